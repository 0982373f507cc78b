"""activescale: egocentric human and robot recordings → one schema → sharded LeRobot datasets."""

import os as _os
import sys as _sys

from core import __version__  # noqa: F401 (the distribution's version, kept in the ground package)


def exit_now(code: int) -> None:
    """Flush and end the process with `code`, skipping C++ static teardown.

    pyarrow's parquet reader threads (reached through pandas.read_parquet, e.g. inside LeRobot) can
    outlive Python's final teardown and abort a process that already finished its work (exit 134,
    "terminate called without an active exception"; apache/arrow#34314, #50482). Everything we write
    is closed or atomically renamed before this point, so nothing is lost by not running it.
    """
    _release_semaphores()
    folders = _sys.modules.get("core.tempdirs")
    if folders is not None:  # a memory:// workspace's catalog and view downloads die with the process
        folders.discard_process_folders()
    for stream in (_sys.stdout, _sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    _os._exit(code)


def _release_semaphores() -> None:
    """Unlink the semaphores of process pools still alive (an interrupted pool's, held by the
    traceback), as the interpreter's own exit would: multiprocessing's resource tracker otherwise
    warns of "leaked semaphore objects" on the user's terminal once this process is gone. Then remove
    multiprocessing's own `pymp-*` temporary folder, also as its exit would. Its other low-priority
    clean-ups are not run: one joins each queue's feeder thread, which can block for ever on a pipe
    to a worker that died, and an interrupted command must still end."""
    mp_util = _sys.modules.get("multiprocessing.util")
    run_finalizers = getattr(mp_util, "_run_finalizers", None)  # what multiprocessing runs at exit
    if run_finalizers is None:
        return
    try:
        run_finalizers(0)  # the exit clean-ups multiprocessing registered (each SemLock's unlink)
        folder = mp_util.process.current_process()._config.get("tempdir")  # type: ignore[union-attr]
        if folder:
            import shutil

            shutil.rmtree(folder, ignore_errors=True)
    except Exception:  # noqa: BLE001 (a clean-up at exit must never change the exit status)
        pass
