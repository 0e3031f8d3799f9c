"""The files a sweep writes from its run records: ``results.csv``, ``summary.md``, plots.

``results.csv``: one row per run of the plan that has a record, in plan order: ``id``,
``status``, the varied parameters, every metric as ``target.metric`` (empty where not
computed, e.g. a failed run or "not settled"), ``wall_time`` and the first line of ``error``.

``summary.md``: per controller of the scenario (a component with a ``tau`` output), the
distributions over the ok runs (n, min, 5/25/50/75/95 % quantiles, max) of IAE, barrier usage
and peak |τ| per metric target, the worst run of each (highest total IAE, highest barrier
usage, highest peak |τ|) with its parameters, and every failed run with its error. With one
controller every target of the scenario is its; with several, a target belongs to the
controller whose variable it measures and the others are listed under "closed loop".

``plots/distributions.png`` (histograms of the per-run total IAE, maximum barrier usage and
maximum peak |τ|, one panel per unit so that forces and moments are never mixed) and
``plots/parameters.png`` (each of them against each numeric varied parameter, on a log axis when
the parameter is log-distributed); every axis carries its unit and every figure a title.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

import numpy as np

QUANTILES = (0.05, 0.25, 0.5, 0.75, 0.95)
KINDS = (("iae", "IAE"), ("barrier_usage", "barrier usage"), ("peak_tau", "peak |τ|"))


def write_reports(report, plots: bool = True) -> list[Path]:
    """Write results.csv, summary.md and (if matplotlib is there) the plots; return the paths."""
    out = Path(report.out)
    records = [r for r in report.records if r is not None]
    files = [write_csv(out / "results.csv", report.plan, records)]
    groups = metric_groups(report.plan.scenario)
    files.append(write_summary(out / "summary.md", report, records, groups))
    if plots:
        files += write_plots(out / "plots", report.plan, records, groups)
    return files


# ---- csv --------------------------------------------------------------------------------
def metric_columns(records: list[dict]) -> list[str]:
    cols: dict[str, None] = {}
    for rec in records:
        for target, values in (rec.get("metrics") or {}).items():
            for name in values:
                cols[f"{target}.{name}"] = None
    return list(cols)


def write_csv(path: Path, plan, records: list[dict]) -> Path:
    params = [v.name for v in plan.varies]
    metrics = metric_columns(records)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["id", "status", *params, *metrics, "wall_time", "error"])
        for rec in records:
            flat = {f"{t}.{m}": v for t, vals in (rec.get("metrics") or {}).items()
                    for m, v in vals.items()}
            row = [rec["id"], rec["status"]]
            row += [_cell(rec["parameters"].get(p)) for p in params]
            row += [_cell(flat.get(m)) for m in metrics]
            row += [_cell(rec.get("wall_time")), (rec.get("error") or "").splitlines()[0]
                    if rec.get("error") else ""]
            w.writerow(row)
    return path


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value)
    return str(value)


# ---- grouping of metric targets by controller -------------------------------------------------
def _is_controller(spec) -> bool:
    return any(p.causality == "output" and p.name.split("[")[0] == "tau"
               for p in spec.ports.values())


def metric_groups(scenario) -> dict[str, dict]:
    """``{section title: {"targets": {target: signal}}}``: per controller, its targets."""
    if scenario is None:
        return {}
    controllers = [n for n, s in scenario.components.items() if _is_controller(s)]
    targets = {m.name: m for m in scenario.metrics}
    groups: dict[str, dict] = {}
    for name in controllers:
        spec = scenario.components[name]
        title = f"{spec.type or spec.fmu.name} (`{name}`)"
        if len(controllers) == 1:
            mine = targets
        else:
            mine = {t: m for t, m in targets.items() if m.signal.split(".")[0] == name}
        groups[title] = {"component": name, "targets": mine}
    if len(controllers) != 1:
        rest = {t: m for t, m in targets.items()
                if len(controllers) == 0 or m.signal.split(".")[0] not in controllers}
        if rest:
            groups["closed loop" if controllers else "metrics"] = {"component": None,
                                                                   "targets": rest}
    return groups


def _values(records: list[dict], target: str, metric: str) -> list[tuple[float, dict]]:
    out = []
    for rec in records:
        v = (rec.get("metrics") or {}).get(target, {}).get(metric)
        if rec["status"] == "ok" and v is not None and math.isfinite(v):
            out.append((float(v), rec))
    return out


def _kind_targets(group: dict, kind: str) -> list[tuple[str, str]]:
    """(target, metric name) pairs of a kind in a group."""
    pairs = []
    for target, spec in group["targets"].items():
        if kind == "peak_tau":
            if "peak_abs" in spec.metrics and spec.signal.split(".", 1)[1].split("[")[0] == "tau":
                pairs.append((target, "peak_abs"))
        elif kind in spec.metrics:
            pairs.append((target, kind))
    return pairs


def per_run(records: list[dict], group: dict, kind: str,
            pairs: list[tuple[str, str]] | None = None) -> list[tuple[float, dict]]:
    """Per ok run, the kind's aggregate over ``pairs`` (default: every target of the kind):
    IAE summed over targets, the others' maximum."""
    pairs = _kind_targets(group, kind) if pairs is None else pairs
    out: list[tuple[float, dict]] = []
    if not pairs:
        return out
    for rec in records:
        if rec["status"] != "ok":
            continue
        vals = [(rec.get("metrics") or {}).get(t, {}).get(m) for t, m in pairs]
        vals = [v for v in vals if v is not None and math.isfinite(v)]
        if vals:
            out.append((float(sum(vals)) if kind == "iae" else float(max(vals)), rec))
    return out


