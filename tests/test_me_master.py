"""The master runs Model Exchange FMUs (issue 21, items 2, 3 and 7): co-simulation
scenario layer.

Third-party ME FMUs: the Reference FMUs (VanDerPol against scipy, BouncingBall's state
events against the closed form, Stair's time events, FMI 2 and 3), built once into a
cache outside the work tree by the Reference-FMUs build script (skipped without it).
MeProbe (tests/fixtures/me_probe, compiled here) is a one-state ME FMU whose ``mode``
misbehaves on purpose for the bad-input cases. The swap example (an ME-only copy of our
Plant in the paper loop) runs once the native Plant has its ME interface.
"""
from __future__ import annotations

import math
import os
import shutil
import subprocess
import tempfile
import zipfile
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import ftcosim
from ftcosim.cli import main
from ftcosim.master import ScenarioError, SimulationError, read_csv

ROOT = Path(__file__).resolve().parents[1]
FIXTURE = Path(__file__).parent / "fixtures" / "me_probe"
BUILD_SCRIPT = Path(os.environ.get("FTCOSIM_FMUSIM_BUILD",
                                   "/work/shared/tools/fmusim/build.sh"))


@pytest.fixture(scope="session")
def reffmus() -> Path:
    """Folder holding reffmus-fmi2/fmus and reffmus-fmi3/fmus (built once, cached)."""
    cache = Path(os.environ.get("FTCOSIM_FMUSIM_DIR", Path(tempfile.gettempdir()) / "fmusim"))
    if not (cache / "reffmus-fmi3" / "fmus" / "Stair.fmu").is_file():
        if not BUILD_SCRIPT.is_file():
            pytest.skip(f"Reference FMUs not built and no build script at {BUILD_SCRIPT}")
        done = subprocess.run([str(BUILD_SCRIPT), str(cache)], capture_output=True, text=True)
        if done.returncode:
            pytest.skip(f"building the Reference FMUs failed: {done.stderr[-300:]}")
    return cache


