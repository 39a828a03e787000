"""The compiled loop makes exactly the FMI calls of the reference algorithms (issue 10).

Every scenario runs twice in this process, with the compiled loop and with the reference
methods of ``Stepper`` (``compiled=False``); each FMI call (function, instance, values
passed or returned, time and step) is traced, and the traces and the results must be equal.
Also here: the pieces the loop is built from (signal tables on the grid, raw C calls), the
reuse of loaded FMUs across runs and the FMI 3 mixed Int32/Enumeration read (issue 12).
"""
from __future__ import annotations

import math
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from fixtures.scenarios import write_chain
from fixtures.traces import assert_same, run_both, traced

from ftcosim.master import slaves as slaves_module
from ftcosim.master.runner import check_scenario, run_wiring
from ftcosim.master.signals import Constant, Ramp, Sine, Step, Table, on_grid

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "scenarios" / "paper.toml"



CASES = {
    "plain": ("", ""),
    "jacobi": ('algorithm = "jacobi"', ""),
    "order": ('order = ["gain", "int", "src"]', ""),
    "order_jacobi": ('order = ["gain", "int", "src"]\nalgorithm = "jacobi"', ""),
    "signals": ("", """
        [signals."int.w[1]"]
        type = "sine"
        amplitude = 0.5
        omega = 2.0
        phase = 0.3
        offset = 1.0
        [signals."int.w[2]"]
        type = "table"
        file = "{table}"
        """),
    "signals_jacobi": ('algorithm = "jacobi"', """
        [signals."int.w"]
        type = "step"
        time = [0.3, 0.55]
        before = [-1.0, 0.0]
        after = [1.0, 2.0]
        """),
    "events_jacobi": ('algorithm = "jacobi"', """
        [[events]]
        target = "int.w[1]"
        action = "override"
        value = 2.0
        start = 0.3
        stop = 0.6
        [[events]]
        target = "int.z[2]"
        action = "bias"
        value = 5.0
        start = 0.4
        stop = 0.7
        [[events]]
        target = "gain.y"
        action = "scale"
        value = -2.0
        start = 0.5
        """),
    "events_every2": ("", """
        [[events]]
        target = "int.w[1]"
        action = "bias"
        value = 1.0
        start = 0.2
        [[events]]
        target = "int.z[2]"
        action = "bias"
        value = 5.0
        start = 0.4
        [[events]]
        target = "int.w[2]"
        action = "scale"
        value = 3.0
        [record]
        every = 2
        variables = ["int.z[1]", "int.z[2]", "int.x"]
        """),
    "ramp_every3": ("", """
        [signals."int.w"]
        type = "ramp"
        slope = [1.0, -2.0]
        start = [0.2, 0.0]
        stop = [0.7, 1.0]
        offset = [0.5, 0.0]
        [record]
        every = 3
        variables = ["int.x", "int.u", "int.w", "int.z", "gain.y", "gain.k", "src.y"]
        """),
    "events": ("", """
        [signals."int.w[1]"]
        type = "constant"
        value = 0.25
        [[events]]
        target = "int.u"
        action = "override"
        value = 5.0
        start = 0.2
        stop = 0.4
        [[events]]
        target = "int.w[1]"
        action = "scale"
        value = 4.0
        start = 0.5
        [[events]]
        target = "int.x"
        action = "bias"
        value = 1.0
        start = 0.7
        [[events]]
        target = "gain.y"
        action = "scale"
        value = -2.0
        start = 0.5
        stop = 0.6
        [[events]]
        target = "gain.k"
        action = "override"
        value = 7.0
        start = 0.3
        stop = 0.8
        """),
    # A node-level cycle without an algebraic loop: gain.y feeds int.w[1] (z[1] follows it
    # directly), int.x feeds gain.u: refreshes reach a node already being refreshed.
    # (lines before any table header go on in [connections])
    "cycle": ('order = ["int", "gain", "src"]', """
        "gain.y" = "int.w[1]"
        """),
    "cycle_jacobi": ('algorithm = "jacobi"', """
        "gain.y" = "int.w[1]"
        """),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_compiled_loop_makes_the_reference_calls_on_mocks(tmp_path, mocks, case):
    experiment, extra = CASES[case]
    table = tmp_path / "w2.csv"
    table.write_text("time,w\n0,0\n0.35,1.5\n1,2\n")
    path = write_chain(tmp_path, mocks, f"stop = 1.0\nstep = 0.1\n{experiment}",
                       textwrap.dedent(extra).replace("{table}", table.name), f"{case}.toml")
    compiled, reference = run_both(path)
    assert compiled[0], "nothing traced"
    assert_same(compiled, reference)


FAIL = """
[experiment]
stop = 1.0
step = 0.1
[components.src]
fmu = "{m}/Source.fmu"
[components.fail]
fmu = "{m}/Fail.fmu"
parameters = {{ mode = {mode}, fail_time = 0.75 }}
[connections]
"src.y" = "fail.u"
[record]
every = {every}
"""


@pytest.mark.parametrize("mode,every", [(1, 1), (1, 4), (3, 1), (3, 4), (1, 3), (3, 3)])
def test_compiled_loop_fails_like_the_reference(tmp_path, mocks, mode, every):
    path = tmp_path / "fail.toml"
    path.write_text(FAIL.format(m=mocks, mode=mode, every=every))
    compiled, reference = run_both(path)
    assert compiled[3] is not None
    assert_same(compiled, reference)
    # the step from 0.8 fails (mode 1; mode 3: its output is NaN, so 0.8 is the last good
    # point): 0.8 ends the results whatever every is (with every = 3 it was held pending)
    times = np.frombuffer(compiled[1], dtype=[(n, "f8") for n in compiled[2]])["time"]
    assert times[-1] == pytest.approx(0.8, abs=1e-12)
    assert list(times[:-1]) == pytest.approx([0.1 * j for j in range(0, 8, every)], abs=1e-12)


def _paper_variant(tmp_path: Path, fmus: dict[str, Path] | None = None, extra: str = "",
                   parameters: dict[str, str] | None = None) -> Path:
    lines = [f'extends = "{PAPER}"']
    for name, fmu in (fmus or {}).items():
        lines += [f"[components.{name}]", f'fmu = "{fmu}"']
        if name in (parameters or {}):
            lines.append(f"parameters = {parameters[name]}")
    path = tmp_path / "paper_variant.toml"
    path.write_text("\n".join(lines) + "\n" + textwrap.dedent(extra))
    return path


PAPER_EXTRA = """
[[events]]
target = "controller.q[1]"
action = "bias"
value = 0.01
start = 0.05
stop = 0.12
[[events]]
target = "actuator.tau_sd[2]"
action = "scale"
value = 0.5
start = 0.1
[record]
every = {every}
"""


@pytest.fixture(scope="module")
def native_paper_fmus(tmp_path_factory: pytest.TempPathFactory) -> dict[int, dict[str, Path]]:
    from ftcosim.fmubuild.native import build_native

    out: dict[int, dict[str, Path]] = {}
    for fmi in (2, 3):
        dest = tmp_path_factory.mktemp(f"native_fmi{fmi}")
        out[fmi] = {name.lower(): build_native(name, dest, fmi=fmi)
                    for name in ("Reference", "Controller", "Actuator", "Plant")}
    return out


@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize("every", [1, 7])
def test_compiled_loop_on_the_native_paper_loop(tmp_path, native_paper_fmus, fmi, algorithm,
                                                every):
    path = _paper_variant(tmp_path, native_paper_fmus[fmi], PAPER_EXTRA.format(every=every))
    compiled, reference = run_both(path, stop=0.25, algorithm=algorithm)
    assert_same(compiled, reference)


def test_native_paper_loop_calls_per_step(tmp_path, native_paper_fmus):
    """14 FMI calls per Gauss-Seidel step of the paper loop, 15 with the Integer record."""
    path = _paper_variant(tmp_path, native_paper_fmus[2])
    wiring = check_scenario(path, stop=0.1)
    with traced() as trace:
        run_wiring(wiring)
    per_step: dict[str, int] = {}
    for entry in trace:
        if len(entry) >= 3 and entry[1].startswith("fmi2") and entry[1] != "fmi2GetInteger":
            per_step[entry[1]] = per_step.get(entry[1], 0) + 1
    steps = per_step["fmi2DoStep"] / 4
    assert steps == 100
    # the init's settles add a few sets and gets; per step: 4 doStep, 5 get, 5 set
    assert per_step["fmi2GetReal"] <= 6 * steps + 20
    assert per_step["fmi2SetReal"] <= 5 * steps + 20


def test_on_grid_is_pointwise_exact():
    rng = np.random.default_rng(7)
    t0, h = 0.3, 1e-3
    sources = [Sine(0.5, 1.0, 1.5707963267948966, 0.5), Sine(2.0, 7.3, -0.1, 1e-3),
               Constant(1.25), Step(0.4, 2.0, -1.0), Ramp(3.0, 0.35, 0.1, 0.9),
               Ramp(-1.0, 0.0, 0.0), Table(np.array([0.0, 0.31, 0.5, 2.0]),
                                           rng.normal(size=4)),
               lambda t: math.exp(-t)]
    for source in sources:
        for j0, n in ((0, 1), (0, 1500), (123, 1025)):
            grid = on_grid(source, t0, h, j0, n)
            assert grid == [source(t0 + j * h) for j in range(j0, j0 + n)]
            assert all(type(v) is float for v in grid)


def test_loaded_fmus_are_reused_across_runs_with_identical_results(tmp_path, native_paper_fmus):
    path = _paper_variant(tmp_path, native_paper_fmus[2])
    slaves_module._POOL.clear()
    first = run_wiring(check_scenario(path, stop=0.2))
    pooled = {k: list(v) for k, v in slaves_module._POOL.items()}
    assert sum(len(v) for v in pooled.values()) == 4
    second = run_wiring(check_scenario(path, stop=0.2))
    assert first.data.tobytes() == second.data.tobytes()
    # the second run took the same loaded objects and gave them back
    assert {id(f) for v in slaves_module._POOL.values() for f in v} == \
        {id(f) for v in pooled.values() for f in v}
    # and both equal a run in a fresh process (nothing loaded before it)
    code = ("import sys; from ftcosim.master.runner import check_scenario, run_wiring; "
            "sys.stdout.buffer.write(run_wiring(check_scenario(sys.argv[1], stop=0.2))"
            ".data.tobytes())")
    fresh = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True,
                           check=True, env={**os.environ, "PYTHONPATH": str(ROOT)}).stdout
    assert fresh == first.data.tobytes()


