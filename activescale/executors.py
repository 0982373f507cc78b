"""Executors: where stage functions run. Stage code never knows (ARCHITECTURE.md §6).

`run` applies a stage (a plain function of one job) to every job and yields `(job, result, error)` as
each finishes, so the caller records successes and failures as they come. A failing job never stops
the others. `--executor local` is a process pool; `workers=1` runs in this process.
"""

import os
import sys
import traceback
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from multiprocessing import get_context
from typing import Any

from tqdm import tqdm

EXECUTORS = ("local",)


@dataclass
class JobError:
    kind: str  # exception class name
    reason: str  # a message naming the file, the episode and the problem
    detail: str  # traceback, for logs


def default_workers() -> int:
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1)


def _error(job: Any, exc: BaseException) -> JobError:
    reason = str(exc)
    describe = getattr(job, "describe", None)
    where = describe() if describe else repr(job)
    # Our own errors already name file and episode; anything else gets them prefixed.
    if not getattr(exc, "path", None):
        reason = f"{where}: {type(exc).__name__}: {exc}"
    return JobError(type(exc).__name__, reason, "".join(traceback.format_exception(exc)))


def _call(stage: Callable, job: Any):
    try:
        return stage(job), None
    except Exception as exc:
        return None, _error(job, exc)


def run(
    stage: Callable[[Any], Any],
    jobs: Iterable[Any],
    *,
    workers: int | None = None,
    executor: str = "local",
    desc: str = "episodes",
    progress: bool = True,
) -> Iterator[tuple[Any, Any, JobError | None]]:
    if executor not in EXECUTORS:
        raise ValueError(f"unknown executor {executor!r}; choose one of {EXECUTORS}")
    jobs = list(jobs)
    workers = min(workers or default_workers(), max(1, len(jobs)))
    bar = tqdm(total=len(jobs), desc=desc, unit="ep", disable=not progress or not jobs, file=sys.stderr)
    try:
        if workers == 1:
            for job in jobs:
                result, err = _call(stage, job)
                bar.update()
                yield job, result, err
            return
        # spawn: workers must not inherit threads (encoders) or locks from the parent.
        with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
            pending = {pool.submit(_call, stage, job): job for job in jobs}
            while pending:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    job = pending.pop(fut)
                    try:
                        result, err = fut.result()
                    except Exception as exc:  # the worker process died (OOM, segfault)
                        result, err = None, _error(job, exc)
                    bar.update()
                    yield job, result, err
    finally:
        bar.close()
