"""Which episodes go into which shard, and what each shard is called and made from.

`read_selection` turns `selections/<name>.parquet` into `ExportEpisode`s (a catalog row with its clip
and curate's priority); `plan_shards` groups episodes into `ShardPlan`s (one source, one fps, one
camera set and size per shard, as LeRobot needs); `signature` is what a rerun compares to keep a shard.
"""

import hashlib
import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import schemas
from core import __version__
from core.workspace import Workspace
from export.errors import ExportError
from schemas.names import SELECTIONS_DIR, selection_file

DEFAULT_SHARD_FRAMES: Final = 200_000
SHARD_FORMAT: Final = 5  # what a shard's files look like for given inputs; a rerun rebuilds shards of another format
EMBODIMENT_GROUP: Final = {"robot": "robot", "human": "human"}
ROLE_LABEL: Final = {"front": "front", "left_wrist": "lwrist", "right_wrist": "rwrist"}
EXPORT_NAME: Final = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")

ShardGroup = tuple[str, int | None, tuple[tuple[str, tuple[int, int] | None], ...]]  # source, fps, cameras


@dataclass(frozen=True)
class ExportEpisode:
    """One episode to export: its catalog row (schemas.EPISODE) and, from a selection, the clip of
    it and curate's priority of that clip."""

    row: dict[str, Any]
    clip: tuple[int, int] | None = None  # [start, end) frames; None: the whole episode
    priority: float | None = None

    @property
    def episode_id(self) -> str:
        return str(self.row["episode_id"])

    @property
    def span(self) -> tuple[int, int]:
        """[start, end) frames exported."""
        return self.clip or (0, int(self.row["frame_count"]))

    @property
    def frames(self) -> int:
        start, end = self.span
        return end - start


@dataclass
class ShardPlan:
    source: str
    name: str
    group: str
    episodes: list[ExportEpisode]

    @property
    def frames(self) -> int:
        return sum(e.frames for e in self.episodes)


def shard_group(ep: dict[str, Any], resize: tuple[int, int] | None = None, fps: int | None = None) -> ShardGroup:
    """What the episodes of one shard share: LeRobot keeps one fps and one shape per camera per dataset.

    (source, fps — unless --fps brings every episode to one —, and each camera role the episode has
    with its height and width — unless --resize brings them to one)."""
    cameras = {c["role"]: (c["height"], c["width"]) for c in ep["cameras"]}
    roles = tuple((r, None if resize else cameras[r]) for r in schemas.CAMERA_ROLES if r in cameras)
    return ep["source"], None if fps else ep["fps"], roles


def _group_label(group: ShardGroup, siblings: list[ShardGroup]) -> str:
    """What sets this group apart from the source's other groups: its fps, its cameras, or both."""
    _, fps, roles = group
    parts = [f"{fps}fps"] if len({g[1] for g in siblings}) > 1 else []
    if len({g[2] for g in siblings}) > 1:
        parts += [ROLE_LABEL[role] + (f"{shape[0]}x{shape[1]}" if shape else "") for role, shape in roles]
    return "-".join(parts) or "nocamera"


def plan_shards(
    episodes: list[ExportEpisode], shard_frames: int, resize: tuple[int, int] | None = None, fps: int | None = None
) -> list[ShardPlan]:
    """Whole episodes per shard, in episode-id order; a new shard when the next overflows.

    A shard holds one source's episodes of one `shard_group` (fps, camera roles and sizes), so mixed
    robots or vendors export with no flags and every video is still stream-copied. Where a source has
    one group its shards are `<source>-0000`, …; where it has several, each group's name says what it
    holds, e.g. `robocoin-front720x1280-lwrist480x640-rwrist480x640-0000` or `robocoin-25fps-…`."""
    by_group: dict[ShardGroup, list[ExportEpisode]] = {}
    for ep in sorted(episodes, key=lambda e: (e.episode_id, (e.clip or (0, 0))[0])):
        by_group.setdefault(shard_group(ep.row, resize, fps), []).append(ep)
    siblings: dict[str, list[ShardGroup]] = {}
    for group in by_group:
        siblings.setdefault(group[0], []).append(group)
    labels = {g: _group_label(g, siblings[g[0]]) for g in by_group}
    plans: list[ShardPlan] = []
    for group, eps in sorted(by_group.items(), key=lambda kv: (kv[0][0], labels[kv[0]])):
        source = group[0]
        prefix = source if len(siblings[source]) == 1 else f"{source}-{labels[group]}"
        plans += _fill_shards(source, prefix, eps, shard_frames)
    return plans


