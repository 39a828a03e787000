"""The CSV writer process: ``python -m ftcosim.master.csvwriter <file.csv> <columns>``.

It reads length-prefixed blocks of doubles on stdin (in a reader thread, so the master
never waits for the formatting), formats them exactly as :class:`~ftcosim.master.sinks.CsvSink`
does and appends them to the file, whose header is already written. A failed write keeps
the complete rows, prints ``errno<TAB>message`` and exits 1. SIGINT is the master's to
handle.

Standard library only: :class:`~ftcosim.master.sinks.ProcessCsvSink` starts this file as
a script (``python -I -S <path>``), which starts in some 30 ms; ``-m`` would first import
the ``ftcosim.master`` package and numpy (some 0.2 s).
"""
from __future__ import annotations

import os
import queue
import signal
import sys
import threading
from array import array
from typing import BinaryIO


def read_exact(inp: BinaryIO, n: int) -> bytes | None:
    """``n`` bytes from ``inp``, or None at the end of the input."""
    parts, left = [], n
    while left:
        chunk = inp.read(left)
        if not chunk:
            return None
        parts.append(chunk)
        left -= len(chunk)
    return b"".join(parts)


def read_blocks(inp: BinaryIO, blocks: queue.Queue[bytes | None]) -> None:
    """Put every block of ``inp`` on ``blocks``, then None."""
    while True:
        head = read_exact(inp, 8)
        data = read_exact(inp, int.from_bytes(head, "little")) if head else None
        blocks.put(data)
        if data is None:
            return


def main(argv: list[str]) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    path, ncols = argv[0], int(argv[1])
    row = ",".join(["%r"] * ncols) + "\n"
    fd = os.open(path, os.O_WRONLY | os.O_APPEND)
    good = os.lseek(fd, 0, os.SEEK_END)
    blocks: queue.Queue[bytes | None] = queue.Queue(maxsize=8)
    threading.Thread(target=read_blocks, args=(sys.stdin.buffer.raw, blocks),
                     daemon=True).start()
    while True:
        data = blocks.get()
        if data is None:
            break
        values = array("d")
        values.frombytes(data)
        text = ((row * (len(values) // ncols)) % tuple(values)).encode("ascii")
        done = 0
        try:
            while done < len(text):
                done += os.write(fd, text[done:])
        except OSError as exc:
            os.ftruncate(fd, good + text[:done].rfind(b"\n") + 1)
            sys.stdout.write(f"{exc.errno}\t{exc.strerror or exc}\n")
            sys.stdout.flush()
            os._exit(1)
        good += done
    os.close(fd)


if __name__ == "__main__":
    main(sys.argv[1:])
