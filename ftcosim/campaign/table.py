"""The results table of a campaign: an append-only CSV that only the parent process writes.

One line per finished run, flushed and fsync'ed at once, so a killed campaign loses no
finished run; a half-written last line is dropped on the next start; the last row of an id
wins (``--retry-failed`` appends a second row); :meth:`Table.compact` rewrites the table in
run order once every run is in, so finished tables are byte-identical across executors.
"""
from __future__ import annotations

import csv
import io
import os
from pathlib import Path
from typing import Any

from ftcosim.master import ScenarioError

__all__ = ["CampaignError", "RESULTS", "Table", "read_results", "repair_tail", "cell"]

RESULTS = "results.csv"


class CampaignError(ScenarioError):
    """A campaign file, or the results folder it points at, is invalid (exit code 2).

    Defined here, the lowest campaign module, so that every campaign module can raise it.
    """


def cell(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)  # round-trips every double; nan and inf as 'nan', 'inf'
    return str(value)


def _line(columns: list[str], row: dict[str, Any]) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow([cell(row.get(c, "")) for c in columns])
    return buf.getvalue()


def repair_tail(path: Path) -> None:
    """Drop a half-written last line (the process died inside a write)."""
    data = path.read_bytes()
    if data and not data.endswith(b"\n"):
        cut = data.rfind(b"\n") + 1
        with open(path, "r+b") as fh:
            fh.truncate(cut)


def read_results(folder: str | Path) -> tuple[list[str], list[dict[str, str]]]:
    """(columns, rows) of ``folder/results.csv``, one row per id (the last one wins)."""
    path = Path(folder) / RESULTS
    if not path.is_file():
        return [], []
    with open(path, newline="", encoding="utf-8") as fh:
        reader = csv.DictReader(fh)
        columns = list(reader.fieldnames or [])
        rows: dict[str, dict[str, str]] = {}
        for row in reader:
            if row.get("id"):
                rows[row["id"]] = row
    return columns, list(rows.values())


class Table:
    """Append-only CSV written by the parent: one fsync'ed line per finished run."""

    def __init__(self, path: Path, columns: list[str]):
        self.path = path
        self.columns = columns
        self.fh: Any = None

    def rows(self) -> dict[str, dict[str, str]]:
        """The rows already in the table, by id (the last one wins), without touching it.

        A half-written last line is left out here and cut off only by :meth:`open`, so that
        a campaign that refuses the folder afterwards has changed nothing in it.
        """
        if not self.path.is_file():
            return {}
        data = self.path.read_bytes()
        data = data[:data.rfind(b"\n") + 1]
        if not data:
            return {}
        try:
            reader = csv.DictReader(io.StringIO(data.decode("utf-8"), newline=""))
            columns = list(reader.fieldnames or [])
            rows = {r["id"]: r for r in reader if r.get("id")}
        except (UnicodeDecodeError, csv.Error) as exc:
            raise CampaignError(f"{self.path}: not a results table ({exc}); use another "
                                "--out folder") from None
        if columns != self.columns:
            raise CampaignError(f"{self.path}: its columns differ from this campaign's; "
                                "use another --out folder")
        return rows

    def open(self) -> dict[str, dict[str, str]]:
        """Open for appending; returns the rows already there, by id."""
        done = self.rows()
        if self.path.is_file():
            repair_tail(self.path)
        new = not self.path.is_file() or self.path.stat().st_size == 0
        self.fh = open(self.path, "a", newline="", encoding="utf-8")
        if new:
            self._write(_line(self.columns, {c: c for c in self.columns}))
        return done

    def _write(self, text: str) -> None:
        try:
            self.fh.write(text)
            self.fh.flush()
            os.fsync(self.fh.fileno())
        except OSError as exc:  # a write error names no file of its own (ENOSPC, EIO)
            raise OSError(exc.errno, exc.strerror, str(self.path)) from None

    def append(self, row: dict[str, Any]) -> None:
        self._write(_line(self.columns, row))

    def close(self) -> None:
        if self.fh is not None:
            fh, self.fh = self.fh, None
            try:
                fh.close()  # flushes what a failed write left in the buffer: may fail again
            except OSError as exc:
                raise OSError(exc.errno, exc.strerror, str(self.path)) from None

    def compact(self, order: list[str]) -> None:
        """Rewrite sorted by run index with one row per id (atomic replace)."""
        _columns, rows = read_results(self.path.parent)
        by_id = {r["id"]: r for r in rows}
        tmp = self.path.with_suffix(".csv.tmp")
        try:
            with open(tmp, "w", newline="", encoding="utf-8") as fh:
                fh.write(_line(self.columns, {c: c for c in self.columns}))
                for rid in order:
                    if rid in by_id:
                        fh.write(_line(self.columns, by_id[rid]))
                fh.flush()
                os.fsync(fh.fileno())
        except OSError as exc:
            tmp.unlink(missing_ok=True)  # the table itself is untouched
            raise OSError(exc.errno, exc.strerror, str(exc.filename or tmp)) from None
        os.replace(tmp, self.path)
