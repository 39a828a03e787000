"""The watchdog reads the main thread's frames while that thread runs on: a read that
fails names no call for that tick, quietly, and the next tick reads again."""
from __future__ import annotations

import logging
from types import SimpleNamespace

import pytest

from ftcosim.master import watchdog
from ftcosim.master.interrupts import StopFlag


def _dog() -> watchdog.Watchdog:
    recorder = SimpleNamespace(n=0, pending=-1)
    return watchdog.Watchdog([], recorder, StopFlag(), call_timeout=1.0, call_timeouts={},
                             run_timeout=None, finish=None, flush=False)


def test_a_failed_frame_read_names_no_call_and_logs_only_at_debug(
        monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture) -> None:
    reads = []

    def unreadable(frame, slaves):
        reads.append(frame)
        raise RuntimeError("frame changed while read")

    monkeypatch.setattr(watchdog, "current_call", unreadable)
    dog = _dog()
    with caplog.at_level(logging.DEBUG, logger="ftcosim"):
        assert dog.call(0.0) is None
        assert dog.call(0.05) is None  # read again at the next tick
    assert len(reads) == 2 and all(r is not None for r in reads)
    assert [r.levelno for r in caplog.records] == [logging.DEBUG, logging.DEBUG]
    assert "frame changed while read" in caplog.text


def test_a_readable_frame_still_names_the_call(monkeypatch: pytest.MonkeyPatch) -> None:
    slave = SimpleNamespace(name="plant", t_arg=SimpleNamespace(value=0.25),
                            STEP_NAME="fmi2DoStep")
    site = SimpleNamespace(f_lasti=10)  # the frame making the call: only f_lasti is read
    monkeypatch.setattr(watchdog, "current_call", lambda frame, slaves: (slave, "fmi2DoStep",
                                                                         site))
    dog = _dog()
    assert dog.call(0.0) is None  # seen once: it may be one call among many
    call = dog.call(0.05)
    assert call is not None and call.function == "fmi2DoStep" and call.since == 0.0