@pytest.fixture(scope="session")
def probe(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """MeProbe.fmu compiled from tests/fixtures/me_probe."""
    if shutil.which("gcc") is None:
        pytest.skip("gcc is needed to build MeProbe.fmu")
    work = tmp_path_factory.mktemp("me_probe")
    lib = work / "MeProbe.so"
    subprocess.run(["gcc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-O1", "-shared",
                    "-fPIC", "-fvisibility=hidden", str(FIXTURE / "me_probe.c"), "-o",
                    str(lib), "-lm"], check=True)
    fmu = work / "MeProbe.fmu"
    with zipfile.ZipFile(fmu, "w") as z:
        z.write(FIXTURE / "modelDescription.xml", "modelDescription.xml")
        z.write(lib, "binaries/linux64/MeProbe.so")
    return fmu


def scenario(tmp_path: Path, text: str, name: str = "s.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def ref(reffmus: Path, fmi: int, name: str) -> Path:
    return reffmus / f"reffmus-fmi{fmi}" / "fmus" / f"{name}.fmu"


# ---- third-party ME FMUs ---------------------------------------------------------------------
@pytest.mark.parametrize("fmi", [2, 3])
def test_vanderpol_me_matches_scipy(tmp_path, reffmus, fmi):
    # interface = "me" on an FMU with both interfaces; FMI 3 through [experiment]
    key = ("[experiment]\ninterface = \"me\"\n", "") if fmi == 3 else \
        ("", "interface = \"me\"\n")
    path = scenario(tmp_path, f"""
[experiment]
stop = 5.0
step = 0.01
me_rtol = 1e-10
me_atol = 1e-10
{key[0].replace('[experiment]', '')}
[components.vdp]
fmu = "{ref(reffmus, fmi, 'VanDerPol')}"
{key[1]}""")
    res = ftcosim.run(path)
    t = res["time"]
    exact = solve_ivp(lambda _t, x: [x[1], (1 - x[0] ** 2) * x[1] - x[0]], (0, 5), [2, 0],
                      method="DOP853", rtol=1e-13, atol=1e-13, t_eval=t)
    err = max(np.abs(res["vdp.x0"] - exact.y[0]).max(), np.abs(res["vdp.x1"] - exact.y[1]).max())
    assert err < 1e-7  # measured 8e-9 (FMI 2 and 3)
    stats = res.meta["model_exchange"]["vdp"]
    assert stats["solver"] == "CVode BDF" and stats["states"] == 2
    assert stats["rhs_evaluations"] > 100


@pytest.mark.parametrize("solver", ["cvode-adams", "RK45", "LSODA"])
def test_vanderpol_other_solvers(tmp_path, reffmus, solver):
    path = scenario(tmp_path, f"""
[experiment]
stop = 2.0
step = 0.01
me_solver = "{solver}"
me_rtol = 1e-9
me_atol = 1e-9
[components.vdp]
fmu = "{ref(reffmus, 2, 'VanDerPol')}"
interface = "me"
""")
    res = ftcosim.run(path)
    exact = solve_ivp(lambda _t, x: [x[1], (1 - x[0] ** 2) * x[1] - x[0]], (0, 2), [2, 0],
                      method="DOP853", rtol=1e-13, atol=1e-13, t_eval=res["time"])
    assert np.abs(res["vdp.x0"] - exact.y[0]).max() < 1e-6
    assert res.meta["model_exchange"]["vdp"]["rhs_evaluations"] > 0


def _ball(t: np.ndarray, bounces: int) -> tuple[np.ndarray, float]:
    """Height of the Reference BouncingBall (h0 = 1, g = 9.81, e = 0.7) in closed form
    through ``bounces`` bounces, and the time of the next one (where it stops holding)."""
    g, e = 9.81, 0.7
    h = 1 - g * t ** 2 / 2
    t_hit = math.sqrt(2 / g)
    v = g * t_hit  # speed at impact
    for _ in range(bounces):
        v *= e
        after = t >= t_hit
        s = t[after] - t_hit
        h[after] = v * s - g * s ** 2 / 2
        t_hit += 2 * v / g
    return h, t_hit


@pytest.mark.parametrize("fmi", [2, 3])
def test_bouncing_ball_state_events(tmp_path, reffmus, fmi):
    path = scenario(tmp_path, f"""
[experiment]
stop = 2.0
step = 0.01
me_rtol = 1e-10
me_atol = 1e-10
[components.ball]
fmu = "{ref(reffmus, fmi, 'BouncingBall')}"
interface = "me"
""")
    res = ftcosim.run(path)
    t = res["time"]
    h, t4 = _ball(t, 3)  # valid up to the 4th bounce, at 1.84 s
    upto = t < t4
    assert np.abs(res["ball.h"][upto] - h[upto]).max() < 1e-6
    assert res.meta["model_exchange"]["ball"]["events"] >= 5  # initial one + 4 bounces


@pytest.mark.parametrize("fmi", [2, 3])
def test_stair_time_events_without_states(tmp_path, reffmus, fmi):
    path = scenario(tmp_path, f"""
[experiment]
stop = 5.0
step = 0.1
[components.stair]
fmu = "{ref(reffmus, fmi, 'Stair')}"
interface = "me"
""")
    res = ftcosim.run(path)
    t = res["time"]
    # counter counts the seconds; at an event time the point shows the value after it
    assert np.array_equal(res["stair.counter"], 1 + np.floor(t + 1e-9))
    stats = res.meta["model_exchange"]["stair"]
    assert stats["states"] == 0 and stats["events"] == 6  # the initial one + t = 1 .. 5


# ---- ME and CS in one scenario, rollback ------------------------------------------------------
def _mixed(tmp_path: Path, probe: Path, extra: str = "") -> Path:
    return scenario(tmp_path, f"""
[experiment]
stop = 3.0
step = 0.01
me_rtol = 1e-10
me_atol = 1e-12
{extra}
[components.reference]
fmu = "{ROOT / 'fmus' / 'Reference.fmu'}"
interface = "cs"
[components.p]
fmu = "{probe}"
[connections]
"reference.yd[1]" = "p.u"
""")


def _lag(t: np.ndarray, u_of_step: np.ndarray) -> np.ndarray:
    """x' = -x + u with u held over each step, x(0) = 1, exactly on the grid."""
    x = np.empty_like(t)
    x[0] = 1.0
    for k in range(len(t) - 1):
        a = math.exp(-(t[k + 1] - t[k]))
        x[k + 1] = a * x[k] + (1 - a) * u_of_step[k]
    return x


def test_me_fmu_beside_cs_fmus(tmp_path, probe):
    res = ftcosim.run(_mixed(tmp_path, probe))
    t = res["time"]
    # Gauss-Seidel: the reference (a producer) steps first, p integrates over [t_k, t_k+1]
    # with the reference's output at t_k+1 held
    assert res.meta["step_order"] == ["reference", "p"]
    expected = _lag(t, np.sin(t[1:]))
    # CVode restarts at every point (the held input jumps): each step adds its local
    # error (rtol 1e-10): measured 1.1e-8 after 300 steps; u at t_k instead: 5e-3 off
    assert np.abs(res["p.x"] - expected).max() < 3e-8
    assert res.meta["model_exchange"]["p"]["solver"] == "CVode BDF"


def test_rollback_under_adaptive_steps(tmp_path, probe):
    path = _mixed(tmp_path, probe, 'step_control = "adaptive"\nrtol = 1e-6\natol = 1e-8\n'
                                   'algorithm = "jacobi"\nextrapolation = 1')
    res = ftcosim.run(path)
    stats = res.meta["step_control"]
    assert stats["mode"] == "adaptive"
    assert stats["rejected_steps"] > 0  # rolled back: group and FMU states restored
    t = res["time"]
    # Jacobi with first-order extrapolation: not the fixed-grid recursion, but close to
    # the continuous solution of x' = -x + sin t
    exact = solve_ivp(lambda tt, x: -x + np.sin(tt), (0, 3), [1.0], rtol=1e-12, atol=1e-12,
                      t_eval=t).y[0]
    assert np.abs(res["p.x"] - exact).max() < 1e-3


def test_step_event(tmp_path, probe):
    path = scenario(tmp_path, f"""
[experiment]
stop = 1.0
step = 0.01
me_rtol = 1e-10
me_atol = 1e-12
[components.p]
fmu = "{probe}"
parameters = {{ mode = 5 }}
""")
    res = ftcosim.run(path)
    t, x = res["time"], res["p.x"]
    # completedIntegratorStep at the end of the segment reaching t = 0.5 asks for the
    # event; x jumps by 1 there (the point shows the value after it)
    expected = np.where(t < 0.5 - 1e-9, np.exp(-t), (math.exp(-0.5) + 1) * np.exp(0.5 - t))
    assert np.abs(x - expected).max() < 1e-8
    assert res.meta["model_exchange"]["p"]["events"] == 2  # the initial one and this


# ---- bad input -----------------------------------------------------------------------------------
def _fails(tmp_path: Path, probe: Path, mode: int, capsys: pytest.CaptureFixture[str],
           solver: str = "cvode-bdf") -> tuple[str, np.ndarray]:
    path = scenario(tmp_path, f"""
[experiment]
stop = 2.0
step = 0.01
me_solver = "{solver}"
[components.p]
fmu = "{probe}"
parameters = {{ mode = {mode} }}
""")
    out = tmp_path / "out"
    code = main(["run", str(path), "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 1
    assert "Traceback" not in err
    lines = [line for line in err.splitlines() if line.startswith("ftcosim: error: ")]
    assert len(lines) == 1
    return lines[0], read_csv(out / "s.csv")


def test_event_iteration_that_never_settles(tmp_path, probe, capsys):
    line, rows = _fails(tmp_path, probe, 1, capsys)
    assert line == ("ftcosim: error: component 'p' failed at t = 0.49 s: the event iteration "
                    "at t = 0.5 s returned no fixed point: discrete states still change after "
                    "100 rounds of newDiscreteStates/updateDiscreteStates; last log: no log "
                    "messages")
    assert rows["time"][-1] == pytest.approx(0.49)  # written up to the last good point


def test_event_storm(tmp_path, probe, capsys):
    line, rows = _fails(tmp_path, probe, 2, capsys)
    assert line.startswith("ftcosim: error: component 'p' failed at t = 1 s: event handling "
                           "returned an event storm: more than 1000 events between t = 1 s "
                           "and t = 1.0000000001")
    assert rows["time"][-1] == pytest.approx(1.0)


@pytest.mark.parametrize("solver", ["cvode-bdf", "RK45"])
def test_nan_derivative(tmp_path, probe, capsys, solver):
    line, rows = _fails(tmp_path, probe, 3, capsys, solver)
    assert line.startswith("ftcosim: error: component 'p' failed at t = 0.5 s: ")
    assert "non-finite derivative der(p.x) at t = 0.5 s" in line
    assert rows["time"][-1] == pytest.approx(0.5) and np.isfinite(rows["p.x"]).all()


def test_solver_failure_names_cvode_flag(tmp_path, probe, capsys):
    # x' = x^2, x(0) = 1 blows up at t = 1
    line, rows = _fails(tmp_path, probe, 4, capsys)
    assert line.startswith("ftcosim: error: component 'p' failed at t = 0.99 s: CVode BDF "
                           "returned CV_")
    assert "at t = 0.99998" in line  # CVode's last time, just before the pole
    assert rows["time"][-1] == pytest.approx(0.99)


def test_solver_keys_checked(tmp_path, probe):
    path = scenario(tmp_path, f"""
[experiment]
me_solver = "euler"
me_rtol = -1
interface = "both"
[components.p]
fmu = "{probe}"
interface = "modelexchange"
""")
    with pytest.raises(ScenarioError) as info:
        ftcosim.run(path)
    assert info.value.problems == [
        "s.toml: [experiment] interface = 'both' unknown; allowed: cs, me",
        "s.toml: [experiment] me_solver = 'euler' unknown; allowed: cvode-bdf, cvode-adams, "
        "RK45, RK23, DOP853, Radau, BDF, LSODA",
        "s.toml: [experiment] me_rtol = -1 must be a number > 0",
        "s.toml: [components.p] interface = 'modelexchange' unknown; allowed: cs, me"]


def test_interface_the_fmu_lacks(tmp_path, probe, mocks):
    path = scenario(tmp_path, f"""
[components.p]
fmu = "{probe}"
interface = "cs"
[components.g]
fmu = "{mocks / 'Gain.fmu'}"
interface = "me"
""")
    with pytest.raises(ScenarioError) as info:
        ftcosim.run(path)
    assert info.value.problems == [
        "s.toml: component 'p': interface = \"cs\": MeProbe.fmu is Model Exchange only (no "
        "CoSimulation element); leave interface unset or set \"me\"",
        "s.toml: component 'g': interface = \"me\": Gain.fmu has no ModelExchange element"]


def test_simulation_error_keeps_partial_result(tmp_path, probe):
    path = scenario(tmp_path, f"""
[experiment]
stop = 2.0
step = 0.01
[components.p]
fmu = "{probe}"
parameters = {{ mode = 3 }}
""")
    with pytest.raises(SimulationError) as info:
        ftcosim.run(path)
    assert info.value.component == "p"
    assert info.value.result["time"][-1] == pytest.approx(0.5)


# ---- the swap example (item 3) -----------------------------------------------------------------
def _plant_me(tmp_path: Path) -> Path:
    md = zipfile.ZipFile(ROOT / "fmus" / "Plant.fmu").read("modelDescription.xml")
    if b"<ModelExchange" not in md:
        pytest.skip("fmus/Plant.fmu has no Model Exchange interface yet")
    from ftcosim.fmubuild.me_description import me_only_copy

    return me_only_copy(ROOT / "fmus" / "Plant.fmu", tmp_path / "PlantME.fmu")


def test_me_only_plant_in_the_paper_loop(tmp_path):
    plant = _plant_me(tmp_path)
    me = scenario(tmp_path, f"""
extends = "{ROOT / 'scenarios' / 'paper.toml'}"
[experiment]
stop = 6.0
me_rtol = 1e-10
me_atol = 1e-12
[components.plant]
fmu = "{plant}"
""", "paper_me_plant.toml")
    got = ftcosim.run(me)
    cs = ftcosim.run(ROOT / "scenarios" / "paper.toml", stop=6.0)
    assert got.meta["model_exchange"]["plant"]["states"] == 4
    dq = max(np.abs(got[f"plant.q[{i}]"] - cs[f"plant.q[{i}]"]).max() for i in (1, 2))
    ddq = max(np.abs(got[f"plant.dq[{i}]"] - cs[f"plant.dq[{i}]"]).max() for i in (1, 2))
    # the goal: max abs(dq) <= 1e-6 rad at rtol 1e-10; measured 4.2e-8 rad (the
    # same over 20 s; 5.0e-10 at rtol 1e-12: the error is CVode's, restarted every step)
    assert dq <= 1e-6
    # the joint rates follow to 1.4e-7 rad/s except where the controller is very sensitive
    # for a moment (t = 4.75 s: 9.9e-6 rad/s; at 11.68 s of 20 s a 5e-10 rad difference of
    # q moved controller.v[2] by 3.8e-4 and dq[2] by 9.2e-6 rad/s)
    assert ddq < 3e-5


def test_info_of_an_me_only_fmu(probe, capsys):
    assert main(["info", str(probe)]) == 0
    assert capsys.readouterr().out.splitlines()[0] == \
        "MeProbe.fmu: MeProbe  FMI 2.0 ME  model identifier MeProbe"


def test_paper_loop_as_one_me_system():
    paper_me = ROOT / "scenarios" / "paper_me.toml"
    if b"<ModelExchange" not in zipfile.ZipFile(ROOT / "fmus" / "Controller.fmu").read(
            "modelDescription.xml"):
        pytest.skip("the native FMUs have no Model Exchange interface yet")
    me = ftcosim.run(paper_me, stop=0.2)
    cs = ftcosim.run(ROOT / "scenarios" / "paper.toml", stop=0.2)
    stats = me.meta["model_exchange"]["reference+controller+actuator+plant"]
    assert (stats["solver"], stats["states"], stats["event_indicators"]) == \
        ("CVode ADAMS", 1036, 12)
    assert me.meta["step_order"] == ["reference+controller+actuator+plant"]
    assert me.names == cs.names  # the same columns, named as the components' own
    # the co-simulation's zero-order hold against the continuous loop: measured 5.4e-5 rad
    dq = max(np.abs(me[f"plant.q[{i}]"] - cs[f"plant.q[{i}]"]).max() for i in (1, 2))
    assert 1e-7 < dq < 1e-4
