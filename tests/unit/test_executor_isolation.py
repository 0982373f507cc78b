"""Issue 25 item 15: with one worker, a stage that runs native encoders runs in a child process, so a
crash there (SVT-AV1's divide error kills the whole process) fails only its own job, never the driver."""

import os
import signal
import time

import pytest

from activescale import executors


def fpe_on_three(job: int) -> tuple[int, int]:
    """Job 3 dies as SVT-AV1 does on a tiny frame: SIGFPE, no Python exception."""
    if job == 3:
        os.kill(os.getpid(), signal.SIGFPE)
    time.sleep(0.02)
    return job * 10, os.getpid()


def test_a_crash_in_the_one_worker_fails_its_own_job_and_the_driver_goes_on():
    out = list(executors.run(fpe_on_three, range(7), workers=1, in_flight=2, isolate=True, progress=False))
    assert sorted(job for job, _, _ in out) == list(range(7))  # every job once
    results = {job: r for job, r, e in out if e is None}
    assert {job: r[0] for job, r in results.items()} == {j: j * 10 for j in range(7) if j != 3}
    assert os.getpid() not in {pid for _, pid in results.values()}  # never in the driver
    ((job, _, err),) = [o for o in out if o[2] is not None]
    assert job == 3 and err.kind == "WorkerDiedError" and "died" in err.reason


def test_an_isolated_job_that_raises_is_an_ordinary_failure():
    def_ok = list(executors.run(_raise_on_one, range(3), workers=1, isolate=True, progress=False))
    assert {j: r for j, r, e in def_ok if e is None} == {0: 0, 2: 2}
    ((job, _, err),) = [o for o in def_ok if o[2] is not None]
    assert job == 1 and err.kind == "ValueError" and "bad episode 1" in err.reason


def _raise_on_one(job: int) -> int:
    if job == 1:
        raise ValueError("bad episode 1")
    return job


def _warn(job: int) -> int:
    import logging

    logging.getLogger("ingest.sample").warning("episode %d: a span was dropped", job)
    return job


def test_what_an_isolated_job_logs_reaches_the_drivers_handlers(caplog):
    out = list(executors.run(_warn, range(2), workers=1, isolate=True, progress=False))
    assert [r for _, r, _ in out] == [0, 1]
    got = sorted((r.name, r.levelname, r.getMessage()) for r in caplog.records)
    assert got == [("ingest.sample", "WARNING", f"episode {j}: a span was dropped") for j in range(2)]


def test_what_a_pool_workers_job_logs_reaches_the_drivers_handlers_with_its_result(caplog):
    out = list(executors.run(_warn, range(3), workers=2, progress=False))
    assert sorted(r for _, r, _ in out) == [0, 1, 2]
    got = sorted((r.name, r.levelname, r.getMessage()) for r in caplog.records)
    assert got == [("ingest.sample", "WARNING", f"episode {j}: a span was dropped") for j in range(3)]


@pytest.mark.parametrize("workers", [1, 2])
def test_a_jobs_warning_is_a_line_of_its_own_under_the_progress_bar(workers):
    """The CLI's handler writes through tqdm: the bar is cleared, the warning written, the bar drawn
    again, so the warning is never glued to the end of the bar's line (nor printed by the worker)."""
    import subprocess
    import sys

    driver = (
        "from core.text import printable_logging; printable_logging()\n"
        "from activescale import executors\n"
        "from tests.unit.test_executor_isolation import _warn\n"
        f"for _ in executors.run(_warn, range(3), workers={workers}, desc='episodes'): pass\n"
    )
    done = subprocess.run([sys.executable, "-c", driver], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    pieces = [p for p in done.stderr.replace("\r", "\n").split("\n") if "span was dropped" in p]
    assert sorted(pieces) == [f"WARNING ingest.sample: episode {j}: a span was dropped" for j in range(3)]


def test_a_killed_driver_leaves_no_isolated_child(tmp_path):
    import subprocess
    import sys
    import textwrap
    from pathlib import Path

    from tests.unit.test_executors import _alive

    pids = tmp_path / "pids"
    pids.mkdir()
    driver = textwrap.dedent(f"""
        from activescale import executors
        from tests.unit.test_executors import sleep_and_record
        for _ in executors.run(sleep_and_record, [{str(pids)!r}] * 2, workers=1, isolate=True, progress=False):
            pass
    """)
    repo = Path(__file__).resolve().parents[2]
    proc = subprocess.Popen([sys.executable, "-c", driver], cwd=repo, start_new_session=True)
    deadline = time.monotonic() + 60
    while not list(pids.iterdir()) and time.monotonic() < deadline:
        time.sleep(0.1)
    (child,) = [int(p.name) for p in pids.iterdir()]
    assert child != proc.pid  # the job runs in a child, not in the driver
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    deadline = time.monotonic() + 20
    while _alive(child) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not _alive(child)


def die_late_on_one(job: int) -> int:
    if job == 1:
        time.sleep(0.3)
        os.kill(os.getpid(), signal.SIGKILL)
    return job * 10


def test_a_worker_that_dies_while_the_caller_records_a_result_fails_only_its_job():
    """The pool breaks between two submissions (the caller was busy with the last result): the next
    submission must not end the run with BrokenProcessPool (export lerobot --resize 16x16 did)."""
    out = []
    for job, result, err in executors.run(die_late_on_one, range(4), workers=2, progress=False):
        out.append((job, result, err))
        if len(out) == 1:
            time.sleep(1.0)  # job 1's worker dies meanwhile
    assert sorted(job for job, _, _ in out) == [0, 1, 2, 3]
    assert {job: r for job, r, e in out if e is None} == {0: 0, 2: 20, 3: 30}
    ((job, _, err),) = [o for o in out if o[2] is not None]
    assert job == 1 and err.kind == "WorkerDiedError"
