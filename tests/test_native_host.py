"""The native C FMUs driven by a plain C host (tests/c_host/native_host.c), no Python.

A C or C++ tool loads an FMU with dlopen and calls it; this is that, for FMI 2.0 and
FMI 3.0 Co-Simulation, under an empty environment (``env -i``: no LD_PRELOAD, no
PYTHONPATH, no PATH). The host runs a small script (see the comment at the top of
native_host.c); the same call sequence through fmpy in this process must give the same
doubles, bit for bit. On top of that: FMU state cycles, error paths, valgrind memcheck,
two instances in one process and the exported symbols.

Everything is built into pytest's temporary directories, never into the repository.
"""
from __future__ import annotations

import math
import platform
import re
import shutil
import subprocess
import sys
import zipfile
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave

from ftcosim.fmubuild.build import COMPONENTS, load_interface
from ftcosim.fmubuild.native import PLATFORMS, build_native, fmi_headers

HERE = Path(__file__).resolve().parent
HOST_SOURCE = HERE / "c_host" / "native_host.c"
ENV = shutil.which("env") or "/usr/bin/env"
VALGRIND = shutil.which("valgrind")
NM = shutil.which("nm")

pytestmark = [
    pytest.mark.skipif(sys.platform != "linux", reason="the host uses dlopen (Linux)"),
    pytest.mark.skipif(platform.machine() != "x86_64",
                       reason=f"the native FMUs are built for x86_64 ({PLATFORMS})"),
    pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc is needed to build the host"),
]
needs_valgrind = pytest.mark.skipif(VALGRIND is None, reason="valgrind is not installed")

VERSIONS = (2, 3)
NAMES = tuple(sorted(COMPONENTS))
#: Type of each interface row -> the host's command suffix ("" Real, i Integer, ...).
KIND = {"Real": "", "Integer": "i", "Enumeration": "e", "Boolean": "b"}
H = 1e-3


# -- FMUs and hosts -------------------------------------------------------------------
@dataclass
class Target:
    """One native FMU, unzipped: where it is and its variables by name."""

    name: str
    fmi: int
    unzipped: Path
    identifier: str
    token: str
    vr: dict[str, int]
    kind: dict[str, str]
    causality: dict[str, str]
    depends_on: dict[str, tuple[str, ...]]
    inputs: list[str] = field(default_factory=list)
    outputs: list[str] = field(default_factory=list)

    @property
    def binary(self) -> Path:
        return self.unzipped / "binaries" / PLATFORMS[self.fmi] / f"{self.identifier}.so"

    def output_gets(self) -> list[tuple]:
        """One get per type: every output, Reals first."""
        ops = []
        for kind in KIND.values():
            names = [n for n in self.outputs if self.kind[n] == kind]
            if names:
                ops.append(("get", names))
        return ops


class Targets:
    """Builds each (component, FMI version) FMU the first time a test asks for it."""

    def __init__(self, root: Path, **build: object) -> None:
        self.root = root
        self.build = build  # more keywords of build_native (platforms, validate)
        self._done: dict[tuple[str, int], Target | BaseException] = {}

    def __call__(self, name: str, fmi: int) -> Target:
        key = (name, fmi)
        if key not in self._done:
            try:
                self._done[key] = self._build(name, fmi)
            except Exception as exc:  # remembered: one broken build fails its own tests
                self._done[key] = exc
        got = self._done[key]
        if isinstance(got, BaseException):
            raise got
        return got

    def _build(self, name: str, fmi: int) -> Target:
        dest = self.root / f"fmi{fmi}"
        fmu = build_native(name, dest, fmi=fmi, **self.build)
        unzipped = dest / f"{name}.unzipped"
        with zipfile.ZipFile(fmu) as zf:
            zf.extractall(unzipped)
        md = read_model_description(str(fmu))
        itf = load_interface(name)
        rows = {row["name"]: row for row in itf.VARIABLES}
        vrs = {v.name: v.valueReference for v in md.modelVariables}
        for i, row in enumerate(itf.VARIABLES):  # the layout the brief and README state
            assert vrs[row["name"]] == i + (fmi == 3), row["name"]
        return Target(
            name=name, fmi=fmi, unzipped=unzipped,
            identifier=md.coSimulation.modelIdentifier,
            token=md.guid, vr={n: vrs[n] for n in rows},
            kind={n: KIND[r["type"]] for n, r in rows.items()},
            causality={n: r["causality"] for n, r in rows.items()},
            depends_on={n: tuple(r.get("depends_on", ())) for n, r in rows.items()},
            inputs=[n for n, r in rows.items() if r["causality"] == "input"],
            outputs=[n for n, r in rows.items() if r["causality"] == "output"])


