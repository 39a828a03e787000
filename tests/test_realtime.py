"""Real-time pacing: points wait for their wall-clock time, lateness is reported, results
are unchanged (ftcosim/master/realtime.py)."""
from __future__ import annotations

import json
import math
import time

import pytest
from fixtures.scenarios import write_chain

import ftcosim
from ftcosim.cli import main
from ftcosim.master.interrupts import StopFlag
from ftcosim.master.realtime import Pacer, check_factor


class FakeClock:
    """A wall clock that moves only when slept on or pushed by the test."""

    def __init__(self) -> None:
        self.now = 100.0
        self.slept: list[float] = []

    def __call__(self) -> float:
        return self.now

    def sleep(self, s: float) -> None:
        self.slept.append(s)
        self.now += s


def test_points_wait_for_their_time_and_late_ones_are_counted():
    clock = FakeClock()
    pacer = Pacer(2.0, clock=clock, sleep=clock.sleep)
    pacer.start(1.0)  # simulation time 1.0 at wall time 100.0; twice as fast as real time
    clock.now += 0.1  # the first step took 0.1 s: point t = 1.5 is due at 100.25
    pacer.wait(1.5)
    assert clock.now == pytest.approx(100.25) and sum(clock.slept) == pytest.approx(0.15)
    clock.now += 0.5  # a slow step: t = 2.0 was due at 100.5, computed at 100.75
    pacer.wait(2.0)
    assert clock.now == pytest.approx(100.75)  # no wait for a late point
    clock.now += 0.01  # t = 3.0 is due at 101.0, as planned: the run is not shifted
    pacer.wait(3.0)
    assert clock.now == pytest.approx(101.0)
    stats = pacer.statistics()
    assert stats["points"] == 3 and stats["missed_deadlines"] == 1
    assert stats["max_lateness_s"] == pytest.approx(0.25)
    assert stats["p99_lateness_s"] == pytest.approx(0.25)  # 1 of 3 is above the 99 %


def test_long_waits_are_sliced_and_end_on_a_stop_request():
    clock = FakeClock()
    flag = StopFlag()
    pacer = Pacer(0.01, stop=flag, clock=clock, sleep=clock.sleep)
    pacer.start(0.0)
    pacer.wait(0.001)  # due 0.1 s later, slept in one slice
    assert clock.slept == [pytest.approx(0.1)]
    clock.slept.clear()

    def sleep_then_stop(s: float) -> None:
        clock.sleep(s)
        flag.signum = 2

    pacer._sleep = sleep_then_stop
    pacer.wait(1.0)  # due 100 s after the start: one slice, then the stop request ends it
    assert clock.slept == [pytest.approx(0.1)]


def _paced(late_at: dict[int, float], n: int = 200) -> dict:
    """n points 1 s apart at factor 1; before point j the clock is pushed by late_at[j]."""
    clock = FakeClock()
    pacer = Pacer(1.0, clock=clock, sleep=clock.sleep)
    pacer.start(0.0)
    for j in range(1, n + 1):
        clock.now += late_at.get(j, 0.0)
        pacer.wait(float(j))
    return pacer.statistics()


def test_p99_counts_on_time_points_as_zero():
    # a push of 1.5 s makes one point 0.5 s late; the next one is on time again
    two = _paced({50: 1.5, 150: 1.7})
    assert two["missed_deadlines"] == 2 and two["points"] == 200
    assert two["max_lateness_s"] == pytest.approx(0.7)
    assert two["p99_lateness_s"] == 0.0  # nearest rank 198 of 200: still an on-time zero
    three = _paced({50: 1.5, 100: 1.2, 150: 1.7})
    assert three["p99_lateness_s"] == pytest.approx(0.2)  # rank 198: the smallest late one


@pytest.mark.parametrize("bad", [0, -1.0, math.nan, math.inf, True, "2"])
def test_a_factor_must_be_a_finite_positive_number(bad):
    with pytest.raises(ValueError, match="must be a finite number > 0"):
        check_factor(bad)


def test_a_run_at_factor_10_takes_its_time_and_keeps_its_results(tmp_path, mocks):
    path = write_chain(tmp_path, mocks, "stop = 1.0\nstep = 0.05")
    plain = ftcosim.run(path)
    t = time.perf_counter()
    paced = ftcosim.run(path, out=tmp_path / "rt", real_time=10)
    wall = time.perf_counter() - t
    # 1 s of simulation at 10x: the last point is not released before 0.1 s have passed
    assert wall >= 0.1
    assert paced.data.tobytes() == plain.data.tobytes()
    rt = json.loads((tmp_path / "rt" / "chain.json").read_text())["real_time"]
    assert rt["factor"] == 10.0 and rt["points"] == 20
    assert 0 <= rt["missed_deadlines"] <= 20 and rt["max_lateness_s"] >= 0.0


def test_step_control_is_paced_too(tmp_path, mocks):
    path = write_chain(tmp_path, mocks, "stop = 0.5\nstep = 0.05\nextrapolation = 1")
    plain = ftcosim.run(path)
    t = time.perf_counter()
    paced = ftcosim.run(path, real_time=10)
    assert time.perf_counter() - t >= 0.05
    assert paced.data.tobytes() == plain.data.tobytes()
    assert paced.meta["real_time"]["points"] == 10 and "step_control" in paced.meta


def test_the_command_line_reports_lateness_and_refuses_a_bad_factor(tmp_path, mocks, capsys):
    path = write_chain(tmp_path, mocks, "stop = 0.2\nstep = 0.05")
    assert main(["run", str(path), "--out", str(tmp_path), "--real-time", "20"]) == 0
    out = capsys.readouterr().out
    assert "real time x20: " in out and " of 4 points late (max " in out
    with pytest.raises(SystemExit) as exit_:
        main(["run", str(path), "--real-time", "0"])
    assert exit_.value.code == 2
    assert "--real-time: real-time factor 0.0 must be a finite number > 0" in \
        capsys.readouterr().err