# ---- summary.md ---------------------------------------------------------------------------
def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def _params(rec: dict) -> str:
    return ", ".join(f"{k} = {_fmt(v)}" for k, v in rec["parameters"].items()) or "(nominal)"


def write_summary(path: Path, report, records: list[dict], groups: dict) -> Path:
    plan = report.plan
    counts = {s: sum(1 for r in records if r["status"] == s) for s in ("ok", "failed", "timeout")}
    missing = len(plan.runs) - len(records)
    lines = [f"# Sweep of {Path(plan.source).name}", ""]
    if plan.scenario is not None and plan.scenario.title:
        lines += [f"{plan.scenario.title}", ""]
    lines += [f"* variations: {', '.join(f'`{v.text or v.name}`' for v in plan.varies) or 'none'}",
              f"* samples: {plan.samples if any(v.random for v in plan.varies) else '-'}, "
              f"seed: {plan.seed}",
              f"* runs: {len(plan.runs)} planned; {counts['ok']} ok, {counts['failed']} failed, "
              f"{counts['timeout']} timed out" + (f", {missing} not run" if missing else ""),
              f"* this invocation: {report.ran} run, {report.skipped} skipped (finished before)",
              ""]
    header = "| target | n | min | q05 | q25 | median | q75 | q95 | max |"
    sep = "|---|---:|---:|---:|---:|---:|---:|---:|---:|"
    for title, group in groups.items():
        lines += [f"## {title}", ""]
        any_kind = False
        for kind, label in KINDS:
            pairs = _kind_targets(group, kind)
            if not pairs:
                continue
            any_kind = True
            lines += [f"### {label}", "", header, sep]
            for target, metric in pairs:
                vals = np.array([v for v, _ in _values(records, target, metric)])
                if len(vals):
                    qs = np.quantile(vals, QUANTILES)
                    cells = [len(vals), vals.min(), *qs, vals.max()]
                else:
                    cells = [0] + ["-"] * 7
                lines.append(f"| {_md(target)} | " + " | ".join(_fmt(c) for c in cells) + " |")
            lines.append("")
        if not any_kind:
            lines += ["(no IAE, barrier usage or peak |τ| metric in the scenario)", ""]
            continue
        worst = []
        for kind, label in KINDS:
            agg = per_run(records, group, kind)
            if agg:
                value, rec = max(agg, key=lambda x: x[0])
                what = "total IAE" if kind == "iae" else f"max {label}"
                worst.append(f"| {_md(what)} | {_fmt(value)} | `{rec['id']}` | "
                             f"{_md(_params(rec))} |")
        if worst:
            lines += ["### Worst case", "", "| criterion | value | run | parameters |",
                      "|---|---:|---|---|", *worst, ""]
    bad = [r for r in records if r["status"] != "ok"]
    if bad:
        lines += ["## Failed runs", "", "| run | status | parameters | error |",
                  "|---|---|---|---|"]
        for rec in bad:
            err = _md(first_cause(rec.get("error") or ""))
            lines.append(f"| `{rec['id']}` | {rec['status']} | {_md(_params(rec))} | {err} |")
        lines.append("")
    path.write_text("\n".join(lines))
    return path


def first_cause(text: str, width: int = 240) -> str:
    """The most telling line of an error: an FMU log error, else the first line."""
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    for ln in lines:
        if "[Error]" in ln:
            return ln[:width]
    return " ".join(lines[:2])[:width] if lines else ""


# ---- plots ----------------------------------------------------------------------------
def _unit(scenario, signal: str) -> str:
    """Unit of a recorded signal ``component.variable[i]`` ("" when unknown)."""
    comp, _, var = signal.partition(".")
    spec = scenario.components.get(comp) if scenario is not None else None
    if spec is None:
        return ""
    port = spec.ports.get(var) or spec.ports.get(var.split("[")[0])
    return (getattr(port, "unit", "") or "") if port is not None else ""