def test_fmi3_integer_read_mixing_int32_and_enumerations(tmp_path, native_paper_fmus):
    """Issue 12: fault_active (Int32) and fault[n].kind (Enumeration) in one batch."""
    params = {"actuator": '{ "fault[1].kind" = "stuck", "fault[2].kind" = "incipient" }'}
    path = _paper_variant(tmp_path, native_paper_fmus[3], parameters=params, extra="""
        [record]
        variables = ["actuator.fault_active", "actuator.fault[1].kind", "actuator.tau",
                     "actuator.fault[2].kind"]
        """)
    res = run_wiring(check_scenario(path, stop=5.2))
    kinds = {"abrupt": 1, "incipient": 2, "stuck": 3, "float": 4}
    assert set(res["actuator.fault[1].kind"]) == {kinds["stuck"]}
    assert set(res["actuator.fault[2].kind"]) == {kinds["incipient"]}
    active = res["actuator.fault_active"]
    assert active[0] == 0 and active[-1] == 1  # the first window opens at t = 5 s
    # the slave reads a mixed batch in the order asked, one getter per type
    from ftcosim.master.fmi3 import Fmi3Slave
    from ftcosim.master.fmufile import read_fmu

    md = read_fmu(native_paper_fmus[3]["actuator"])
    from ftcosim.master.fmi3 import normalise_types

    normalise_types(md)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    slave = Fmi3Slave("act", native_paper_fmus[3]["actuator"], md)
    slave.instantiate(0.0, 1.0)
    try:
        slave.set_typed("Integer", [vr["fault[1].kind"]], [kinds["float"]])
        names = ["fault[2].kind", "fault_active", "fault[1].kind"]
        assert slave.get_typed("Integer", [vr[n] for n in names]) == \
            [kinds["abrupt"], 0, kinds["float"]]
        readers = slave.typed_readers("Integer", [vr[n] for n in names])
        assert sorted(r[2] for r in readers) == ["fmi3GetInt32", "fmi3GetInt64"]
    finally:
        slave.free()