@pytest.fixture(scope="module")
def targets(tmp_path_factory: pytest.TempPathFactory) -> Targets:
    return Targets(tmp_path_factory.mktemp("native_fmus"))


@pytest.fixture(scope="module")
def hosts(tmp_path_factory: pytest.TempPathFactory) -> dict[int, Path]:
    """The host compiled for each FMI version, as strictly as the FMUs themselves."""
    out = tmp_path_factory.mktemp("native_host")
    built = {}
    for fmi in VERSIONS:
        exe = out / f"native_host_fmi{fmi}"
        cmd = ["gcc", "-std=c99", "-O1", "-g", "-Wall", "-Wextra", "-pedantic", "-Werror",
               f"-DFMI_VERSION={fmi}", f"-I{fmi_headers()}", str(HOST_SOURCE), "-o",
               str(exe), "-ldl"]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        assert proc.returncode == 0, f"{' '.join(cmd)}\n{proc.stderr}"
        built[fmi] = exe
    return built


# -- scripts --------------------------------------------------------------------------
def grouped(target: Target, values: dict) -> list[tuple[str, list[tuple[str, object]]]]:
    """Values to set, one group per type in a fixed order (host and fmpy alike)."""
    groups = []
    for kind in KIND.values():
        pairs = [(n, x) for n, x in values.items() if target.kind[n] == kind]
        if pairs:
            groups.append((kind, pairs))
    return groups


def word(kind: str, x: object) -> str:
    """A value as the host reads it back exactly (repr of a float round-trips)."""
    return repr(float(x)) if kind == "" else str(int(x))


def script(target: Target, ops: Iterable[tuple]) -> str:
    """The host script of an op list; ops name variables, the target gives the vrs."""
    lines: list[str] = []
    ops = merge_steps(list(ops))
    for op in ops:
        what = op[0]
        if what == "set":
            for kind, pairs in grouped(target, op[1]):
                lines.append(f"set{kind} " + " ".join(f"{target.vr[n]} {word(kind, x)}"
                                                      for n, x in pairs))
        elif what == "get":
            kinds = {target.kind[n] for n in op[1]}
            assert len(kinds) == 1, op
            lines.append(f"get{kinds.pop()} " + " ".join(str(target.vr[n]) for n in op[1]))
        elif what == "init":
            lines.append(f"init {op[1]!r}")
        elif what == "step":
            lines.append(f"step {op[1]} {op[2]!r}")
        elif what == "steps":
            lines.append(f"steps {op[1]} {op[2]} {op[3]!r}")
        elif what == "expect":
            lines.append(f"expect-status {op[1]}")
        elif what == "raw":
            lines.append(op[1])
        else:  # instantiate NAME, select SLOT, save, restore, terminate, ...
            lines.append(" ".join(str(w) for w in op))
    return "\n".join(lines) + "\n"


def merge_steps(ops: list[tuple]) -> list[tuple]:
    """Runs of steps k, k + 1, ... over one h as one ``steps`` command (not right after an
    expect-status, which must address the one step it precedes)."""
    out: list[tuple] = []
    for op in ops:
        prev = out[-1] if out else None
        expected = len(out) > 1 and out[-2][0] == "expect"  # prev is that one step
        if op[0] == "step" and prev is not None and not expected:
            if prev[0] == "step" and prev[1] + 1 == op[1] and prev[2] == op[2]:
                out[-1] = ("steps", prev[1], 2, op[2])
                continue
            if prev[0] == "steps" and prev[1] + prev[2] == op[1] and prev[3] == op[2]:
                out[-1] = ("steps", prev[1], prev[2] + 1, op[2])
                continue
        out.append(op)
    return out


def env_i(*cmd: object) -> list[str]:
    """``env -i CMD...``: the command runs with an empty environment."""
    return [ENV, "-i", *(str(c) for c in cmd)]


def run_host(host: Path, target: Target, text: str, valgrind: bool = False,
             timeout: float = 120) -> subprocess.CompletedProcess:
    cmd = [host, target.unzipped, target.identifier, target.token, "-"]
    if valgrind:
        cmd = [VALGRIND, "--tool=memcheck", "--leak-check=full", "--error-exitcode=99",
               "--errors-for-leak-kinds=definite", *cmd]
    return subprocess.run(env_i(*cmd), input=text, capture_output=True, text=True,
                          timeout=timeout)


def host_lines(host: Path, target: Target, ops: list[tuple]) -> list[str]:
    """stdout lines of a run that must succeed (exit code 0)."""
    proc = run_host(host, target, script(target, ops))
    assert proc.returncode == 0, f"host exit code {proc.returncode}:\n{proc.stderr[-4000:]}"
    return proc.stdout.splitlines()


