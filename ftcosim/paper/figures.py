"""The paper's result figures (Figs. 3-6 and 8-15) from run data, as PNG files.

Each case is a mapping of plain arrays with the keys of :data:`SIGNALS`; Fig. 7 of the
paper is a block diagram, not a result, and is not redrawn.
"""
from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ftcosim.paper.analysis import (  # noqa: E402
    CASES,
    FAULT_WINDOWS,
    GROUPS,
    MAX_POINTS,  # noqa: F401  (ftcosim.paper.figures.MAX_POINTS, as before)
    thin,
)

__all__ = ["SIGNALS", "GROUPS", "PLANT_LABELS", "STYLES", "figure_context", "paper_figures",
           "thin"]

#: Keys each case's data must provide (joint index appended where per joint).
SIGNALS = ("t", "q1", "q2", "yd1", "yd2", "e11", "e12", "b11", "b12", "tau_sd1", "tau_sd2",
           "v1", "v2", "norm_W", "norm_Wtau")

Case = Mapping[str, np.ndarray]

#: Subtitle of every figure, per plant model (``reproduce --plant-model``).
PLANT_LABELS = {
    "printed": "plant: eq. 50 as printed (paper_eq50 = true)",
    "corrected": "plant: corrected Euler-Lagrange model (paper_eq50 = false)",
}

#: Input saturation bounds u_M of the paper's actuator (eq. 11, Sec. 4.1) [N.m].
U_M = (13.0, 10.0)

#: One line style per controller of Figs. 14-15. F-DSC and F-FDSC differ by about 1 %: a
#: wide pale line under a dashed dark one keeps both visible where they overlap; MB's
#: chatter is drawn under the others.
STYLES: dict[str, dict[str, object]] = {
    "uncompensated": {"color": "tab:blue", "lw": 1.1, "ls": "-", "zorder": 2.2},
    "mb": {"color": "tab:orange", "lw": 0.7, "ls": "-", "alpha": 0.85, "zorder": 1.8},
    "fdsc": {"color": "tab:green", "lw": 3.0, "ls": "-", "alpha": 0.45, "zorder": 2.4},
    "ffdsc": {"color": "black", "lw": 1.0, "ls": (0, (4, 2)), "zorder": 2.6},
    "pd": {"color": "tab:purple", "lw": 1.0, "ls": "-"},
}

_LEGEND = {"loc": "upper left", "bbox_to_anchor": (1.01, 1.0), "fontsize": 8,
           "borderaxespad": 0.0, "frameon": False}


def _shade_faults(ax: plt.Axes) -> None:
    for k, (a, b) in enumerate(FAULT_WINDOWS):
        ax.axvspan(a, b, color="tab:red", alpha=0.08, lw=0,
                   label="actuator fault (eq. 52)" if k == 0 else None)


