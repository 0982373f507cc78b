"""A Ctrl-C held back while a block runs, then delivered.

Native libraries that call back into Python can lose a KeyboardInterrupt raised in the callback:
delta-rs (pyo3) runs `isinstance` checks while it lists a table's files, and a Ctrl-C landing there
was swallowed, so the run went on as if never interrupted. In the main thread the handler only
records a Ctrl-C for the block's length; when the block ends the previous handler gets it (Python's
default raises KeyboardInterrupt). Other threads never receive Python signal handlers, so there the
block runs unchanged.
"""

import signal
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from functools import wraps


@contextmanager
def ctrl_c_deferred() -> Iterator[None]:
    """Ctrl-C recorded while the block runs and delivered once it ends (nesting delivers it once, at the
    outermost block's end)."""
    if threading.current_thread() is not threading.main_thread() or signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
        yield  # no handler here, or Ctrl-C ignored (a background job): nothing to hold back
        return
    caught: list[int] = []
    previous = signal.signal(signal.SIGINT, lambda signum, _frame: caught.append(signum))
    try:
        yield
    finally:
        # signal.signal first runs a pending handler (the recorder), so no Ctrl-C is lost in between
        signal.signal(signal.SIGINT, previous if previous is not None else signal.SIG_DFL)
        if caught:
            if callable(previous):
                previous(signal.SIGINT, None)
            elif previous == signal.SIG_DFL:
                signal.raise_signal(signal.SIGINT)


def defers_ctrl_c[**P, R](func: Callable[P, R]) -> Callable[P, R]:
    """`func` run inside `ctrl_c_deferred`."""

    @wraps(func)
    def wrapper(*args: P.args, **kwargs: P.kwargs) -> R:
        with ctrl_c_deferred():
            return func(*args, **kwargs)

    return wrapper
