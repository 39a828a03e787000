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

from ftcosim.paper.analysis import CASES, FAULT_WINDOWS  # noqa: E402

__all__ = ["SIGNALS", "GROUPS", "paper_figures", "thin"]

#: Keys each case's data must provide (joint index appended where per joint).
SIGNALS = ("t", "q1", "q2", "yd1", "yd2", "e11", "e12", "b11", "b12", "tau_sd1", "tau_sd2",
           "v1", "v2", "norm_W", "norm_Wtau")

Case = Mapping[str, np.ndarray]

#: Samples per line at most: a 20 s run at 1 ms has 20001; every n-th keeps the figures
#: readable at 10 ms resolution and draws them several times faster.
MAX_POINTS = 4000


def thin(data: Case) -> dict[str, np.ndarray]:
    step = max(1, len(data["t"]) // MAX_POINTS)
    return {k: np.asarray(v)[::step] for k, v in data.items()}


def _shade_faults(ax: plt.Axes) -> None:
    for k, (a, b) in enumerate(FAULT_WINDOWS):
        ax.axvspan(a, b, color="tab:red", alpha=0.08, lw=0,
                   label="actuator fault (eq. 52)" if k == 0 else None)


def _tracking(data: Case, j: int, title: str, path: Path) -> None:
    t = data["t"]
    e, b = data[f"e1{j}"], data[f"b1{j}"]
    fig, (ax1, ax2, ax3) = plt.subplots(3, 1, figsize=(8, 8), sharex=True,
                                        gridspec_kw={"height_ratios": [1.2, 1, 1]})
    ax1.plot(t, data[f"yd{j}"], "k--", lw=1.2, label=f"reference $y_{{d{j}}}$")
    ax1.plot(t, data[f"q{j}"], "tab:blue", lw=1.0, label=f"$q_{j}$")
    ax1.set_ylabel(f"$q_{j}$ [rad]")
    ax2.plot(t, e, "tab:blue", lw=1.0, label=f"$e_{{1{j}}} = q_{j} - y_{{d{j}}}$")
    ax2.plot(t, b, "tab:red", lw=0.8, label=r"barrier $\pm b_1$ (output constraint)")
    ax2.plot(t, -b, "tab:red", lw=0.8)
    late = t >= 0.5
    bmax = float(np.max(b[late])) if late.any() else float(np.max(b))
    ax2.set_ylim(-1.15 * bmax, 1.15 * bmax)
    ax2.set_ylabel(f"$e_{{1{j}}}$ [rad]")
    ax3.plot(t, e, "tab:blue", lw=1.0, label=f"$e_{{1{j}}}$, zoomed (t > 1 s scale)")
    after = t >= 1.0
    lim = 1.3 * float(np.max(np.abs(e[after]))) if after.any() else 1.3 * float(np.max(np.abs(e)))
    ax3.set_ylim(-max(lim, 1e-4), max(lim, 1e-4))
    ax3.set_ylabel(f"$e_{{1{j}}}$ [rad]")
    ax3.set_xlabel("time [s]")
    for ax in (ax1, ax2, ax3):
        _shade_faults(ax)
        ax.set_xlim(t[0], t[-1])
        ax.legend(loc="upper right", fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _inputs(data: Case, j: int, title: str, path: Path) -> None:
    t = data["t"]
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.plot(t, data[f"v{j}"], "tab:orange", lw=0.9, label=f"actuator command $v_{j}$")
    ax.plot(t, data[f"tau_sd{j}"], "tab:blue", lw=1.0,
            label=rf"actuator output $\tau_{{SD{j}}}$ (eq. 11)")
    _shade_faults(ax)
    ax.set_xlim(t[0], t[-1])
    ax.set_xlabel("time [s]")
    ax.set_ylabel("torque [N.m]")
    ax.set_title(title)
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _norm(data: Case, key: str, label: str, title: str, path: Path) -> None:
    fig, ax = plt.subplots(figsize=(8, 3.5))
    ax.plot(data["t"], data[key], "tab:green", lw=1.0, label=label)
    _shade_faults(ax)
    ax.set_xlim(data["t"][0], data["t"][-1])
    ax.set_xlabel("time [s]")
    ax.set_ylabel("norm [-]")
    ax.set_title(title)
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _comparison(cases: Mapping[str, Case], j: int, title: str, path: Path) -> None:
    fig, ax = plt.subplots(figsize=(9, 4.5))
    for _stem, mode, label in CASES:
        if mode in cases:
            ax.plot(cases[mode]["t"], cases[mode][f"e1{j}"], lw=0.9, label=label)
    _shade_faults(ax)
    t_end = max(float(c["t"][-1]) for c in cases.values()) if cases else 20.0
    ax.set_xlim(min(1.0, 0.5 * t_end), t_end)
    ax.set_xlabel("time [s]")
    ax.set_ylabel(f"$e_{{1{j}}}$ [rad]")
    ax.set_title(title)
    ax.legend(loc="upper right", fontsize=8, ncol=3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


GROUPS = ("mb", "nn", "compare")


def paper_figures(cases: Mapping[str, Case], out: Path,
                  groups: tuple[str, ...] = GROUPS) -> list[Path]:
    """Write every figure of ``groups`` the available cases allow; return the files.

    Groups: ``mb`` (Figs. 3-6), ``nn`` (Figs. 8-13, F-FDSC), ``compare`` (Figs. 14-15);
    they are independent, so callers may draw them in parallel processes.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cases = {mode: thin(data) for mode, data in cases.items()}
    written: list[Path] = []

    def emit(name: str, fn, *args) -> None:
        path = out / name
        fn(*args, path)
        written.append(path)

    if "mb" in groups and "mb" in cases:
        mb = cases["mb"]
        emit("fig03_mb_q1_e11.png", _tracking, mb, 1,
             "Fig. 3: joint 1 position and tracking error, model-based (MB) control")
        emit("fig04_mb_q2_e12.png", _tracking, mb, 2,
             "Fig. 4: joint 2 position and tracking error, model-based (MB) control")
        emit("fig05_mb_tau_v1.png", _inputs, mb, 1,
             "Fig. 5: actuator command and output, joint 1, MB control")
        emit("fig06_mb_tau_v2.png", _inputs, mb, 2,
             "Fig. 6: actuator command and output, joint 2, MB control")
    if "nn" in groups and "ffdsc" in cases:
        nn = cases["ffdsc"]
        emit("fig08_nn_q1_e11.png", _tracking, nn, 1,
             "Fig. 8: joint 1 position and tracking error, NN control (F-FDSC)")
        emit("fig09_nn_q2_e12.png", _tracking, nn, 2,
             "Fig. 9: joint 2 position and tracking error, NN control (F-FDSC)")
        emit("fig10_nn_tau_v1.png", _inputs, nn, 1,
             "Fig. 10: actuator command and output, joint 1, NN control (F-FDSC)")
        emit("fig11_nn_tau_v2.png", _inputs, nn, 2,
             "Fig. 11: actuator command and output, joint 2, NN control (F-FDSC)")
        emit("fig12_nn_norm_W.png", _norm, nn, "norm_W", r"$\|\hat W\|$ (eq. 30)",
             "Fig. 12: norm of the model-approximating NN weights W (F-FDSC)")
        emit("fig13_nn_norm_Wtau.png", _norm, nn, "norm_Wtau", r"$\|\hat W_\tau\|$ (eq. 31)",
             "Fig. 13: norm of the fault-approximating NN weights W_tau (F-FDSC)")
    if "compare" in groups:
        emit("fig14_compare_e11.png", _comparison, cases, 1,
             "Fig. 14: joint 1 tracking error, all controllers (t > 1 s)")
        emit("fig15_compare_e12.png", _comparison, cases, 2,
             "Fig. 15: joint 2 tracking error, all controllers (t > 1 s)")
    return written