def _finish(fig: plt.Figure, axes: list[plt.Axes], title: str, context: str,
            path: Path) -> None:
    """Legends to the right of the data, the title with the run's context, save."""
    for ax in axes:
        ax.legend(**_LEGEND)
        ax.grid(True, alpha=0.25)
    fig.suptitle(f"{title}\n{context}" if context else title, fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _tracking(data: Case, j: int, title: str, context: str, path: Path) -> None:
    t = data["t"]
    e, b = data[f"e1{j}"], data[f"b1{j}"]
    fig, (ax1, ax2, ax3) = plt.subplots(3, 1, figsize=(10, 8), sharex=True,
                                        gridspec_kw={"height_ratios": [1.2, 1, 1]},
                                        layout="constrained")
    ax1.plot(t, data[f"yd{j}"], "k--", lw=1.2, label=f"reference $y_{{d{j}}}$")
    ax1.plot(t, data[f"q{j}"], "tab:blue", lw=1.0, label=f"$q_{j}$")
    ax1.set_ylabel(f"$q_{j}$ [rad]")
    ax2.plot(t, e, "tab:blue", lw=1.0, label=f"$e_{{1{j}}} = q_{j} - y_{{d{j}}}$")
    ax2.plot(t, b, "tab:red", lw=0.9, label=rf"barrier $\pm b_{{1{j}}}$" + "\n(output constraint)")
    ax2.plot(t, -b, "tab:red", lw=0.9)
    # The whole barrier from t = 0 (it starts wide and shrinks to b_inf), and the error.
    lim = 1.08 * max(float(np.max(b)), float(np.max(np.abs(e))))
    ax2.set_ylim(-lim, lim)
    ax2.set_ylabel(f"$e_{{1{j}}}$ [rad]")
    ax3.plot(t, e, "tab:blue", lw=1.0, label=f"$e_{{1{j}}}$, zoomed\n(scale of t > 1 s)")
    after = t >= 1.0
    lim = 1.3 * float(np.max(np.abs(e[after]))) if after.any() else 1.3 * float(np.max(np.abs(e)))
    ax3.set_ylim(-max(lim, 1e-4), max(lim, 1e-4))
    ax3.set_ylabel(f"$e_{{1{j}}}$ [rad]")
    ax3.set_xlabel("time [s]")
    for ax in (ax1, ax2, ax3):
        _shade_faults(ax)
        ax.set_xlim(t[0], t[-1])
    _finish(fig, [ax1, ax2, ax3], title, context, path)


def _inputs(data: Case, j: int, title: str, context: str, path: Path,
            u_m: tuple[float, ...] = U_M) -> None:
    """Command v (its own scale: it can reach hundreds of N.m) above the actuator output
    tau_SD (bounded by u_M, eq. 11) so that both can be read."""
    t = data["t"]
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(10, 5.6), sharex=True,
                                   layout="constrained")
    ax1.plot(t, data[f"v{j}"], "tab:orange", lw=0.8, label=f"actuator command $v_{j}$")
    ax1.set_ylabel(f"$v_{j}$ [N.m]")
    ax2.plot(t, data[f"tau_sd{j}"], "tab:blue", lw=0.8,
             label=rf"actuator output $\tau_{{SD{j}}}$" + "\n(eq. 11)")
    um = u_m[j - 1]
    ax2.axhline(um, color="k", ls="--", lw=0.9, label=rf"$\pm u_{{M{j}}}$ = $\pm${um:g} N.m")
    ax2.axhline(-um, color="k", ls="--", lw=0.9)
    ax2.set_ylim(-1.2 * um, 1.2 * um)
    ax2.set_ylabel(rf"$\tau_{{SD{j}}}$ [N.m]")
    ax2.set_xlabel("time [s]")
    for ax in (ax1, ax2):
        _shade_faults(ax)
        ax.set_xlim(t[0], t[-1])
    _finish(fig, [ax1, ax2], title, context, path)


def _norm(data: Case, key: str, label: str, title: str, context: str, path: Path) -> None:
    fig, ax = plt.subplots(figsize=(10, 3.8), layout="constrained")
    ax.plot(data["t"], data[key], "tab:green", lw=1.0, label=label)
    _shade_faults(ax)
    ax.set_xlim(data["t"][0], data["t"][-1])
    ax.set_xlabel("time [s]")
    ax.set_ylabel("norm [-]")
    _finish(fig, [ax], title, context, path)


def _comparison(cases: Mapping[str, Case], j: int, title: str, context: str,
                path: Path) -> None:
    """The four barrier controllers on one scale, PD (no barrier, errors ten times larger)
    in its own panel below."""
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(10, 6.4), sharex=True,
                                   gridspec_kw={"height_ratios": [1.6, 1]},
                                   layout="constrained")
    t_end = max(float(c["t"][-1]) for c in cases.values()) if cases else 20.0
    t_min = min(1.0, 0.5 * t_end)
    for _stem, mode, label in CASES:
        if mode not in cases:
            continue
        ax = ax2 if mode == "pd" else ax1
        c = cases[mode]
        ax.plot(c["t"], c[f"e1{j}"], label=label, **STYLES[mode])
    shown = [c[f"e1{j}"][c["t"] >= t_min] for m, c in cases.items() if m != "pd"]
    if shown and all(len(x) for x in shown):
        lim = 1.1 * max(float(np.max(np.abs(x))) for x in shown)
        ax1.set_ylim(-lim, lim)
    for ax in (ax1, ax2):
        _shade_faults(ax)
        ax.set_xlim(t_min, t_end)
        ax.set_ylabel(f"$e_{{1{j}}}$ [rad]")
    ax2.set_xlabel("time [s]")
    ax1.set_title("controllers with the barrier Lyapunov function", fontsize=9)
    ax2.set_title("PD (no barrier; own scale)", fontsize=9)
    _finish(fig, [ax1, ax2], title, context, path)


