"""Text that came from input data, made safe to print on a terminal.

A task text or a file name can hold ESC sequences (colours, an OSC window title, clear-screen) that a
terminal would act on. Everything printed from input data goes through `printable`: control
characters become visible escapes (`\\x1b`), the rest of the text is kept as it is.
"""

import logging
import re
import sys
from typing import TextIO

from tqdm import tqdm

# C0 controls, DEL and the C1 block (0x80-0x9f: CSI, OSC... on terminals that read them).
_CONTROL = re.compile(r"[\x00-\x1f\x7f-\x9f]")


def _escape(match: re.Match[str]) -> str:
    return f"\\x{ord(match.group()):02x}"


def printable(text: object, limit: int | None = None) -> str:
    """`text` with every control character (newline and tab included) shown as `\\xNN`; cut to
    `limit` characters with an ellipsis when given."""
    out = _CONTROL.sub(_escape, str(text))
    if limit is not None and len(out) > limit:
        out = out[: max(limit - 1, 0)] + "…"
    return out


class PrintableFormatter(logging.Formatter):
    """A log formatter whose lines are `printable`: a warning that quotes a task text or a file name
    cannot drive the terminal either. Newlines between lines of one record are kept."""

    def format(self, record: logging.LogRecord) -> str:
        return "\n".join(printable(line) for line in super().format(record).split("\n"))


class _StderrHandler(logging.StreamHandler[TextIO]):
    """Writes to whatever `sys.stderr` is when a record comes (as logging's own last-resort handler),
    through `tqdm.write`: a progress bar on stderr is cleared, the line written, the bar drawn again
    below it, so a warning never lands on the end of a bar's line."""

    def __init__(self, fmt: str) -> None:
        super().__init__()
        self.setFormatter(PrintableFormatter(fmt))

    @property
    def stream(self) -> TextIO:  # the stderr of now, not of when the handler was made
        return sys.stderr

    @stream.setter
    def stream(self, _value: TextIO) -> None:
        pass

    def emit(self, record: logging.LogRecord) -> None:
        try:
            tqdm.write(self.format(record), file=self.stream)
        except Exception:
            self.handleError(record)


def printable_logging(level: int = logging.WARNING, fmt: str = "%(levelname)s %(name)s: %(message)s") -> None:
    """Log to stderr through `PrintableFormatter`: the root logger's handler (when it has none yet) and
    `logging.lastResort`, which prints the warnings of a process that configured no logging (a worker)."""
    logging.basicConfig(level=level, handlers=[_StderrHandler(fmt)])
    printable_last_resort()


def printable_last_resort() -> None:
    """`logging.lastResort` (what prints the warnings of a process that configured no logging, such
    as a pool worker) as before, `%(message)s` to stderr, but through `PrintableFormatter`."""
    last = _StderrHandler("%(message)s")
    last.setLevel(logging.WARNING)
    logging.lastResort = last
