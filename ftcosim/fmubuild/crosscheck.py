"""Write FMI cross-check style reference files for each component FMU.

For component ``NAME`` (folder ``components/<folder>/documentation/``):

- ``NAME_ref.opt``: ``StartTime``, ``StopTime``, ``StepSize``, ``RelTol`` (cross-check rules);
- ``NAME_in.csv``: the input signals, when the FMU has inputs (quoted header, time first);
- ``NAME_ref.csv``: the FMU's result from ``fmpy.simulate_fmu`` with those inputs and
  ``output_interval = StepSize`` (every output, quoted header, time first).

fmpy applies the inputs at t, calls doStep(t, h) and samples the outputs at t + h, so a
direct-feedthrough output in row t + h shows the input of row t (rows at t = StartTime show
the outputs after initialisation). The build pipeline bundles the documentation folder into
the FMU, so each FMU ships with its own reference result, as the Reference-FMUs do.

Examples::

    python -m ftcosim.fmubuild.crosscheck                 # build every available FMU, write all
    python -m ftcosim.fmubuild.crosscheck --only Plant    # one component
    python -m ftcosim.fmubuild.crosscheck --fmu-dir fmus  # use FMUs already built (must be current)
"""
from __future__ import annotations

import argparse
import math
import shutil
import sys
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ftcosim.fmubuild.build import COMPONENTS, COMPONENTS_DIR, BuildError, build_one, is_stale

__all__ = ["CASES", "CrossCheck", "input_signals", "simulate", "write_reference", "main",
           "read_opt", "documentation_dir"]

#: Relative tolerance written to ``_ref.opt`` and passed to setupExperiment. Every component
#: integrates on a fixed grid (RK4 substeps of at most h_max), so the FMUs ignore it.
REL_TOL = 1e-6

#: Input signals of one case: ``f(t, fmu_of)``, ``fmu_of(name)`` giving the path of another
#: component's FMU built from the same sources (the Controller's inputs come from a loop).
FmuOf = Callable[[str], Path]
Signals = Callable[[np.ndarray, FmuOf], dict[str, np.ndarray]]


def _ramp(t: np.ndarray, t0: float, t1: float, y0: float, y1: float) -> np.ndarray:
    return y0 + (y1 - y0) * np.clip((t - t0) / (t1 - t0), 0.0, 1.0)


def plant_inputs(t: np.ndarray, _fmu_of: FmuOf) -> dict[str, np.ndarray]:
    """A torque profile near what holds the arm up, plus the paper's disturbance Lambda."""
    return {
        "tau[1]": 6.0 + 2.0 * np.sin(2.0 * t),         # about the gravity torque of joint 1
        "tau[2]": _ramp(t, 0.5, 1.5, 0.0, -1.0),        # a ramp: inputs held over each step
        "tau_ext[1]": 0.5 * np.sin(t) + 1.0,            # Lambda_1, Section 4
        "tau_ext[2]": 0.5 * np.cos(t) + 0.5,            # Lambda_2
    }


def actuator_inputs(t: np.ndarray, _fmu_of: FmuOf) -> dict[str, np.ndarray]:
    """Slow ramps of v through saturation, the dead zone and into the other saturation,
    crossing the default fault window [5, 10) s (eq. 52: D = 0.4) on the way."""
    return {"v[1]": _ramp(t, 0.0, 12.0, -30.0, 30.0),  # band [-2, 10], u_M = 13
            "v[2]": _ramp(t, 0.0, 12.0, 25.0, -25.0)}  # band [-1, 3], u_M = 10


def disturbance(t: np.ndarray | float) -> tuple[Any, Any]:
    """Lambda of Section 4: (0.5 sin t + 1, 0.5 cos t + 0.5)."""
    return 0.5 * np.sin(t) + 1.0, 0.5 * np.cos(t) + 0.5


