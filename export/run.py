"""`export lerobot` from plan to manifest: `plan_export` plans it, the app runs its jobs, `collect` takes
each result (a shard is assembled by its single writer as soon as its last piece is in) and `finish`
writes the failures or the manifest.

The export names no executor: it says what it needs (`needs_this_process`: its storage lives in this
process only; `default_workers`: one where no episode is re-encoded) and the app
(`activescale.pipeline.export_lerobot`) decides where the jobs run.
"""

import json
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Protocol, TypedDict

import pyarrow as pa

import schemas
from core.storage import Storage, sweep_stale_staging
from core.video import VideoError
from core.workspace import Workspace
from export.card import write_card
from export.errors import ExportError
from export.features import CODEBASE_VERSION, WINDOW_STATS_FILE
from export.integrity import shard_record
from export.manifest import build_manifest, write_manifest
from export.openpi import write_norm_stats
from export.options import check_options
from export.ownership import FAILURES, PIECES, ExportLock, open_export_folder
from export.piece import EpisodeExportJob, Piece
from export.plan import (
    DEFAULT_SHARD_FRAMES,
    ExportEpisode,
    ShardPlan,
    cameras_of,
    check_export_name,
    plan_shards,
    read_selection,
    shard_fps,
    signature,
)
from export.shard import AssembledShard, ShardInputs, assemble_shard
from schemas.manifest import ManifestError, ShardEntry, parse_shard_record
from schemas.names import SHARD_RECORD
from transforms.sketch import StreamingStats, read_stats

__all__ = ["DEFAULT_SHARD_FRAMES", "ExportSummary", "LeRobotExport", "plan_export"]


class ExportFailure(TypedDict):
    episode_id: str
    shard: str
    source: str
    input_path: str
    error: str  # the executor's error kind
    reason: str


class SummaryShard(ShardEntry):
    kept: bool  # unchanged since an earlier export, and left as it was


class JobError(Protocol):
    """What an executor reports of a failed job."""

    kind: str
    reason: str


@dataclass
class ShardResult:
    """A shard that is whole: written now or kept from an earlier export."""

    entry: ShardEntry
    window_state: StreamingStats
    window_action: StreamingStats
    kept: bool


@dataclass
class ShardLayout:
    fps: int
    roles: list[str]
    pieces: str  # its pieces' folder, relative to the export


@dataclass
class ExportSummary:
    root: Path | str
    shards: list[SummaryShard] = field(default_factory=list)
    failed: list[ExportFailure] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.failed

    def report(self) -> str:
        lines = [f"exported {len(self.shards)} shard(s) to {self.root}"]
        for s in self.shards:
            kept = " (unchanged, kept)" if s.get("kept") else ""
            lines.append(
                f"  {s['name']}: {s['source']} ({s['group']}), {_count(s['episodes'], 'episode')}, "
                f"{_count(s['frames'], 'frame')}, "
                f"cameras {', '.join(s['cameras'])}{kept}"
            )
        if self.failed:
            shards = sorted({f["shard"] for f in self.failed})
            lines.append(
                f"FAILED: {len(self.failed)} episode(s); shard(s) {', '.join(shards)} not written, "
                "mixture.json not written"
            )
            lines += [
                f"  FAILED {f['episode_id']}: {f['reason'].removeprefix(f['episode_id'] + ': ')}" for f in self.failed
            ]
        return "\n".join(lines)


def _summary_shard(result: ShardResult) -> SummaryShard:
    return {**result.entry, "kept": result.kept}


def _kept_shard(out: Storage, plan: ShardPlan, shard_signature: str) -> ShardEntry | None:
    """The manifest entry of a shard already at its place with this signature (a rerun keeps it)."""
    record = f"{plan.name}/{SHARD_RECORD}"
    if not all(
        out.exists(f"{plan.name}/{rel}") for rel in (SHARD_RECORD, "meta/info.json", f"meta/{WINDOW_STATS_FILE}")
    ):
        return None
    try:
        stored = parse_shard_record(out.read_text(record), out.join(record))
    except ManifestError:
        return None
    return stored.get("shard") if stored.get("signature") == shard_signature else None