def parse_gets(target: Target, ops: list[tuple], lines: list[str]) -> list[list]:
    """The host's printed values, one list per get op, as Python numbers."""
    gets = [op for op in ops if op[0] == "get"]
    assert len(lines) == len(gets), (len(lines), len(gets))
    out = []
    for op, line in zip(gets, lines):
        words = line.split()
        assert len(words) == len(op[1]), (op, line)
        out.append([float(w) if target.kind[n] == "" else int(w)
                    for n, w in zip(op[1], words)])
    return out


def run_fmpy(target: Target, ops: list[tuple]) -> list[list]:
    """The same call sequence through fmpy in this process; values of every get op."""
    slaves: dict[int, FMU2Slave | FMU3Slave] = {}
    slot, out = 0, []
    setters = ({"": "setReal", "i": "setInteger", "e": "setInteger", "b": "setBoolean"}
               if target.fmi == 2 else
               {"": "setFloat64", "i": "setInt32", "e": "setInt64", "b": "setBoolean"})
    getters = {k: v.replace("set", "get") for k, v in setters.items()}
    try:
        for op in ops:
            what, s = op[0], slaves.get(slot)
            if what == "select":
                slot = op[1]
            elif what == "instantiate":
                cls = FMU2Slave if target.fmi == 2 else FMU3Slave
                slaves[slot] = cls(guid=target.token, unzipDirectory=str(target.unzipped),
                                   modelIdentifier=target.identifier, instanceName=op[1])
                slaves[slot].instantiate(loggingOn=False)
            elif what == "set":
                for kind, pairs in grouped(target, op[1]):
                    vals = [float(x) if kind == "" else int(x) for _, x in pairs]
                    getattr(s, setters[kind])([target.vr[n] for n, _ in pairs], vals)
            elif what == "get":
                kind = target.kind[op[1][0]]
                vals = getattr(s, getters[kind])([target.vr[n] for n in op[1]])
                out.append([float(x) if kind == "" else int(x) for x in vals])
            elif what == "init":
                if target.fmi == 2:
                    s.setupExperiment(startTime=op[1])
                    s.enterInitializationMode()
                else:
                    s.enterInitializationMode(startTime=op[1])
                s.exitInitializationMode()
            elif what == "step":
                s.doStep(op[1] * op[2], op[2], False)
            elif what == "terminate":
                s.terminate()
            else:
                raise AssertionError(f"run_fmpy cannot replay {op}")
    finally:
        for s in slaves.values():
            s.freeInstance()
    return out


# -- scenarios --------------------------------------------------------------------------
def _plant_inputs(k: int) -> dict[str, float]:
    x = 0.05 * k
    return {"tau[1]": 3.0 * math.sin(x) + 1.0, "tau[2]": -2.0 * math.cos(1.3 * x),
            "tau_ext[1]": 0.1 * math.sin(7.0 * x), "tau_ext[2]": 0.05 * math.cos(5.0 * x)}


def _actuator_inputs(k: int) -> dict[str, float]:
    x = 0.05 * k  # sweeps both sides of the dead zone and into saturation
    return {"v[1]": 16.0 * math.sin(x), "v[2]": 2.0 - 14.0 * math.cos(0.7 * x)}


def _controller_inputs(k: int) -> dict[str, float]:
    t, x = k * H, 0.05 * k
    yd = (math.sin(t), math.cos(t))
    return {"q[1]": yd[0] + 0.05 * math.sin(x + 0.3), "q[2]": yd[1] - 0.04 * math.cos(x),
            "dq[1]": math.cos(t) + 0.3 * math.cos(x), "dq[2]": -math.sin(t) + 0.2 * math.sin(x),
            "yd[1]": yd[0], "yd[2]": yd[1], "dyd[1]": math.cos(t), "dyd[2]": -math.sin(t),
            "ddyd[1]": -math.sin(t), "ddyd[2]": -math.cos(t),
            "tau_sd[1]": 2.0 * math.sin(3.0 * x), "tau_sd[2]": -1.5 * math.cos(2.0 * x),
            "phi[1]": 0.1 * math.sin(11.0 * x), "phi[2]": 0.05 * math.cos(x)}


INPUTS: dict[str, Callable[[int], dict[str, float]]] = {
    "Plant": _plant_inputs, "Actuator": _actuator_inputs, "Controller": _controller_inputs,
    "Reference": lambda k: {}}


