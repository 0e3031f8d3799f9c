"""The paper's claims, each with a verdict under our reading, measured from the report's tables.

``claims(tables)`` takes the tables of ``l1fmu.analysis.report`` (the dicts that go into
``report.json``) and returns one dict per claim: ``claim`` (the paper's statement), ``verdict``,
``evidence``, ``why`` and ``values`` (every number the text cites, by name). Every number in
the text is formatted from a table value; none is typed in.
"""

from __future__ import annotations

from .formatting import num, sci

AXES6 = ("u", "v", "w", "p", "q", "r")


def _pct(v, digits: int = 2) -> str:
    """A signed relative change, "+14.8 %"."""
    s = num(abs(v), digits + 1)
    return ("−" if v < 0 else "+") + s + " %"


def _rows(table: dict, key: str) -> dict:
    return {r[key]: r for r in table["rows"]}


def claims(tables: dict) -> list[dict]:
    """The claims of the paper with verdict, evidence and reason (see the module docstring)."""
    out: list[dict] = []

    def add(claim, verdict, evidence, why, values):
        out.append({"claim": claim, "verdict": verdict, "evidence": evidence, "why": why,
                    "values": values})

    t1 = _rows(tables["table1"], "key")

    def one(key, c):
        return t1[key][f"{c} (ours)"]

    def paper(key, c):
        return t1[key][f"{c} (paper)"]

    sb, sl = one("settling_time", "BLF"), one("settling_time", "L1")
    similar = sb is not None and sl is not None and abs(sb - sl) <= 0.15 * max(sb, sl)
    add(f"Case I: both controllers settle in similar times "
        f"(paper {num(paper('settling_time', 'BLF'))} s "
        f"vs {num(paper('settling_time', 'L1'))} s).",
        "holds" if similar else "does not hold",
        f"BLF {num(sb, column='settling')} s, L1 {num(sl, column='settling')} s.",
        "Both track the paper's reference model A_m." if similar else
        "A settling time needs the band to hold to the end of the run.",
        {"BLF settling": sb, "L1 settling": sl})
    ob, ol = one("overshoot", "BLF"), one("overshoot", "L1")
    add(f"Case I: the BLF controller shows no overshoot (paper {num(paper('overshoot', 'BLF'))} % "
        f"vs {num(paper('overshoot', 'L1'))} % for L1).",
        "holds" if ob is not None and ob < 0.5 else "does not hold",
        f"BLF {num(ob, 3)} %, L1 {num(ol, 3)} %.",
        "Under our reading the BLF 'predictor' is the reference model x̂̈ = −x̂ − 1.4x̂̇ + r (the "
        "paper's A_m, lightly damped), whose own unit-step response overshoots; the BLF follows "
        "it closely and overshoots as much. No overshoot would need an over-damped reference "
        "model, which the paper does not give.",
        {"BLF overshoot": ob, "L1 overshoot": ol})
    keys = ("ietr", "iae", "rmse")
    better = [k for k in keys if (t1[k]["BLF vs L1 % (ours)"] or 0.0) < 0.0]
    ratio_iae = {c: paper("iae", c) / one("iae", c) for c in ("BLF", "L1")}
    ratio_tr = {c: paper("iae", c) / paper("ietr", c) for c in ("BLF", "L1")}
    add("Case I (Table 1): BLF has lower TR, IAE and RMSE than standard L1.",
        "holds in direction, not in size" if len(better) == 3 else
        ("partly" if better else "does not hold"),
        "BLF vs L1: TR {}, IAE {}, RMSE {} (paper: {}, {}, {}).".format(
            *(_pct(t1[k]["BLF vs L1 % (ours)"]) for k in keys),
            *(_pct(t1[k]["BLF vs L1 % (paper)"]) for k in keys)),
        "Both controllers reproduce the same reference model; what differs is the residual "
        f"tracking error, small for both. The paper's IAE ({num(paper('iae', 'BLF'), 3)} and "
        f"{num(paper('iae', 'L1'), 3)}) is {num(ratio_iae['BLF'], 3)}× and "
        f"{num(ratio_iae['L1'], 3)}× what a unit step gives, so the paper's reference signal is "
        f"unknown; its IAE/TR ratios ({num(ratio_tr['BLF'], 3)} and {num(ratio_tr['L1'], 3)}) "
        "cannot come from one signal (IAE and the trapezoid of |e| agree up to zero crossings).",
        {**{f"{k} change ours": t1[k]["BLF vs L1 % (ours)"] for k in keys},
         **{f"{k} change paper": t1[k]["BLF vs L1 % (paper)"] for k in keys},
         **{f"paper IAE / ours {c}": v for c, v in ratio_iae.items()},
         **{f"paper IAE / TR {c}": v for c, v in ratio_tr.items()}})
    cons = tables["constraints"]["rows"]
    worst_x, worst_v = max(r["max e_x"] for r in cons), max(r["max e_v"] for r in cons)
    matched_cons = [r for r in cons if "@" not in r["scenario"] and "xy" not in r["scenario"]]
    mx = max(r["max e_x"] for r in matched_cons)
    viol = sum(r["violations"] or 0 for r in cons)
    ok = viol == 0 and worst_x < 1 and worst_v < 1
    add("The position and velocity error constraints are never violated (Theorem 1).",
        "holds" if ok else "does not hold",
        f"Largest barrier usage over every BLF run: e_x {num(worst_x, 3)}, e_v {num(worst_v, 3)} "
        f"of Δ; {viol} violating communication points.",
        "The largest usage is Table 2's initial error itself, in the runs that keep it (the "
        "asymmetric start and the x/y sequence); from matched starts the largest e_x usage is "
        f"{num(mx, 3)}: these experiments never press the barriers.",
        {"max e_x": worst_x, "max e_v": worst_v, "violations": viol, "matched max e_x": mx})

    s3, s3a = tables["table3"]["summary"], tables["table3_asymmetric"]["summary"]
    l1 = _rows(tables["l1_rows"], "run")
    lit, oneg, tuned = (l1["rov_velocity_l1@paper"], l1["rov_velocity_l1@paper_one_gamma"],
                        l1["rov_velocity_l1"])
    all_axes = s3["number of axes BLF lower"] == len(AXES6)
    add(f"Velocity task (Table 3): BLF beats standard L1 on every axis (Σ IAE "
        f"{num(s3['Σ IAE BLF (paper)'])} vs {num(s3['Σ IAE L1 (paper)'])}).",
        ("holds in direction, not in size" if all_axes else "does not hold")
        + " (matched starts)",
        f"Matched starts: Σ IAE BLF {num(s3['Σ IAE BLF'])} vs L1 {num(s3['Σ IAE L1'])} "
        f"({_pct(s3['Σ IAE BLF vs L1 %'])}; paper {_pct(s3['Σ IAE BLF vs L1 % (paper)'])}); BLF "
        f"lower on {s3['number of axes BLF lower']} axes "
        f"({', '.join(s3['axes BLF lower']) or 'none'}). "
        f"Asymmetric start of Table 2 (BLF with e_x(0), L1 from rest): BLF "
        f"{num(s3a['Σ IAE BLF'])} vs {num(s3a['Σ IAE L1'])} ({_pct(s3a['Σ IAE BLF vs L1 %'])}). "
        f"Standard L1 as the paper configures it: Σ IAE {num(lit['Σ IAE'], 3)} (Q = I, "
        f"Γ_ω = {num(lit['Γ_ω'])}; overshoot u {num(lit['overshoot u %'], 2)} %, p "
        f"{num(lit['overshoot p %'], 2)} %, q {num(lit['overshoot q %'], 2)} %; not settled: "
        f"{lit['not settled']}), {num(oneg['Σ IAE'], 3)} with one Γ = {sci(oneg['Γ_ω'])}, "
        f"{num(tuned['Σ IAE'], 3)} tuned (Q = diag(M_nom²)).",
        "With matched starts the BLF's advantage over a well-tuned standard L1 is small: fast "
        "adaptation recovers the L1 reference system almost exactly. Against the paper's own "
        "L1 configuration the BLF's lead is large, as the paper says; the gap in the "
        "asymmetric set-up is the BLF's correction of its private initial offset "
        "(ν_d = ν_ref + k_x J⁻¹e_x), not tracking.",
        {"matched BLF": s3["Σ IAE BLF"], "matched L1": s3["Σ IAE L1"],
         "matched change": s3["Σ IAE BLF vs L1 %"], "paper change": s3["Σ IAE BLF vs L1 % (paper)"],
         "axes BLF lower": s3["number of axes BLF lower"],
         "asymmetric BLF": s3a["Σ IAE BLF"], "asymmetric L1": s3a["Σ IAE L1"],
         "asymmetric change": s3a["Σ IAE BLF vs L1 %"], "L1 paper": lit["Σ IAE"],
         "L1 paper one Γ": oneg["Σ IAE"], "L1 tuned": tuned["Σ IAE"]})
    t3a = _rows(tables["table3_asymmetric"], "axis")
    over_a = [f"{a} {num(t3a[f'e_v {a}']['BLF overshoot %'], 3)} %" for a in AXES6
              if (t3a[f"e_v {a}"]["BLF overshoot %"] or 0.0) > 0.5]
    add("Velocity task: the BLF controller has 0 % overshoot on every axis.",
        "holds (matched starts)" if s3["max BLF overshoot %"] < 0.5 else "does not hold",
        f"Matched starts: largest BLF overshoot {num(s3['max BLF overshoot %'], 2)} %. Asymmetric "
        "start: " + (", ".join(over_a) or "none above 0.5 %") + ".",
        "The asymmetric overshoot is the e_x(0) correction: Table 2's initial pitch error "
        "becomes an extra pitch-rate demand on top of the small pitch-rate step.",
        {"matched max": s3["max BLF overshoot %"],
         **{f"asymmetric {a}": t3a[f"e_v {a}"]["BLF overshoot %"] for a in AXES6}})

    pairs = tables["energy"]["rows"]

    def ratio(r):
        v = r["energy BLF / L1 (forces)"]
        return v if v is not None else r["energy BLF / L1 (moments)"]

    matched = [r for r in pairs if r["start"] == "matched"]
    asym = [r for r in pairs if r["start"] != "matched"]
    less = [r for r in matched if r["BLF uses less energy"]]
    g_rows = sorted(tables["gamma"]["rows"], key=lambda r: r["Γ"])
    g_low, g_t2 = g_rows[0], g_rows[-1]
    eff = _rows(tables["effort"], "scenario")
    low_ratio = g_low["energy force"] / eff["rov_position_l1"]["energy force"]
    add("The BLF controller consumes less control energy than standard L1 (Fig. 8 vs Fig. 16).",
        "holds" if len(less) == len(matched) else ("partly" if less else "does not hold"),
        "Energy ratio BLF/L1 (∫τ² dt, forces; moments for case I), matched starts: " + ", ".join(
            f"{r['comparison']} {num(ratio(r), 4)}" for r in matched) + "; peak |τ| ratio up to "
        f"{num(max(r['peak BLF / L1'] for r in matched), 3)}. Asymmetric start: " + ", ".join(
            f"{r['comparison']} {num(ratio(r), 3)}" for r in asym) + f". With Γ = "
        f"{sci(g_low['Γ'])} the position-task ratio is {num(low_ratio, 3)}.",
        "From the same start both controllers need about the same force to make the same "
        "motion against the same damping; the large ratios of the paper's set-up come from "
        "the BLF's private initial offset and the ringing it excites.",
        {**{f"matched {r['comparison']}": ratio(r) for r in matched},
         **{f"asymmetric {r['comparison']}": ratio(r) for r in asym},
         "peak ratio": max(r["peak BLF / L1"] for r in matched), "low Γ ratio": low_ratio})

    ring = _rows(tables["ringing"], "run")

    def band(name, part):
        r = ring[name]
        lo, hi = r[f"{part} band low Hz"], r[f"{part} band high Hz"]
        amp = r[f"{part} ringing peak {'N' if part == 'force' else 'N m'}"]
        span = num(lo, 2) if num(lo, 2) == num(hi, 2) else f"{num(lo, 2)}-{num(hi, 2)}"
        return (f"{span} Hz (peak {num(amp, 3)} "
                f"{'N' if part == 'force' else 'N m'})" if lo is not None else "none")

    ring_names = ("rov_position_blf", "rov_velocity_blf", "rov_position_blf@table2_ex0",
                  "rov_velocity_blf@table2_ex0")
    labels = {"rov_position_blf": "position", "rov_velocity_blf": "velocity",
              "rov_position_blf@table2_ex0": "position, Table 2 e_x(0)",
              "rov_velocity_blf@table2_ex0": "velocity, Table 2 e_x(0)"}
    ch = tables["chatter"]["rows"]
    ref_step = max(ch, key=lambda r: r["step ms"])
    quiet = [r for r in ch if r["peak above 50 Hz"] < 0.1 * ref_step["peak above 50 Hz"]]
    stops = max(quiet, key=lambda r: r["step ms"]) if quiet else None
    at_half = min(ch, key=lambda r: abs(r["step ms"] - 0.5))
    add("The BLF control signals are smooth and well-behaved, without drastic changes "
        "(Figs. 8, 11).",
        "does not hold with Table 2's Γ",
        "Ringing of the BLF's τ in the first seconds (spectral peak per channel): " + "; ".join(
            f"{labels[n]}: forces {band(n, 'force')}, moments {band(n, 'moment')}"
            for n in ring_names) +
        f". Share of τ_X's energy above the high-pass corner: "
        f"{num(g_t2['τ_X energy > 2 Hz %'], 3)} % "
        f"at Γ = {sci(g_t2['Γ'])}, {num(g_low['τ_X energy > 2 Hz %'], 2)} % at Γ = "
        f"{sci(g_low['Γ'])} (peak force {num(g_t2['peak force'])} vs {num(g_low['peak force'])} N, "
        f"set-point IAE x {num(g_t2['IAE x'])} vs {num(g_low['IAE x'])}). The standard L1 is not "
        f"smooth either: in the velocity task {at_half['channel']} chatters at "
        f"{num(at_half['frequency Hz'], 3)} Hz (peak {num(at_half['peak above 50 Hz'], 3)} N "
        f"above the corner at a {num(at_half['step ms'])} ms step); " +
        (f"it stops at a {num(stops['step ms'])} ms step." if stops else
         "it does not stop with a smaller step (" + ", ".join(
             f"{num(r['peak above 50 Hz'], 3)} N at {num(r['step ms'])} ms" for r in ch)
         + "): a closed-loop mode, not a discretisation artefact."),
        "Table 2's Γ makes the adaptation loops fast and lightly damped; the tracking is set by "
        "the reference model, not by Γ.",
        {**{f"{n} {p} {k}": ring[n][f"{p} {k}"] for n in ring_names
            for p in ("force", "moment") for k in ("band low Hz", "band high Hz")},
         **{f"{n} force peak": ring[n]["force ringing peak N"] for n in ring_names},
         **{f"{n} moment peak": ring[n]["moment ringing peak N m"] for n in ring_names},
         **{f"chatter {r['step ms']} ms": r["peak above 50 Hz"] for r in ch},
         "chatter frequency": at_half["frequency Hz"]})

    t3, t3d = _rows(tables["table3"], "axis"), _rows(tables["table3_disturbed"], "axis")
    d_iae = max(abs(t3d[f"e_v {a}"]["BLF IAE"] - t3[f"e_v {a}"]["BLF IAE"]) for a in AXES6)
    add("Tracking is kept under the time-varying disturbance (Fig. 9-11).", "holds",
        f"Largest change of a BLF velocity-task IAE with the disturbance: {num(d_iae, 3)}.",
        "The disturbance is a stand-in (Fig. 5 is not given numerically) of at most a few "
        "hundred newtons, small against Table 2's gains, so this is a weak test.",
        {"largest change": d_iae})

    lag = {(r["scenario"], r["axis"]): r for r in tables["lag"]["rows"]}
    L, T, S = ("IAE set-point − reference model (lag)", "IAE reference model − plant (tracking)",
               "IAE set-point − plant")

    def split(name, axis):
        r = lag[(name, axis)]
        return f"{num(r[S], 4)} (lag {num(r[L], 4)}, tracking {num(r[T], 3)})"

    add("Step-sequence tracking (Fig. 12-13) with 'the least possible error'.",
        "holds under our reading",
        f"IAE against the set-point steps, split from the signals: x/y sequence x "
        f"{split('rov_xy_sequence_blf', 'x')}, y {split('rov_xy_sequence_blf', 'y')} m s. "
        f"Position task, matched start: x {split('rov_position_blf', 'x')}; with Table 2's "
        f"e_x(0): x {split('rov_position_blf@table2_ex0', 'x')}.",
        "Almost all of the error against the steps is the critically damped reference model's "
        "lag; the tracking part is Table 2's initial offset decaying where the run keeps it, "
        "and nearly nothing from a matched start.",
        {f"{n} {a} {k}": lag[(n, a)][col] for (n, a) in lag
         for k, col in (("total", S), ("lag", L), ("tracking", T))})
    return out
