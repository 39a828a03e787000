"""The time grid and event windows on it, under both algorithms, in closed form on mock FMUs.

Chain: src (y = t at the FMU's time) -> int (x_k+1 = x_k + h u_k, no feedthrough) ->
gain (y = k u, feedthrough, k tunable). Under Gauss-Seidel int's step k sees
u_k = y(t_k+1) (src steps first); under Jacobi u_k = y(t_k). Either way
x_j = h * sum(u_k, k < j) and the recorded gain.y at point j is k * (recorded int.x at j).
"""
from __future__ import annotations

import itertools
import textwrap
from pathlib import Path

import numpy as np
import pytest
from fixtures.scenarios import write_chain

import ftcosim
from ftcosim.master import check_scenario
from ftcosim.master.events import to_index


def chain(tmp_path: Path, mocks: Path, extra: str = "", *, stop: float = 1.0,
          step: float = 0.1, algorithm: str = "gauss-seidel", order: list[str] | None = None,
          name: str = "chain.toml") -> Path:
    order_line = f"order = {order!r}".replace("'", '"') if order else ""
    return write_chain(tmp_path, mocks, f'stop = {stop!r}\nstep = {step!r}\n'
                       f'algorithm = "{algorithm}"\n{order_line}', extra, name)


def event(target: str, action: str, value: float, start: float | None = None,
          stop: float | None = None) -> str:
    lines = ["[[events]]", f'target = "{target}"', f'action = "{action}"', f"value = {value!r}"]
    lines += [f"start = {start!r}"] if start is not None else []
    lines += [f"stop = {stop!r}"] if stop is not None else []
    return "\n".join(lines) + "\n"


# ---- the grid -----------------------------------------------------------------------
@pytest.mark.parametrize("h", [0.1, 0.01, 1e-3, 0.15])
@pytest.mark.parametrize("t0", [0.0, 0.3, -2.0])
def test_grid_points_map_to_their_own_index(h: float, t0: float) -> None:
    # n*h / h is not always n in binary (0.07 / 0.01 = 7.000000000000001): without the
    # 1e-9 h tolerance such points would map to the next index and open an event late.
    for n in range(300):
        assert to_index(t0 + n * h, t0, h) == n, (t0, h, n)
    assert to_index(0.07, 0.0, 0.01) == 7


@pytest.mark.parametrize("h", [0.1, 0.01])
def test_times_just_past_a_grid_point_map_to_the_next_one(h: float) -> None:
    for n in (0, 3, 7, 14, 28):
        t = n * h
        assert to_index(t + 1e-6 * h, 0.0, h) == n + 1
        assert to_index(t + 0.5 * h, 0.0, h) == n + 1
        assert to_index(t - 0.5 * h, 0.0, h) == n
        assert to_index(t + 1e-12 * h, 0.0, h) == n  # within the rounding tolerance


def test_infinite_event_times_lie_beyond_every_grid_point() -> None:
    assert to_index(-np.inf, 0.0, 1e-3) < -10**15
    assert to_index(np.inf, 0.0, 1e-3) > 10**15


@pytest.mark.parametrize(("stop", "step", "n"), [
    (1.0, 0.15, 6),   # 6.67 steps: the remainder is above half a step
    (1.0, 0.6, 1),    # 1.67 steps
    (1.0, 0.3, 3),    # 3.33 steps
    (0.3, 0.1, 3),    # on the grid, though 0.3 / 0.1 = 2.9999999999999996
    (0.07, 0.01, 7),  # on the grid, 0.07 / 0.01 = 7.000000000000001
])
def test_grid_ends_at_the_last_point_not_after_stop(tmp_path, mocks, caplog, stop, step, n):
    path = chain(tmp_path, mocks, stop=stop, step=step)
    res = ftcosim.run(path)
    np.testing.assert_allclose(res["time"], np.arange(n + 1) * step, rtol=0, atol=1e-12)
    assert res["time"][-1] <= stop + 1e-12
    assert res.meta["n_steps"] == n and res.meta["steps"] == n
    on_grid = abs(n * step - stop) < 1e-9 * step
    warnings = [w for w in check_scenario(path).warnings if "not a multiple" in w]
    if on_grid:
        assert warnings == []
    else:
        assert warnings == [f"chain.toml: stop - start is not a multiple of step: the grid "
                            f"ends at t = {n * step:.9g} s, before stop = {stop:g} s"]


