"""RoboCOIN (LeRobot v2.1 releases, one folder per robot and task) → workspace episodes.

`plan_jobs` finds every dataset folder (one holding `meta/info.json`) and makes one job per episode of
its `meta/episodes.jsonl`; `convert.convert` turns one into an episode. What a release cannot say
about its robot (camera roles, arms, pose columns) comes from `settings.toml`, which a user extends
with `--settings FILE`.
"""

import json
import logging
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from core.workspace import HeldIds, Workspace, safe_native_id, unique_native_ids
from ingest.converter import Converter, EpisodeJob, JobFactory, JobSpec
from ingest.errors import IngestError
from ingest.lerobot.dataset import find_datasets
from ingest.robocoin.dataset import read_episodes, read_info
from ingest.robocoin.errors import DatasetLayoutError
from ingest.robocoin.settings import MISSING_ROBOT_TYPES, Platforms, camera_keys, load_platforms, normalized

SOURCE = "robocoin"
log = logging.getLogger(__name__)
NATIVE_ID_MAX = 200  # core.workspace's limit on the part after "robocoin/"


def dataset_names(roots: list[Path], held: HeldIds | None = None) -> dict[Path, str]:
    """Folder name of each dataset, one per dataset (see core.workspace.unique_native_ids): folders that
    share a name get parent folders prefixed, names that still meet a hash of their own.
    `held`: dataset names the catalog holds episodes (`<dataset>-<index>`) of -> an input path of one."""
    return unique_native_ids(roots, held=held)


def episode_id(dataset_name: str, episode_index: int) -> str:
    suffix = f"-{episode_index:06d}"
    return f"{SOURCE}/{safe_native_id(dataset_name[: NATIVE_ID_MAX - len(suffix)] + suffix)}"


@dataclass(frozen=True, kw_only=True)
class RobocoinJob(EpisodeJob):
    """`input_path` is the episode's parquet (unique per episode, so failures are tracked per episode)."""

    dataset_root: str
    episode_index: int
    episode_json: str  # its meta/episodes.jsonl line
    platforms: Platforms


def plan_jobs(
    paths: Iterable[str | Path], workspace: Workspace, platforms: Platforms | None = None, *, force: bool = False
) -> list[EpisodeJob]:
    """One job per episode of every dataset under `paths` (`platforms`: the shipped table if None).

    A dataset whose meta files cannot be read (or lead out of its folder) becomes one job that fails
    with the reason, so it is recorded in failures.parquet while the other datasets are ingested.
    """
    platforms = platforms if platforms is not None else load_platforms()
    refused: dict[Path, str] = {}
    roots = find_datasets(paths, refused, "RoboCOIN")
    make = JobFactory(RobocoinJob, workspace, force, platforms=platforms)
    names = dataset_names([*roots, *refused], make.held_datasets(SOURCE))

    def failed(root: Path, where, problem: str) -> JobSpec:  # the whole dataset: one job that fails with the reason
        fields = dict(dataset_root=str(root), episode_index=-1, episode_json="{}", planning_error=problem)
        return JobSpec(where, f"{SOURCE}/{names[root]}", fields)

    specs = [failed(link, link, why) for link, why in sorted(refused.items())]
    for root in roots:
        try:
            specs += _dataset_specs(root, names[root], platforms)
        except IngestError as exc:
            specs.append(failed(root, exc.path or root / "meta", exc.problem))
        except Exception as exc:  # noqa: BLE001 -- hostile metadata must fail its dataset alone, whatever it is
            specs.append(failed(root, root / "meta", f"unreadable metadata ({type(exc).__name__}: {exc})"))
    return make.make_all(specs)


def _dataset_specs(root: Path, name: str, platforms: Platforms) -> list[JobSpec]:
    info = read_info(root)
    entries = [(e, info.data_file(e["episode_index"])) for e in read_episodes(root)]
    described = [json.dumps(e, sort_keys=True) for e, _ in entries]
    _warn_once(root, info, platforms)
    return [
        JobSpec(
            parquet,
            episode_id(name, entry["episode_index"]),
            dict(dataset_root=str(root), episode_index=entry["episode_index"], episode_json=text),
        )
        for (entry, parquet), text in zip(entries, described)
    ]


def _warn_once(root: Path, info, platforms: Platforms) -> None:
    """What a user should know about a whole dataset, said once rather than per episode: a platform
    chosen by folder name, and wrist cameras the platform names that the dataset does not have."""
    try:
        platform = platforms.resolve(info.robot_type, root, info.video_keys())
        placed = camera_keys(platform, info.video_keys(), root / "meta" / "info.json")
    except IngestError:  # unknown platform, no front camera: every episode fails with the message
        return
    if platforms.by_robot_type(info.robot_type) is None:
        stated = (
            "no robot_type"
            if normalized(info.robot_type or "") in MISSING_ROBOT_TYPES
            else f"robot_type {info.robot_type!r}, which no platform names"
        )
        log.warning(
            "%s: meta/info.json has %s; platform %s chosen by the folder name's robot prefix "
            "(add the robot_type as an alias with --settings FILE to choose another)",
            root,
            stated,
            platform.name,
        )
    for role, candidates in platform.camera_candidates().items():
        if role not in placed:
            log.warning(
                "%s: platform %s names %s camera %s, which this dataset does not have: %s is not exported "
                "(its video features: %s)",
                root,
                platform.name,
                role,
                " or ".join(candidates),
                role,
                ", ".join(info.video_keys()) or "none",
            )


CONVERTER = Converter.declare(
    __name__,
    load_settings=load_platforms,
    plan=plan_jobs,
    planning_failure=DatasetLayoutError,
)
