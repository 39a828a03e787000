"""Progress on long work: ``reproduce`` per case from the first second, campaigns by time.

A batch job (no terminal) must never be silent for long: ``reproduce`` prints a status
line at once and then every few seconds, campaigns a line every 5 % of the runs *and*
every ~5 s between them, with an ETA.
"""
from __future__ import annotations

import io
import sys
import threading
import types

import pytest

from ftcosim.campaign.progress import Progress
from ftcosim.paper.analysis import CASES
from ftcosim.paper.progress import CaseProgress, _Reporter

STEMS = [stem for stem, _m, _l in CASES]


class Stream(io.StringIO):
    def __init__(self, tty: bool) -> None:
        super().__init__()
        self._tty = tty
        self.three_lines = threading.Event()

    def write(self, text: str) -> int:
        n = super().write(text)
        if self.getvalue().count("\n") >= 3:
            self.three_lines.set()
        return n

    def isatty(self) -> bool:
        return self._tty


def test_case_progress_in_a_log_prints_at_once_then_by_time():
    out = Stream(tty=False)
    bar = CaseProgress(STEMS, stream=out, interval=3600.0)
    first = out.getvalue().splitlines()
    assert len(first) == 1 and first[0].startswith("ftcosim reproduce   0.0 s: ")
    assert "uncompensated queued, mb queued, fdsc queued, ffdsc queued, pd queued" in first[0]
    bar.update("paper_mb", 5000, 20000)
    bar.tick()
    assert len(out.getvalue().splitlines()) == 1  # the interval has not passed
    bar.interval = 0.0
    bar.tick()
    assert "mb 25%" in out.getvalue().splitlines()[-1]
    bar.finish("paper_mb", "completed", 1.25)
    assert out.getvalue().splitlines()[-1].endswith("paper_mb: completed in 1.2 s")
    bar.update("paper_mb", 20000, 20000)  # a late progress message changes nothing
    bar.tick()
    assert "mb completed in 1.2 s" in out.getvalue().splitlines()[-1]
    bar.close()


def test_case_progress_on_a_terminal_without_tqdm(monkeypatch):
    monkeypatch.setitem(sys.modules, "tqdm", None)  # import tqdm -> ImportError
    out = Stream(tty=True)
    bar = CaseProgress(STEMS, stream=out)
    bar.update("paper_uncompensated", 10, 20)
    bar.tick()
    bar.close()
    text = out.getvalue()
    assert text.count("\r") == 2 and "uncompensated 50%" in text and text.endswith("\n")


def test_case_progress_on_a_terminal_uses_one_tqdm_bar_per_case(monkeypatch):
    made = []

    class FakeBar:
        def __init__(self, total, desc, position, **kw):
            self.total, self.desc, self.position, self.n = total, desc, position, 0
            self.closed, self.postfix = False, ""
            made.append(self)

        def refresh(self):
            pass

        def set_postfix_str(self, text):
            self.postfix = text

        def close(self):
            self.closed = True

    monkeypatch.setitem(sys.modules, "tqdm", types.SimpleNamespace(tqdm=FakeBar))
    out = Stream(tty=True)
    bar = CaseProgress(STEMS, stream=out)
    assert [b.position for b in made] == list(range(len(STEMS)))
    assert [b.desc.strip() for b in made] == STEMS
    bar.update("paper_fdsc", 300, 20000)
    assert (made[2].n, made[2].total) == (300, 20000)
    bar.finish("paper_fdsc", "completed", 1.0)
    assert made[2].n == 20000 and made[2].postfix == "completed"
    bar.close()
    assert all(b.closed for b in made)
    assert out.getvalue() == ""  # tqdm draws; nothing else is written


def test_worker_reporter_sends_at_most_every_interval_and_always_the_end():
    class Q(list):
        def put_nowait(self, item):
            self.append(item)

    q = Q()
    rep = _Reporter("paper_pd", q, every=3600.0)
    for k in range(0, 20001, 100):
        rep(k, 20000)
    assert q == [("paper_pd", 0, 20000), ("paper_pd", 20000, 20000)]


def test_campaign_progress_reports_by_time_between_counts():
    out = Stream(tty=False)
    bar = Progress(100, 0, stream=out, interval=0.05)
    bar.update(1, 0)  # 1 % : not a 5 % step, nothing by count
    # An event, not a deadline: the ticker thread writes every 0.05 s however slow the
    # machine; the 60 s bound only stops a broken ticker from hanging the suite.
    assert out.three_lines.wait(60.0), out.getvalue()
    bar.close()
    lines = out.getvalue().splitlines()
    assert lines[0].startswith("ftcosim campaign: 0/100 runs, 0 failed, 00:00 elapsed, "
                               "eta --:--")
    assert len(lines) >= 3, lines
    assert all("elapsed" in line and "eta" in line for line in lines)
    assert "1/100 runs" in lines[-1] and "eta --:--" not in lines[-1]


def test_campaign_progress_by_count_still_works():
    out = Stream(tty=False)
    bar = Progress(40, 0, stream=out, interval=3600.0)
    for k in range(1, 41):
        bar.update(k, 0)
    bar.close()
    lines = out.getvalue().splitlines()
    assert len(lines) == 1 + 20  # the start, then every 2 runs (5 % of 40)
    assert lines[-1].startswith("ftcosim campaign: 40/40 runs, 0 failed")


@pytest.mark.slow
def test_reproduce_reports_every_case_through_the_pool(tmp_path):
    """The progress messages cross the spawned pool: each case reports steps and its end."""
    from ftcosim.paper.reproduce import reproduce

    out = Stream(tty=False)
    bar = CaseProgress(STEMS, stream=out, interval=0.0)
    logged: list[str] = []
    seen: dict[str, list[tuple[int, int]]] = {}
    update = bar.update

    def spy(stem, k, n):
        seen.setdefault(stem, []).append((k, n))
        update(stem, k, n)

    bar.update = spy  # type: ignore[method-assign]
    reproduce(tmp_path, jobs=2, stop=0.5, log=logged.append, progress=bar)
    assert sorted(seen) == sorted(STEMS)
    for stem, calls in seen.items():
        assert calls[-1] == (500, 500), stem  # the last step always arrives
    text = out.getvalue()
    for stem in STEMS:
        assert f"{stem}: completed in" in text
    assert logged[0].startswith("reproduce: the 5 cases of Table 2, printed plant")
    assert any("--stop 0.5: the fault window [5, 10) is never reached" in m for m in logged)
    table = (tmp_path / "table2.md").read_text()
    assert "| F-FDSC | - |" in table and "No ratio: --stop 0.5" in table


def test_worker_log_lines_name_their_source_and_tidy_times():
    import logging

    from ftcosim.paper.reproduce import _WorkerLogFormat

    record = logging.LogRecord("ftcosim.fmu.controller", logging.WARNING, __file__, 1,
                               "Controller at t = %s: |e1| reached b1", (repr(15312 * 1e-3),),
                               None)
    assert _WorkerLogFormat("%(levelname)s %(name)s: %(message)s").format(record) == \
        "WARNING ftcosim.fmu.controller: Controller at t = 15.312: |e1| reached b1"
