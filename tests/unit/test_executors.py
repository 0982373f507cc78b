"""The local executor isolates faults: a worker killed mid-job fails only that job, the pool is rebuilt
and the run goes on; a driver killed with SIGKILL leaves no worker processes behind."""

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

from activescale import executors

REPO = Path(__file__).resolve().parents[2]


def crash_on_three(job: int) -> int:
    """A stage whose job 3 kills its own process, as the OOM killer or a segfault would."""
    if job == 3:
        os.kill(os.getpid(), signal.SIGKILL)
    time.sleep(0.05)
    return job * 10


def test_a_killed_worker_fails_only_its_own_job():
    results = {
        job: (result, err) for job, result, err in executors.run(crash_on_three, range(8), workers=2, progress=False)
    }
    assert sorted(results) == list(range(8))
    assert {j: r for j, (r, e) in results.items() if e is None} == {j: j * 10 for j in range(8) if j != 3}
    result, err = results[3]
    assert result is None and err.kind == "WorkerDiedError" and "died" in err.reason


def test_a_killed_driver_leaves_no_workers(tmp_path):
    pids = tmp_path / "pids"
    pids.mkdir()
    driver = textwrap.dedent(f"""
        import os, time
        from activescale import executors
        from tests.unit.test_executors import sleep_and_record
        jobs = [{str(pids)!r}] * 4
        for _ in executors.run(sleep_and_record, jobs, workers=2, progress=False):
            pass
    """)
    proc = subprocess.Popen([sys.executable, "-c", driver], cwd=REPO, start_new_session=True)
    deadline = time.monotonic() + 60
    while len(list(pids.iterdir())) < 2 and time.monotonic() < deadline:
        time.sleep(0.1)
    workers = [int(p.name) for p in pids.iterdir()]
    assert len(workers) >= 2, "the workers did not start"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    deadline = time.monotonic() + 20
    while any(_alive(pid) for pid in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not [pid for pid in workers if _alive(pid)]


def sleep_and_record(folder: str) -> None:
    (Path(folder) / str(os.getpid())).touch()
    time.sleep(120)


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split()[2] != "Z"  # a zombie has exited
    except FileNotFoundError:
        return False


def _cores_seen(_job):
    from core.video import cores_per_task

    return cores_per_task()


def test_pool_workers_are_given_their_share_of_the_cores():
    results = [r for _, r, err in executors.run(_cores_seen, range(4), workers=2, progress=False) if err is None]
    assert results == [max(1, executors.default_workers() // 2)] * 4


def test_one_worker_runs_in_flight_jobs_side_by_side_and_isolates_a_failure():
    import threading

    lock, running, peak = threading.Lock(), [0], [0]

    def stage(job: int) -> int:
        with lock:
            running[0] += 1
            peak[0] = max(peak[0], running[0])
        time.sleep(0.05)
        with lock:
            running[0] -= 1
        if job == 4:
            raise ValueError("bad episode 4")
        return job * 10

    out = list(executors.run(stage, range(9), workers=1, in_flight=2, progress=False))
    assert sorted(job for job, _, _ in out) == list(range(9))  # every job once
    assert {job: r for job, r, e in out if e is None} == {j: j * 10 for j in range(9) if j != 4}
    (err,) = [e for _, _, e in out if e is not None]
    assert err.kind == "ValueError" and "bad episode 4" in err.reason
    assert peak[0] == 2  # two side by side, never more


def test_ingest_amp_runs_two_bags_side_by_side_on_one_worker():
    from activescale.cli.ingest import ingest_workers
    from ingest import amp

    assert amp.CONVERTER.episodes_in_flight == 2
    assert ingest_workers(amp.CONVERTER) == max(1, executors.default_workers() // 2)


def test_a_threaded_run_stopped_early_starts_nothing_more_and_does_not_wait():
    import threading

    started, second_began = [], threading.Event()

    def stage(job: int) -> int:
        started.append(job)
        if job == 0:
            assert second_began.wait(10)  # both jobs are in flight
        if job == 1:
            second_began.set()
            time.sleep(2.0)  # still running when the caller stops
        return job

    run = executors.run(stage, range(6), workers=1, in_flight=2, progress=False)
    first = next(run)
    assert first[0] == 0 and first[2] is None
    began = time.monotonic()
    run.close()  # what Ctrl-C in the caller's loop does to the generator
    assert time.monotonic() - began < 1.0
    time.sleep(0.2)
    assert sorted(started) == [0, 1]  # job 1 was in flight; nothing after it started