@dataclass(frozen=True)
class Scenario:
    name: str
    label: str
    params: dict = field(default_factory=dict)
    k0: int = 0          # first step index: t0 = k0 * h
    n: int = 200
    h: float = H
    every: int = 50      # outputs read every `every` steps (and after init)

    @property
    def id(self) -> str:
        return f"{self.name}-{self.label}"

    def phases(self, target: Target, slot_name: str = "a") -> list[list[tuple]]:
        """[set up and initialise, step k0, step k0 + 1, ...]: ops per phase."""
        inputs = INPUTS[self.name]
        first = [("instantiate", slot_name)]
        if self.params:
            first.append(("set", self.params))
        if target.inputs:
            first.append(("set", inputs(self.k0)))
        first += [("init", self.k0 * self.h), *target.output_gets()]
        out = [first]
        for k in range(self.k0, self.k0 + self.n):
            ops = [("set", inputs(k))] if target.inputs else []
            ops.append(("step", k, self.h))
            if (k - self.k0 + 1) % self.every == 0:
                ops += target.output_gets()
            out.append(ops)
        return out

    def ops(self, target: Target, slot_name: str = "a") -> list[tuple]:
        return [op for phase in self.phases(target, slot_name) for op in phase]

    def shortened(self, n: int, every: int) -> Scenario:
        return Scenario(self.name, self.label, self.params, self.k0, n, self.h, every)


_ALL_FAULT_KINDS = {
    # incipient, stuck, float and abrupt windows inside the first 200 ms
    "fault[1].start": 0.02, "fault[1].stop": 0.06, "fault[1].kind": 2, "fault[1].ramp": 0.03,
    "fault[2].start": 0.07, "fault[2].stop": 0.11, "fault[2].kind": 3,
    "fault[3].enabled": True, "fault[3].start": 0.12, "fault[3].stop": 0.16,
    "fault[3].kind": 4, "fault[3].D[1]": 0.5, "fault[3].D[2]": 0.3,
    "fault[4].enabled": True, "fault[4].start": 0.17, "fault[4].stop": 0.19,
    "fault[4].kind": 1, "fault[4].D[1]": 0.2, "fault[4].offset[2]": -1.5,
    "fault[4].amplitude[1]": 0.7, "fault[4].omega[1]": 40.0, "fault[4].phase[1]": 0.4,
}

SCENARIOS = [
    Scenario("Plant", "default"),
    Scenario("Plant", "eq50-substeps", {"paper_eq50": True, "h_max": 2.5e-4, "m1": 2.4,
                                        "q0[2]": 0.3, "dq0[2]": -0.5}),
    # t0 = 4.9 s: the default fault[1] window (abrupt, from 5 s) starts mid-run
    Scenario("Actuator", "default-window", k0=4900, every=10),
    Scenario("Actuator", "all-kinds", _ALL_FAULT_KINDS, every=10),
    *(Scenario("Controller", mode, {"mode": i}) for i, mode in
      enumerate(("ffdsc", "fdsc", "uncompensated", "mb", "pd"), start=1)),
    # h = 2.5 ms: three substeps of h_max = 1 ms per step, from t0 = 0.1 s
    Scenario("Controller", "ffdsc-substeps", {"mode": 1}, k0=40, n=80, h=2.5e-3, every=20),
    Scenario("Reference", "default"),
    Scenario("Reference", "shaped", {"amp[1]": 0.5, "amp[2]": 2.0, "omega[1]": 3.0,
                                     "omega[2]": 0.5, "phase[1]": 0.1, "phase[2]": -1.0,
                                     "offset[1]": 0.2, "offset[2]": -0.3}),
]
BY_NAME = {name: next(s for s in SCENARIOS if s.name == name) for name in NAMES}

#: Per component: a parameter value the model's check refuses.
BAD_PARAMETER = {"Plant": ("m1", -1.0), "Controller": ("K1[1]", -1.0),
                 "Actuator": ("u_M[1]", -1.0), "Reference": ("amp[1]", math.nan)}


def assert_same(got: list[list], want: list[list], what: str) -> None:
    """Bit for bit: the %.17g text read back equals the double, and no NaN anywhere."""
    assert len(got) == len(want), what
    for i, (g, w) in enumerate(zip(got, want)):
        assert not any(isinstance(x, float) and math.isnan(x) for x in g), (what, i, g)
        assert g == w, f"{what}: read {i} differs\n host: {g}\n want: {w}"


# -- host versus fmpy -----------------------------------------------------------------------
@pytest.mark.parametrize("fmi", VERSIONS, ids=lambda v: f"fmi{v}")
@pytest.mark.parametrize("sc", SCENARIOS, ids=lambda s: s.id)
def test_host_matches_fmpy(sc: Scenario, fmi: int, hosts: dict[int, Path],
                           targets: Targets) -> None:
    target = targets(sc.name, fmi)
    ops = sc.ops(target)
    got = parse_gets(target, ops, host_lines(hosts[fmi], target, ops))
    assert_same(got, run_fmpy(target, ops), f"{sc.id} FMI {fmi}: host vs fmpy")


