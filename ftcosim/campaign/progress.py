"""Progress of a campaign on stderr: a bar on a terminal, lines with ETA in a log."""
from __future__ import annotations

import math
import sys
import time
from typing import Any

__all__ = ["Progress"]


class Progress:
    """Progress with ETA on stderr, by count and by time.

    On a terminal a bar, redrawn at every finished run and every ``interval`` seconds; in a
    log or pipe (batch jobs) a line every 5 % of the runs and, between them, one every
    ``interval`` seconds (a timer thread: runs may take longer than that), so a campaign
    is never silent for long. The ETA counts only this invocation's runs (a resumed
    campaign starts part-done). With ``campaign`` (the campaign's size, when this call does
    only ``total`` of its runs: ``--limit``) the counts are this call's and say so, so that
    the first line does not promise the whole campaign.
    """

    def __init__(self, total: int, done: int, stream: Any = None, interval: float = 5.0,
                 tty: bool | None = None, campaign: int | None = None):
        import threading

        self.stream = stream or sys.stderr
        self.tty = (hasattr(self.stream, "isatty") and self.stream.isatty()) if tty is None \
            else tty
        self.total, self.start_done, self.t0 = total, done, time.perf_counter()
        self.campaign = campaign
        self.done, self.failed = done, 0
        self.every = max(1, total // 20)
        self.interval = interval
        self.last = -math.inf
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._show()
        self._timer = threading.Thread(target=self._beat, name="campaign-progress",
                                       daemon=True)
        self._timer.start()

    def _beat(self) -> None:
        while not self._stop.wait(min(1.0, self.interval)):
            if time.perf_counter() - self.last >= self.interval:
                self._show()

    def text(self) -> str:
        elapsed = time.perf_counter() - self.t0
        new = self.done - self.start_done
        eta = elapsed / new * (self.total - self.done) if new else math.nan
        eta_txt = "--:--" if math.isnan(eta) else f"{int(eta) // 60:02d}:{int(eta) % 60:02d}"
        scope = "" if self.campaign is None else f" this call ({self.campaign} in the campaign)"
        return (f"{self.done}/{self.total} runs{scope}, {self.failed} failed, "
                f"{int(elapsed) // 60:02d}:{int(elapsed) % 60:02d} elapsed, eta {eta_txt}")

    def _show(self) -> None:
        with self._lock:
            frac = self.done / self.total if self.total else 1.0
            if self.tty:
                self.stream.write(f"\r[{'#' * int(30 * frac):<30}] {self.text()} ")
            else:
                self.stream.write(f"ftcosim campaign: {self.text()}\n")
            self.stream.flush()
            self.last = time.perf_counter()

    def update(self, done: int, failed: int) -> None:
        self.done, self.failed = done, failed
        by_count = (done - self.start_done) % self.every == 0 or done == self.total
        if self.tty or by_count:
            self._show()

    def close(self) -> None:
        self._stop.set()
        self._timer.join(timeout=2.0)
        if self.tty:
            with self._lock:
                self.stream.write("\n")
                self.stream.flush()