def test_stop_shorter_than_one_step_stays_at_start(tmp_path, mocks):
    path = chain(tmp_path, mocks, stop=0.05, step=0.1)
    warnings = check_scenario(path).warnings
    assert ("chain.toml: stop - start is not a multiple of step: the grid ends at t = 0 s, "
            "before stop = 0.05 s") in warnings
    res = ftcosim.run(path)
    assert res["time"].tolist() == [0.0]  # the grid the warning names: no step fits
    assert res.meta["steps"] == 0


# ---- events on the grid -------------------------------------------------------------
@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_event_on_an_inexact_grid_point_acts_from_that_point(tmp_path, mocks, algorithm):
    # 0.07 and 0.14 are grid points of h = 0.01 whose quotient by h rounds up.
    extra = event("int.u", "bias", 1.0, 0.07, 0.14)
    res = ftcosim.run(chain(tmp_path, mocks, extra, stop=0.2, step=0.01, algorithm=algorithm))
    h, k = 0.01, np.arange(20)
    u = (k + 1) * h if algorithm == "gauss-seidel" else k * h
    u = u + np.where((k >= 7) & (k < 14), 1.0, 0.0)
    x = np.concatenate([[0.0], np.cumsum(h * u)])
    np.testing.assert_allclose(res["int.x"], x, rtol=1e-12, atol=1e-15)


EVENTS = (event("int.u", "override", 10.0, 0.2, 0.4)     # steps k = 2, 3
          + event("int.u", "bias", 1.0, 0.7)             # steps k >= 7
          + event("int.x", "scale", -1.0, 0.3, 0.5)      # output read at points 3, 4
          + event("gain.y", "bias", 100.0, 0.5, 0.6)     # output read at point 5
          + event("gain.k", "override", 10.0, 0.6, 0.8))  # held over steps 6, 7