@pytest.mark.parametrize("sc", SCENARIOS, ids=lambda s: s.id)
def test_fmi2_and_fmi3_agree(sc: Scenario, hosts: dict[int, Path], targets: Targets) -> None:
    """One model under two front-ends: the same calls give the same doubles."""
    runs = []
    for fmi in VERSIONS:
        target = targets(sc.name, fmi)
        ops = sc.ops(target)
        runs.append(parse_gets(target, ops, host_lines(hosts[fmi], target, ops)))
    assert_same(runs[1], runs[0], f"{sc.id}: FMI 3 vs FMI 2")


# -- FMU states -------------------------------------------------------------------------------
def state_cycle_ops(target: Target, sc: Scenario, k_save: int) -> tuple[list[tuple], int]:
    """Run to k_save, save and serialize; run on; restore and rerun; deserialize and
    rerun; deserialize into a second, fresh instance and rerun there; corrupt the blob.
    Returns the ops and the number of gets in each rerun segment."""
    phases = sc.phases(target)
    split = k_save - sc.k0 + 1  # phases[0] is the set-up
    head, tail = phases[:split], phases[split:]
    segment = [op for phase in tail for op in phase]
    n_gets = sum(op[0] == "get" for op in segment)
    ops = [op for phase in head for op in phase]
    ops += [("save",), ("serialize",), ("save", 1), *segment,   # first run
            ("restore",), *segment,                             # restored
            ("save", 1),  # overwrites state 1 in place
            ("deserialize",), ("restore",), *segment,           # deserialized
            ("restore",), ("restore", 1), *target.output_gets(),  # k_save, then the end
            ("select", 1), ("instantiate", "b"),                # a fresh instance
            ("deserialize",), ("restore",), *segment,
            ("raw", "poke 0 0 88"), ("expect", "Error"), ("deserialize",),
            ("raw", "poke 0 0 70"), ("deserialize",), ("freestate",), ("freestate", 1)]
    return ops, n_gets


#: Per component: the run and the step to save at. The Actuator's only state is the
#: latched torque of a stuck window, so it saves inside one (0.07 s to 0.11 s) and runs
#: past its end; the Reference has no state beyond time.
STATE_CYCLE = {name: (BY_NAME[name].shortened(n=120, every=20), 59) for name in NAMES}
STATE_CYCLE["Actuator"] = (Scenario("Actuator", "all-kinds", _ALL_FAULT_KINDS, n=150,
                                    every=10), 89)


@pytest.mark.parametrize("fmi", VERSIONS, ids=lambda v: f"fmi{v}")
@pytest.mark.parametrize("name", NAMES)
def test_state_cycle(name: str, fmi: int, hosts: dict[int, Path], targets: Targets) -> None:
    target = targets(name, fmi)
    sc, k_save = STATE_CYCLE[name]
    ops, n = state_cycle_ops(target, sc, k_save=sc.k0 + k_save)
    proc = run_host(hosts[fmi], target, script(target, ops))
    assert proc.returncode == 0, proc.stderr[-4000:]
    gets = parse_gets(target, ops, proc.stdout.splitlines())
    k = len(gets) - 4 * n - len(target.output_gets())
    first = gets[k:k + n]
    restored, deserialized = gets[k + n:k + 2 * n], gets[k + 2 * n:k + 3 * n]
    end, other = gets[k + 3 * n:-n], gets[-n:]
    assert n >= 3
    assert_same(restored, first, "rerun after SetFMUstate")
    assert_same(deserialized, first, "rerun after a serialize/deserialize round trip")
    assert_same(other, first, "rerun in a second instance from the deserialized state")
    assert_same(end, first[-len(end):], "state saved at the end, overwritten in place")
    # the whole first run also agrees with fmpy (which never saw the state calls)
    plain = sc.ops(target)
    assert_same(gets[:k + n], run_fmpy(target, plain), "first run vs fmpy")
    assert re.search(r"\|Error\|[^\]]*\] fmi[23]DeserializeFMUState: .*bad magic",
                     proc.stderr, re.I), proc.stderr[-2000:]


# -- error paths ------------------------------------------------------------------------------
def bad_parameter_ops(target: Target, slot: int = 0) -> list[tuple]:
    pname, bad = BAD_PARAMETER[target.name]
    good = next(r for r in load_interface(target.name).VARIABLES if r["name"] == pname)
    sc = BY_NAME[target.name].shortened(n=10, every=10)
    reals = [n for n in target.outputs if target.kind[n] == ""]
    after_reset = [op for phase in sc.phases(target)[1:] for op in phase]
    return [("select", slot), ("instantiate", f"bad{slot}"), ("set", {pname: bad}),
            ("raw", "setup 0.0"), ("raw", "enter-init"),
            ("expect", "Error"), ("raw", "exit-init"),
            ("expect", "Error"), ("step", 0, H),     # error state: only get, reset, free
            ("expect", "Error"), ("set", {pname: good["start"]}),
            ("get", reals),                          # allowed: the last values
            ("raw", "reset"), *[op for op in sc.phases(target)[0] if op[0] != "instantiate"],
            *after_reset, ("raw", "free")]


