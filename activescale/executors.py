"""Executors: where stage functions run. Stage code never knows (ARCHITECTURE.md §6).

`run` applies a stage (a plain function of one job) to every job and yields `(job, result, error)` as
each finishes, so the caller records successes and failures as they come. A failing job never stops
the others.

- `executor="local"`: a process pool of `workers` processes. `workers=1` runs the jobs in this
  process, or with `isolate` (stages that run native decoders and encoders) in one child process
  (`_run_child`), so a crash in native code there fails one job and never takes the driver with it.
- `executor="ray"`: every job is one Ray task declaring `RayOptions.task_cpus` CPUs and
  `task_memory` bytes. Without `RayOptions.address` a local Ray instance is started with
  `workers` CPUs (× task_cpus) and a small object store, and shut down at the end; with an address
  (`auto`, `ray://head:10001`) the run joins that cluster, whose nodes must have activescale installed
  (or be given a `runtime_env`) and see the input and workspace paths. A Ray session already open in
  this process is reused and left running. `ray` is imported only here, only for this executor.

Either way a job that raises becomes the same `JobError` (kind and reason are computed where the job
ran, by `_call`), and a worker that dies (segfault, OOM kill, lost node) fails only its own job: the
pool is rebuilt and the run goes on (`_run_pool`). Local pool workers die with the driver.
"""

import logging
import math
import os
import re
import signal
import sys
import threading
import traceback
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from contextlib import contextmanager
from dataclasses import dataclass
from multiprocessing import get_context
from multiprocessing.context import ForkServerProcess, SpawnContext, SpawnProcess
from typing import Any

from tqdm import tqdm

from activescale import worker_logs
from core.errors import ActivescaleError
from core.interrupts import ctrl_c_deferred
from core.storage import current_umask
from core.video import CORES_PER_TASK_ENV

EXECUTORS = ("local", "ray")

GiB = 1 << 30
MiB = 1 << 20
DEFAULT_RAY_TASK_MEMORY = 2 * GiB  # declared per episode; Ray schedules no more tasks on a node than its memory allows
LOCAL_RAY_OBJECT_STORE = 384 * MiB  # stage results are catalog rows (small); frames and media go to the workspace
RAY_INSTALL_HINT = "pip install 'activescale[ray]'"


class ExecutorError(ActivescaleError, RuntimeError):
    """The executor itself cannot run (Ray missing, cluster unreachable, a task that fits no node)."""


@dataclass
class JobError:
    kind: str  # exception class name
    reason: str  # a message naming the file, the episode and the problem
    detail: str  # traceback, for logs


@dataclass(frozen=True)
class RayOptions:
    address: str | None = None  # None: a local Ray instance; "auto" or "ray://host:10001": a cluster
    task_cpus: float = 1.0  # CPUs declared per task (episode)
    task_memory: int = DEFAULT_RAY_TASK_MEMORY  # bytes declared per task
    object_store_memory: int = LOCAL_RAY_OBJECT_STORE  # local instance only
    max_retries: int = 1  # retries of a task whose worker died (not of a job that raised)
    runtime_env: dict | None = None  # e.g. {"pip": [...]} when the cluster lacks activescale

    def __post_init__(self) -> None:
        if not self.task_cpus > 0 or not self.task_memory > 0:
            raise ExecutorError(
                f"a Ray task must declare some CPUs and memory, got {self.task_cpus} CPUs, {self.task_memory} bytes"
            )


def default_workers() -> int:
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1)


_UNITS = {
    "": 1,
    "b": 1,
    "k": 1000,
    "kb": 1000,
    "kib": 1 << 10,
    "m": 1000**2,
    "mb": 1000**2,
    "mib": MiB,
    "g": 1000**3,
    "gb": 1000**3,
    "gib": GiB,
}


