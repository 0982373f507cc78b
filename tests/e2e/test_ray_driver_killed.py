"""Issue 25 item 16d: a local Ray instance does not outlive its driver, even one killed with SIGKILL.

Ray fate-shares its raylet and GCS with the driver, but not the agents the raylet starts
(`ray::DashboardAgent`, `ray::RuntimeEnvAgent`): the watchdog `start_local_ray` leaves beside the driver
kills them. A real driver process starts the instance, is SIGKILLed, and every process of the instance
(its descendants when it was killed) is gone within seconds."""

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

pytest.importorskip("ray")

from activescale.watchdog import _parents  # noqa: E402

REPO = Path(__file__).resolve().parents[2]


def _descendants(root: int) -> dict[int, str]:
    processes = _parents()
    found = {root: processes[root][1]}
    grew = True
    while grew:
        grew = False
        for pid, (ppid, started) in processes.items():
            if ppid in found and pid not in found:
                found[pid] = started
                grew = True
    return found


def _alive(tracked: dict[int, str]) -> list[int]:
    processes = _parents()
    return [pid for pid, started in tracked.items() if processes.get(pid, (0, None))[1] == started]


def test_a_driver_killed_with_sigkill_leaves_no_ray_process(tmp_path):
    driver = textwrap.dedent(
        """
        import sys, time
        from activescale import executors
        executors.start_local_ray(1)
        print("ready", flush=True)
        time.sleep(600)
        """
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", driver], cwd=REPO, stdout=subprocess.PIPE, stderr=(tmp_path / "err").open("w"), text=True
    )
    try:
        assert proc.stdout.readline().strip() == "ready", (tmp_path / "err").read_text()[-2000:]
        deadline = time.monotonic() + 60  # the raylet starts its agents just after init returns
        while time.monotonic() < deadline:
            tracked = _descendants(proc.pid)
            names = {Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")[0] for pid in _alive(tracked)}
            if {b"ray::DashboardAgent", b"ray::RuntimeEnvAgent"} <= names:
                break
            time.sleep(0.5)
        else:
            pytest.fail(f"the Ray agents did not start: {names}")
        watchdog = [p for p in _alive(tracked) if b"activescale.watchdog" in Path(f"/proc/{p}/cmdline").read_bytes()]
        assert len(watchdog) == 1  # it kills the rest, then ends too
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    tracked.pop(proc.pid)
    deadline = time.monotonic() + 20
    while _alive(tracked) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not _alive(tracked)