def controller_inputs(t: np.ndarray, fmu_of: FmuOf) -> dict[str, np.ndarray]:
    """The Controller's inputs in one closed-loop run of the four default FMUs.

    Gauss-Seidel on the grid ``t``: at each t_k the Reference and Plant outputs (states,
    no feedthrough) and the Controller's ``v`` (a state) are read, ``v`` goes into the
    Actuator, whose direct-feedthrough ``tau_sd``, ``phi``, ``tau`` are then read; the
    Controller gets (q, dq, yd, dyd, ddyd, tau_sd, phi) at t_k (recorded here), the Plant
    ``tau`` and ``tau_ext = Lambda(t_k)``; then every FMU steps to t_(k+1). An open-loop
    synthetic profile would not do: the Controller's ``v`` integrates (eq. 13) and runs
    away when tau_sd does not answer it.
    """
    from fmpy import extract, instantiate_fmu, read_model_description

    names = ("Reference", "Controller", "Actuator", "Plant")
    fmus, vrs, dirs = {}, {}, []
    for name in names:
        path = fmu_of(name)
        md = read_model_description(str(path))
        dirs.append(extract(str(path)))
        fmus[name] = instantiate_fmu(dirs[-1], md, fmi_type="CoSimulation")
        vrs[name] = {v.name: v.valueReference for v in md.modelVariables}
    joints = ("[1]", "[2]")

    def refs(name: str, base: tuple[str, ...]) -> list[int]:
        return [vrs[name][b + j] for b in base for j in joints]

    ref_out = refs("Reference", ("yd", "dyd", "ddyd"))
    plant_out, plant_in = refs("Plant", ("q", "dq")), refs("Plant", ("tau", "tau_ext"))
    act_in, act_out = refs("Actuator", ("v",)), refs("Actuator", ("tau_sd", "phi", "tau"))
    ctl_v = refs("Controller", ("v",))
    ctl_in = refs("Controller", ("q", "dq", "yd", "dyd", "ddyd", "tau_sd", "phi"))
    labels = [b + j for b in ("q", "dq", "yd", "dyd", "ddyd", "tau_sd", "phi") for j in joints]
    try:
        for fmu in fmus.values():
            fmu.setupExperiment(startTime=float(t[0]))
            fmu.enterInitializationMode()
            fmu.exitInitializationMode()
        rows = []
        for k, tk in enumerate(t):
            ref = fmus["Reference"].getReal(ref_out)
            plant = fmus["Plant"].getReal(plant_out)
            fmus["Actuator"].setReal(act_in, fmus["Controller"].getReal(ctl_v))
            tau_sd_phi_tau = fmus["Actuator"].getReal(act_out)
            row = plant + ref + tau_sd_phi_tau[:4]
            rows.append(row)
            if k == len(t) - 1:
                break
            fmus["Controller"].setReal(ctl_in, row)
            lam = disturbance(float(tk))
            fmus["Plant"].setReal(plant_in, tau_sd_phi_tau[4:] + [float(lam[0]), float(lam[1])])
            h = float(t[k + 1] - tk)
            for fmu in fmus.values():
                fmu.doStep(currentCommunicationPoint=float(tk), communicationStepSize=h)
    finally:
        for fmu in fmus.values():
            fmu.terminate()
            fmu.freeInstance()
        for d in dirs:
            shutil.rmtree(d, ignore_errors=True)
    data = np.array(rows)
    return {label: data[:, i] for i, label in enumerate(labels)}


@dataclass(frozen=True)
class CrossCheck:
    """One reference experiment: a time grid, input signals and start values."""

    start: float
    stop: float
    step: float
    inputs: Signals | None = None
    start_values: dict[str, Any] = field(default_factory=dict)

    @property
    def times(self) -> np.ndarray:
        n = round((self.stop - self.start) / self.step)
        return self.start + np.arange(n + 1) * self.step  # integer index, no running sum


# Grids keep each CSV under the cross-check rules' 1 MB.
CASES: dict[str, CrossCheck] = {
    "Plant": CrossCheck(0.0, 2.0, 1e-3, plant_inputs),
    "Actuator": CrossCheck(0.0, 12.0, 1e-2, actuator_inputs),
    "Reference": CrossCheck(0.0, 10.0, 1e-2),
    "Controller": CrossCheck(0.0, 1.0, 1e-3, controller_inputs),
}


def documentation_dir(name: str) -> Path:
    return COMPONENTS_DIR / COMPONENTS[name].folder / "documentation"


def input_signals(name: str, fmu_of: FmuOf) -> np.ndarray | None:
    """The structured input array (time first) for ``name``, or None without inputs.

    Raises ValueError naming every FMU input the case gives no signal for (and every signal
    that is no input), so an interface change cannot silently leave an input at 0.
    """
    from fmpy import read_model_description

    case = CASES[name]
    md = read_model_description(str(fmu_of(name)))
    inputs = [v.name for v in md.modelVariables if v.causality == "input"]
    if not inputs:
        return None
    if case.inputs is None:
        raise ValueError(f"{name}: the FMU has inputs {inputs} but CASES[{name!r}] no signals")
    t = case.times
    signals = case.inputs(t, fmu_of)
    missing = [n for n in inputs if n not in signals]
    extra = [n for n in signals if n not in inputs]
    if missing or extra:
        raise ValueError(f"{name}: no signal for inputs {missing}; signals for non-inputs "
                         f"{extra}")
    data = np.zeros(len(t), dtype=[("time", np.float64)] + [(n, np.float64) for n in inputs])
    data["time"] = t
    for n in inputs:
        data[n] = signals[n]
    return data


