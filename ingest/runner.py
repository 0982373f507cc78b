"""Running a converter over many episodes and recording the outcome in the workspace catalog.

Shared by every source: the converter supplies the jobs and the stage function; this records
ingested episodes in `catalog/episodes.parquet` and failures in `catalog/failures.parquet`.

Resumable: the stage writes an episode's frame table and media completely before it returns; the
moment its result reaches this driver, the episode's catalog row (or the failure's) is written as its
own small file in the workspace's journal (`catalog/pending/`, see core.workspace). The journal
is compacted into the two tables every `COMPACT_EVERY_S` seconds and at the end. A run killed at any
point (driver, workers, the whole machine) keeps every episode whose row was written, and the catalog
readers see those rows, so a rerun with the same arguments skips exactly them. An episode whose
files were written but whose row was not is simply done again (its files are replaced whole).
"""

import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from datetime import UTC, datetime

from activescale import executors
from core.workspace import Workspace, WorkspaceError

COMPACT_EVERY_S = 5.0
FLUSH_EVERY_S = COMPACT_EVERY_S  # the former name


@dataclass
class Outcome:
    """What a converter's stage returns for one episode."""

    status: str  # "ingested" | "skipped" (input unchanged since it was ingested)
    episode: dict | None = None  # the catalog row, when ingested


@dataclass
class IngestSummary:
    ingested: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    failed: list[dict] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.failed

    def report(self) -> str:
        lines = [f"ingested {len(self.ingested)}, skipped {len(self.skipped)} (unchanged), failed {len(self.failed)}"]
        lines += [f"  FAILED {f['episode_id']}: {f['reason']}" for f in self.failed]
        return "\n".join(lines)


def check_reachable(workspace: Workspace, jobs: list, workers: int | None, executor: str) -> None:
    """A workspace that exists in this process only (memory://) cannot be written by worker processes."""
    if not workspace.storage.process_local:
        return
    effective = min(workers or executors.default_workers(), max(1, len(jobs)))
    if executor != "local" or effective > 1:
        raise WorkspaceError(
            f"workspace {workspace.uri} lives in this process's memory only; worker processes cannot write it: "
            f"use --workers 1 (and the local executor), or a workspace on a shared filesystem"
        )


def run_ingest(
    source: str,
    stage: Callable,
    jobs: Iterable,
    workspace: Workspace,
    *,
    workers: int | None = None,
    executor: str = "local",
    progress: bool = True,
    **executor_options,
) -> IngestSummary:
    """Run `stage` over `jobs` with the executor and record every result as it arrives.
    `executor_options` go to `executors.run` (e.g. a Ray address)."""
    jobs = list(jobs)
    check_reachable(workspace, jobs, workers, executor)
    summary = IngestSummary()
    journal = workspace.journal()
    last_compact = time.monotonic()
    results = executors.run(
        stage, jobs, workers=workers, executor=executor, desc=f"ingest {source}", progress=progress, **executor_options
    )
    for job, outcome, error in results:
        if error is not None:
            failure = {
                "source": source,
                "input_path": job.input_path,
                "episode_id": job.episode_id,
                "stage": "ingest",
                "error": error.kind,
                "reason": error.reason,
                "failed_at": datetime.now(UTC).replace(microsecond=0),
            }
            journal.failure(failure)
            summary.failed.append(failure)
        elif outcome.status == "skipped":
            journal.skipped(job.input_path)
            summary.skipped.append(job.episode_id)
        else:
            journal.episode(outcome.episode, job.input_path)
            summary.ingested.append(job.episode_id)
        if time.monotonic() - last_compact > COMPACT_EVERY_S:
            journal.compact()
            last_compact = time.monotonic()
    journal.compact(always=True)
    return summary