def _axis_label(what: str, kind: str, unit: str) -> str:
    """A metric axis label with its unit: IAE in signal unit × s, barrier usage in Δ."""
    unit = unit.replace(".", "·")
    if kind == "iae":
        return f"{what} [{unit + '·s' if unit else 's × signal unit'}]"
    if kind == "barrier_usage":
        return f"{what} [fraction of Δ]"
    return f"{what} [{unit or 'signal unit'}]"


def plot_series(plan, groups: dict, records: list[dict]) -> list[tuple[str, list]]:
    """``[(axis label, [(value, record)])]``: per controller group and metric kind, one series
    per unit (so that N and N·m, or m and rad, are never summed or maxed together)."""
    series = []
    for group in groups.values():
        for kind, label in KINDS:
            by_unit: dict[str, list] = {}
            for target, metric in _kind_targets(group, kind):
                unit = "" if kind == "barrier_usage" else _unit(plan.scenario,
                                                                 group["targets"][target].signal)
                by_unit.setdefault(unit, []).append((target, metric))
            for unit, pairs in by_unit.items():
                agg = per_run(records, group, kind, pairs)
                if agg:
                    what = "total IAE" if kind == "iae" else f"max {label}"
                    prefix = (f"{group['component']}: " if len(groups) > 1 and group["component"]
                              else "")
                    series.append((_axis_label(prefix + what, kind, unit), agg))
    return series


def _log_distributed(vary, x: np.ndarray) -> bool:
    """A parameter drawn log-uniformly or on a geometric grid (or spanning two decades)."""
    if vary.kind == "loguniform" or "geomspace" in vary.text:
        return True
    u = np.unique(x)
    if len(u) < 2 or u.min() <= 0:
        return False
    ratios = u[1:] / u[:-1]
    return bool(u.max() > 100 * u.min() or (len(u) >= 3 and np.ptp(np.log(ratios)) < 1e-6
                                             and ratios[0] > 1.5))


def _plain(axis) -> None:
    """Plain tick labels (no offset or scientific notation) on a linear axis."""
    from matplotlib.ticker import ScalarFormatter

    if axis.get_scale() == "linear":
        fmt = ScalarFormatter(useOffset=False)
        fmt.set_scientific(False)
        axis.set_major_formatter(fmt)


def write_plots(folder: Path, plan, records: list[dict], groups: dict) -> list[Path]:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.ticker import MaxNLocator

    series = plot_series(plan, groups, records)
    if not series:
        return []
    folder.mkdir(parents=True, exist_ok=True)
    files = []
    n_bad = sum(1 for r in records if r["status"] != "ok")
    stem = Path(plan.source).stem
    fig = Figure(figsize=(4.2 * len(series), 3.4), layout="constrained")
    FigureCanvasAgg(fig)
    for i, (label, agg) in enumerate(series):
        ax = fig.add_subplot(1, len(series), i + 1)
        ax.hist([v for v, _ in agg], bins=min(30, max(5, int(math.sqrt(len(agg))) + 1)),
                color="tab:blue", alpha=0.8)
        ax.set_xlabel(label)
        ax.set_ylabel("runs [count]")
        ax.yaxis.set_major_locator(MaxNLocator(integer=True))
        _plain(ax.xaxis)
    fig.suptitle(f"{stem}: distributions over {len(records) - n_bad} ok runs"
                 + (f", {n_bad} failed (not shown)" if n_bad else ""))
    files.append(folder / "distributions.png")
    fig.savefig(files[-1], dpi=110)
    numeric = [v for v in plan.varies
               if all(isinstance(r["parameters"].get(v.name), (int, float))
                      and not isinstance(r["parameters"].get(v.name), bool) for r in records)]
    if numeric:
        fig = Figure(figsize=(3.8 * len(numeric), 3.0 * len(series)), layout="constrained")
        FigureCanvasAgg(fig)
        for i, (label, agg) in enumerate(series):
            for j, v in enumerate(numeric):
                ax = fig.add_subplot(len(series), len(numeric), i * len(numeric) + j + 1)
                x = np.array([rec["parameters"][v.name] for _, rec in agg], dtype=float)
                y = np.array([val for val, _ in agg])
                ax.scatter(x, y, s=14, alpha=0.8)
                if _log_distributed(v, x):
                    ax.set_xscale("log")
                unit = _unit(plan.scenario, v.name)
                ax.set_xlabel(f"{v.name} [{unit.replace('.', '·') or '–'}]")
                ax.set_ylabel(label)
                _plain(ax.xaxis)
                _plain(ax.yaxis)
        fig.suptitle(f"{stem}: metrics against the varied parameters ({len(records) - n_bad} "
                     "ok runs)")
        files.append(folder / "parameters.png")
        fig.savefig(files[-1], dpi=110)
    return files


def _md(text: str) -> str:
    """Text safe inside a Markdown table cell."""
    return text.replace("|", "\\|")