def _fill_shards(source: str, prefix: str, episodes: list[ExportEpisode], shard_frames: int) -> list[ShardPlan]:
    """`prefix-0000`, `prefix-0001`, …: whole episodes in order, a new shard when the next overflows."""
    plans: list[ShardPlan] = []
    current: list[ExportEpisode] = []
    frames = 0
    for ep in episodes:
        if current and frames + ep.frames > shard_frames:
            plans.append(_plan(source, f"{prefix}-{len(plans):04d}", current))
            current, frames = [], 0
        current.append(ep)
        frames += ep.frames
    if current:
        plans.append(_plan(source, f"{prefix}-{len(plans):04d}", current))
    return plans


def _plan(source: str, name: str, episodes: list[ExportEpisode]) -> ShardPlan:
    return ShardPlan(source, name, EMBODIMENT_GROUP[episodes[0].row["embodiment"]], episodes)


def cameras_of(plan: ShardPlan) -> list[str]:
    """Camera roles every episode of the shard has (LeRobot needs the same features in every episode)."""
    roles: set[str] | None = None
    for ep in plan.episodes:
        have = {c["role"] for c in ep.row["cameras"]}
        roles = have if roles is None else roles & have
    return [r for r in schemas.CAMERA_ROLES if r in (roles or set())]


def shard_fps(plan: ShardPlan) -> int:
    fps_values = {e.row["fps"] for e in plan.episodes}
    if len(fps_values) != 1:
        raise ExportError(
            f"shard {plan.name}: episodes have different fps {sorted(fps_values)} (pass --fps to convert)"
        )
    return int(fps_values.pop())


def signature(
    plan: ShardPlan,
    resize: tuple[int, int] | None,
    fps: int | None,
    concat_videos: bool,
    videos: str = "link",
    format: str = "v3.0",  # noqa: A002  # --format
) -> str:
    """What a shard was made from; an existing shard with the same signature is kept on a rerun."""
    parts = {
        "exporter": __version__,
        "shard_format": SHARD_FORMAT,
        "resize": list(resize) if resize else None,
        "fps": fps,
        "concat_videos": concat_videos,
        "videos": videos,
        "episodes": [[e.episode_id, e.row["content_hash"], list(e.span)] for e in plan.episodes],
    }
    if format != "v3.0":  # v3.0 shards keep the signatures they had before --format existed
        parts["format"] = format
    return hashlib.sha256(json.dumps(parts, sort_keys=True).encode()).hexdigest()


def check_export_name(name: str) -> None:
    if not EXPORT_NAME.fullmatch(name) or ".." in name:
        raise ExportError(
            f"--name {name!r}: an export name is letters, digits, '.', '_' and '-' (a folder under --out)"
        )


def read_selection(ws: Workspace, name: str, version: int | None = None) -> list[ExportEpisode]:
    """The catalog rows (at `version`) a selection names, one per clip, with curate's priority of the
    clip; only those rows are read."""
    rel = selection_file(name)
    path = ws.join(rel)
    if not ws.exists(rel):
        have = sorted(Path(p).stem for p in ws.storage.glob(f"{SELECTIONS_DIR}/*.parquet"))
        raise ExportError(
            f"{path}: no selection named {name!r} (have {have or 'none'}; run `activescale curate` first)"
        )
    selected = ws.read_table(rel).to_pylist()
    ids = sorted({r["episode_id"] for r in selected})
    by_id = {e["episode_id"]: e for e in ws.episodes(version=version, ids=ids).to_pylist()}
    out = []
    for r in selected:
        ep = by_id.get(r["episode_id"])
        if ep is None:
            raise ExportError(f"{path}: selects {r['episode_id']!r}, which is not in the workspace catalog")
        start = r.get("clip_start") or 0
        end = r.get("clip_end") if r.get("clip_end") is not None else ep["frame_count"]
        out.append(ExportEpisode(ep, (int(start), int(end)), r.get("priority")))
    if not out:
        raise ExportError(f"{path}: the selection is empty")
    return out
