"""What a native library prints straight to the process's stdout and stderr, sent to a logger instead.

Some C++ readers report with printf-style lines of their own (projectaria_tools: `[ProgressLogger]
[INFO] …`, `Loaded #closed loop trajectory poses records: …`, in colour). Written to the terminal
they land on the driver's progress bar, and on stdout they would mix into the command's own output.
`native_output_logged` points file descriptors 1 and 2 at a temporary file while the block runs, then
logs each line it caught (INFO: shown with --verbose). One block at a time per process: the
descriptors are the process's, so another thread's native output in that window is caught too (and
logged, not lost).
"""

import ctypes
import logging
import os
import re
import sys
import tempfile
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field

_ONE_AT_A_TIME = threading.Lock()
_COLOUR = re.compile(r"\x1b\[[0-9;]*m")  # SGR sequences: the library's colours, not text


@dataclass
class Caught:
    """The lines a `native_output_logged` block caught (filled in when the block ends)."""

    lines: list[str] = field(default_factory=list)

    def summary(self, count: int = 3) -> str:
        """The lines that say ERROR (the library's reason), else the last `count`; "" when none."""
        errors = [line for line in self.lines if "error" in line.lower()]
        return " | ".join((errors or self.lines)[-count:])


@contextmanager
def native_output_logged(log: logging.Logger, what: str) -> Iterator[Caught]:
    """While the block runs, what is printed to fds 1 and 2 goes to `log` (INFO, `what: line`) when it
    ends, as `Caught.lines` too (for an error message that quotes the library's own words)."""
    caught = Caught()
    with _ONE_AT_A_TIME, tempfile.TemporaryFile() as sink:
        _flush_all()
        saved = os.dup(1), os.dup(2)
        try:
            os.dup2(sink.fileno(), 1)
            os.dup2(sink.fileno(), 2)
            yield caught
        finally:
            _flush_all()  # C stdio's buffers too: their bytes belong in the sink, not on the terminal later
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            for fd in saved:
                os.close(fd)
            sink.seek(0)
            text = _COLOUR.sub("", sink.read().decode(errors="replace"))
            caught.lines[:] = [line.strip() for line in text.splitlines() if line.strip()]
            for line in caught.lines:
                log.info("%s: %s", what, line)


def _flush_all() -> None:
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    try:
        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):
        pass
