"""The wiring of stages to executors: the app decides where a stage's per-episode function runs.

Ingest: a converter's `plan` supplies the jobs and `ingest.converter.ingest_episode` is the stage;
this runs them on an executor and records ingested episodes in the Delta table `catalog/episodes` and
failures in `catalog/failures`. Export: `export.run` plans the episodes of each shard and
assembles a shard from its pieces; this runs `export.piece.export_episode` on the executor in between,
where the export's needs allow (`needs_this_process`, `default_workers`).

Resumable: the stage writes an episode's frame table and media completely before it returns; once
its result reaches this driver, the episode's catalog row (or the failure's) is committed to the
workspace's Delta tables in a small batch (`CatalogJournal`, see core.workspace: the first result at
once, then every few seconds, and whatever is left when the run ends or is interrupted). A run killed
at any point (driver, workers, the whole machine) keeps every episode whose row was committed, so a
rerun with the same arguments skips exactly them. An episode whose files were written but whose row
was not is simply done again (its files are replaced whole).
"""

import logging
from collections.abc import Iterable
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import TYPE_CHECKING

from activescale import executors
from core.workspace import Workspace, WorkspaceError
from ingest.converter import ingest_episode

if TYPE_CHECKING:
    from export.run import ExportSummary, LeRobotExport

log = logging.getLogger(__name__)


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
    jobs: Iterable,
    workspace: Workspace,
    *,
    workers: int | None = None,
    executor: str = "local",
    progress: bool = True,
    in_flight: int = 1,
    **executor_options,
) -> IngestSummary:
    """Run a converter's `jobs` through `ingest_episode` with the executor and record every result as
    it arrives. `executor_options` go to `executors.run` (e.g. a Ray address)."""
    jobs = list(jobs)
    check_reachable(workspace, jobs, workers, executor)
    if swept := workspace.sweep_staging(source):  # what an interrupted run's killed workers were writing
        log.info("removed %d unfinished staging folder(s) an interrupted run left in %s", swept, workspace.root)
    summary = IngestSummary()
    journal = workspace.journal()
    results = executors.run(
        ingest_episode,
        jobs,
        workers=workers,
        executor=executor,
        desc=f"ingest {source}",
        progress=progress,
        in_flight=in_flight,
        isolate=not workspace.storage.process_local,  # native decoders and encoders: never in this process
        **executor_options,
    )
    try:
        for job, outcome, error in results:
            _record(source, job, outcome, error, journal, summary)
    finally:  # interrupted too: what finished is committed (its files are whole)
        journal.compact(always=True)
    return summary


def _record(source: str, job, outcome, error, journal, summary: IngestSummary) -> None:
    """One result of the ingest stage, into the run's journal and summary."""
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
        journal.skipped(job.input_path, job.episode_id)
        summary.skipped.append(job.episode_id)
    else:
        journal.episode(outcome.episode, job.input_path)
        summary.ingested.append(job.episode_id)


def _export_workers(export: "LeRobotExport", executor: str, workers: int | None) -> int | None:
    """How many workers run the export's episodes: its own default on the local executor unless told
    otherwise; an export whose storage lives in this process runs nowhere else."""
    from export.errors import ExportError

    if export.needs_this_process and (executor != "local" or (workers or 1) > 1):
        raise ExportError(
            f"{export.store.uri} exists in this process only: export to it with --workers 1 "
            "(no worker processes, no Ray)"
        )
    if workers is None and executor == "local":
        return export.default_workers
    return workers


def export_lerobot(
    workspace: Workspace,
    out,
    name: str,
    *,
    shard_frames: int | None = None,
    progress: bool = True,
    selection: str | None = None,
    resize: tuple[int, int] | None = None,
    fps: int | None = None,
    concat_videos: bool = False,
    videos: str = "link",
    format: str = "v3.0",  # noqa: A002  # the flag's name
    catalog_version: int | None = None,
    executor: str = "local",
    workers: int | None = None,
    executor_options: dict | None = None,
) -> "ExportSummary":
    """`activescale export lerobot`: plan the export, run every episode's `export_episode` on the
    executor (each shard assembled as its last piece comes in), then write the manifest.

    Shards whose signature is unchanged are kept. An episode that fails is reported and its shard is
    not written (never a shard missing an episode); the other shards are, and `mixture.json` is only
    written when every shard is whole."""
    from export.piece import export_episode
    from export.run import DEFAULT_SHARD_FRAMES, plan_export

    export = plan_export(
        workspace,
        out,
        name,
        shard_frames=shard_frames or DEFAULT_SHARD_FRAMES,
        selection=selection,
        resize=resize,
        fps=fps,
        concat_videos=concat_videos,
        videos=videos,
        format=format,
        catalog_version=catalog_version,
    )
    try:  # the export's lock is held until it is over
        results = executors.run(
            export_episode,
            export.jobs,
            workers=_export_workers(export, executor, workers),
            executor=executor,
            desc="export episodes",
            progress=progress,
            isolate=export.reencodes and not (export.needs_this_process or workspace.storage.process_local),
            **(executor_options or {}),
        )
        for job, piece, error in results:
            export.collect(job, piece, error)
        return export.finish(progress)
    finally:
        export.close()
