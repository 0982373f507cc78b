"""Running a converter over many episodes and recording the outcome in the workspace catalog.

Shared by every source: the converter supplies the jobs and the stage function; this records
ingested episodes in `catalog/episodes.parquet` and failures in `catalog/failures.parquet` as results
arrive, so an interrupted run keeps what finished.
"""

import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from datetime import UTC, datetime

from activescale import executors
from activescale.workspace import Workspace

FLUSH_EVERY_S = 5.0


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


def run_ingest(
    source: str,
    stage: Callable,
    jobs: Iterable,
    workspace: Workspace,
    *,
    workers: int | None = None,
    executor: str = "local",
    progress: bool = True,
) -> IngestSummary:
    summary = IngestSummary()
    rows: list[dict] = []
    failures: list[dict] = []
    succeeded: list[str] = []
    last_flush = time.monotonic()

    def flush() -> None:
        workspace.upsert_episodes(rows)
        workspace.update_failures(failures, succeeded)
        rows.clear()
        failures.clear()
        succeeded.clear()

    for job, outcome, error in executors.run(
        stage, jobs, workers=workers, executor=executor, desc=f"ingest {source}", progress=progress
    ):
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
            failures.append(failure)
            summary.failed.append(failure)
        elif outcome.status == "skipped":
            summary.skipped.append(job.episode_id)
            succeeded.append(job.input_path)
        else:
            rows.append(outcome.episode)
            succeeded.append(job.input_path)
            summary.ingested.append(job.episode_id)
        if time.monotonic() - last_flush > FLUSH_EVERY_S:
            flush()
            last_flush = time.monotonic()
    flush()
    return summary