def _kept_window_stats(out: Storage, plan: ShardPlan) -> tuple[StreamingStats, StreamingStats]:
    """Window statistics of a kept shard, from the sketches it stored (no frame table is read)."""
    with out.local_path(f"{plan.name}/meta/{WINDOW_STATS_FILE}") as path:
        state, action = read_stats(path, "state", "action")
    return state, action


@dataclass
class LeRobotExport:
    """A planned `export lerobot`: the episodes to run (`jobs`, each for `export_episode` on any
    executor), then `collect` for every result as it arrives and `finish` for the kept shards, the
    failures and the manifest."""

    workspace: Workspace
    store: Storage
    plans: list[ShardPlan]
    jobs: list[EpisodeExportJob]
    selection: str | None
    reencodes: bool  # some episode is re-encoded (a clip, --resize, --fps)
    concat_videos: bool
    signatures: dict[str, str]
    kept: dict[str, ShardEntry]  # shard name -> its manifest entry, for shards already in place and unchanged
    layout: dict[str, ShardLayout]
    videos: str = "link"  # --videos: how a workspace mp4 used as it is is placed (export/videos.py)
    format: str = CODEBASE_VERSION  # --format: the shards' LeRobot version (export/legacy.py for v2.1)
    catalog_version: int | None = None  # the workspace catalog's version read (recorded in mixture.json)
    lock: ExportLock | None = None  # held from planning until `close`
    options: dict[str, Any] = field(default_factory=dict)  # the flags given, as each shard's card states them
    pieces: dict[str, dict[int, Piece]] = field(default_factory=dict)
    waiting: dict[str, int] = field(default_factory=dict)
    written: dict[str, ShardResult] = field(default_factory=dict)
    failed: list[ExportFailure] = field(default_factory=list)

    @property
    def root(self) -> Path | str:
        return self.store.local_root if self.store.is_local else self.store.uri

    @property
    def needs_this_process(self) -> bool:
        """The export's storage exists in this process only: its jobs cannot run in another."""
        return bool(self.store.process_local)

    @property
    def default_workers(self) -> int | None:
        """Episodes used as they are take a few file reads each: one worker, in this process, unless told
        otherwise (starting worker processes would cost more than the work); re-encodes use every core."""
        return None if self.reencodes else 1

    def collect(self, job: EpisodeExportJob, piece: Piece | None, error: JobError | None) -> None:
        """One episode's result (`error`: the executor's JobError, or None)."""
        if error is not None:
            row = job.episode.row
            self.failed.append(
                {
                    "episode_id": job.episode_id,
                    "shard": job.shard,
                    "source": row["source"],
                    "input_path": row["input_path"],
                    "error": error.kind,
                    "reason": error.reason,
                }
            )
        elif piece is not None:
            self.pieces[job.shard][job.position] = piece
        self.waiting[job.shard] -= 1
        if self.waiting[job.shard] == 0 and not any(f["shard"] == job.shard for f in self.failed):
            self._assemble(next(p for p in self.plans if p.name == job.shard))

    def _done(self, plan: ShardPlan, state: StreamingStats, action: StreamingStats, entry: ShardEntry) -> None:
        if self.selection is not None:  # curate's priority per clip, aligned with "clips": a sampling weight
            entry["clip_priority"] = [e.priority for e in plan.episodes]
        self.written[plan.name] = ShardResult(entry, state, action, kept=plan.name in self.kept)

    def _assemble(self, plan: ShardPlan) -> None:
        """The single writer of one shard, as soon as its last piece is in: so only the pieces of the
        shards still being exported are on disk at any time."""
        layout = self.layout[plan.name]
        ordered = [(f"{layout.pieces}/{i:06d}", self.pieces[plan.name][i]) for i in range(len(plan.episodes))]
        inputs = ShardInputs(
            self.workspace,
            plan,
            layout.roles,
            layout.fps,
            self.store,
            ordered,
            self.concat_videos,
            self.videos,
            self.format,
        )

        def build(folder: Path) -> AssembledShard:
            made = assemble_shard(inputs, folder)
            write_card(folder, made.entry, [e.row["licence"] for e in plan.episodes], self.options)
            record = shard_record(
                self.signatures[plan.name], made.entry, made.episode_digests, folder, made.video_digests
            )
            (folder / SHARD_RECORD).write_text(json.dumps(record, indent=1))
            return made

        try:  # built in a local staging folder, then put in place (locally a rename: the old shard stays
            with self.store.staged_dir(plan.name) as folder:  # whole until the new one is complete)
                made = build(folder)
        except (VideoError, OSError, pa.ArrowException) as exc:
            raise ExportError(f"shard {plan.name}: {exc}") from exc
        self.store.remove(layout.pieces, recursive=True)  # the shard holds everything now
        self.pieces[plan.name].clear()
        self._done(plan, made.window_state, made.window_action, made.entry)

    def close(self) -> None:
        """Release the export lock (the export is over, whole or not)."""
        if self.lock is not None:
            self.lock.release()

    def finish(self, progress: bool = True) -> ExportSummary:
        """Kept shards' statistics, then the failures or the manifest."""
        from tqdm import tqdm

        kept_plans = [p for p in self.plans if p.name in self.kept]
        for plan in tqdm(kept_plans, desc="kept shards", unit="shard", disable=not progress or not kept_plans):
            self._done(plan, *_kept_window_stats(self.store, plan), dict(self.kept[plan.name]))
        results = [self.written[plan.name] for plan in self.plans if plan.name in self.written]  # plan order
        if self.failed:  # shards that are whole stay (a rerun keeps them); no manifest that would omit data
            self._write_failures()
            return ExportSummary(self.root, [_summary_shard(r) for r in results], self.failed)
        self.store.remove(FAILURES)  # an earlier run's failures are fixed now
        self._remove_stale({r.entry["name"] for r in results})
        write_norm_stats(self.store, [r.entry["path"] for r in results])  # openpi's, beside the shards
        manifest = build_manifest(
            [r.entry for r in results],
            [(r.entry["source"], r.window_state, r.window_action) for r in results],
            self.catalog_version,
        )
        write_manifest(self.store, manifest)
        return ExportSummary(self.root, [_summary_shard(r) for r in results])

    def _write_failures(self) -> None:
        now = datetime.now(UTC).replace(microsecond=0)
        keys = ("source", "input_path", "episode_id", "error", "reason")
        rows = [{**{k: f[k] for k in keys}, "stage": "export", "failed_at": now} for f in self.failed]
        self.store.write_table(pa.Table.from_pylist(rows, schema=schemas.FAILURE), FAILURES)

    def _remove_stale(self, names: set[str]) -> None:
        """Shards and pieces of an earlier export that this one no longer has would mislead a reader."""
        for stale in self.store.listdir():  # hidden names (temporaries, pieces) are not listed
            if stale not in names and self.store.exists(f"{stale}/{SHARD_RECORD}"):  # only shards we wrote
                self.store.remove(stale, recursive=True)
        self.store.remove(PIECES, recursive=True)
        if self.store.is_local:  # a shard folder an interrupted run was writing, unless a live run holds it
            sweep_stale_staging(self.store.local_root)


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}" if n == 1 else f"{n} {noun}s"