def parse_memory(text: str) -> int:
    """'2GiB', '512MiB', '1.5G', '3000000000' → bytes (K/M/G and KB/MB/GB are powers of 1000)."""
    m = re.fullmatch(r"\s*([0-9]+(?:\.[0-9]+)?)\s*([a-zA-Z]*)\s*", str(text))
    unit = m.group(2).lower() if m else None
    if m is None or unit not in _UNITS or float(m.group(1)) <= 0:
        raise ValueError(f"memory must be a positive size like 2GiB, 512MiB or a byte count, got {text!r}")
    return int(float(m.group(1)) * _UNITS[unit])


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
    ray_options: RayOptions | None = None,
    in_flight: int = 1,
    isolate: bool = False,
) -> Iterator[tuple[Any, Any, JobError | None]]:
    """`in_flight`: with one local worker, how many jobs run side by side on threads of that process.
    For stages whose time is native code that releases the GIL (video encoders), a second job's
    Python part (reading, parsing) then fills the cores the first one's encoder tail leaves idle,
    without the imports a second process would repeat. `isolate`: with one local worker, the jobs
    run in a child process rather than this one (the stage and jobs must then be picklable)."""
    if executor not in EXECUTORS:
        raise ValueError(f"unknown executor {executor!r}; choose one of {EXECUTORS}")
    jobs = list(jobs)
    if executor == "ray":
        yield from _run_ray(stage, jobs, workers, ray_options or RayOptions(), desc, progress)
        return
    workers = min(workers or default_workers(), max(1, len(jobs)))
    bar = tqdm(total=len(jobs), desc=desc, unit="ep", disable=not progress or not jobs, file=sys.stderr)
    try:
        if workers == 1 and isolate and jobs:
            for job, result, err in _run_child(stage, jobs, max(1, min(in_flight, len(jobs)))):
                bar.update()
                yield job, result, err
            return
        if workers == 1 and in_flight > 1 and len(jobs) > 1:
            for job, result, err in _run_threads(stage, jobs, in_flight):
                bar.update()
                yield job, result, err
            return
        if workers == 1:
            for job in jobs:
                result, err = _call(stage, job)
                bar.update()
                yield job, result, err
            return
        for job, result, err in _run_pool(stage, jobs, workers):
            bar.update()
            yield job, result, err
    finally:
        bar.close()


def _run_threads(stage: Callable, jobs: list, in_flight: int) -> Iterator[tuple[Any, Any, JobError | None]]:
    """Jobs on `in_flight` threads of this process, at most `in_flight` started and not yet yielded,
    each yielded as it finishes (so the caller records it before more work starts)."""
    from concurrent.futures import ThreadPoolExecutor

    queue = iter(jobs)
    pool = ThreadPoolExecutor(in_flight, thread_name_prefix="job")
    finished = False
    try:
        pending = {}
        for job in queue:
            pending[pool.submit(_call, stage, job)] = job
            if len(pending) == in_flight:
                break
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for future in done:
                job = pending.pop(future)
                result, err = future.result()  # _call turns the job's exceptions into a JobError
                yield job, result, err
                nxt = next(queue, None)
                if nxt is not None:
                    pending[pool.submit(_call, stage, nxt)] = nxt
        finished = True
    finally:
        # Interrupted (Ctrl-C, the caller stopped): start nothing more and do not wait for the jobs in
        # flight; the process exits without them and their staged files are never read.
        pool.shutdown(wait=finished, cancel_futures=not finished)


class WorkerDiedError(ActivescaleError):
    """The process running a job died (killed by the OS, out of memory, a crash in native code)."""


def _call_with_cores(stage: Callable, job: Any, cores: int):
    """`_call` in a task that may use `cores` cores (its encoders size their threads by it)."""
    os.environ[CORES_PER_TASK_ENV] = str(cores)
    return _call(stage, job)


def _die_with_parent(cores: int | None = None) -> None:
    """Pool worker initializer: on Linux the kernel kills the worker when the driver dies (even by
    SIGKILL), so a killed run leaves no workers behind. `cores`: the worker's share of the machine."""
    if cores is not None:
        os.environ[CORES_PER_TASK_ENV] = str(cores)
    if sys.platform.startswith("linux"):
        import ctypes

        PR_SET_PDEATHSIG = 1
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
        if os.getppid() == 1:  # the driver died before the call took effect
            os._exit(1)
    from core.text import printable_last_resort

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the driver's: it stops the workers itself
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})  # started blocked: one pending is now dropped
    printable_last_resort()  # a worker's warnings that quote input data reach the terminal escaped


_KEPT_LOGS = worker_logs.KeptLogHandler()  # in a pool worker: the records of the job it runs