@pytest.mark.parametrize("fmi", VERSIONS, ids=lambda v: f"fmi{v}")
@pytest.mark.parametrize("name", NAMES)
def test_bad_parameter_is_refused(name: str, fmi: int, hosts: dict[int, Path],
                                  targets: Targets) -> None:
    target = targets(name, fmi)
    ops = bad_parameter_ops(target)
    proc = run_host(hosts[fmi], target, script(target, ops))
    assert proc.returncode == 0, proc.stderr[-4000:]
    pname, bad = BAD_PARAMETER[name]
    line = next((ln for ln in proc.stderr.splitlines()
                 if f"{target.identifier}: 1 invalid parameter(s)" in ln), None)
    assert line is not None, proc.stderr
    assert line.startswith("[bad0|Error|logStatusError] ") and pname in line, line
    assert f"fmi{fmi}DoStep: illegal call in error state" in proc.stderr
    # after Reset the instance runs like a fresh one
    sc = BY_NAME[name].shortened(n=10, every=10)
    fresh = sc.ops(target)
    gets = parse_gets(target, ops, proc.stdout.splitlines())
    assert_same(gets[1:], run_fmpy(target, fresh), "after Reset vs a fresh instance")


def gets_of(target: Target, names: list[str]) -> list[tuple]:
    """Get ops for these variables, one per type."""
    sub = Target(**{**target.__dict__, "outputs": list(names)})
    return sub.output_gets()


def nan_input_ops(target: Target, k_nan: int, slot: int = 0) -> list[list[tuple]]:
    """[run up to k_nan, NaN input and a discarded step, retry and run on]."""
    sc = BY_NAME[target.name].shortened(n=40, every=10)
    phases = sc.phases(target, f"nan{slot}")
    bad_input = target.inputs[0]
    split = k_nan - sc.k0 + 1
    fine = [n for n in target.outputs if bad_input not in target.depends_on[n]]
    before = [("select", slot), *[op for p in phases[:split] for op in p]]
    nan = [("set", {bad_input: math.nan}), ("expect", "Discard"), ("step", k_nan, sc.h),
           ("raw", "lasttime"), *gets_of(target, fine)]
    after = [op for p in phases[split:] for op in p]  # sets the input again, retries
    return [before, nan, after]


@pytest.mark.parametrize("fmi", VERSIONS, ids=lambda v: f"fmi{v}")
@pytest.mark.parametrize("name", [n for n in NAMES if n != "Reference"])  # no inputs
def test_nan_input_discards_the_step(name: str, fmi: int, hosts: dict[int, Path],
                                     targets: Targets) -> None:
    target = targets(name, fmi)
    sc = BY_NAME[name].shortened(n=40, every=10)
    k_nan = sc.k0 + 20
    before, nan, after = nan_input_ops(target, k_nan)
    proc = run_host(hosts[fmi], target, script(target, before + nan + after))
    assert proc.returncode == 0, proc.stderr[-4000:]
    lines = proc.stdout.splitlines()
    n0, n1 = (sum(op[0] == "get" for op in part) for part in (before, nan))
    assert float(lines[n0]) == k_nan * sc.h, "a discarded step keeps its time"
    got_before = parse_gets(target, before, lines[:n0])
    during = parse_gets(target, nan, lines[n0 + 1:n0 + 1 + n1])
    got_after = parse_gets(target, after, lines[n0 + 1 + n1:])
    # right after the discard every output that does not depend on the NaN input is
    # finite (outputs fed through from it may be NaN while it is set)
    assert all(math.isfinite(x) for g in during for x in g), during
    # the step retried with the finite input: the run equals one that never saw the NaN
    assert_same(got_before + got_after, run_fmpy(target, sc.ops(target)),
                "retried vs clean run")
    msg = [ln for ln in proc.stderr.splitlines() if "not finite" in ln]
    assert msg and msg[0].startswith("[nan0|Error|logStatusError] "), proc.stderr
    assert "nan" in msg[0], msg[0]