def simulate(name: str, fmu: Path, inputs: np.ndarray | None) -> np.ndarray:
    """fmpy's run of ``fmu`` on the case's grid, every output recorded."""
    from fmpy import simulate_fmu

    case = CASES[name]
    return simulate_fmu(str(fmu), start_time=case.start, stop_time=case.stop,
                        step_size=case.step, output_interval=case.step,
                        relative_tolerance=REL_TOL, input=inputs,
                        start_values=dict(case.start_values), validate=False)


def _literal(value: Any) -> str:
    if isinstance(value, (bool, np.bool_)):
        return "1" if value else "0"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    x = float(value)
    if not math.isfinite(x):
        raise ValueError(f"non-finite value {x!r} in a reference result")
    return repr(x)  # shortest text that reads back as the same double


def write_csv(path: Path, data: np.ndarray) -> None:
    """Cross-check CSV: quoted header, time first, one row per sample, full precision."""
    names = data.dtype.names
    lines = [",".join(f'"{n}"' for n in names)]
    lines += [",".join(_literal(row[n]) for n in names) for row in data]
    path.write_text("\n".join(lines) + "\n")


def write_opt(path: Path, case: CrossCheck) -> None:
    path.write_text(f"StartTime,{case.start!r}\nStopTime,{case.stop!r}\n"
                    f"StepSize,{case.step!r}\nRelTol,{REL_TOL!r}\n")


def read_opt(path: Path) -> dict[str, float]:
    """``_ref.opt`` as {key: value}."""
    out = {}
    for line in Path(path).read_text().splitlines():
        if line.strip():
            key, value = line.split(",", 1)
            out[key.strip()] = float(value)
    return out


def write_reference(name: str, fmu_of: FmuOf, dest: Path | None = None) -> list[Path]:
    """Write the opt, input and reference files of ``name``; return the paths written.

    ``fmu_of(name)`` gives the path of a component's FMU (built from the current sources).
    """
    fmu = fmu_of(name)
    dest = documentation_dir(name) if dest is None else Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    case = CASES[name]
    written = [dest / f"{name}_ref.opt"]
    write_opt(written[0], case)
    inputs = input_signals(name, fmu_of)
    if inputs is not None:
        written.append(dest / f"{name}_in.csv")
        write_csv(written[-1], inputs)
    written.append(dest / f"{name}_ref.csv")
    write_csv(written[-1], simulate(name, fmu, inputs))
    return written


def available() -> list[str]:
    """Components whose wrapper script exists."""
    return [n for n, c in COMPONENTS.items() if (COMPONENTS_DIR / c.folder / c.script).is_file()]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m ftcosim.fmubuild.crosscheck", description=__doc__.split("\n\n")[0],
        epilog="examples: python -m ftcosim.fmubuild.crosscheck --only Plant Actuator; "
               "python -m ftcosim.fmubuild.crosscheck --fmu-dir fmus",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--only", nargs="+", choices=sorted(COMPONENTS), metavar="NAME",
                        help=f"only these components ({', '.join(COMPONENTS)})")
    parser.add_argument("--fmu-dir", type=Path, default=None,
                        help="use <dir>/<NAME>.fmu (refused when stale) instead of building "
                             "into a temporary directory")
    args = parser.parse_args(argv)
    names = args.only or available()
    problems = 0
    with tempfile.TemporaryDirectory() as tmp:
        built: dict[str, Path] = {}

        def fmu_of(name: str) -> Path:
            if name not in built:
                if args.fmu_dir is not None:
                    if is_stale(name, args.fmu_dir):
                        raise BuildError(f"{args.fmu_dir / (name + '.fmu')} is missing or "
                                         "stale; run build_fmus.py first")
                    built[name] = args.fmu_dir / f"{name}.fmu"
                else:
                    built[name] = build_one(name, Path(tmp))
            return built[name]

        for name in names:
            try:
                for path in write_reference(name, fmu_of):
                    print(f"wrote {path.relative_to(COMPONENTS_DIR.parent)}")
            except (BuildError, ValueError, OSError) as exc:
                print(f"crosscheck: {name}: error: {exc}", file=sys.stderr)
                problems += 1
    return problems


if __name__ == "__main__":
    sys.exit(main())
