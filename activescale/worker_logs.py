"""What a job logs in another process (a pool worker, the isolated child) reaches the driver's handlers.

The driver's handlers are the CLI's (one format, `--verbose`, lines kept off the progress bar) or
pytest's `caplog`. A worker writing to its own stderr would put its warnings in the middle of the
driver's progress bar and ignore `--verbose`. Records travel as plain dicts (the message already
formatted, a traceback as text), since arguments and exceptions may not pickle.
"""

import logging
import threading
from collections.abc import Callable
from typing import Any


def record_attrs(record: logging.LogRecord) -> dict[str, Any]:
    """`record` as a picklable dict for `replay`."""
    attrs = dict(record.__dict__, msg=record.getMessage(), args=None, exc_info=None)
    if record.exc_info:
        attrs["exc_text"] = logging.Formatter().formatException(record.exc_info)
    return attrs


def replay(attrs: dict[str, Any]) -> None:
    """A record from `record_attrs`, handled here as if its job had logged it in this process."""
    record = logging.makeLogRecord(attrs)
    logging.getLogger(record.name).handle(record)


def lowest_level() -> int:
    """The lowest level this process's root logger or its handlers take: what a worker must send."""
    levels = [logging.getLogger().getEffectiveLevel()]
    levels += [h.level for h in logging.getLogger().handlers if h.level]
    return max(logging.DEBUG, min(levels))


class SendLogHandler(logging.Handler):
    """Each record goes out through `send` at once (the isolated child's pipe to the driver)."""

    def __init__(self, send: Callable[[tuple[str, dict[str, Any]]], None]) -> None:
        super().__init__()
        self._send = send

    def emit(self, record: logging.LogRecord) -> None:
        try:
            self._send(("log", record_attrs(record)))
        except Exception:
            self.handleError(record)


class KeptLogHandler(logging.Handler):
    """Records kept until `take` (a pool worker: they go back to the driver with the job's result)."""

    def __init__(self) -> None:
        super().__init__()
        self._records: list[dict[str, Any]] = []
        self._guard = threading.Lock()

    def emit(self, record: logging.LogRecord) -> None:
        try:
            attrs = record_attrs(record)
        except Exception:
            self.handleError(record)
            return
        with self._guard:
            self._records.append(attrs)

    def take(self) -> list[dict[str, Any]]:
        with self._guard:
            taken, self._records = self._records, []
        return taken


def log_to(handler: logging.Handler, level: int) -> None:
    """This process's every record at `level` or above goes to `handler` alone."""
    root = logging.getLogger()
    root.handlers[:] = [handler]
    root.setLevel(level)