def plan_export(
    workspace: Workspace,
    out: str | Path,
    name: str,
    *,
    shard_frames: int = DEFAULT_SHARD_FRAMES,
    selection: str | None = None,
    resize: tuple[int, int] | None = None,
    fps: int | None = None,
    concat_videos: bool = False,
    videos: str = "link",
    format: str = CODEBASE_VERSION,  # noqa: A002  # --format
    catalog_version: int | None = None,
) -> LeRobotExport:
    """Plan `out/name/` from the workspace (or from `selections/<selection>.parquet` of it): shards,
    their signatures, the shards a rerun keeps, and one job per episode of the others. Nothing is
    written but the export folder itself, its marker and its lock (held until `LeRobotExport.close`).
    `catalog_version`: the workspace catalog as it was at that version (default: the latest), so an
    earlier export is made again as it was."""
    check_export_name(name)
    version = workspace.catalog_version() if catalog_version is None else catalog_version
    nothing = ExportError(f"{workspace.episodes_path}: no episodes to export (run `activescale ingest` first)")
    if version is None:
        raise nothing
    if selection is None:  # the catalog read once: its rows are the plan
        episodes = [ExportEpisode(r) for r in workspace.episodes(version=version).to_pylist()]
        if not episodes:
            raise nothing
    else:  # only the rows the selection names are read (pushed down into the catalog's files)
        episodes = read_selection(workspace, selection, version)
    check_options([e.row for e in episodes], resize, fps, videos, format, concat_videos)
    store, lock = open_export_folder(out, name)
    try:
        plans = plan_shards(episodes, shard_frames, resize, fps)
        export = _plan_jobs(workspace, store, plans, selection, resize, fps, concat_videos, videos, format)
    except BaseException:
        lock.release()
        raise
    export.lock = lock
    export.catalog_version = version
    given = {"--selection": selection, "--resize": "x".join(map(str, resize)) if resize else None, "--fps": fps}
    given |= {"--shard-frames": shard_frames, "--concat-videos": concat_videos, "--videos": videos}
    given["--format"] = format if format != CODEBASE_VERSION else None  # a default v3.0 card is as before
    export.options = {flag: value for flag, value in given.items() if value is not None}
    return export


