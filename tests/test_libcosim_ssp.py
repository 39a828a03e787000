"""The paper loop exported as SSP, run by libcosim and by our master (Jacobi), compared.

libcosim's fixed-step algorithm and our Jacobi both step every FMU from the same
communication point; they differ in two ways, and only these:

1. Direct feedthrough at a communication point. After the steps, our master re-reads the
   outputs of a consumer whose feedthrough inputs just changed (actuator ``tau`` from the
   new ``v``, controller ``e1`` from the new ``q``) before the next step. libcosim transfers
   the outputs read right after the step, computed from the previous inputs: on a
   feedthrough path (controller.v -> actuator.tau -> plant) it delivers values one step
   late. In the paper loop this is large (measured over 1 s, h = 1 ms: q apart by up to 6e-2
   rad, |d tau| up to 26 N.m where one run saturates and the other does not).
2. Time doubles. libcosim keeps integer nanoseconds and gives the FMU t_k = k h_ns / 1e9
   and h_k = t_(k+1) - t_k, which differ from our t0 + k h and h by an ulp on some steps;
   the high-gain loop amplifies that to about 1e-8 rad in q over 1 s.

The test runs libcosim, our Jacobi, and our Jacobi with both differences switched off
(no feedthrough refresh, libcosim's time doubles): the last one matches libcosim exactly.
The libcosim run happens in a child process (this file as a script), so a crash in the
C++ host fails this test instead of killing pytest.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import FmuBuilds, available

from ftcosim.master.plan import Algorithm, DoStep, GetOutputs, Propagate, Publish, SetInputs
from ftcosim.master.runner import check_scenario, run
from ftcosim.master.sampling import Recorder
from ftcosim.master.stepper import Stepper
from ftcosim.master.system import build_system
from ftcosim.ssp.export import export_ssp

pytest.importorskip("libcosimpy", reason="libcosimpy (extra 'interop') is not installed")

PAPER = Path(__file__).resolve().parents[1] / "scenarios" / "paper.toml"
H_NS = 1_000_000  # paper.toml: h = 1 ms
STOP = 1.0
VARIABLES = ["plant.q[1]", "plant.q[2]", "plant.dq[1]", "plant.dq[2]", "actuator.tau[1]",
             "actuator.tau[2]", "controller.v[1]", "controller.v[2]", "controller.e1[1]",
             "controller.e1[2]", "controller.norm_W", "reference.yd[1]"]
COMPONENTS = ("Reference", "Controller", "Actuator", "Plant")

pytestmark = pytest.mark.skipif(
    not (PAPER.is_file() and all(available(n) for n in COMPONENTS)),
    reason="the paper loop needs scenarios/paper.toml and every component wrapper")


def libcosim_run(ssp: str, variables: list[str], steps: int) -> dict[str, Any]:
    """Child side: ``CosimExecution.from_ssp_file``, the values after each step.

    A time-series observer of the chosen variables: a last-value observer reads every
    variable of every slave after each step (some 2300 here), 30 ms a step."""
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.ERROR)  # it warns about every Enumeration it ignores
    execution = CosimExecution.from_ssp_file(ssp)
    observer = CosimObserver.create_time_series(buffer_size=steps)
    assert execution.add_observer(observer=observer)
    where = []
    for name in variables:
        comp, var = name.split(".", 1)
        i = execution.slave_index_from_instance_name(comp)
        refs = {v.name.decode(): v.reference for v in execution.slave_variables(i)}
        where.append((i, refs[var]))
        assert observer.start_time_series(i, refs[var], CosimVariableType.REAL)
    for _ in range(steps):
        assert execution.step(), str(execution.status())
    columns = []
    for i, ref in where:
        times, numbers, values = observer.time_series_real_samples(i, ref, from_step=1,
                                                                   sample_count=steps)
        assert list(numbers) == list(range(1, steps + 1)), "a step's sample is missing"
        columns.append(list(values))
    return {"rows": [list(row) for row in zip(*columns)],
            "time_ns": execution.status().current_time}


class LibcosimJacobi(Algorithm):
    """Jacobi with libcosim's exchange: every FMU is published only after all outputs are
    passed on, so no feedthrough refresh."""

    name = "test-libcosim-jacobi"

    def ops(self, system):
        order = system.order
        yield from (SetInputs(node) for node in order)
        yield from (DoStep(node) for node in order)
        yield from (GetOutputs(node) for node in order if node.out_names)
        yield from (Propagate(node) for node in order if node.routes)
        yield from (Publish(node) for node in order)


class LibcosimLikeJacobi(Stepper):
    """That plan on libcosim's clock: times are ns integers converted to doubles."""

    def step(self, k: int) -> None:
        t = (k * H_NS) / 1e9
        self.run_plan(k, t, ((k + 1) * H_NS) / 1e9 - t)


def run_libcosim_like(ssp: Path) -> np.ndarray:
    wiring = check_scenario(ssp)
    system = build_system(wiring)
    stepper = LibcosimLikeJacobi(system, algorithm=LibcosimJacobi())
    stepper.attach(Recorder(system, stepper.n_steps, 1))
    try:
        stepper.initialise()
        stepper.advance()
    finally:
        system.free()
    return stepper.recorder.array()


