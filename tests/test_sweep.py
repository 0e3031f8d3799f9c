"""Parameter sweeps on Dask: planning, runs on a local cluster and on a separately started
scheduler and worker, failures and timeouts recorded, re-runs that skip finished work.

Runs use a 2 s version of the ROV position task with the BLF controller (2000 steps).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import distributed
import pytest

from l1fmu.errors import L1fmuError, ScenarioError
from l1fmu.sweep import apply_parameters, parse_vary, plan, run_sweep

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def scenario(tmp_path_factory) -> Path:
    """rov_position_blf.toml with a 2 s experiment."""
    text = (ROOT / "scenarios" / "rov_position_blf.toml").read_text()
    assert "\nstop = 20.0\n" in text
    path = tmp_path_factory.mktemp("scenario") / "blf_short.toml"
    path.write_text(text.replace("\nstop = 20.0\n", "\nstop = 2.0\n"))
    return path


@pytest.fixture(scope="module")
def fmus(tmp_path_factory) -> Path:
    """An empty folder: the first sweep exports the three FMUs it needs into it."""
    return tmp_path_factory.mktemp("sweep_fmus")


@pytest.fixture(scope="module")
def cluster():
    """One local cluster (2 worker processes, 1 thread each) shared by the later tests."""
    from distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=":0") as c:
        yield c


def records(out: Path) -> list[dict]:
    return [json.loads(line) for line in (out / "runs.jsonl").read_text().splitlines()]


def direct_metrics(scenario: Path, parameters: dict) -> dict:
    """The same run done in this process with the in-process engine."""
    from l1fmu.metrics.evaluate import evaluate
    from l1fmu.cosim.scenario import parse_scenario
    from l1fmu.runner import simulate

    text = scenario.read_text()
    sc = parse_scenario(apply_parameters(tomllib.loads(text), parameters), str(scenario), text,
                        scenario.parent)
    return json.loads(json.dumps(evaluate(sc.metrics, simulate(sc, "direct"))))


def extraction_folders(root: Path) -> list[Path]:
    return [p.parent for p in root.rglob("modelDescription.xml")]


# ---- planning (no cluster) ------------------------------------------------------------------
def test_parse_vary_forms_and_errors():
    v = parse_vary("ctrl.gamma_theta=5e3,5e4,5e5")
    assert (v.name, v.kind, v.values) == ("ctrl.gamma_theta", "grid", (5e3, 5e4, 5e5))
    assert parse_vary("ctrl.k_v[1]=normal(850,50)").args == (850.0, 50.0)
    assert parse_vary("rov.added_mass_scale = loguniform(0.5, 2)").kind == "loguniform"
    assert parse_vary("ctrl.regressor=nu_inf,norm").values == ("nu_inf", "norm")
    assert parse_vary("ctrl.omega_bar=linspace(1,2,3)").values == (1.0, 1.5, 2.0)
    for bad, needle in [("ctrl.gamma_theta", "NAME=SPEC"), ("gamma=1,2", "component.parameter"),
                        ("ctrl.g=beta(1,2)", "unknown function 'beta'"),
                        ("ctrl.g=uniform(2,1)", "a < b"), ("ctrl.g=normal(1,0)", "sigma > 0"),
                        ("ctrl.g=loguniform(0,1)", "0 < a < b"), ("ctrl.g=1,1", "repeated"),
                        ("ctrl.g=uniform(1)", "2 numbers"), ("ctrl.g[a]=1", "component.parameter")]:
        with pytest.raises(L1fmuError, match=needle.replace("(", r"\(").replace(")", r"\)")):
            parse_vary(bad)


def test_plan_grid_times_samples_reproducible(scenario):
    varies = ["ctrl.gamma_theta=5e4,5e5,5e6", "rov.added_mass_scale=uniform(0.8,1.2)"]
    runs = plan(scenario, varies, samples=2, seed=7)
    assert len(runs) == 6 and len({r.id for r in runs}) == 6
    assert [r.parameters["ctrl.gamma_theta"] for r in runs] == [5e4, 5e4, 5e5, 5e5, 5e6, 5e6]
    # common random numbers: sample j has the same draw at every grid point
    draws = [r.parameters["rov.added_mass_scale"] for r in runs]
    assert draws[0::2] == [draws[0]] * 3 and draws[1::2] == [draws[1]] * 3
    assert all(0.8 <= d < 1.2 for d in draws) and draws[0] != draws[1]
    # same seed: same runs; more samples keep the earlier ones; another seed: other draws
    assert [r.id for r in plan(scenario, varies, samples=2, seed=7)] == [r.id for r in runs]
    more = plan(scenario, list(reversed(varies)), samples=3, seed=7)
    assert {r.id for r in runs} <= {r.id for r in more}
    assert plan(scenario, varies, samples=2, seed=8)[0].id != runs[0].id
    # no grid: `samples` runs in total
    assert len(plan(scenario, ["rov.added_mass_scale=normal(1,0.05)"], samples=5)) == 5
    # the id depends on the scenario file's content
    other = scenario.with_name("blf_other.toml")
    other.write_text(scenario.read_text() + "\n# changed\n")
    assert plan(other, varies, samples=2, seed=7)[0].id != runs[0].id


def test_plan_lists_every_problem_before_running(scenario):
    with pytest.raises(ScenarioError) as info:
        plan(scenario, ["ctrl.gamma_thta=1,2", "plant.mass=1,2", "rov.eta=0,1",
                        "ctrl.regressor=uniform(0,1)", "ctrl.gamma_theta=-1,5"], samples=2)
    text = str(info.value)
    assert "5 problem(s)" in text
    for needle in ["no parameter 'gamma_thta'", "did you mean 'gamma_theta'",
                   "unknown component 'plant'", "'eta' is an output", "needs a Real parameter",
                   "below its minimum"]:
        assert needle in text
    with pytest.raises(L1fmuError, match="--samples"):
        plan(scenario, ["rov.added_mass_scale=uniform(0.8,1.2)"])


def test_a_grid_value_that_fails_a_parameter_check_is_found_before_running(scenario):
    """e_x0[1] = 2 puts the start outside delta_ex = 1.1, known from the parameters alone."""
    with pytest.raises(ScenarioError) as info:
        plan(scenario, ["ctrl.e_x0[1]=0.5,2.0", "ctrl.mu_bounds[1]=0.3,5.0"])
    text = str(info.value)
    assert "2 problem(s)" in text
    assert "--vary ctrl.e_x0[1]: value 2.0" in text and "|e_x0[1]| = 2 must be below" in text
    assert ("--vary ctrl.mu_bounds[1]: value 5.0" in text
            and "'mu_bounds' must be increasing" in text)


def test_apply_parameters_element_and_base(scenario):
    """A varied element overrides that element of the scenario's vector (here in the BLF's
    sub-table), a varied base name the whole vector and the elements varied before."""
    from l1fmu import components
    from l1fmu.cosim.scenario import parse_scenario

    def controller(data):
        return components.create("blf_6dof", **parse_scenario(data).components["ctrl"].parameters)

    data = tomllib.loads(scenario.read_text())
    out = apply_parameters(data, {"ctrl.k_v[1]": 900.0, "ctrl.gamma_theta": 1e4})
    ctrl = controller(out)
    assert ctrl.v("k_v").tolist() == [900.0] + [850.0] * 5
    assert ctrl.v("gamma_theta")[0] == 1e4
    assert data["components"]["ctrl"]["parameters"]["gamma_theta"] == 5e5  # not modified
    again = apply_parameters(out, {"ctrl.k_v": 700.0})
    assert "k_v[1]" not in again["components"]["ctrl"]["parameters"]
    assert controller(again).v("k_v").tolist() == [700.0] * 6


def worker_task(scenario: Path, text: str, parameters: dict) -> dict:
    """A sweep task as the client submits it, for the in-process engine."""
    return {"id": "t", "index": 0, "parameters": parameters, "text": text,
            "source": str(scenario), "base_dir": str(scenario.parent), "engine": "direct"}


def test_a_worker_parses_the_scenario_once_and_each_run_gives_the_same_bits(scenario,
                                                                             monkeypatch):
    """Runs in a worker take the scenario parsed once and replace the varied components'
    parameters (both components here, one of them in the BLF's sub-table): each run equals
    the scenario parsed from the dict with the values applied, to the bit."""
    from l1fmu.cosim import scenario as scenario_module
    from l1fmu.metrics.evaluate import evaluate
    from l1fmu.runner import simulate
    from l1fmu.sweep.worker import execute

    parses = []
    parse = scenario_module.parse_scenario
    monkeypatch.setattr(scenario_module, "parse_scenario",
                        lambda *args, **kw: parses.append(args[1]) or parse(*args, **kw))
    text = scenario.read_text() + "\n# parsed once per worker (test_sweep)\n"
    runs = [{"ctrl.k_v[1]": 900.0, "ctrl.gamma_theta": 1e4, "rov.added_mass_scale": 1.1},
            {"ctrl.gamma_theta": 5e4, "rov.added_mass_scale": 0.9}]
    records = [execute(worker_task(scenario, text, params)) for params in runs]
    assert parses == [str(scenario)]   # one parse for both runs
    results = []
    for params, rec in zip(runs, records):
        sc = parse(apply_parameters(tomllib.loads(text), params), str(scenario), text,
                   scenario.parent)
        result = simulate(sc, "direct")
        results.append(result)
        assert rec["status"] == "ok", rec["error"]
        assert rec["metrics"] == evaluate(sc.metrics, result)
    assert results[0].data.tolist() != results[1].data.tolist()  # the values took effect
    # the scenario a run builds its master from, against a second parse: the same run
    from l1fmu.sweep.spec import varied_scenario

    data = tomllib.loads(text)
    mine = simulate(varied_scenario(parse(data, str(scenario), text, scenario.parent), data,
                                    runs[0], text), "direct")
    assert mine.time.tobytes() == results[0].time.tobytes()
    assert mine.data.tobytes() == results[0].data.tobytes()


def test_a_refused_value_in_a_worker_gives_the_error_of_a_full_parse(scenario):
    """One refused value in each of two components: the run's error is the text
    parse_scenario gives for the dict with those values, lines included."""
    from l1fmu.cosim.scenario import parse_scenario, with_parameters
    from l1fmu.sweep.worker import execute

    text = scenario.read_text()
    params = {"rov.added_mass_scale": -1.0, "ctrl.e_x0[1]": 2.0, "ctrl.mu_bounds[1]": 5.0}
    with pytest.raises(ScenarioError) as info:
        parse_scenario(apply_parameters(tomllib.loads(text), params), str(scenario), text,
                       scenario.parent)
    assert len(info.value.problems) == 3 and "(line " in str(info.value)
    rec = execute(worker_task(scenario, text, params))
    assert (rec["status"], rec["error_type"]) == ("failed", "ScenarioError")
    assert rec["error"] == str(info.value)
    with pytest.raises(L1fmuError, match="has no component plant"):
        with_parameters(parse_scenario(tomllib.loads(text)), {"plant": {}})


# ---- on Dask ----------------------------------------------------------------------------
def test_local_cluster_sweep_matches_in_process_runs(scenario, fmus, tmp_path, monkeypatch):
    """6 runs on a 2-worker local cluster (FMUs, instances reused) = the same runs done one
    by one in this process with in-process components, exactly."""
    worker_tmp = tmp_path / "worker_tmp"
    worker_tmp.mkdir()
    monkeypatch.setenv("TMPDIR", str(worker_tmp))  # the workers' FMU extraction folders
    seen = []
    out = tmp_path / "out"
    report = run_sweep(scenario, ["ctrl.gamma_theta=5e4,5e5,5e6",
                                  "rov.added_mass_scale=uniform(0.8,1.2)"],
                       samples=2, seed=3, out=out, workers=2, fmu_dir=fmus,
                       progress=lambda done, total, rec: seen.append((done, total, rec["id"])))
    assert report.ran == 6 and report.skipped == 0 and report.count("ok") == 6
    assert [s[:2] for s in seen] == [(i, 6) for i in range(1, 7)]
    recs = records(out)
    assert len(recs) == 6 and {r["id"] for r in recs} == {r.id for r in report.plan.runs}
    assert len({r["worker"] for r in recs}) == 2
    assert any(r["fmu_instances"] == "reused" for r in recs)
    for rec in recs:
        assert rec["status"] == "ok" and rec["error"] is None and rec["sim_time"] == 2.0
        assert rec["metrics"] == direct_metrics(scenario, rec["parameters"]), rec["id"]
    rows = (out / "results.csv").read_text().splitlines()
    assert len(rows) == 7
    assert rows[0].startswith("id,status,ctrl.gamma_theta,rov.added_mass_scale,x.iae")
    summary = (out / "summary.md").read_text()
    assert "## blf_6dof (`ctrl`)" in summary and "### Worst case" in summary
    assert "barrier e_x[1]" in summary and "tau[1]" in summary
    assert (out / "plots" / "distributions.png").stat().st_size > 1000
    assert (out / "plots" / "parameters.png").stat().st_size > 1000
    assert json.loads((out / "sweep.json").read_text())["runs"] == 6
    assert extraction_folders(worker_tmp) == []  # every FMU extraction was removed


def test_failing_run_recorded_and_rerun_skips_finished(scenario, fmus, cluster, tmp_path):
    """dv0[6] = 0.8 puts e_v(0)[6] = 0.2 + 0.8 beyond delta_ev = 0.9 (a start that depends on the
    plant's η, so found at initialisation): the BLF refuses to start (ConstraintViolation); the
    other runs complete. A re-run runs only the failed ones again."""
    varies = ["ctrl.dv0[6]=0.0,0.8", "ctrl.gamma_theta=5e4,5e5"]
    out = tmp_path / "out"
    first = run_sweep(scenario, varies, out=out, scheduler=cluster.scheduler_address,
                      fmu_dir=fmus, plots=False)
    assert first.ran == 4 and first.count("ok") == 2 and first.count("failed") == 2
    for rec in records(out):
        if rec["parameters"]["ctrl.dv0[6]"] == 0.8:
            assert rec["status"] == "failed" and rec["error_type"] == "SimulationFailed"
            assert "ConstraintViolation" in rec["error"] and "delta_ev" in rec["error"]
            assert rec["metrics"] == {}
        else:
            assert rec["status"] == "ok" and rec["metrics"]["x"]["iae"] > 0
    summary = (out / "summary.md").read_text()
    assert "## Failed runs" in summary and "ConstraintViolation" in summary

    ran = []
    second = run_sweep(scenario, varies, out=out, scheduler=cluster.scheduler_address,
                       fmu_dir=fmus, plots=False,
                       progress=lambda d, t, rec: ran.append(rec["parameters"]))
    assert second.ran == 2 and second.skipped == 2 and len(ran) == 2
    assert all(p["ctrl.dv0[6]"] == 0.8 for p in ran)  # only the failed runs ran again
    assert len(records(out)) == 6 and second.count("failed") == 2
    assert len((out / "results.csv").read_text().splitlines()) == 5

    third = run_sweep(scenario, varies, out=out, scheduler=cluster.scheduler_address,
                      fmu_dir=fmus, retry_failed=False, plots=False)
    assert third.ran == 0 and third.skipped == 4 and len(records(out)) == 6


def test_timeout_recorded_and_worker_survives(fmus, cluster, tmp_path):
    # the full 20 s task (20 000 steps, several seconds a run): far beyond a 0.05 s limit on any
    # machine, yet a timed-out run stops at the first check (step 1000)
    scenario = ROOT / "scenarios" / "rov_position_blf.toml"
    varies = ["ctrl.gamma_theta=5e4,5e5"]
    out = tmp_path / "out"
    first = run_sweep(scenario, varies, out=out, scheduler=cluster.scheduler_address,
                      fmu_dir=fmus, timeout=0.05, plots=False)
    assert first.count("timeout") == 2
    assert all("time limit of 0.05 s" in r["error"] for r in records(out))
    with distributed.Client(cluster) as client:
        assert len(client.scheduler_info()["workers"]) == 2
    again = run_sweep(scenario, varies, out=out, scheduler=cluster.scheduler_address,
                      fmu_dir=fmus, plots=False)
    assert again.ran == 2 and again.count("ok") == 2


def test_sweep_on_separately_started_scheduler_and_worker(scenario, fmus, tmp_path):
    """`dask scheduler` and `dask worker` as their own processes on loopback."""
    sched_file = tmp_path / "scheduler.json"
    worker_tmp = tmp_path / "worker_tmp"
    worker_tmp.mkdir()
    env = dict(os.environ, TMPDIR=str(worker_tmp))
    logs = tmp_path / "logs"
    logs.mkdir()
    procs = []

    def start(args, name):
        log = (logs / f"{name}.log").open("w")
        procs.append(subprocess.Popen([sys.executable, "-m", *args], stdout=log,
                                      stderr=subprocess.STDOUT, env=env, cwd=tmp_path,
                                      start_new_session=True))

    try:
        start(["distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", "0",
               "--no-dashboard", "--scheduler-file", str(sched_file), "--idle-timeout", "300"],
              "scheduler")
        deadline = time.monotonic() + 60
        while not sched_file.is_file() and time.monotonic() < deadline:
            assert procs[0].poll() is None, (logs / "scheduler.log").read_text()
            time.sleep(0.1)
        address = json.loads(sched_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        start(["distributed.cli.dask_worker", "--scheduler-file", str(sched_file),
               "--nworkers", "1", "--nthreads", "1", "--no-dashboard", "--death-timeout", "60",
               "--local-directory", str(tmp_path / "dask_local")], "worker")
        out = tmp_path / "out"
        report = run_sweep(scenario, ["ctrl.k_v[1]=800,900"], out=out, scheduler=address,
                           fmu_dir=fmus, plots=False)
        assert report.count("ok") == 2
        recs = records(out)
        assert {r["worker"] for r in recs} != {None} and len({r["worker"] for r in recs}) == 1
        assert recs[0]["metrics"]["x"]["iae"] > 0 and recs[0]["fmu_instances"] == "new"
        assert recs[1]["fmu_instances"] == "reused"
    finally:
        for proc in reversed(procs):  # worker first, then the scheduler
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
    assert all(p.returncode is not None for p in procs)
    assert extraction_folders(worker_tmp) == []
