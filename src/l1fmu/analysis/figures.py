"""The report's figures (paper Figs. 3-16 and the Γ sensitivity), drawn with matplotlib (Agg).

``draw_all(runs, gamma_runs, out)`` writes one PNG per figure into ``out`` and returns
``[(file name, caption), ...]`` in report order. Runs are ``l1fmu.analysis.experiments.Run``.

Curves that may coincide are told apart by width: in a panel the first measured curve is the
widest and each later one narrower on top of it; estimates are drawn dotted on top of a pale,
wide measured curve.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from .experiments import controller_instance
from .formatting import sci

SIZE = (7.0, 4.0)        # in, one or two panels
SIZE_GRID = (8.0, 5.6)   # in, 2 × 2 panels
DPI = 110
COLORS = ("C0", "C1", "C2", "C3", "C4", "C5")
POS_LABELS = ("x", "y", "z", "φ", "θ", "ψ")
VEL_LABELS = ("u", "v", "w", "p", "q", "r")
TAU_LABELS = ("X", "Y", "Z", "K", "M", "N")


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.rcParams.update({"font.size": 9, "axes.titlesize": 9.5, "axes.labelsize": 9,
                         "legend.fontsize": 7.5, "lines.linewidth": 1.2, "axes.grid": True,
                         "grid.alpha": 0.3, "legend.framealpha": 0.85})
    return plt


def _save(fig, out: Path, name: str) -> str:
    fig.savefig(out / name, dpi=DPI)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return name


def _thin(t, y, n=6000):
    k = max(1, len(t) // n)
    return t[::k], y[::k]


def _plot(ax, run, name, full=False, **kw):
    t, y = run.signal(name, full)
    if not full:
        t, y = _thin(t, y)
    return ax.plot(t, y, **kw)


WIDTHS = (3.2, 2.0, 1.0)   # measured curves of one panel, widest first
MEASURED: dict[str, Any] = {"alpha": 0.55, "solid_capstyle": "butt"}
ESTIMATE: dict[str, Any] = {"ls": (0, (1.2, 1.2)), "lw": 1.6, "zorder": 4}


def _tracking(ax, run, measured, axes, labels, ref=None, estimate=None):
    """Measured (solid, pale, the panel's first curve widest so identical curves stay
    visible), estimate (dotted on top, same colour), set-point (dashed)."""
    for k, i in enumerate(axes):
        c = COLORS[(i - 1) % 6]
        _plot(ax, run, f"{measured}[{i}]", color=c, label=labels[i - 1],
              lw=WIDTHS[k % len(WIDTHS)], **MEASURED)
        if estimate is not None and run.has(f"{estimate}[{i}]"):
            _plot(ax, run, f"{estimate}[{i}]", color=c, **ESTIMATE)
        if ref is not None and run.has(f"{ref}[{i}]"):
            _plot(ax, run, f"{ref}[{i}]", color=c, ls="--", lw=0.9, alpha=0.7)


def _style_legend(fig, est_label, ref=True):
    """One figure legend for the line styles."""
    from matplotlib.lines import Line2D

    handles = [Line2D([], [], color="0.3", lw=2.0, label="measured", **MEASURED),
               Line2D([], [], color="0.3", label=est_label, **ESTIMATE)]
    if ref:
        handles.append(Line2D([], [], color="0.3", ls="--", lw=0.9, label="set-point"))
    fig.legend(handles=handles, loc="upper right", ncol=len(handles), fontsize=7.5,
               bbox_to_anchor=(0.995, 0.995))


def _legend(ax, ncol=3, **kw):
    ax.legend(ncol=ncol, loc=kw.pop("loc", "best"), **kw)


# ---- case study I -----------------------------------------------------------------------------
def fig_single_link(runs, out):
    plt = _plt()
    blf, l1 = runs["single_link_blf"], runs["single_link_l1"]
    fig, axs = plt.subplots(2, 1, figsize=(7.0, 5.2), sharex=True)
    for ax, run, est, title in ((axs[0], blf, ("x_ref", "v_ref"), "L1 back-stepping BLF"),
                                (axs[1], l1, ("x_hat", None), "standard L1")):
        p, c = run.plant, run.ctrl
        _plot(ax, run, f"{run.component('reference_1')}.r[1]", color="k", ls="--", lw=0.9,
              label="r (set-point)")
        _plot(ax, run, f"{p}.eta[1]", color="C0", label=r"$\varphi$", lw=3.0, **MEASURED)
        _plot(ax, run, f"{p}.nu[1]", color="C1", label=r"$\dot\varphi$", lw=3.0, **MEASURED)
        kind = "reference model" if est[1] else "predictor"
        pos, vel = (f"{c}.{est[0]}[1]", f"{c}.{est[1]}[1]") if est[1] else (f"{c}.x_hat[1]",
                                                                           f"{c}.x_hat[2]")
        _plot(ax, run, pos, color="navy", label=r"$\hat\varphi$ " + f"({kind})", **ESTIMATE)
        _plot(ax, run, vel, color="darkred", label=r"$\dot{\hat{\varphi}}$ " + f"({kind})",
              **ESTIMATE)
        ax.set_ylabel(r"$\varphi$ [rad], $\dot\varphi$ [rad/s]")
        ax.set_title(f"Case I, {title}")
        _legend(ax, ncol=2, loc="center right")
    axs[1].set_xlabel("time [s]")
    fig.tight_layout()
    return _save(fig, out, "fig03_single_link_tracking.png"), (
        "Fig. 3 analog: case I, unit step; measured φ, φ̇ (wide, pale) and estimated states "
        "(dotted, dark, on top): "
        "the BLF reference model (top), the L1 predictor (bottom)")


def fig_single_link_control(runs, out):
    plt = _plt()
    fig, axs = plt.subplots(2, 1, figsize=SIZE, sharex=True)
    for ax, name, label in ((axs[0], "single_link_blf", "BLF"),
                            (axs[1], "single_link_l1", "standard L1")):
        run = runs[name]
        _plot(ax, run, f"{run.ctrl}.tau[1]", full=True, color="C3", label=f"u ({label})")
        ax.set_ylabel("u [N m]")
        _legend(ax, ncol=1, loc="upper right")
    axs[1].set_xlabel("time [s]")
    axs[0].set_title("Case I control signals")
    fig.tight_layout()
    return _save(fig, out, "fig03b_single_link_control.png"), (
        "Case I control signals u(t) of both controllers (the paper shows none)")


# ---- ROV, BLF ---------------------------------------------------------------------------------
def fig_coefficient(runs, out):
    plt = _plt()
    run = runs["rov_position_blf@table2_ex0"]
    ctrl = controller_instance(run.scenario, run.ctrl)
    dx, dv = np.ravel(ctrl.v("delta_ex")), np.ravel(ctrl.v("delta_ev"))
    fig, axs = plt.subplots(1, 2, figsize=SIZE, gridspec_kw={"width_ratios": [1.15, 1]})
    for i in range(1, 7):
        _plot(axs[0], run, f"{run.ctrl}.position_error_coefficient[{i}]", color=COLORS[i - 1],
              label=POS_LABELS[i - 1])
    axs[0].set_xlabel("time [s]")
    axs[0].set_ylabel("S_x/S_v  [–]")
    axs[0].set_title("coefficient of e_x in u_ad, per axis")
    _legend(axs[0], ncol=3)
    a = np.linspace(0, 0.95, 200)
    A, B = np.meshgrid(a, a)
    ratio = (1 + np.tan(np.pi / 2 * A ** 2) ** 2) / (1 + np.tan(np.pi / 2 * B ** 2) ** 2)
    cs = axs[1].contourf(A, B, np.log10(ratio), levels=np.linspace(-2, 2, 21), cmap="RdBu_r",
                         extend="both")
    cb = fig.colorbar(cs, ax=axs[1], ticks=[-2, -1, 0, 1, 2])
    cb.set_label("log10(S_x/S_v)")
    for i in range(1, 7):
        _, ex = run.signal(f"{run.ctrl}.e_x[{i}]")
        _, ev = run.signal(f"{run.ctrl}.e_v[{i}]")
        axs[1].plot(np.abs(ex) / dx[i - 1], np.abs(ev) / dv[i - 1], color=COLORS[i - 1], lw=1.4)
    axs[1].set_xlabel("|e_x| / Δe_x  [–]")
    axs[1].set_ylabel("|e_v| / Δe_v  [–]")
    axs[1].set_title("over the normalised errors (lines: this run)")
    axs[1].grid(False)
    fig.tight_layout()
    return _save(fig, out, "fig04_position_error_coefficient.png"), (
        "Fig. 4 analog: the position error coefficient S_x/S_v = sec²(Λe_x²)/sec²(Fe_v²), "
        "ROV position task with the BLF controller from Table 2's e_x(0): over time (left) and "
        "over the normalised errors with the run's trajectories (right)")


def fig_disturbance(runs, out):
    plt = _plt()
    run = runs["rov_position_blf_disturbed"]
    d = run.component("disturbance_6")
    fig, axs = plt.subplots(2, 1, figsize=(8.0, 4.0), sharex=True)
    for i in range(1, 7):
        ax = axs[0] if i <= 3 else axs[1]
        _plot(ax, run, f"{d}.tau_d[{i}]", color=COLORS[i - 1], label=f"τ_d {TAU_LABELS[i - 1]}")
    axs[0].set_ylabel("force [N]")
    axs[1].set_ylabel("moment [N m]")
    axs[1].set_xlabel("time [s]")
    axs[0].set_title("disturbance stand-in (docs/paper-notes.md)")
    for ax in axs:
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), ncol=1)
    fig.tight_layout()
    return _save(fig, out, "fig05_disturbance.png"), (
        "Fig. 5 analog: the time-varying disturbance applied to the ROV (the documented stand-in "
        "of the unpublished profile), from the disturbance source's output")


def _grid_position(run, title, est="x_ref", vest="v_ref", est_label="reference model"):
    plt = _plt()
    fig, axs = plt.subplots(2, 2, figsize=SIZE_GRID, sharex=True)
    r = f"{run.component('reference_6')}.r"
    _tracking(axs[0, 0], run, f"{run.plant}.eta", (1, 2, 3), POS_LABELS, r,
              f"{run.ctrl}.{est}" if est else None)
    _tracking(axs[0, 1], run, f"{run.plant}.eta", (4, 5, 6), POS_LABELS, r,
              f"{run.ctrl}.{est}" if est else None)
    _tracking(axs[1, 0], run, f"{run.plant}.nu", (1, 2, 3), VEL_LABELS, None, f"{run.ctrl}.{vest}")
    _tracking(axs[1, 1], run, f"{run.plant}.nu", (4, 5, 6), VEL_LABELS, None, f"{run.ctrl}.{vest}")
    axs[0, 0].set_ylabel("position [m]")
    axs[0, 1].set_ylabel("attitude [rad]")
    axs[1, 0].set_ylabel("linear velocity [m/s]")
    axs[1, 1].set_ylabel("angular velocity [rad/s]")
    for ax in axs.flat:
        _legend(ax, ncol=3, loc="best")
    for ax in axs[1]:
        ax.set_xlabel("time [s]")
    fig.suptitle(title, fontsize=10, x=0.02, ha="left")
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    _style_legend(fig, est_label)
    return fig


def _grid_velocity(run, title, est="v_ref", est_label="reference model"):
    plt = _plt()
    fig, axs = plt.subplots(2, 1, figsize=(7.0, 5.2), sharex=True)
    r = f"{run.component('reference_6')}.r"
    _tracking(axs[0], run, f"{run.plant}.nu", (1, 2, 3), VEL_LABELS, r, f"{run.ctrl}.{est}")
    _tracking(axs[1], run, f"{run.plant}.nu", (4, 5, 6), VEL_LABELS, r, f"{run.ctrl}.{est}")
    axs[0].set_ylabel("linear velocity [m/s]")
    axs[1].set_ylabel("angular velocity [rad/s]")
    axs[1].set_xlabel("time [s]")
    for ax in axs:
        _legend(ax, ncol=3, loc="center right")
    fig.suptitle(title, fontsize=10, x=0.02, ha="left")
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    _style_legend(fig, est_label)
    return fig


def fig_position_blf(runs, out, disturbed=False):
    name = "rov_position_blf" + ("_disturbed" if disturbed else "")
    fig = _grid_position(runs[name], "ROV position task, BLF" + (", with disturbance" if disturbed
                                                                  else ", no disturbance"))
    n = 9 if disturbed else 6
    return _save(fig, out, f"fig{n:02d}_position_blf{'_disturbed' if disturbed else ''}.png"), (
        f"Fig. {n} analog: ROV position set-point r_p = [1, 1, 0, 0, 0, 0] with the BLF "
        f"controller {'with' if disturbed else 'without'} disturbance, from rest (matched start): "
        "measured (solid, pale; x is the widest, y on top of it), reference model η_d and its "
        "body velocity (dotted, the 'estimated states'), set-point (dashed)")


def fig_velocity_blf(runs, out, disturbed=False):
    name = "rov_velocity_blf" + ("_disturbed" if disturbed else "")
    fig = _grid_velocity(runs[name], "ROV velocity task, BLF" + (", with disturbance" if disturbed
                                                                  else ", no disturbance"))
    n = 10 if disturbed else 7
    return _save(fig, out, f"fig{n:02d}_velocity_blf{'_disturbed' if disturbed else ''}.png"), (
        f"Fig. {n} analog: ROV velocity set-point r_v = [1, 1, 0.5, 0.2, 0.1, 1] with the BLF "
        f"controller {'with' if disturbed else 'without'} disturbance: measured (solid), "
        "reference model ν_ref (dotted), set-point (dashed)")


def _control_grid(pos, vel, title):
    plt = _plt()
    fig, axs = plt.subplots(2, 2, figsize=SIZE_GRID, sharex="col")
    for col, run, task in ((0, pos, "(a) position task"), (1, vel, "(b) velocity task")):
        for i in range(1, 7):
            ax = axs[0, col] if i <= 3 else axs[1, col]
            _plot(ax, run, f"{run.ctrl}.tau[{i}]", full=True, color=COLORS[i - 1],
                  label=f"τ {TAU_LABELS[i - 1]}", lw=0.8)
        axs[0, col].set_title(task)
        axs[0, col].set_ylabel("force [N]")
        axs[1, col].set_ylabel("moment [N m]")
        axs[1, col].set_xlabel("time [s]")
        for ax in axs[:, col]:
            _legend(ax, ncol=3, loc="upper right", fontsize=7)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig


def fig_control_blf(runs, out, disturbed=False):
    s = "_disturbed" if disturbed else ""
    fig = _control_grid(runs[f"rov_position_blf{s}"], runs[f"rov_velocity_blf{s}"],
                        "BLF control signals" + (", with disturbance" if disturbed else
                                                 ", no disturbance"))
    n = 11 if disturbed else 8
    return _save(fig, out, f"fig{n:02d}_control_blf{s}.png"), (
        f"Fig. {n} analog: BLF control signals τ (full rate) {'with' if disturbed else 'without'} "
        "disturbance, matched starts: (a) position task, (b) velocity task (ringing bands: the "
        "ringing table)")


def fig_xy_sequence(runs, out):
    plt = _plt()
    run = runs["rov_xy_sequence_blf"]
    r = run.component("reference_6")
    fig, axs = plt.subplots(2, 1, figsize=SIZE, sharex=True)
    for ax, i, lab in ((axs[0], 1, "x"), (axs[1], 2, "y")):
        _plot(ax, run, f"{r}.r[{i}]", color="k", ls="--", lw=0.9, label=f"{lab} set-point")
        _plot(ax, run, f"{run.ctrl}.x_ref[{i}]", color="C1", ls=":", lw=1.8,
              label=f"{lab} ref. model")
        _plot(ax, run, f"{run.plant}.eta[{i}]", color="C0", label=f"{lab} measured")
        ax.set_ylabel(f"{lab} [m]")
        _legend(ax, ncol=1, loc="upper left", fontsize=7)
    axs[0].set_title("(a) x and (b) y step sequence, BLF")
    axs[1].set_xlabel("time [s]")
    fig.tight_layout()
    return _save(fig, out, "fig12_xy_sequence.png"), (
        "Fig. 12 analog: ROV x (a) and y (b) positions for the step sequences x: 2, 5, 7, −2, 0 m "
        "and y: −1, 4, 6, 2, 0 m (every 20 s), BLF controller")


def fig_xy_plane(runs, out):
    plt = _plt()
    run = runs["rov_xy_sequence_blf"]
    r = run.component("reference_6")
    fig, ax = plt.subplots(figsize=(5.6, 4.6))
    _, x = run.signal(f"{run.plant}.eta[1]")
    _, y = run.signal(f"{run.plant}.eta[2]")
    _, xr = run.signal(f"{run.ctrl}.x_ref[1]")
    _, yr = run.signal(f"{run.ctrl}.x_ref[2]")
    _, sx = run.signal(f"{r}.r[1]")
    _, sy = run.signal(f"{r}.r[2]")
    ax.plot(xr, yr, color="C1", ls=":", lw=1.8, label="reference model")
    ax.plot(x, y, color="C0", label="ROV")
    pts = list(dict.fromkeys(zip(np.round(sx, 6), np.round(sy, 6))))
    ax.plot([p[0] for p in pts], [p[1] for p in pts], "ks", ms=5, label="set-points")
    for k, (px, py) in enumerate(pts, 1):
        ax.annotate(str(k), (px, py), textcoords="offset points", xytext=(5, 4), fontsize=8)
    ax.plot([x[0]], [y[0]], "o", color="C2", ms=5, label="start")
    ax.set_xlabel("x (north) [m]")
    ax.set_ylabel("y (east) [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title("x-y trajectory, BLF")
    _legend(ax, ncol=1, loc="best")
    fig.tight_layout()
    return _save(fig, out, "fig13_xy_plane.png"), (
        "Fig. 13 analog: the ROV's path in the x-y plane through the set-points (numbered in "
        "order), with the reference-model path")


# ---- ROV, standard L1 -------------------------------------------------------------------------
def fig_position_l1(runs, out):
    fig = _grid_position(runs["rov_position_l1"], "ROV position task, standard L1, no disturbance",
                         est=None, vest="x_hat", est_label="predictor x̂ (velocities)")
    return _save(fig, out, "fig14_position_l1.png"), (
        "Fig. 14 analog: ROV position set-point with the standard L1 controller (outer loop "
        "K_p = 0.5): measured (solid), set-point (dashed), velocity predictor x̂ (dotted)")


def fig_velocity_l1(runs, out):
    fig = _grid_velocity(runs["rov_velocity_l1"], "ROV velocity task, standard L1, no disturbance",
                         est="x_hat", est_label="predictor x̂")
    return _save(fig, out, "fig15_velocity_l1.png"), (
        "Fig. 15 analog: ROV velocity set-point with the standard L1 controller: measured "
        "(solid), predictor x̂ (dotted), set-point (dashed)")


def fig_control_l1(runs, out):
    fig = _control_grid(runs["rov_position_l1"], runs["rov_velocity_l1"],
                        "standard L1 control signals, no disturbance")
    return _save(fig, out, "fig16_control_l1.png"), (
        "Fig. 16 analog: standard L1 control signals τ: (a) position task, (b) velocity task")


def fig_velocity_compare(runs, out):
    plt = _plt()
    fig, axs = plt.subplots(2, 1, figsize=(7.0, 5.2), sharex=True)
    blf, l1 = runs["rov_velocity_blf"], runs["rov_velocity_l1"]
    for ax, idx in ((axs[0], (1, 2, 3)), (axs[1], (4, 5, 6))):
        for i in idx:
            c = COLORS[i - 1]
            tb, yb = blf.signal(f"{blf.plant}.nu[{i}]", full=True)
            _, rb = blf.signal(f"{blf.component('reference_6')}.r[{i}]", full=True)
            tl, yl = l1.signal(f"{l1.plant}.nu[{i}]", full=True)
            _, rl = l1.signal(f"{l1.component('reference_6')}.r[{i}]", full=True)
            ax.plot(*_thin(tb, yb - rb), color=c, label=f"{VEL_LABELS[i - 1]} BLF")
            ax.plot(*_thin(tl, yl - rl), color=c, ls="--", label=f"{VEL_LABELS[i - 1]} L1")
    axs[0].set_ylabel("ν − r_v [m/s]")
    axs[1].set_ylabel("ν − r_v [rad/s]")
    axs[1].set_xlabel("time [s]")
    axs[0].set_title("velocity-task errors: BLF (solid) vs standard L1 (dashed)")
    for ax in axs:
        _legend(ax, ncol=3, loc="lower right", fontsize=7)
    fig.tight_layout()
    return _save(fig, out, "fig_compare_velocity.png"), (
        "Beyond the paper: velocity-task errors against the step set-point, BLF vs standard L1 "
        "(the signals behind Table 3)")


# ---- Γ sensitivity ----------------------------------------------------------------------------
def fig_gamma(gamma_rows, out):
    plt = _plt()
    from matplotlib.ticker import ScalarFormatter

    g = np.array([r["Γ"] for r in gamma_rows])
    iae = np.array([r["IAE x"] for r in gamma_rows])
    iae_e = np.array([r["IAE e_x[1]"] for r in gamma_rows])
    peak = np.array([r["peak force"] for r in gamma_rows]) / 1e3
    ring = np.array([r["RMS dτ/dt (max XYZ)"] for r in gamma_rows]) / 1e3
    hp = np.array([r["τ_X energy > 2 Hz %"] for r in gamma_rows])
    fig, axs = plt.subplots(1, 2, figsize=SIZE)
    ax = axs[0]
    ax.plot(peak, iae, "o-", color="C0", label="IAE of x vs set-point")
    ax.plot(peak, iae_e, "s--", color="C1", label="IAE of e_x vs reference model")
    for gi, px, py in zip(g, peak, iae):
        ax.annotate(f"Γ={sci(gi)}", (px, py), textcoords="offset points", xytext=(0, 9),
                    fontsize=7.5, ha="center", rotation=30)
    ax.set_xscale("log")
    ax.set_xticks([0.5, 1, 2, 5, 10])
    ax.xaxis.set_major_formatter(ScalarFormatter())
    ax.xaxis.set_minor_formatter(plt.NullFormatter())
    ax.set_xlim(peak.min() / 1.5, peak.max() * 1.5)
    ax.set_ylim(0, 1.35 * max(iae.max(), iae_e.max()))
    ax.set_xlabel("peak |τ| over X, Y, Z [kN]")
    ax.set_ylabel("IAE [m s]")
    ax.set_title("(a) tracking vs peak force")
    _legend(ax, ncol=1, loc="lower center")
    ax = axs[1]
    ax.loglog(g, ring, "o-", color="C3", label="RMS dτ/dt")
    ax.set_xlabel("adaptation gain Γ [–]")
    ax.set_ylabel("RMS dτ/dt, max over X, Y, Z [kN/s]", color="C3")
    ax2 = ax.twinx()
    ax2.semilogx(g, hp, "s--", color="C2", label="τ_X energy > 2 Hz")
    ax2.set_ylabel("share of τ_X energy above 2 Hz [%]", color="C2")
    ax2.set_ylim(-3, 103)
    ax2.grid(False)
    ax.set_title("(b) ringing of the control")
    lines = ax.get_lines() + ax2.get_lines()
    ax.legend(lines, [ln.get_label() for ln in lines], loc="upper left")
    fig.tight_layout()
    return _save(fig, out, "fig_gamma_sensitivity.png"), (
        "Beyond the paper: Γ sensitivity of the BLF controller, ROV position task: (a) IAE "
        "against the peak force (the set-point IAE is the reference model's own lag), (b) "
        "ringing of τ against Γ (Γ = 5e5 is Table 2)")


def fig_gamma_tau(gamma_runs, out):
    plt = _plt()
    fig, ax = plt.subplots(figsize=SIZE)
    for k, (g, run) in enumerate(sorted(gamma_runs.items())):
        t, tau = run.signal(f"{run.ctrl}.tau[1]", full=True)
        m = t <= min(4.0, t[-1])
        ax.plot(t[m], tau[m] / 1e3, color=f"C{k}", lw=0.9, label=f"Γ = {g:.2g}")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("τ_X [kN]")
    ax.set_title("surge force in the first seconds, BLF position task")
    _legend(ax, ncol=5, loc="upper right")
    fig.tight_layout()
    return _save(fig, out, "fig_gamma_tau.png"), (
        "Beyond the paper: surge force τ_X over the first 4 s for each Γ")


def draw_all(runs, gamma_runs, gamma_rows, out: Path, progress=None) -> list[tuple[str, str]]:
    """Every figure of the report; returns ``[(file name, caption)]`` in order.

    ``gamma_runs``: Γ → Run of the sweep; ``gamma_rows``: the rows of the report's Γ table;
    ``progress``: called with the fraction of figures drawn.
    """
    out = Path(out)
    jobs = [
        lambda: fig_single_link(runs, out), lambda: fig_single_link_control(runs, out),
        lambda: fig_coefficient(runs, out), lambda: fig_disturbance(runs, out),
        lambda: fig_position_blf(runs, out), lambda: fig_velocity_blf(runs, out),
        lambda: fig_control_blf(runs, out), lambda: fig_position_blf(runs, out, True),
        lambda: fig_velocity_blf(runs, out, True), lambda: fig_control_blf(runs, out, True),
        lambda: fig_xy_sequence(runs, out), lambda: fig_xy_plane(runs, out),
        lambda: fig_position_l1(runs, out), lambda: fig_velocity_l1(runs, out),
        lambda: fig_control_l1(runs, out), lambda: fig_velocity_compare(runs, out),
        lambda: fig_gamma(gamma_rows, out), lambda: fig_gamma_tau(gamma_runs, out),
    ]
    figs = []
    for k, job in enumerate(jobs, 1):
        figs.append(job())
        if progress is not None:
            progress(k / len(jobs))
    return figs