def illegal_call_ops(target: Target, slot: int = 0) -> list[tuple]:
    """Calls out of sequence (each Error, none changes anything), around a short run."""
    param = next(n for n in target.vr if target.causality[n] == "parameter")
    out = target.outputs[0]
    sc = BY_NAME[target.name].shortened(n=10, every=10)
    setup = [op for op in sc.phases(target)[0] if op[0] != "instantiate"]
    steps = [op for phase in sc.phases(target)[1:] for op in phase]
    k_end = sc.k0 + sc.n
    ops = [("select", slot), ("instantiate", f"ill{slot}"),
           ("expect", "Error"), ("step", 0, H),
           ("expect", "Error"), ("raw", "exit-init"),
           ("expect", "Error"), ("raw", "terminate"),
           *setup, *steps,
           ("expect", "Error"), ("set", {param: 1}),
           ("expect", "Error"), ("raw", f"set{target.kind[out]} {target.vr[out]} 0"),
           ("expect", "Error"), ("raw", f"step {k_end} -0.001"),
           ("expect", "Error"), ("raw", "get 9999")]
    if target.fmi == 3:
        ops += [("expect", "Error"), ("raw", "set 0 1.0")]  # time is read-only
    ops += [("raw", "log 1"), ("raw", "log 0"), *target.output_gets(), ("raw", "terminate"),
            ("expect", "Error"), ("step", k_end, sc.h),
            ("raw", "reset"), *setup, *steps, ("raw", "free"),
            # a token of another build is refused at instantiation
            ("select", slot + 1), ("raw", "token {00000000-0000-0000-0000-000000000000}"),
            ("expect", "Error"), ("instantiate", f"tok{slot}"),
            ("raw", f"token {target.token}"), ("select", slot)]
    return ops


@pytest.mark.parametrize("fmi", VERSIONS, ids=lambda v: f"fmi{v}")
@pytest.mark.parametrize("name", NAMES)
def test_illegal_calls_are_errors(name: str, fmi: int, hosts: dict[int, Path],
                                  targets: Targets) -> None:
    target = targets(name, fmi)
    ops = illegal_call_ops(target)
    proc = run_host(hosts[fmi], target, script(target, ops))
    assert proc.returncode == 0, proc.stderr[-4000:]
    f = f"fmi{fmi}"
    for text in (f"{f}DoStep: illegal call in instantiated state",
                 f"{f}ExitInitializationMode: illegal call in instantiated state",
                 f"{f}Terminate: illegal call in instantiated state",
                 "cannot set parameter", "cannot set output",
                 "communication step size -0.001 must be finite and > 0",
                 "unknown value reference 9999",
                 f"{f}DoStep: illegal call in terminated state",
                 "does not match"):
        assert text in proc.stderr, f"{text!r} not logged:\n{proc.stderr}"
    if fmi == 3:
        assert "cannot set the independent variable" in proc.stderr
    # illegal calls change nothing: the run equals a clean one, before and after Reset
    clean = run_fmpy(target, BY_NAME[name].shortened(n=10, every=10).ops(target))
    gets = parse_gets(target, ops, proc.stdout.splitlines())
    m = len(target.output_gets())
    assert len(gets) == 2 * len(clean) + m
    assert_same(gets[:len(clean)], clean, "before the illegal calls vs clean")
    assert_same(gets[len(clean):len(clean) + m], clean[-m:], "after the illegal calls")
    assert_same(gets[-len(clean):], clean, "after Reset vs clean")


# -- valgrind ---------------------------------------------------------------------------------
def valgrind_ops(target: Target) -> list[tuple]:
    """Everything once, short (50 steps): a run with the state cycle (instances 0, 1), a
    NaN discard (2), a refused parameter and illegal calls (3) and a refused
    instantiation (4)."""
    sc = BY_NAME[target.name].shortened(n=50, every=10)
    ops, _ = state_cycle_ops(target, sc, k_save=sc.k0 + 24)
    ops = [("raw", "keep-loaded"), *ops]  # valgrind can name the FMU's frames at exit
    if target.inputs:
        for part in nan_input_ops(target, BY_NAME[target.name].k0 + 20, slot=2):
            ops += part
    return [*ops, *bad_parameter_ops(target, slot=3), *illegal_call_ops(target, slot=3)]


@needs_valgrind
@pytest.mark.parametrize("fmi", VERSIONS, ids=lambda v: f"fmi{v}")
@pytest.mark.parametrize("name", NAMES)
def test_valgrind_memcheck_clean(name: str, fmi: int, hosts: dict[int, Path],
                                 targets: Targets) -> None:
    target = targets(name, fmi)
    text = script(target, valgrind_ops(target))
    proc = run_host(hosts[fmi], target, text, valgrind=True, timeout=300)
    tail = proc.stderr[-6000:]
    assert proc.returncode == 0, f"exit code {proc.returncode} (99: valgrind errors)\n{tail}"
    assert re.search(r"ERROR SUMMARY: 0 errors from 0 contexts", proc.stderr), tail
    assert (re.search(r"definitely lost: 0 bytes in 0 blocks", proc.stderr)
            or "All heap blocks were freed -- no leaks are possible" in proc.stderr), tail
    # valgrind's CPU gives the same doubles as the real one
    plain = run_host(hosts[fmi], target, text)
    assert plain.returncode == 0 and plain.stdout == proc.stdout