def _start_pool_worker(cores: int, log_level: int) -> None:
    """Pool worker initializer: `_die_with_parent`, and what a job logs goes back with its result."""
    _die_with_parent(cores)
    worker_logs.log_to(_KEPT_LOGS, log_level)


def _call_keeping_logs(stage: Callable, job: Any):
    """`_call` in a pool worker, and the log records of the job (`_start_pool_worker`)."""
    _KEPT_LOGS.take()  # none of an earlier job's
    result, err = _call(stage, job)
    return result, err, _KEPT_LOGS.take()


@contextmanager
def _ctrl_c_blocked() -> Iterator[None]:
    """A Ctrl-C held back while this thread starts a child process, then delivered.

    SIGINT is blocked in this thread and the child inherits the mask, so a Ctrl-C during the child's
    interpreter start-up and imports (before `_die_with_parent` ignores SIGINT) never reaches it as a
    traceback on the user's terminal. Another thread of this process may still take the signal; in the
    main thread its handler only records it meanwhile (`ctrl_c_deferred`), so no KeyboardInterrupt is
    raised half-way through starting the child (which would leave a child that nobody kills)."""
    with ctrl_c_deferred():
        mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        try:
            yield
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, mask)


class _QuietSpawnProcess(SpawnProcess):
    def start(self) -> None:
        with _ctrl_c_blocked():
            super().start()


class _QuietForkServerProcess(ForkServerProcess):
    def start(self) -> None:  # the fork server itself starts here, the first time
        with _ctrl_c_blocked():
            super().start()


class _QuietSpawnContext(SpawnContext):
    """The spawn start method, its children started with Ctrl-C blocked (`_ctrl_c_blocked`) and kept in
    `started`: a Ctrl-C delivered as `start` unblocks it can interrupt the pool before it records the
    new worker, and the driver must still find that worker to kill it."""

    def __init__(self) -> None:
        super().__init__()
        self.started: list[_QuietSpawnProcess] = []

    def Process(self, *args, **kwargs) -> _QuietSpawnProcess:  # type: ignore[override]  # noqa: N802
        process = _QuietSpawnProcess(*args, **kwargs)
        self.started.append(process)
        return process