def expected_chain(algorithm: str, n: int = 10, h: float = 0.1) -> tuple[np.ndarray, ...]:
    """int.x and gain.y at points 0..n under EVENTS, in closed form."""
    k = np.arange(n)
    u = (k + 1) * h if algorithm == "gauss-seidel" else k * h
    u[2:4] = 10.0
    u[7:] += 1.0
    x = np.concatenate([[0.0], np.cumsum(h * u)])
    j = np.arange(n + 1)
    x_read = np.where((j == 3) | (j == 4), -x, x)
    gain_k = np.where((j == 7) | (j == 8), 10.0, 3.0)  # outputs at the end of steps 6, 7
    y = gain_k * x_read + np.where(j == 5, 100.0, 0.0)
    return x_read, y


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_input_output_parameter_events_at_step_boundaries(tmp_path, mocks, algorithm):
    """Every window edge is a grid point (0.2 / 0.1 = 2, 0.3 / 0.1 = 2.9999999999999996)."""
    res = ftcosim.run(chain(tmp_path, mocks, EVENTS, algorithm=algorithm))
    assert res.meta["algorithm"] == algorithm
    x_read, y = expected_chain(algorithm)
    np.testing.assert_allclose(res["time"], np.arange(11) * 0.1, rtol=0, atol=1e-15)
    np.testing.assert_allclose(res["int.x"], x_read, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(res["gain.y"], y, rtol=1e-12, atol=1e-13)


def test_event_without_window_acts_at_every_point(tmp_path, mocks):
    res = ftcosim.run(chain(tmp_path, mocks, event("gain.y", "bias", 0.5), algorithm="jacobi"))
    np.testing.assert_allclose(res["gain.y"], 3.0 * res["int.x"] + 0.5, rtol=1e-14, atol=1e-15)


SIGNAL = """
[signals."int.w[1]"]
type = "ramp"
slope = 2.0
[signals."int.w[2]"]
type = "sine"
amplitude = 1.0
omega = 3.0
"""


def test_jacobi_is_bit_identical_under_every_order(tmp_path, mocks):
    names = ["src", "int", "gain"]
    runs = {}
    for perm in itertools.permutations(names):
        path = chain(tmp_path, mocks, EVENTS + SIGNAL, algorithm="jacobi", order=list(perm),
                     name=f"jacobi_{'_'.join(perm)}.toml")
        res = ftcosim.run(path)
        assert res.meta["step_order"] == list(perm)
        runs[perm] = res.data.tobytes()
    assert len(set(runs.values())) == 1
    # The orders were applied: Gauss-Seidel does depend on them.
    gs = {perm: ftcosim.run(chain(tmp_path, mocks, algorithm="gauss-seidel", order=list(perm),
                                  name="gs.toml")).data.tobytes()
          for perm in (("src", "int", "gain"), ("gain", "int", "src"))}
    assert len(set(gs.values())) == 2


def test_jacobi_feedback_loop_is_bit_identical_under_both_orders(tmp_path, mocks):
    text = textwrap.dedent(f"""
        [experiment]
        stop = 0.5
        step = 0.1
        algorithm = "jacobi"
        order = ORDER
        [components.int]
        fmu = "{mocks}/Integrator.fmu"
        parameters = {{ x0 = 1.0 }}
        [components.gain]
        fmu = "{mocks}/Gain.fmu"
        parameters = {{ k = -2.0 }}
        [connections]
        "int.x" = "gain.u"
        "gain.y" = "int.u"
        """)
    data = []
    for order in ('["int", "gain"]', '["gain", "int"]'):
        path = tmp_path / "loop.toml"
        path.write_text(text.replace("ORDER", order))
        res = ftcosim.run(path)
        data.append(res.data.tobytes())
        # gain is feedthrough: u_k = -2 x_k at point k, so x_k+1 = 0.8 x_k as under GS
        np.testing.assert_allclose(res["int.x"], 0.8 ** np.arange(6), rtol=1e-14)
    assert data[0] == data[1]


# ---- start time, recursive refresh, events on unconnected variables -------------------
def test_grid_from_a_nonzero_start(tmp_path, mocks):
    path = chain(tmp_path, mocks, event("int.u", "override", 10.0, 0.7, 0.9))
    path.write_text(path.read_text().replace("[experiment]\n", "[experiment]\nstart = 0.5\n")
                    .replace("stop = 1.0", "stop = 1.5"))
    res = ftcosim.run(path)
    h, k = 0.1, np.arange(10)
    np.testing.assert_allclose(res["time"], 0.5 + np.arange(11) * h, rtol=0, atol=1e-12)
    u = 0.5 + (k + 1) * h  # src's time after its step k
    u[2:4] = 10.0          # t_k = 0.7, 0.8
    np.testing.assert_allclose(res["int.x"], np.concatenate([[0.0], np.cumsum(h * u)]),
                               rtol=1e-12, atol=1e-15)
    assert res.meta["n_steps"] == 10
    assert not [w for w in res.meta["warnings"] if "multiple of step" in w]


def test_refresh_reaches_a_chain_of_feedthrough_consumers(tmp_path, mocks):
    # gain2 and gain step before int: int's new x must be carried through gain (refreshed)
    # on to gain2 (refreshed in turn) at the same point.
    path = chain(tmp_path, mocks, order=["gain2", "gain", "int", "src"])
    path.write_text(path.read_text() + f'"gain.y" = "gain2.u"\n[components.gain2]\n'
                    f'fmu = "{mocks}/Gain.fmu"\nparameters = {{ k = -0.5 }}\n')
    res = ftcosim.run(path)
    assert res.meta["step_order"] == ["gain2", "gain", "int", "src"]
    n = np.arange(11)
    np.testing.assert_allclose(res["int.x"], 0.01 * n * (n - 1) / 2, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(res["gain.y"], 3.0 * res["int.x"], rtol=1e-15)
    np.testing.assert_allclose(res["gain2.y"], -0.5 * res["gain.y"], rtol=1e-15)


def test_events_on_unconnected_input_and_record_only_output(tmp_path, mocks):
    """w[1] and w[2] are driven by nothing but their start values and events; z[2] is
    read for the record only (every 2nd point): each event still acts on its window."""
    extra = """
        [record]
        every = 2
        variables = ["int.z[1]", "int.z[2]", "int.x"]
        """ + event("int.w[1]", "bias", 1.0, 0.2) + event("int.z[2]", "bias", 5.0, 0.4) \
        + event("int.w[2]", "scale", 3.0)  # w[2] keeps its start value 0: 0 * 3
    path = chain(tmp_path, mocks, extra)
    path.write_text(path.read_text().replace('fmu = "' + str(mocks) + '/Integrator.fmu"',
                                             'fmu = "' + str(mocks) + '/Integrator.fmu"\n'
                                             'start = { "w[1]" = 2.0 }'))
    res = ftcosim.run(path)
    t = res["time"]
    np.testing.assert_allclose(t, [0.0, 0.2, 0.4, 0.6, 0.8, 1.0], atol=1e-15)
    np.testing.assert_array_equal(res["int.z[1]"], np.where(t > 0.15, 3.0, 2.0))
    np.testing.assert_array_equal(res["int.z[2]"], np.where(t > 0.35, 5.0, 0.0))


def test_events_on_two_parameters_and_an_input(tmp_path, mocks):
    extra = (event("gain.k", "override", 10.0, 0.3, 0.6) + event("src.slope", "scale", 2.0, 0.5)
             + event("int.u", "bias", 1.0, 0.8))
    res = ftcosim.run(chain(tmp_path, mocks, extra))
    h, k = 0.1, np.arange(10)
    slope = np.where(k >= 5, 2.0, 1.0)   # held over src's steps from t_k = 0.5
    u = slope * (k + 1) * h + np.where(k >= 8, 1.0, 0.0)
    x = np.concatenate([[0.0], np.cumsum(h * u)])
    j = np.arange(11)
    gain_k = np.where((j >= 4) & (j <= 6), 10.0, 3.0)
    np.testing.assert_allclose(res["int.x"], x, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(res["gain.y"], gain_k * x, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_parameter_event_without_window_holds_from_the_first_step(tmp_path, mocks, algorithm):
    res = ftcosim.run(chain(tmp_path, mocks, event("gain.k", "override", 10.0),
                            algorithm=algorithm))
    x = res["int.x"]
    assert np.all(x[2:] > 0)
    np.testing.assert_allclose(res["gain.y"][1:], 10.0 * x[1:], rtol=1e-15)


def test_progress_is_reported_in_order_about_200_times(tmp_path, mocks):
    calls: list[tuple[int, int]] = []
    ftcosim.run(chain(tmp_path, mocks, stop=1.0, step=0.1),
                progress=lambda k, n: calls.append((k, n)))
    assert calls == [(k, 10) for k in range(1, 11)]  # few steps: every one
    calls.clear()
    ftcosim.run(chain(tmp_path, mocks, stop=60.1, step=0.1),  # 601 steps: not 200 * 3
                progress=lambda k, n: calls.append((k, n)))
    done = [k for k, n in calls]
    assert {n for _k, n in calls} == {601}
    assert done[0] == 1 and done == sorted(set(done)) and done[-1] > 590
    assert 150 <= len(done) <= 201  # throttled: a bar redraw per step would cost


def test_non_finite_record_only_output_fails_the_run(tmp_path, mocks):
    path = tmp_path / "nan.toml"
    path.write_text(textwrap.dedent(f"""
        [experiment]
        stop = 1.0
        step = 0.1
        [components.src]
        fmu = "{mocks}/Source.fmu"
        [components.f]
        fmu = "{mocks}/Fail.fmu"
        parameters = {{ mode = "nan" }}
        [connections]
        "src.y" = "f.u"
        [record]
        every = 2
        variables = ["f.y", "f.u"]
        """))
    with pytest.raises(ftcosim.SimulationError) as info:
        ftcosim.run(path)
    # y is NaN from the step at t = 0.5 on; f.y is read for the record only (every 2nd
    # point), and that read must catch it: no NaN reaches the results.
    msg = str(info.value)
    assert msg.startswith("component 'f' failed at t = ") and "non-finite value in y" in msg
    assert info.value.component == "f" and info.value.status == "NaN/Inf"
    partial = info.value.result.data
    assert partial["time"][-1] <= 0.5 + 1e-12 and list(partial["time"][:3]) == \
        pytest.approx([0.0, 0.2, 0.4], abs=1e-15)
    assert np.all(np.isfinite(partial["f.y"]))


def test_inputs_are_set_in_initialisation_mode_with_point_0_values(tmp_path, mocks):
    # Latch keeps the u it sees on leaving initialisation: the master must have set u
    # (the signal at t0 = 0) before exitInitializationMode, not only after it.
    path = tmp_path / "latch.toml"
    path.write_text(textwrap.dedent(f"""
        [experiment]
        stop = 0.3
        step = 0.1
        [components.latch]
        fmu = "{mocks}/Latch.fmu"
        [signals."latch.u"]
        type = "ramp"
        slope = 1.0
        offset = 2.0
        """))
    res = ftcosim.run(path)
    np.testing.assert_array_equal(res["latch.y"], [2.0, 2.0, 2.0, 2.0])


@pytest.mark.parametrize("bias", [None, 0.5])
@pytest.mark.parametrize("latch_first", [True, False])
def test_connected_inputs_reach_the_fmu_before_it_leaves_initialisation(tmp_path, mocks,
                                                                         latch_first, bias):
    # latch.y does not depend on latch.u as an output, so latch may be handled before src
    # in initialisation; src's value must still be set before exitInitializationMode
    # (before the fix: y kept the start value 2.5 when latch was declared first), with
    # the input events of point 0 applied (a bias active at t0 only).
    latch = f'[components.latch]\nfmu = "{mocks}/Latch.fmu"\nstart = {{ u = 2.5 }}\n'
    src = f'[components.src]\nfmu = "{mocks}/Source.fmu"\nparameters = {{ offset = 7.0 }}\n'
    event = "" if bias is None else (f'[[events]]\ntarget = "latch.u"\naction = "bias"\n'
                                     f"value = {bias}\nstart = 0.0\nstop = 0.05\n")
    path = tmp_path / "latch.toml"
    path.write_text("[experiment]\nstop = 0.3\nstep = 0.1\n"
                    + (latch + src if latch_first else src + latch)
                    + '[connections]\n"src.y" = "latch.u"\n' + event)
    res = ftcosim.run(path)
    np.testing.assert_array_equal(res["latch.y"], [7.0 + (bias or 0.0)] * 4)


def test_an_input_holds_its_start_value_until_its_producer_delivers(tmp_path, mocks):
    """The first values set in initialisation are the start values (scenario's included),
    not zeros: an FMU may compute from them before the connected value arrives."""
    from fixtures.traces import traced

    path = tmp_path / "start.toml"
    path.write_text(textwrap.dedent(f"""
        [experiment]
        stop = 0.1
        step = 0.1
        [components.latch]
        fmu = "{mocks}/Latch.fmu"
        start = {{ u = 2.5 }}
        [components.src]
        fmu = "{mocks}/Source.fmu"
        parameters = {{ offset = 7.0 }}
        [connections]
        "src.y" = "latch.u"
        """))
    with traced() as trace:
        ftcosim.run(path)
    sets = [entry[2] for entry in trace if entry[:2] == ("latch", "fmi2SetReal")]
    assert sets[:2] == [(2.5,), (7.0,)]


def test_every_fmu_is_freed_even_when_one_free_fails(tmp_path, mocks, monkeypatch, caplog):
    import logging

    from ftcosim.master.fmi2 import Fmi2Slave

    freed: list[str] = []
    original = Fmi2Slave.free

    def free(self) -> None:
        freed.append(self.name)
        original(self)
        if self.name == "int":
            raise RuntimeError("cannot free int")

    monkeypatch.setattr(Fmi2Slave, "free", free)
    with caplog.at_level(logging.WARNING, logger="ftcosim"):
        res = ftcosim.run(chain(tmp_path, mocks))
    assert res.status == "completed"
    assert sorted(freed) == ["gain", "int", "src"]  # one free each, the failure not in the way
    assert [r.getMessage() for r in caplog.records if "freeing" in r.getMessage()] == \
        ["freeing FMUs: int: cannot free int"]
