"""What the command line prints: exit codes, and each message on one line with tidy times."""
from __future__ import annotations

import logging
import re

__all__ = ["EXIT_BAD_INPUT", "EXIT_FAILED", "EXIT_INTERRUPTED", "EXIT_OK", "one_line",
           "tidy_times"]

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130


#: ``t = 15.312000000000001`` in FMU log lines and errors: the time t0 + k h carries the
#: rounding of k h; 12 significant digits show the grid time without it.
_LONG_TIME = re.compile(r"(\bt = )(-?\d+\.\d{12,}(?:e[-+]?\d+)?)")


def tidy_times(text: str) -> str:
    """``text`` with every ``t = <float of 13+ digits>`` shown with 12 significant digits."""
    return _LONG_TIME.sub(lambda m: f"{m[1]}{float(m[2]):.12g}", text)


def one_line(text: str) -> str:
    """``text`` on one line: a message with line breaks (an FMU's log, a schema validator's
    report) must not continue on lines that lack the ``ftcosim: error:`` prefix."""
    return " ".join(part.strip() for part in str(text).splitlines() if part.strip())


class _TidyFormatter(logging.Formatter):
    def formatMessage(self, record: logging.LogRecord) -> str:  # noqa: N802 - logging's name
        # The message only: a traceback (exc_info, --debug) keeps its lines.
        return tidy_times(one_line(super().formatMessage(record)))