#: The scenario of each figure group (Figs. 14-15 use all five).
_GROUP_SCENARIOS = {"mb": "scenarios/paper_mb.toml", "nn": "scenarios/paper_ffdsc.toml",
                    "compare": "scenarios/paper_<mode>.toml of each controller"}


def figure_context(group: str, plant_model: str = "printed", fmus: str = "native",
                   horizon: str = "") -> str:
    """The subtitle of a group's figures: plant model, scenario, FMUs (and horizon)."""
    parts = [PLANT_LABELS.get(plant_model, f"plant: {plant_model}"), _GROUP_SCENARIOS[group],
             f"{fmus} FMUs"]
    return "; ".join(parts + ([horizon] if horizon else []))


def paper_figures(cases: Mapping[str, Case], out: Path, groups: tuple[str, ...] = GROUPS,
                  *, plant_model: str = "printed", fmus: str = "native",
                  horizon: str = "") -> list[Path]:
    """Write every figure of ``groups`` the available cases allow; return the files.

    Groups: ``mb`` (Figs. 3-6), ``nn`` (Figs. 8-13, F-FDSC), ``compare`` (Figs. 14-15);
    they are independent, so callers may draw them in parallel processes. ``plant_model``,
    ``fmus`` and ``horizon`` go into every title (:func:`figure_context`).
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cases = {mode: thin(data) for mode, data in cases.items()}
    written: list[Path] = []

    def emit(name: str, group: str, fn, *args) -> None:
        path = out / name
        fn(*args, figure_context(group, plant_model, fmus, horizon), path)
        written.append(path)

    if "mb" in groups and "mb" in cases:
        mb = cases["mb"]
        emit("fig03_mb_q1_e11.png", "mb", _tracking, mb, 1,
             "Fig. 3: joint 1 position and tracking error, model-based (MB) control")
        emit("fig04_mb_q2_e12.png", "mb", _tracking, mb, 2,
             "Fig. 4: joint 2 position and tracking error, model-based (MB) control")
        emit("fig05_mb_tau_v1.png", "mb", _inputs, mb, 1,
             "Fig. 5: actuator command and output, joint 1, MB control")
        emit("fig06_mb_tau_v2.png", "mb", _inputs, mb, 2,
             "Fig. 6: actuator command and output, joint 2, MB control")
    if "nn" in groups and "ffdsc" in cases:
        nn = cases["ffdsc"]
        emit("fig08_nn_q1_e11.png", "nn", _tracking, nn, 1,
             "Fig. 8: joint 1 position and tracking error, NN control (F-FDSC)")
        emit("fig09_nn_q2_e12.png", "nn", _tracking, nn, 2,
             "Fig. 9: joint 2 position and tracking error, NN control (F-FDSC)")
        emit("fig10_nn_tau_v1.png", "nn", _inputs, nn, 1,
             "Fig. 10: actuator command and output, joint 1, NN control (F-FDSC)")
        emit("fig11_nn_tau_v2.png", "nn", _inputs, nn, 2,
             "Fig. 11: actuator command and output, joint 2, NN control (F-FDSC)")
        emit("fig12_nn_norm_W.png", "nn", _norm, nn, "norm_W", r"$\|\hat W\|$ (eq. 30)",
             "Fig. 12: norm of the model-approximating NN weights W (F-FDSC)")
        emit("fig13_nn_norm_Wtau.png", "nn", _norm, nn, "norm_Wtau",
             r"$\|\hat W_\tau\|$ (eq. 31)",
             "Fig. 13: norm of the fault-approximating NN weights W_tau (F-FDSC)")
    if "compare" in groups and cases:
        emit("fig14_compare_e11.png", "compare", _comparison, cases, 1,
             "Fig. 14: joint 1 tracking error, all controllers (t > 1 s)")
        emit("fig15_compare_e12.png", "compare", _comparison, cases, 2,
             "Fig. 15: joint 2 tracking error, all controllers (t > 1 s)")
    return written
