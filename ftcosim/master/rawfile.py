"""Result files written safely: :class:`ResultWriteError` and a file cut back on failure.

A failed write (disk full, file size limit, Ctrl-C part-way) leaves the file on its last
complete record, and every error names the file.
"""
from __future__ import annotations

import os
from pathlib import Path

__all__ = ["RawFile", "ResultWriteError", "file_error"]


class ResultWriteError(OSError):
    """A result file could not be written; the message names the file."""

    def __str__(self) -> str:
        # "<file>: <reason>", not OSError's "[Errno n] <file>: <reason>: '<file>'"
        return self.strerror if isinstance(self.strerror, str) else super().__str__()


def file_error(path: Path, exc: OSError) -> ResultWriteError:
    text = exc.strerror or str(exc)
    err = ResultWriteError(exc.errno, f"{path}: {text}")
    err.filename = str(path)
    return err



class RawFile:
    """An unbuffered file whose complete writes are known: a failed write is cut back."""

    def __init__(self, path: Path):
        self.path = path
        try:
            self.fd: int | None = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o666)
        except OSError as exc:
            raise file_error(path, exc) from None
        self.good = 0
        """Bytes written completely (a record boundary)."""

    def append(self, data: bytes | memoryview, record: int | bytes = 0) -> None:
        """Write ``data``; on failure keep its complete records (``record``: their size in
        bytes, or the separator ending each) and cut the rest off."""
        assert self.fd is not None
        view = memoryview(data).cast("B")
        done = 0
        try:
            while done < len(view):
                done += os.write(self.fd, view[done:])
        except BaseException as exc:  # a full disk, or Ctrl-C part-way: keep what is whole
            if isinstance(record, bytes) and record:
                kept = bytes(view[:done]).rfind(record) + 1
            elif isinstance(record, int) and record > 0:
                kept = done - done % record
            else:
                kept = 0
            self.good += kept
            self.cut()
            if isinstance(exc, OSError):
                raise file_error(self.path, exc) from None
            raise
        self.good += done

    def write_at(self, offset: int, data: bytes) -> None:
        assert self.fd is not None
        try:
            os.pwrite(self.fd, data, offset)
        except OSError as exc:
            raise file_error(self.path, exc) from None

    def cut(self) -> None:
        """Back to the last complete record (truncating needs no free space)."""
        if self.fd is not None:
            try:
                os.ftruncate(self.fd, self.good)
            except OSError:
                pass

    def close(self) -> None:
        if self.fd is not None:
            fd, self.fd = self.fd, None
            try:
                os.close(fd)
            except OSError as exc:
                raise file_error(self.path, exc) from None