def _run_pool(stage: Callable, jobs: list, workers: int) -> Iterator[tuple[Any, Any, JobError | None]]:
    """Jobs on a pool of `workers` spawned processes, at most `workers` in flight.

    A worker that dies breaks the whole pool (every job in flight fails with BrokenProcessPool), so
    the jobs that were in flight are run again one at a time in a pool of their own: the one that
    kills its worker alone fails (`WorkerDiedError`), the others finish; then a fresh pool takes the
    remaining jobs. One dead worker fails at most its own job.
    """
    queue, suspects = deque(jobs), deque()
    while queue or suspects:
        alone = bool(suspects)
        source, width = (suspects, 1) if alone else (queue, workers)
        # spawn: workers must not inherit threads (encoders) or locks from the parent.
        context = _QuietSpawnContext()
        pool = ProcessPoolExecutor(
            max_workers=width,
            mp_context=context,
            initializer=_start_pool_worker,
            initargs=(max(1, default_workers() // width), worker_logs.lowest_level()),
        )
        finished = False
        try:
            yield from _pool_round(pool, stage, source, width, alone, suspects)
            finished = True
        finally:
            # Waiting lets the pool release its semaphores (else Python warns of leaked ones at exit);
            # on an interrupt or a consumer that stops early, the jobs in flight are abandoned: their
            # workers are killed first (files are written whole under temporary names, then renamed).
            if not finished:
                for process in context.started:
                    if process.is_alive():
                        process.kill()
            _shutdown(pool, interrupted=not finished)


def _shutdown(pool: ProcessPoolExecutor, interrupted: bool) -> None:
    """Shut `pool` down and wait for it. A Ctrl-C that lands inside `submit`, between the pool creating
    its manager thread and starting it, makes the wait raise "cannot join thread before it is
    started": on an interrupt that is no error of ours, and the interrupt itself goes on."""
    try:
        pool.shutdown(wait=True, cancel_futures=True)
    except RuntimeError:
        if not interrupted:
            raise


def _pool_round(
    pool: ProcessPoolExecutor, stage: Callable, source: deque, width: int, alone: bool, suspects: deque
) -> Iterator[tuple[Any, Any, JobError | None]]:
    """The jobs of `source` on one pool, `width` in flight, until none is left or the pool breaks;
    then the jobs it had in flight go to `suspects`. `alone`: one job at a time, so a broken pool
    names the job that killed its worker."""
    from concurrent.futures.process import BrokenProcessPool

    pending: dict = {}
    while source or pending:
        if not _submit(pool, stage, source, pending, width):
            suspects.extend(pending.values())  # as below: in flight when the pool broke
            return
        done, _ = wait(pending, return_when=FIRST_COMPLETED)
        broken = False
        for fut in done:
            job = pending.pop(fut)
            try:
                result, err, records = fut.result()
                for attrs in records:  # what the job logged, to this process's handlers
                    worker_logs.replay(attrs)
            except BrokenProcessPool:
                broken = True  # alone, the pool is gone with it: the next suspects get a fresh one
                if not alone:  # one of the jobs in flight killed its worker: find out which
                    suspects.append(job)
                    continue
                result, err = None, _error(job, WorkerDiedError(WORKER_DIED))
            except Exception as exc:  # e.g. a result that cannot be sent back
                result, err = None, _error(job, exc)
            yield job, result, err
        if broken:
            suspects.extend(pending.values())
            return


def _submit(pool: ProcessPoolExecutor, stage: Callable, source: deque, pending: dict, width: int) -> bool:
    """Jobs from `source` into the pool until `width` are in flight; False when the pool broke (a
    worker died since the last wait: the job that never started goes back to `source`)."""
    from concurrent.futures.process import BrokenProcessPool

    while source and len(pending) < width:
        job = source.popleft()
        try:
            pending[pool.submit(_call_keeping_logs, stage, job)] = job
        except BrokenProcessPool:
            source.appendleft(job)
            return False
    return True


WORKER_DIED = (
    "the worker process running it died (killed by the system, out of memory or a crash in native code); "
    "the other episodes go on"
)


def _serve(stage: Callable, conn, width: int, environ: dict, cwd: str, umask: int, log_level: int) -> None:
    """The child of `_run_child`: run the jobs it is sent, `width` at a time on threads, and send each
    `("done", key, result, error)` back as it finishes, and each log record as `("log", attrs)`; ends
    when the driver sends None or goes away."""
    from concurrent.futures import ThreadPoolExecutor
    from functools import partial

    os.environ.clear()  # the driver's environment, folder and umask now (the fork server's are older)
    os.environ.update(environ)
    os.chdir(cwd)
    os.umask(umask)
    _die_with_parent()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the driver's to handle; it ends this process
    sending = threading.Lock()

    def send(message) -> None:
        with sending:
            conn.send(message)

    worker_logs.log_to(worker_logs.SendLogHandler(send), log_level)

    def reply(key, job, future) -> None:
        result, err = future.result()
        try:
            send(("done", key, result, err))
        except Exception as exc:  # a result that cannot be sent back
            send(("done", key, None, _error(job, exc)))

    with ThreadPoolExecutor(width, thread_name_prefix="job") as pool:
        while True:
            try:
                message = conn.recv()
            except (EOFError, OSError):  # the driver is gone (killed): so is this process, jobs and all
                os._exit(1)
            if message is None:
                break
            key, job = message
            pool.submit(_call, stage, job).add_done_callback(partial(reply, key, job))
    conn.close()


def _child_context(stage: Callable, jobs: list):
    """A fork server (started once per driver, single-threaded, the stage's and the jobs' modules
    imported once), so each child is a cheap fork that shares nothing with this process's threads.
    pandas is preloaded too: pyarrow imports it (≈0.45 s) at its first array built from a Python list,
    which every episode writer does, and a child would otherwise pay that again each time."""
    modules = [__name__, getattr(stage, "__module__", None) or __name__]
    modules += sorted({type(job).__module__ for job in jobs} - {"builtins"})
    ctx = get_context("forkserver")
    ctx.set_forkserver_preload([*dict.fromkeys(modules), "pyarrow.parquet", "pandas"])
    return ctx


def _run_child(stage: Callable, jobs: list, width: int) -> Iterator[tuple[Any, Any, JobError | None]]:
    """The jobs in one child process, `width` of them side by side on its threads. A child that dies
    (a crash in native code, an OOM kill) fails no more than its own job: as in `_run_pool`, the jobs it
    had in flight are run again alone, each in a fresh child, the one that kills its child fails with
    `WorkerDiedError`, and a fresh child takes the remaining jobs. A child ends as soon as its pipe to
    this process closes, so a driver killed with SIGKILL leaves none behind (nor the fork server).
    Cost: the fork server's imports once per driver (≈0.6–1 s), then a fork per child."""
    ctx = _child_context(stage, jobs)
    queue, suspects = deque(enumerate(jobs)), deque()
    while queue or suspects:
        alone = bool(suspects)
        source, size = (suspects, 1) if alone else (queue, width)
        conn, child_end = ctx.Pipe()
        child = _QuietForkServerProcess(  # ctx's class (its fork server is the module's one), quiet
            target=_serve,
            args=(stage, child_end, size, dict(os.environ), os.getcwd(), current_umask(), worker_logs.lowest_level()),
            daemon=True,
            name="job",
        )
        child.start()
        child_end.close()
        finished = False
        try:
            yield from _child_round(conn, source, size, alone, suspects)
            finished = True
        finally:
            # Done: the child ends when told; interrupted (Ctrl-C, the caller stopped) or dead: it is killed.
            try:
                if finished:
                    conn.send(None)
            except OSError:
                pass
            conn.close()
            child.join(timeout=30 if finished else 0)
            if child.is_alive():
                child.kill()
                child.join()


def _child_round(
    conn: Any, source: deque, size: int, alone: bool, suspects: deque
) -> Iterator[tuple[Any, Any, JobError | None]]:
    """The `(key, job)`s of `source` through one child, `size` in flight, until none is left or the
    child dies; then the jobs it had in flight go to `suspects` (or, `alone`, fail)."""
    pending: dict[int, Any] = {}
    while source or pending:
        died = _send_jobs(conn, source, pending, size)
        try:
            message = None if died else conn.recv()
        except (EOFError, OSError):
            died = True
        if died:
            if alone:
                for job in pending.values():
                    yield job, None, _error(job, WorkerDiedError(WORKER_DIED))
            else:
                suspects.extend(pending.items())
            return
        if message[0] == "log":  # a record the job logged: to this process's handlers
            worker_logs.replay(message[1])
            continue
        _, key, result, err = message
        yield pending.pop(key), result, err


def _send_jobs(conn: Any, source: deque, pending: dict[int, Any], size: int) -> bool:
    """Jobs from `source` to the child until `size` are in flight; True when the child is gone."""
    while source and len(pending) < size:
        key, job = source.popleft()
        pending[key] = job
        try:
            conn.send((key, job))
        except OSError:
            return True
    return False


# -- Ray -------------------------------------------------------------------------------------------


def _import_ray():
    try:
        import ray
    except ImportError as exc:
        raise ExecutorError(f"--executor ray needs Ray, an optional dependency: {RAY_INSTALL_HINT}") from exc
    return ray


def start_local_ray(num_cpus: int, object_store_memory: int = LOCAL_RAY_OBJECT_STORE) -> None:
    """Start a local Ray instance in this process: `num_cpus` CPUs, a small object store, no dashboard.
    `run` reuses it (and leaves it running) until `ray.shutdown()`. It does not outlive this process,
    even one killed with SIGKILL (`_watch_local_ray`)."""
    ray = _import_ray()
    import uuid

    from activescale.watchdog import INSTANCE_ENV

    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # a local instance reports nothing anywhere
    token = uuid.uuid4().hex
    os.environ[INSTANCE_ENV] = token  # inherited by every process of the instance (the watchdog finds them)
    try:
        ray.init(
            address="local",  # a new instance even where RAY_ADDRESS names a cluster
            num_cpus=num_cpus,
            object_store_memory=object_store_memory,
            include_dashboard=False,
            logging_level=logging.WARNING,
            log_to_driver=True,  # workers' warnings (e.g. a dropped span) still reach the terminal
        )
    finally:
        os.environ.pop(INSTANCE_ENV, None)
    _watch_local_ray(ray, token)


def _watch_local_ray(ray, token: str) -> None:
    """Ray fate-shares its raylet and GCS with this driver, not the agents the raylet starts: a watchdog
    (activescale/watchdog.py) kills whatever of the instance is left once this process is gone."""
    from activescale import watchdog

    node = getattr(getattr(ray, "_private", None), "worker", None)
    node = getattr(node, "_global_node", None)
    try:
        roots = [pid for _, process in node.live_processes() if (pid := getattr(process, "pid", None))]
    except AttributeError:  # another Ray version's internals: nothing to follow
        return
    global _RAY_WATCHDOG
    _RAY_WATCHDOG = watchdog.start(token, roots) if roots else None  # its pipe closes when this process ends


_RAY_WATCHDOG = None


def _connect(ray, workers: int, options: RayOptions) -> bool:
    """Join or start Ray; True when this call started the session (and so must end it)."""
    if ray.is_initialized():
        return False
    if options.address is None:
        start_local_ray(max(1, math.ceil(workers * options.task_cpus)), options.object_store_memory)
        problem = _unfit(ray, options)
        if problem:
            ray.shutdown()
            raise ExecutorError(problem)
        return True
    try:
        ray.init(
            address=options.address,
            logging_level=logging.WARNING,
            log_to_driver=True,
            runtime_env=options.runtime_env,
        )
    except (ConnectionError, RuntimeError, ValueError) as exc:
        raise ExecutorError(f"cannot connect to the Ray cluster at {options.address!r}: {exc}") from exc
    return True


def _unfit(ray, options: RayOptions) -> str | None:
    """Why a task fits no node (it would wait forever), or None. Checked on a local instance; a cluster
    may autoscale, so there Ray's own 'infeasible task' warning has to do."""
    nodes = [n["Resources"] for n in ray.nodes() if n.get("Alive")]
    if any(r.get("CPU", 0) >= options.task_cpus and r.get("memory", 0) >= options.task_memory for r in nodes):
        return None
    have = ", ".join(f"{r.get('CPU', 0):g} CPUs / {r.get('memory', 0) / GiB:.1f} GiB" for r in nodes)
    return (
        f"a Ray task declaring {options.task_cpus:g} CPUs and {options.task_memory / GiB:.2f} GiB fits no node "
        f"({have}); lower --ray-task-memory / --ray-task-cpus"
    )


def _run_ray(stage, jobs: list, workers: int | None, options: RayOptions, desc: str, progress: bool):
    ray = _import_ray()
    if not jobs:
        return
    local_workers = min(workers or default_workers(), max(1, len(jobs)))
    started = _connect(ray, local_workers, options)
    pending: dict = {}  # ObjectRef -> job
    bar = tqdm(total=len(jobs), desc=desc, unit="ep", disable=not progress or not jobs, file=sys.stderr)
    try:
        if workers is None and options.address is not None:
            slots = int(ray.cluster_resources().get("CPU", 1) // options.task_cpus)
        else:
            slots = local_workers
        window = 2 * max(1, slots)  # enough queued that no CPU idles between tasks, never all jobs at once
        cores = max(1, math.ceil(options.task_cpus))
        task = ray.remote(_call_with_cores).options(
            num_cpus=options.task_cpus,
            memory=options.task_memory,
            max_retries=options.max_retries,
            retry_exceptions=False,  # _call turns a job's exception into its JobError; only lost workers retry
        )
        todo = iter(jobs)
        while True:
            for job in todo:
                pending[task.remote(stage, job, cores)] = job
                if len(pending) >= window:
                    break
            if not pending:
                break
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                job = pending.pop(ref)
                try:
                    result, err = ray.get(ref)
                except ray.exceptions.RayTaskError as exc:  # raised outside _call's net (BaseException, unpickling)
                    cause = exc.cause if isinstance(getattr(exc, "cause", None), BaseException) else exc
                    result, err = None, _error(job, cause)
                except ray.exceptions.RayError as exc:  # the worker died (OOM kill, segfault, lost node)
                    result, err = None, _error(job, exc)
                bar.update()
                yield job, result, err
    finally:
        bar.close()
        for ref in pending:  # the caller stopped early (Ctrl-C, an error recording a result)
            ray.cancel(ref)
        if started:
            ray.shutdown()
