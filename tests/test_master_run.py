"""The algorithms on mock FMUs: step order, feedthrough, signals, events, failures, files."""
from __future__ import annotations

import json
import logging
import math
import platform
import textwrap
from pathlib import Path

import numpy as np
import pytest
from fixtures.figures import capture_figures, colour_pixels
from fixtures.scenarios import write_chain
from fmpy import read_model_description

import ftcosim
from ftcosim.cli import main
from ftcosim.master.results import read_csv

H = 0.1


def scenario(tmp_path: Path, mocks: Path, extra: str = "", experiment: str = "",
             name: str = "chain.toml") -> Path:
    return write_chain(tmp_path, mocks, f"stop = 1.0\nstep = 0.1\n{experiment}", extra, name)


def steps(n: int) -> np.ndarray:
    return np.arange(n + 1) * H


def test_gauss_seidel_consumers_see_new_values(tmp_path, mocks):
    res = ftcosim.run(scenario(tmp_path, mocks))
    assert res.status == "completed"
    assert res.meta["step_order"] == ["src", "int", "gain"]
    n = np.arange(11)
    # int steps after src, so over [t_k, t_k+1] it sees u = t_k+1: x_n = h^2 n (n+1) / 2
    np.testing.assert_allclose(res["time"], n * H, rtol=0, atol=1e-15)
    np.testing.assert_allclose(res["int.x"], H * H * n * (n + 1) / 2, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(res["gain.y"], 3.0 * res["int.x"], rtol=1e-15)


def test_jacobi_consumers_see_previous_values(tmp_path, mocks):
    res = ftcosim.run(scenario(tmp_path, mocks), algorithm="jacobi")
    n = np.arange(11)
    np.testing.assert_allclose(res["int.x"], H * H * n * (n - 1) / 2, rtol=1e-12, atol=1e-15)
    # gain is direct feedthrough: its output is re-read after its new input is set
    np.testing.assert_allclose(res["gain.y"], 3.0 * res["int.x"], rtol=1e-15)


def test_gauss_seidel_call_sequence(tmp_path, mocks, caplog):
    trace = {f"{c}.trace": True for c in ("src", "int", "gain")}
    with caplog.at_level(logging.INFO, logger="ftcosim.fmu"):
        ftcosim.run(scenario(tmp_path, mocks), stop=0.2, sets=trace)
    seq = [(r.name.rsplit(".", 1)[1], r.getMessage().split()[-1]) for r in caplog.records
           if "step" in r.getMessage()]
    assert seq == [("src", "0.000000"), ("int", "0.000000"), ("gain", "0.000000"),
                   ("src", "0.100000"), ("int", "0.100000"), ("gain", "0.100000")]


def test_explicit_order_and_feedthrough_refresh(tmp_path, mocks):
    # gain steps first; when int's new x arrives, gain (already at t_k+1, feedthrough)
    # must be set and read again, so gain.y matches int.x at every point.
    path = scenario(tmp_path, mocks, experiment='order = ["gain", "int", "src"]')
    res = ftcosim.run(path)
    assert res.meta["step_order"] == ["gain", "int", "src"]
    n = np.arange(11)
    np.testing.assert_allclose(res["int.x"], H * H * n * (n - 1) / 2, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(res["gain.y"], 3.0 * res["int.x"], rtol=1e-15)


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_signals_on_vector_inputs(tmp_path, mocks, algorithm):
    table = tmp_path / "w2.csv"
    table.write_text("time,w\n0,0\n1,2\n")
    extra = f"""
        [signals."int.w[1]"]
        type = "sine"
        amplitude = 0.5
        omega = 2.0
        phase = 0.3
        offset = 1.0
        [signals."int.w[2]"]
        type = "table"
        file = "{table.name}"
        """
    res = ftcosim.run(scenario(tmp_path, mocks, extra), algorithm=algorithm)
    t = res["time"]
    # z = w is direct feedthrough: recorded at t_k it shows the signal at t_k
    np.testing.assert_allclose(res["int.z[1]"], 1.0 + 0.5 * np.sin(2.0 * t + 0.3), rtol=1e-14)
    np.testing.assert_allclose(res["int.z[2]"], 2.0 * t, rtol=1e-14, atol=1e-15)


def test_vector_signal_step_ramp_constant(tmp_path, mocks):
    extra = """
        [signals."int.w"]
        type = "step"
        time = [0.3, 0.55]
        before = [-1.0, 0.0]
        after = [1.0, 2.0]
        """
    res = ftcosim.run(scenario(tmp_path, mocks, extra))
    t = res["time"]
    np.testing.assert_array_equal(res["int.z[1]"], np.where(t >= 0.3 - 1e-12, 1.0, -1.0))
    np.testing.assert_array_equal(res["int.z[2]"], np.where(t >= 0.55, 2.0, 0.0))
    ramp = """
        [signals."int.w"]
        type = "ramp"
        slope = [1.0, -2.0]
        start = 0.2
        stop = 0.6
        offset = 0.5
        """
    res = ftcosim.run(scenario(tmp_path, mocks, ramp))
    t = res["time"]
    np.testing.assert_allclose(res["int.z[1]"], 0.5 + np.clip(t, 0.2, 0.6) - 0.2, atol=1e-15)
    np.testing.assert_allclose(res["int.z[2]"], 0.5 - 2 * (np.clip(t, 0.2, 0.6) - 0.2),
                               atol=1e-15)


def test_events_act_on_their_steps(tmp_path, mocks):
    extra = """
        [[events]]
        target = "int.u"
        action = "override"
        value = 10.0
        start = 0.2
        stop = 0.4
        [[events]]
        target = "int.u"
        action = "bias"
        value = 1.0
        start = 0.7
        [[events]]
        target = "gain.y"
        action = "scale"
        value = -1.0
        start = 0.5
        stop = 0.6
        """
    res = ftcosim.run(scenario(tmp_path, mocks, extra))
    # int's step k (from t_k) sees u = t_k+1 (Gauss-Seidel), overridden for t_k in
    # [0.2, 0.4) i.e. k = 2, 3, biased by 1 from t_k = 0.7 on (k = 7, 8, 9)
    u = np.array([(k + 1) * H for k in range(10)])
    u[2:4] = 10.0
    u[7:] += 1.0
    x = np.concatenate([[0.0], np.cumsum(H * u)])
    np.testing.assert_allclose(res["int.x"], x, rtol=1e-12, atol=1e-15)
    # the output event scales gain.y read at t_j = 0.5 only
    sign = np.where(np.isclose(res["time"], 0.5), -1.0, 1.0)
    np.testing.assert_allclose(res["gain.y"], 3.0 * x * sign, rtol=1e-12, atol=1e-15)


def test_record_subset_every_n_and_inputs(tmp_path, mocks):
    extra = """
        [record]
        variables = ["int.x", "int.u", "src.offset", "int.z[1]", "gain.y"]
        every = 3
        [signals."int.w[1]"]
        type = "ramp"
        slope = 2.0
        """
    res = ftcosim.run(scenario(tmp_path, mocks, extra))
    assert res.names == ["time", "int.x", "int.u", "src.offset", "int.z[1]", "gain.y"]
    t = res["time"]
    np.testing.assert_allclose(t, [0.0, 0.3, 0.6, 0.9, 1.0], atol=1e-15)
    np.testing.assert_allclose(res["int.u"][1:], t[1:], rtol=1e-12)
    np.testing.assert_array_equal(res["src.offset"], 0.0)
    # record-only outputs are read on record points, with the inputs of that point
    np.testing.assert_allclose(res["int.z[1]"], 2.0 * t, rtol=1e-14)
    np.testing.assert_allclose(res["gain.y"], 3.0 * res["int.x"], rtol=1e-15)


def test_extends_and_overrides(tmp_path, mocks):
    scenario(tmp_path, mocks, name="base.toml")
    child = tmp_path / "sub" / "child.toml"
    child.parent.mkdir()
    child.write_text('extends = "../base.toml"\n[experiment]\nstop = 0.5\n'
                     "[components.gain.parameters]\nk = 5.0\n")
    res = ftcosim.run(child)
    assert res["time"][-1] == pytest.approx(0.5)
    np.testing.assert_allclose(res["gain.y"], 5.0 * res["int.x"], rtol=1e-15)
    res = ftcosim.run(child, sets={"gain.k": -1.0}, step=0.05)
    assert len(res.data) == 11
    np.testing.assert_allclose(res["gain.y"], -res["int.x"], rtol=1e-15)
    assert res.meta["scenario"]["components"]["gain"]["parameters"]["k"] == -1.0


def test_rerun_is_bit_identical_and_files(tmp_path, mocks):
    path = scenario(tmp_path, mocks, '[signals."int.w"]\ntype = "sine"\namplitude = 1.0\n')
    assert main(["run", str(path), "--out", str(tmp_path / "a")]) == 0
    assert main(["run", str(path), "--out", str(tmp_path / "b"), "--algorithm", "gs"]) == 0
    a, b = (tmp_path / d / "chain.csv" for d in "ab")
    assert a.read_bytes() == b.read_bytes()
    header = a.read_text().splitlines()[0]
    assert header == '"time","src.y","int.z[1]","int.z[2]","int.x","gain.y"'
    meta = json.loads((tmp_path / "a" / "chain.json").read_text())
    assert meta["status"] == "completed"
    for comp, fmu in (("src", "Source"), ("int", "Integrator"), ("gain", "Gain")):
        md = read_model_description(str(mocks / f"{fmu}.fmu"), validate=False)
        assert meta["fmus"][comp]["guid"] == md.guid
        assert meta["fmus"][comp]["path"] == str(mocks / f"{fmu}.fmu")
        assert meta["fmus"][comp]["modelName"] == md.modelName
    assert meta["fmus"]["gain"]["generationTool"].startswith("PythonFMU")
    assert meta["tool"]["fmpy"] == "0.3.32"
    assert meta["tool"]["python"] == platform.python_version()
    # A duration, whatever the machine's speed: a finite, non-negative number of seconds.
    assert isinstance(meta["wall_time_s"], float) and 0 <= meta["wall_time_s"] < math.inf
    assert (meta["steps"], meta["n_steps"], meta["algorithm"]) == (10, 10, "gauss-seidel")
    assert meta["stop_time_reached"] == pytest.approx(1.0, abs=1e-12)
    assert meta["step_order"] == ["src", "int", "gain"]
    assert meta["scenario_file"] == str(path.resolve())
    assert meta["scenario"]["experiment"]["step"] == 0.1


FAIL = """
[experiment]
stop = 1.0
step = 0.1
[components.src]
fmu = "{m}/Source.fmu"
[components.f]
fmu = "{m}/Fail.fmu"
parameters = {{ mode = "{mode}" }}
[connections]
"src.y" = "f.u"
"""


@pytest.mark.parametrize(("mode", "status", "detail"), [
    ("discard", "fmi2DoStep returned Discard", "refusing the step"),
    ("raise", "fmi2DoStep returned Fatal", "RuntimeError('mock failure at t = 0.5')"),
    ("nan", "non-finite value in y", ""),
    (2, "fmi2DoStep returned Fatal", "mock failure"),
])
def test_failure_stops_writes_partial_results(tmp_path, mocks, capsys, mode, status, detail):
    text = FAIL.format(m=mocks, mode=mode)
    if isinstance(mode, int):
        text = text.replace(f'"{mode}"', str(mode))
    path = tmp_path / "fail.toml"
    path.write_text(text)
    code = main(["run", str(path), "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 1
    assert "Traceback" not in err
    assert err.splitlines()[1:] == [f"ftcosim: partial results in {tmp_path / 'fail.csv'}"]
    first = err.splitlines()[0]
    assert first.startswith(f"ftcosim: error: component 'f' failed at t = 0.5 s: {status}")
    assert detail in first
    rows = (tmp_path / "fail.csv").read_text().splitlines()
    assert rows[-1].split(",")[0] == "0.5"
    assert len(rows) == 1 + 6
    meta = json.loads((tmp_path / "fail.json").read_text())
    assert meta["status"] == "failed"
    assert meta["steps"] == 5


def test_partial_results_name_every_result_file(tmp_path, mocks, capsys):
    path = tmp_path / "fail.toml"
    path.write_text(FAIL.format(m=mocks, mode="discard"))
    assert main(["run", str(path), "--out", str(tmp_path), "--format", "npz,csv"]) == 1
    last = capsys.readouterr().err.splitlines()[-1]
    assert last == (f"ftcosim: partial results in {tmp_path / 'fail.npz'}, "
                    f"{tmp_path / 'fail.csv'}")
    assert len(np.load(tmp_path / "fail.npz")["time"]) == 6


def test_failure_api_raises_with_partial_result(tmp_path, mocks):
    path = tmp_path / "fail.toml"
    path.write_text(FAIL.format(m=mocks, mode="raise"))
    with pytest.raises(ftcosim.SimulationError) as info:
        ftcosim.run(path)
    err = info.value
    assert (err.component, err.time, err.status) == ("f", 0.5, "Fatal")
    assert any("mock failure" in line for line in err.log)
    assert err.result.data["time"][-1] == 0.5
    assert not math.isnan(err.result.data["f.y"][-1])
    # every FMU was freed: the same FMUs run again in this process
    assert ftcosim.run(path, sets={"f.fail_time": 5.0}).status == "completed"


def test_info_and_plot(tmp_path, mocks, capsys, monkeypatch):
    assert main(["info", str(mocks / "Fail.fmu")]) == 0
    out = capsys.readouterr().out
    assert "Enumeration(discard=1, raise=2, nan=3)" in out
    assert "y <- (none)" in out
    path = scenario(tmp_path, mocks)
    assert main(["run", str(path), "--out", str(tmp_path)]) == 0
    capsys.readouterr()
    shots = capture_figures(monkeypatch)
    assert main(["plot", str(tmp_path / "chain.csv"), "int.x", "gain.y"]) == 0
    assert (tmp_path / "chain.png").is_file()
    # one axes per variable, each showing that column against time, nothing else
    data = read_csv(tmp_path / "chain.csv")
    axes = shots["chain.png"]
    assert [ax["ylabel"].split(" ")[0] for ax in axes] == ["int.x", "gain.y"]
    for ax, name in zip(axes, ["int.x", "gain.y"], strict=True):
        (line,) = ax["lines"]
        np.testing.assert_array_equal(line["x"], data["time"])
        np.testing.assert_array_equal(line["y"], data[name])
    assert colour_pixels(tmp_path / "chain.png", axes[0]["lines"][0]["color"]) > 300
    assert main(["plot", str(tmp_path / "chain.csv"), "int.xx"]) == 2
    assert "no column 'int.xx' (did you mean 'int.x'?)" in capsys.readouterr().err


def test_help_has_examples(capsys):
    with pytest.raises(SystemExit) as info:
        main(["run", "--help"])
    assert info.value.code == 0
    assert "ftcosim run scenarios/paper.toml --out out/paper" in capsys.readouterr().out


class FakeTty:
    def __init__(self) -> None:
        self.text = ""

    def isatty(self) -> bool:
        return True

    def write(self, s: str) -> None:
        self.text += s

    def flush(self) -> None:
        pass


def test_progress_bar_only_on_tty_after_delay():
    from ftcosim.cli import Progress

    tty = FakeTty()
    bar = Progress(delay=0.0, stream=tty)
    bar(50, 100)
    bar.close()
    assert "50.0%" in tty.text and tty.text.endswith("\n")
    late = Progress(delay=60.0, stream=tty)
    tty.text = ""
    late(50, 100)
    late.close()
    assert tty.text == ""
    pipe = FakeTty()
    pipe.isatty = lambda: False  # type: ignore[method-assign]
    quiet = Progress(delay=0.0, stream=pipe)
    quiet(1, 2)
    assert pipe.text == ""


def test_fmu_log_goes_to_logging_under_instance_name(tmp_path, mocks, caplog):
    path = tmp_path / "fail.toml"
    path.write_text(FAIL.format(m=mocks, mode="discard"))
    with caplog.at_level(logging.INFO, logger="ftcosim.fmu"):
        with pytest.raises(ftcosim.SimulationError):
            ftcosim.run(path)
    assert [(r.name, r.getMessage()) for r in caplog.records if "refusing" in r.getMessage()] \
        == [("ftcosim.fmu.f", "[logStatusDiscard] refusing the step")]


def test_cli_log_level_option(tmp_path, mocks, capsys):
    path = scenario(tmp_path, mocks)
    assert main(["--log-level", "DEBUG", "run", str(path), "--out", str(tmp_path)]) == 0
    with pytest.raises(SystemExit) as info:
        main(["--log-level", "LOUD", "run", str(path)])
    assert info.value.code == 2


def test_feedback_loop_is_cut_at_the_state_output(tmp_path, mocks):
    # int.x (a state, no feedthrough) -> gain.u -> gain.y (feedthrough) -> int.u: the loop is
    # cut at int.x, so gain steps first with x(t_k) and int then sees gain.y(t_k+1) = k x(t_k)
    path = tmp_path / "loop.toml"
    path.write_text(textwrap.dedent(f"""
        [experiment]
        stop = 0.5
        step = 0.1
        [components.int]
        fmu = "{mocks}/Integrator.fmu"
        parameters = {{ x0 = 1.0 }}
        [components.gain]
        fmu = "{mocks}/Gain.fmu"
        parameters = {{ k = -2.0 }}
        [connections]
        "int.x" = "gain.u"
        "gain.y" = "int.u"
        """))
    res = ftcosim.run(path)
    assert res.meta["step_order"] == ["gain", "int"]
    # x_k+1 = x_k + h * (-2 x_k) = 0.8 x_k
    np.testing.assert_allclose(res["int.x"], 0.8 ** np.arange(6), rtol=1e-14)
    np.testing.assert_allclose(res["gain.y"], -2.0 * res["int.x"], rtol=1e-15)


def test_event_on_tunable_parameter(tmp_path, mocks):
    extra = """
        [[events]]
        target = "gain.k"
        action = "override"
        value = 10.0
        start = 0.3
        stop = 0.6
        """
    res = ftcosim.run(scenario(tmp_path, mocks, extra))
    # k = 10 is held by the gain over the steps from t_k = 0.3, 0.4, 0.5: the outputs read
    # at the end of those steps (t = 0.4, 0.5, 0.6) use it; the scenario's k = 3 before/after
    gain = np.where((res["time"] > 0.35) & (res["time"] < 0.65), 10.0, 3.0)
    np.testing.assert_allclose(res["gain.y"], gain * res["int.x"], rtol=1e-15)


def test_event_on_fixed_parameter_is_rejected(tmp_path, mocks, capsys):
    path = scenario(tmp_path, mocks, '[[events]]\ntarget = "int.x0"\naction = "bias"\n'
                    "value = 1.0\n")
    assert main(["check", str(path)]) == 2
    assert ("event #1 on 'int.x0': 'int.x0' must be a Real input, output or tunable "
            "parameter (is Real parameter, fixed)") in capsys.readouterr().err


def test_grid_that_misses_stop_is_a_warning(tmp_path, mocks, capsys):
    path = scenario(tmp_path, mocks)
    res = ftcosim.run(path, step=0.3)
    assert res["time"][-1] == pytest.approx(0.9)
    assert main(["check", str(path)]) == 0
    path.write_text(path.read_text().replace("step = 0.1", "step = 0.3"))
    assert main(["check", str(path)]) == 0
    assert ("chain.toml: stop - start is not a multiple of step: the grid ends at t = 0.9 s, "
            "before stop = 1 s") in capsys.readouterr().err
