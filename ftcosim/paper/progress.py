"""Progress of the five runs: each worker's reporter, and the display in the parent."""
from __future__ import annotations

import math
import queue as queue_module
import sys
import time
from typing import Any

__all__ = ["CaseProgress"]


class _Reporter:
    """The master's progress callback in a worker: (stem, k, n) at most every 0.2 s."""

    def __init__(self, stem: str, q: Any, every: float = 0.2):
        self.stem, self.q, self.every, self.last = stem, q, every, -math.inf

    def __call__(self, k: int, n: int) -> None:
        now = time.perf_counter()
        if now - self.last >= self.every or k >= n:
            self.last = now
            try:
                self.q.put_nowait((self.stem, k, n))
            except (OSError, ValueError, queue_module.Full):  # parent gone: run on, silent
                pass


class CaseProgress:
    """Progress of the five runs from the first second on.

    On a terminal: one tqdm bar per case when tqdm is installed, else one line redrawn in
    place; otherwise (a log, a pipe) one line every ``interval`` seconds and one per finished
    case, so that a batch job is never silent for long.
    """

    def __init__(self, stems: list[str], stream: Any = None, interval: float = 5.0,
                 tty: bool | None = None):
        self.stream = stream or sys.stderr
        self.tty = (hasattr(self.stream, "isatty") and self.stream.isatty()) if tty is None \
            else tty
        self.stems, self.interval = stems, interval
        self.state: dict[str, tuple[int, int] | str] = {s: "queued" for s in stems}
        self.t0 = time.perf_counter()
        self.last_line = -math.inf
        self.bars: dict[str, Any] = {}
        if self.tty:
            try:
                from tqdm import tqdm
            except ImportError:
                tqdm = None
            if tqdm is not None:
                width = max(len(s) for s in stems)
                self.bars = {s: tqdm(total=1, desc=s.ljust(width), position=i, leave=True,
                                     file=self.stream, unit="step", unit_scale=True,
                                     bar_format="{desc} {percentage:3.0f}%|{bar}| "
                                     "{elapsed}<{remaining} {postfix}")
                             for i, s in enumerate(stems)}
        self.tick(force=True)

    def _short(self, stem: str) -> str:
        return stem.removeprefix("paper_")

    def _describe(self, stem: str) -> str:
        st = self.state[stem]
        if isinstance(st, tuple):
            k, n = st
            return f"{self._short(stem)} {100 * k / max(n, 1):.0f}%"
        return f"{self._short(stem)} {st}"

    def update(self, stem: str, k: int, n: int) -> None:
        if isinstance(self.state.get(stem), str) and self.state[stem] not in ("queued",):
            return  # finished already
        self.state[stem] = (k, n)
        bar = self.bars.get(stem)
        if bar is not None:
            bar.total = n
            bar.n = k
            bar.refresh()

    def finish(self, stem: str, status: str, wall_s: float) -> None:
        self.state[stem] = f"{status} in {wall_s:.1f} s"
        bar = self.bars.get(stem)
        if bar is not None:
            bar.n = bar.total or 1
            bar.set_postfix_str(status)
            bar.refresh()
        elif not self.tty:
            self._line(f"{stem}: {status} in {wall_s:.1f} s")

    def _line(self, text: str) -> None:
        self.stream.write(f"ftcosim reproduce {time.perf_counter() - self.t0:5.1f} s: {text}\n")
        self.stream.flush()
        self.last_line = time.perf_counter()

    def tick(self, force: bool = False) -> None:
        """Redraw (terminal) or print a status line when ``interval`` has passed."""
        if self.bars:
            return
        text = ", ".join(self._describe(s) for s in self.stems)
        if self.tty:
            self.stream.write(f"\r{text} ({time.perf_counter() - self.t0:.0f} s)\x1b[K")
            self.stream.flush()
        elif force or time.perf_counter() - self.last_line >= self.interval:
            self._line(text)

    def close(self) -> None:
        for bar in self.bars.values():
            bar.close()
        if self.tty and not self.bars:
            self.stream.write("\n")
            self.stream.flush()