def _check_replaceable(store: Storage, plans: list[ShardPlan]) -> None:
    for plan in plans:  # a shard replaces only a shard this exporter wrote
        if store.exists(plan.name) and not store.exists(f"{plan.name}/{SHARD_RECORD}"):
            raise ExportError(
                f"{store.join(plan.name)}: exists and was not written by activescale export (no {SHARD_RECORD}); "
                "it is left as it is: move it away, or export with another --out or --name"
            )


def _plan_jobs(
    workspace: Workspace,
    store: Storage,
    plans: list[ShardPlan],
    selection: str | None,
    resize: tuple[int, int] | None,
    fps: int | None,
    concat_videos: bool,
    videos: str,
    format: str,  # noqa: A002
) -> LeRobotExport:
    _check_replaceable(store, plans)
    signatures = {plan.name: signature(plan, resize, fps, concat_videos, videos, format) for plan in plans}
    kept = {plan.name: k for plan in plans if (k := _kept_shard(store, plan, signatures[plan.name])) is not None}
    layout: dict[str, ShardLayout] = {}
    jobs = []
    for plan in plans:
        shape = ShardLayout(
            fps or shard_fps(plan), cameras_of(plan), f"{PIECES}/{plan.name}-{signatures[plan.name][:16]}"
        )
        layout[plan.name] = shape
        if plan.name in kept:
            continue
        for position, ep in enumerate(plan.episodes):
            jobs.append(
                EpisodeExportJob(
                    workspace.location,
                    ep,
                    plan.name,
                    position,
                    tuple(shape.roles),
                    shape.fps,
                    resize,
                    store.location,
                    f"{shape.pieces}/{position:06d}",
                )
            )
    return LeRobotExport(
        workspace=workspace,
        store=store,
        plans=plans,
        jobs=jobs,
        selection=selection,
        reencodes=resize is not None or fps is not None or selection is not None,
        concat_videos=concat_videos,
        videos=videos,
        format=format,
        signatures=signatures,
        kept=kept,
        layout=layout,
        pieces={plan.name: {} for plan in plans},
        waiting={plan.name: len(plan.episodes) for plan in plans if plan.name not in kept},
    )