@pytest.fixture(scope="module")
def paper_toml(fmus: FmuBuilds, tmp_path_factory: pytest.TempPathFactory) -> Path:
    lines = [f'extends = "{PAPER}"', "[experiment]", f"stop = {STOP}",
             'algorithm = "jacobi"', "[record]", "every = 1",
             f"variables = {json.dumps(VARIABLES)}"]
    for name in COMPONENTS:
        lines += [f"[components.{name.lower()}]", f'fmu = "{fmus.path(name)}"']
    toml = tmp_path_factory.mktemp("paper_ssp") / "paper_short.toml"
    toml.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return toml


@pytest.fixture(scope="module")
def paper_ssp(paper_toml: Path) -> Path:
    ssp = paper_toml.with_suffix(".ssp")
    report = export_ssp(paper_toml, ssp)
    assert report.signals_fmu == "signals" and report.left_out == []
    return ssp


def libcosim_rows_of(ssp: Path) -> np.ndarray:
    steps = round(STOP * 1e9 / H_NS)
    proc = subprocess.run([sys.executable, __file__, str(ssp), json.dumps(VARIABLES),
                           str(steps)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, f"libcosim child failed ({proc.returncode}):\n{proc.stderr}"
    out = json.loads(proc.stdout.splitlines()[-1])
    assert out["time_ns"] == steps * H_NS
    return np.array(out["rows"])


@pytest.fixture(scope="module")
def libcosim_rows(paper_ssp: Path) -> np.ndarray:
    return libcosim_rows_of(paper_ssp)


def columns(data: np.ndarray) -> np.ndarray:
    # Our rows start at t0; libcosim's observer gives the values after each step.
    return np.column_stack([data[name][1:] for name in VARIABLES])


def test_libcosim_equals_our_jacobi_with_libcosim_semantics(paper_ssp: Path,
                                                            libcosim_rows: np.ndarray) -> None:
    ours = columns(run_libcosim_like(paper_ssp))
    assert ours.shape == libcosim_rows.shape
    worst = np.max(np.abs(ours - libcosim_rows))
    assert worst <= 1e-12, f"libcosim and the emulation differ by {worst:.3g}"
    assert np.ptp(libcosim_rows[:, 0]) > 0.1  # the loop really moves


def test_libcosim_vs_our_jacobi_differs_by_feedthrough_delay(paper_ssp: Path,
                                                              libcosim_rows: np.ndarray) -> None:
    result = run(paper_ssp)  # algorithm from the archive's annotation: jacobi
    assert result.meta["algorithm"] == "jacobi"
    ours = columns(result.data)
    diff = np.max(np.abs(ours - libcosim_rows), axis=0)
    q = diff[:2]
    # Same first step (consistent initialisation in both), then the one-step feedthrough
    # delay: visible, but both runs track the same reference (|e1| ~ 1e-2 rad scale).
    np.testing.assert_allclose(ours[0, :4], libcosim_rows[0, :4], rtol=0, atol=1e-12)
    # Measured 0.016 / 0.053 rad (both flavours): at least a third of that (the delay is
    # there) and at most 1.5 times that per joint, where 1e-6 .. 0.2 rad would have let a
    # vanished delay or a much larger discrepancy through.
    assert np.all(q > np.array([0.005, 0.015])), f"expected a feedthrough-delay difference, got {q}"
    assert np.all(q < np.array([0.025, 0.08])), \
        f"q differs by {q} rad: more than a one-step delay explains"


def test_integer_enums_let_libcosim_set_the_mode(paper_toml: Path, libcosim_rows: np.ndarray,
                                                 tmp_path: Path) -> None:
    """libcosim ignores FMI 2.0 Enumerations: ``mode = fdsc`` reaches it only from an
    archive exported with ``integer_enums`` (the FMU copy declares ``mode`` Integer)."""
    plain, fixed = tmp_path / "plain.ssp", tmp_path / "fixed.ssp"
    export_ssp(paper_toml, plain, sets={"controller.mode": "fdsc"})
    report = export_ssp(paper_toml, fixed, sets={"controller.mode": "fdsc"},
                        integer_enums=True)
    assert any("controller.mode = 2: declared Integer" in n for n in report.notes)
    ignored = libcosim_rows_of(plain)
    np.testing.assert_array_equal(ignored, libcosim_rows)  # ran ffdsc, the start value
    rows = libcosim_rows_of(fixed)
    assert np.max(np.abs(rows - libcosim_rows)) > 1e-6  # fdsc is a different law
    ours = columns(run_libcosim_like(fixed))
    assert np.max(np.abs(ours - rows)) <= 1e-12


if __name__ == "__main__":
    result = libcosim_run(sys.argv[1], json.loads(sys.argv[2]), int(sys.argv[3]))
    print(json.dumps(result))
    # libcosim may have loaded pythonfmu libraries, whose exit-time use-after-free aborts
    # the process now and then (ftcosim/master/process_exit.py): end without C exit handlers.
    sys.stdout.flush()
    os._exit(0)