@needs_valgrind
@pytest.mark.parametrize("fmi", VERSIONS, ids=lambda v: f"fmi{v}")
def test_free_instance_frees_the_states_it_still_holds(fmi: int, hosts: dict[int, Path],
                                                       targets: Targets) -> None:
    """FMI: FreeInstance frees all memory its functions allocated, FMU states included."""
    target = targets("Controller", fmi)
    text = "\n".join(["keep-loaded", "instantiate a 1", "init 0.0", "steps 0 5 0.001",
                      "save 0", "save 1", "serialize 1", "deserialize 1", "steps 5 5 0.001",
                      "free-only"]) + "\n"
    proc = run_host(hosts[fmi], target, text, valgrind=True, timeout=300)
    tail = proc.stderr[-6000:]
    assert proc.returncode == 0, f"exit code {proc.returncode} (99: valgrind errors)\n{tail}"
    assert re.search(r"ERROR SUMMARY: 0 errors from 0 contexts", proc.stderr), tail
    assert (re.search(r"definitely lost: 0 bytes in 0 blocks", proc.stderr)
            or "All heap blocks were freed -- no leaks are possible" in proc.stderr), tail


# -- two instances in one process -------------------------------------------------------------
#: Per component, a second parameter set for instance b.
OTHER = {"Plant": {"m1": 2.6, "l2": 0.4, "q0[1]": 0.2},
         "Actuator": {"u_M[1]": 9.0, "zeta_l[2]": 0.5, "fault[1].start": 0.03,
                      "fault[1].stop": 0.09, "fault[1].kind": 3},
         "Controller": {"mode": 2, "K1[1]": 9.0, "Gamma": 12.0},
         "Reference": {"amp[1]": 1.7, "omega[2]": 2.5}}


@pytest.mark.parametrize("fmi", VERSIONS, ids=lambda v: f"fmi{v}")
@pytest.mark.parametrize("name", NAMES)
def test_two_instances_in_one_process(name: str, fmi: int, hosts: dict[int, Path],
                                      targets: Targets) -> None:
    target = targets(name, fmi)
    a = BY_NAME[name].shortened(n=100, every=25)
    b = Scenario(name, "other", {**a.params, **OTHER[name]}, k0=0, n=100, every=25)
    pa, pb = a.phases(target, "a"), b.phases(target, "b")
    together = []
    for phase_a, phase_b in zip(pa, pb):  # interleaved call by call
        together += [("select", 0), *phase_a, ("select", 1), *phase_b]
    both = parse_gets(target, together, host_lines(hosts[fmi], target, together))
    alone_a = parse_gets(target, a.ops(target), host_lines(hosts[fmi], target, a.ops(target)))
    alone_b = parse_gets(target, b.ops(target), host_lines(hosts[fmi], target, b.ops(target)))
    per_get = len(target.output_gets())
    got_a = [g for i, g in enumerate(both) if (i // per_get) % 2 == 0]
    got_b = [g for i, g in enumerate(both) if (i // per_get) % 2 == 1]
    assert_same(got_a, alone_a, "instance a next to b vs a alone")
    assert_same(got_b, alone_b, "instance b next to a vs b alone")
    assert alone_a != alone_b, "the two parameter sets should give different results"


# -- exported symbols -------------------------------------------------------------------------
@pytest.mark.skipif(NM is None, reason="nm (binutils) is not installed")
@pytest.mark.parametrize("fmi", VERSIONS, ids=lambda v: f"fmi{v}")
@pytest.mark.parametrize("name", NAMES)
def test_only_fmi_symbols_exported(name: str, fmi: int, targets: Targets) -> None:
    target = targets(name, fmi)
    proc = subprocess.run([NM, "-D", "--defined-only", str(target.binary)],
                          capture_output=True, text=True, check=True)
    symbols = {line.split()[-1] for line in proc.stdout.splitlines() if line.strip()}
    assert symbols, proc.stdout
    foreign = sorted(s for s in symbols if not s.startswith(f"fmi{fmi}"))
    assert not foreign, f"{target.binary.name} exports non-FMI symbols: {foreign}"
    assert not {"ftc_model", "ftc_log", "ftc_problem", "ftc_repr"} & symbols
    needed = {"DoStep", "Instantiate" if fmi == 2 else "InstantiateCoSimulation",
              "GetFMUstate" if fmi == 2 else "GetFMUState", "FreeInstance"}
    assert {f"fmi{fmi}{n}" for n in needed} <= symbols
