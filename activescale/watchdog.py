"""A watchdog that ends a local Ray instance when its driver dies, even by SIGKILL.

Ray fate-shares its raylet and GCS with the driver that started them, but the agents the raylet starts
(`ray::DashboardAgent`, `ray::RuntimeEnvAgent`, ≈180 MB) are orphaned and live on. `start` launches this
module as a small process of its own (stdlib only, its own session, so a Ctrl-C or kill of the
driver's group does not reach it first) holding the read end of a pipe from the driver. Every process
of the instance carries `INSTANCE_ENV` in its environment (set while `ray.init` starts the node, so the
raylet hands it on to what it starts); the watchdog also follows the node processes and their
descendants. When the pipe closes (the driver ended, whatever the way) it kills every process still
alive of either kind. It exits by itself once the instance is gone (after `ray.shutdown()`).
"""

import os
import select
import signal
import subprocess
import sys

POLL_S = 0.5
INSTANCE_ENV = "ACTIVESCALE_RAY_INSTANCE"


def _parents() -> dict[int, tuple[int, str]]:
    """pid -> (parent pid, start time) of every process (Linux /proc)."""
    out = {}
    for name in os.listdir("/proc"):
        if not name.isdigit():
            continue
        try:
            with open(f"/proc/{name}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        out[int(name)] = (int(fields[1]), fields[19])  # ppid, starttime (clock ticks since boot)
    return out


def _follow(tracked: dict[int, str], processes: dict[int, tuple[int, str]]) -> None:
    """Add every descendant of a tracked process (a child reparented to init is already tracked)."""
    grew = True
    while grew:
        grew = False
        for pid, (ppid, started) in processes.items():
            if pid not in tracked and ppid in tracked and processes.get(ppid, (0, None))[1] == tracked[ppid]:
                tracked[pid] = started
                grew = True


def _marked(token: str) -> set[int]:
    """The processes whose environment holds INSTANCE_ENV=token (those this user may read)."""
    marker = f"{INSTANCE_ENV}={token}".encode()
    found = set()
    for name in os.listdir("/proc"):
        if name.isdigit() and int(name) != os.getpid():
            try:
                with open(f"/proc/{name}/environ", "rb") as f:
                    if marker in f.read().split(b"\0"):
                        found.add(int(name))
            except OSError:
                continue
    return found


def watch(token: str, roots: list[int], stream, said=None) -> int:
    processes = _parents()
    tracked = {pid: processes[pid][1] for pid in roots if pid in processes}
    _follow(tracked, processes)  # what the instance started already (its agents), before the driver goes on
    if said is not None:
        said.write(f"watching {len(tracked)}\n")
        said.close()
    while True:
        ready, _, _ = select.select([stream], [], [], POLL_S)
        processes = _parents()
        if ready and not os.read(stream.fileno(), 4096):  # the driver is gone
            break
        _follow(tracked, processes)
        if not any(processes.get(pid, (0, None))[1] == started for pid, started in tracked.items()):
            return 0  # the instance was shut down
    processes = _parents()
    _follow(tracked, processes)
    doomed = {pid for pid, started in tracked.items() if processes.get(pid, (0, None))[1] == started} | _marked(token)
    doomed -= {0, 1, os.getpid()}  # never init, never itself
    for pid in doomed:  # (the same processes: a tracked pid is checked against its start time)
        try:
            os.kill(pid, signal.SIGKILL)
        except OSError:
            pass
    return 0


def start(token: str, roots: list[int]) -> subprocess.Popen | None:
    """Start a watchdog over the processes marked with `token` and `roots` (and their descendants) for
    this driver; None where /proc is not there to follow them."""
    if not os.path.isdir("/proc"):
        return None
    process = subprocess.Popen(
        [sys.executable, "-m", "activescale.watchdog", token, *map(str, roots)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        start_new_session=True,
        close_fds=True,
        text=True,
    )
    process.stdout.readline()  # it follows the instance's processes now (or it failed to start)
    process.stdout.close()
    return process


if __name__ == "__main__":
    sys.exit(watch(sys.argv[1], [int(a) for a in sys.argv[2:]], sys.stdin, sys.stdout))
