"""Adaptive communication steps with rollback (ftcosim/master/stepcontrol.py)."""
from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import ftcosim
from ftcosim.master.errors import ScenarioError
from ftcosim.master.sampling import Recorder
from ftcosim.master.stepcontrol import ControlledStepper
from ftcosim.master.system import build_system

ROOT = Path(__file__).resolve().parent.parent


def _paper(tmp_path: Path, native_fmus: Any, experiment: str, name: str = "p.toml",
           mode: str = "ffdsc") -> Path:
    """The paper loop on this session's native FMUs, with extra [experiment] lines."""
    fmu = {c: native_fmus.path(c.capitalize()) for c in
           ("reference", "controller", "actuator", "plant")}
    path = tmp_path / name
    path.write_text(f"""
extends = "{ROOT / 'scenarios' / 'paper_base.toml'}"
[experiment]
{experiment}
[components.reference]
fmu = "{fmu['reference']}"
[components.controller]
fmu = "{fmu['controller']}"
parameters = {{ mode = "{mode}" }}
[components.actuator]
fmu = "{fmu['actuator']}"
[components.plant]
fmu = "{fmu['plant']}"
""")
    return path


def _run_stepper(path: Path, cls: type[ControlledStepper]) -> tuple[np.ndarray,
                                                                    ControlledStepper,
                                                                    dict[str, bytes]]:
    """Run ``path`` with a ControlledStepper subclass; results, stepper and each FMU's
    serialised state at the end."""
    wiring = ftcosim.check_scenario(path)
    system = build_system(wiring)
    stepper = cls(system)
    rec = Recorder(system, 0, 1, keep=True)
    stepper.attach(rec)
    states: dict[str, bytes] = {}
    try:
        stepper.initialise()
        stepper.advance()
        for node in system.nodes:
            fmu = node.slave._fmu
            state = fmu.getFMUstate()
            states[node.name] = bytes(fmu.serializeFMUstate(state))
            fmu.freeFMUstate(state)
    finally:
        system.free()
    return rec.array(), stepper, states


class _Forced(ControlledStepper):
    """Rejects its 6th attempt whatever the error; remembers the accepted lengths."""

    def __init__(self, *args: Any, **kwargs: Any):
        super().__init__(*args, **kwargs)
        self.attempts = 0
        self.lengths: list[int] = []

    def judge(self, n: int, length: int, err: float) -> bool:
        self.attempts += 1
        return self.attempts != 6 and super().judge(n, length, err)

    def accept_step(self, n: int, length: int) -> None:
        self.lengths.append(length)
        super().accept_step(n, length)


def test_rollback_leaves_every_fmu_as_if_the_step_was_never_taken(
        tmp_path: Path, native_fmus: Any) -> None:
    path = _paper(tmp_path, native_fmus, 'stop = 0.05\nalgorithm = "jacobi"\n'
                  'extrapolation = 2\nstep_control = "adaptive"\natol = 1e3\n')
    forced_data, forced, forced_states = _run_stepper(path, _Forced)
    assert forced.rejected >= 1 and forced.attempts >= 6
    lengths = list(forced.lengths)

    class Replay(ControlledStepper):
        """Takes exactly the accepted steps of the forced run, never rejects."""

        def propose(self, n: int, m: int) -> int:
            return lengths[self.accepted]

        def judge(self, n: int, length: int, err: float) -> bool:
            return True

    data, replay, states = _run_stepper(path, Replay)
    assert replay.rejected == 0 and replay.do_steps == forced.do_steps - 4 * forced.rejected
    assert data.tobytes() == forced_data.tobytes()
    assert states == forced_states
    assert len(states) == 4 and all(len(s) > 0 for s in states.values())


def test_steps_stay_within_bounds_and_land_on_event_times(tmp_path: Path,
                                                          native_fmus: Any) -> None:
    path = _paper(tmp_path, native_fmus, 'stop = 0.5\nalgorithm = "jacobi"\n'
                  'extrapolation = 1\nstep_control = "adaptive"\natol = 1e-3\n'
                  'rtol = 1e-3\nmin_step = 1.5625e-5\nmax_step = 4e-3\n'
                  'event_times = [0.1, 0.2503]\n')
    res = ftcosim.run(path, out=tmp_path / "out")
    t = res["time"]
    unit = 1.5625e-5
    n = np.rint(t / unit)
    assert np.array_equal(t, n * unit)  # every time is t0 + n h_min, not a running sum
    steps = np.diff(n)
    assert steps.min() >= 1 and steps.max() <= 4e-3 / unit
    assert 0.1 in t and np.ceil(0.2503 / unit - 1e-9) * unit in t
    sc = res.meta["step_control"]
    assert sc["accepted_steps"] == len(t) - 1
    assert sc["fmu_do_steps"] == 4 * (sc["accepted_steps"] + sc["rejected_steps"])
    assert sc["rejected_steps"] > 0 and steps.max() > steps.min()  # it did adapt
    assert sc["smallest_step_s"] == steps.min() * unit
    assert sc["largest_step_s"] == steps.max() * unit <= 4e-3


