"""Every FMU in an independent C++ importer: libcosim (through libcosimpy 0.0.6).

libcosim loads the FMU's shared library itself, so this checks what fmpy cannot: the model
description and binary work for a non-fmpy host. pythonfmu FMUs then run inside the host's
own Python (the one running libcosimpy), in libcosim's worker threads.

The libcosim run happens in a child process (this file run as a script): a crash or hang in
the C++ host must fail one test with its output, not kill the whole pytest session.
"""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from conftest import component_params

H_NS = 1_000_000  # libcosim's time is integer nanoseconds: h = 1 ms exactly
H = H_NS * 1e-9
STEPS = 300

pytest.importorskip("libcosimpy", reason="libcosimpy (extra 'interop') is not installed")

# Initial values per component so that inputs are not all zero (the Plant runs free motion
# from eq. 51, the reference case for the comparison with fmpy).
START: dict[str, dict[str, float]] = {"Plant": {}, "Actuator": {"v[1]": 2.0, "v[2]": -0.5}}


def libcosim_run(jobs: list[dict[str, Any]], steps: int) -> dict[str, Any]:
    """Child side: one execution with every FMU as a slave (no connections), stepped
    ``steps`` times; the Real outputs after each step from a time-series observer (a
    last-value one reads every variable of every slave after each step: the controller's
    2000 make that 30 ms a step)."""
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.WARNING)
    execution = CosimExecution.from_step_size(step_size=H_NS)
    observer = CosimObserver.create_time_series(buffer_size=steps)
    assert execution.add_observer(observer=observer)
    slaves = []  # keep the CosimLocalSlave objects alive for the execution's lifetime
    index = {}
    for job in jobs:
        slave = CosimLocalSlave(fmu_path=job["path"], instance_name=job["name"])
        slaves.append(slave)
        i = execution.add_local_slave(local_slave=slave)
        index[job["name"]] = i
        for vr, value in job["start"]:
            assert execution.real_initial_value(slave_index=i, variable_reference=vr,
                                                value=value)
        for vr in job["outputs"]:
            assert observer.start_time_series(i, vr, CosimVariableType.REAL)
    for _ in range(steps):
        assert execution.step(), str(execution.status())
    out: dict[str, Any] = {}
    times: list[int] = []
    for job in jobs:
        columns = []
        for vr in job["outputs"]:
            times, numbers, values = observer.time_series_real_samples(
                index[job["name"]], vr, from_step=1, sample_count=steps)
            assert list(numbers) == list(range(1, steps + 1)), "a step's sample is missing"
            columns.append(list(values))
        out[job["name"]] = [list(row) for row in zip(*columns)]
    return {"outputs": out, "times": list(times), "status": str(execution.status())}


def fmpy_run(instantiate, name: str, steps: int) -> tuple[list[str], list[list[float]]]:
    inst = instantiate(name, START.get(name, {}))
    names = [v.name for v in inst.md.modelVariables
             if v.causality == "output" and v.type == "Real"]
    refs = [inst.vr[n] for n in names]
    rows = []
    for k in range(steps):
        # libcosim keeps time in integer nanoseconds and hands the FMU t_k = k h_ns / 1e9
        # and h_k = t_(k+1) - t_k in double seconds, which differs from 1e-3 by an ulp on
        # some steps (measured: 2.2e-15 rad apart after 300 Plant steps with h = 1e-3).
        # The same doubles here make the two runs comparable bit for bit.
        t = k * H_NS / 1e9
        inst.fmu.doStep(t, (k + 1) * H_NS / 1e9 - t)
        rows.append(inst.fmu.getReal(refs))
    return names, rows


@pytest.fixture(scope="module")
def libcosim_result(fmus) -> dict[str, Any]:
    from fmpy import read_model_description

    names = [p.values[0] for p in component_params() if not p.marks[0].args[0]]
    jobs = []
    for name in names:
        path = fmus.path(name)
        md = read_model_description(str(path))
        vr = {v.name: v.valueReference for v in md.modelVariables}
        outputs = [v.valueReference for v in md.modelVariables
                   if v.causality == "output" and v.type == "Real"]
        jobs.append(dict(name=name, path=str(path), outputs=outputs,
                         start=[(vr[k], v) for k, v in START.get(name, {}).items()]))
    proc = subprocess.run([sys.executable, __file__, json.dumps(jobs), str(STEPS)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, f"libcosim child failed ({proc.returncode}):\n{proc.stderr}"
    return json.loads(proc.stdout.splitlines()[-1])


@pytest.mark.parametrize("name", component_params())
def test_libcosim_steps_fmu(libcosim_result: dict[str, Any], name: str) -> None:
    rows = libcosim_result["outputs"][name]
    assert len(rows) == STEPS
    assert all(math.isfinite(x) for row in rows for x in row)
    # Integer nanosecond time: exactly STEPS * h, no drift.
    assert libcosim_result["times"][-1] == STEPS * H_NS


@pytest.mark.parametrize("name", component_params())
def test_libcosim_matches_fmpy(libcosim_result: dict[str, Any], instantiate, name: str) -> None:
    _, expected = fmpy_run(instantiate, name, STEPS)
    got = libcosim_result["outputs"][name]
    worst = max(abs(a - b) for ra, rb in zip(got, expected) for a, b in zip(ra, rb))
    assert worst <= 1e-12, f"{name}: libcosim and fmpy differ by {worst:.3g}"
    assert got == expected  # with libcosim's time doubles: identical, not just close


def test_plant_free_motion_moves(libcosim_result: dict[str, Any]) -> None:
    # Guard against a vacuous comparison: the free motion really goes somewhere.
    rows = libcosim_result["outputs"]["Plant"]
    assert abs(rows[-1][0] - 0.0) > 0.1


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    result = libcosim_run(json.loads(sys.argv[1]), int(sys.argv[2]))
    print(json.dumps(result))
    # libcosim may have loaded pythonfmu libraries, whose exit-time use-after-free aborts
    # the process now and then (ftcosim/master/process_exit.py): end without C exit handlers.
    sys.stdout.flush()
    os._exit(0)