def test_fallback_to_fixed_steps_with_one_warning(tmp_path: Path, mocks: Path,
                                                  caplog: pytest.LogCaptureFixture) -> None:
    def scenario(name: str, extra: str) -> Path:
        path = tmp_path / name
        path.write_text(f"""
[experiment]
stop = 1.0
step = 0.125
algorithm = "jacobi"
extrapolation = 1
{extra}
[components.src]
fmu = "{mocks / 'Source.fmu'}"
[components.int1]
fmu = "{mocks / 'Integrator.fmu'}"
[connections]
"src.y" = "int1.u"
""")
        return path

    fixed = ftcosim.run(scenario("f.toml", ""))
    with caplog.at_level(logging.WARNING, logger="ftcosim"):
        res = ftcosim.run(scenario("a.toml", 'step_control = "adaptive"\n'))
    warned = [r.getMessage() for r in caplog.records if "needs FMU state" in r.getMessage()]
    assert len(warned) == 1
    assert "'src' (Source.fmu), 'int1' (Integrator.fmu) cannot do" in warned[0]
    assert "a.toml: " in warned[0] and "fixed steps of h = 0.125 s" in warned[0]
    assert res.meta["step_control"]["mode"] == "fixed (fallback)"
    assert warned[0] in res.meta["warnings"]
    assert res.data.tobytes() == fixed.data.tobytes()


@pytest.mark.parametrize(("line", "message"), [
    ("rtol = -1", "[experiment] rtol = -1 must be >= 0"),
    ("atol = 0", "[experiment] atol = 0 must be > 0"),
    ('step_control = "auto"', "[experiment] step_control = 'auto' unknown; allowed: fixed, "
                              "adaptive"),
    ("min_step = 3e-4", "[experiment] min_step = 0.0003: step / min_step = 3.33333333 must "
                        "be an integer (e.g. min_step = 1.5625e-05)"),
    ("max_step = 5e-4", "[experiment] max_step = 0.0005: max_step / min_step = 32 must be an "
                        "integer and max_step >= step = 0.001"),
    ("extrapolation = 3", "[experiment] extrapolation = 3 must be 0, 1 or 2"),
    ("event_times = [1, \"x\"]", "[experiment] event_times = [1, 'x'] must be a list"),
    ("stpo = 1", "unknown key 'stpo' in [experiment]"),
])
def test_schema_errors_are_one_line_each(tmp_path: Path, line: str, message: str) -> None:
    adaptive = 'step_control = "adaptive"\n' if "step_control" not in line else ""
    path = tmp_path / "bad.toml"
    path.write_text(f"[experiment]\n{adaptive}{line}\n[components.a]\nfmu = \"A.fmu\"\n")
    with pytest.raises(ScenarioError) as err:
        ftcosim.load_scenario(path)
    hits = [p for p in err.value.problems if message in p]
    assert len(hits) == 1 and hits[0].startswith("bad.toml: ") and "\n" not in hits[0]


def test_adaptive_keys_need_adaptive_control(tmp_path: Path) -> None:
    path = tmp_path / "bad.toml"
    path.write_text('[experiment]\natol = 1e-3\n[components.a]\nfmu = "A.fmu"\n')
    with pytest.raises(ScenarioError, match=r"bad.toml: \[experiment\] atol only apply with "
                                            r"step_control = \"adaptive\""):
        ftcosim.load_scenario(path)


def test_short_paper_loop_against_the_monolithic_reference(tmp_path: Path,
                                                           native_fmus: Any) -> None:
    from ftcosim.paper.accuracy import _mono_at

    path = _paper(tmp_path, native_fmus, 'stop = 1.0\nalgorithm = "jacobi"\n'
                  'extrapolation = 2\nstep_control = "adaptive"\natol = 1e-3\nrtol = 1e-3\n')
    res = ftcosim.run(path)
    t = res["time"]
    q = np.column_stack([res["plant.q[1]"], res["plant.q[2]"]])
    ref = _mono_at("ffdsc", 1.0, t)
    err = float(np.max(np.abs(q - ref)))
    assert err < 1e-4
    # fixed Jacobi with a hold at the initial step is far off on the same loop
    fixed = _paper(tmp_path, native_fmus, 'stop = 1.0\nalgorithm = "jacobi"\n', "j.toml")
    resj = ftcosim.run(fixed)
    qj = np.column_stack([resj["plant.q[1]"], resj["plant.q[2]"]])
    assert float(np.max(np.abs(qj - _mono_at("ffdsc", 1.0, resj["time"])))) > 10 * err
