"""RoboCOIN (LeRobot v2.1 releases, one folder per robot and task) → workspace episodes.

`plan_jobs` finds every dataset folder (one holding `meta/info.json`) and makes one job per episode of
its `meta/episodes.jsonl`; `convert.convert` turns one into an episode. What a release cannot say
about its robot (camera roles, arms, pose columns) comes from `platforms.toml`, which a user extends
with `--settings FILE` (or `--platforms FILE`).
"""

import json
from dataclasses import dataclass
from pathlib import Path

from core.workspace import Workspace, safe_native_id, unique_native_ids
from ingest.converter import Converter, EpisodeJob, JobFactory
from ingest.errors import IngestError
from ingest.robocoin.dataset import find_datasets, read_episodes, read_info
from ingest.robocoin.errors import DatasetLayoutError
from ingest.robocoin.platforms import Platforms, load_platforms

SOURCE = "robocoin"
NATIVE_ID_MAX = 200  # core.workspace's limit on the part after "robocoin/"


def dataset_names(roots: list[Path]) -> dict[Path, str]:
    """Folder name of each dataset; folders that share a name get parent folders prefixed until unique."""
    return unique_native_ids(roots)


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


def plan_jobs(paths, workspace: Workspace, platforms: Platforms | None = None, *, force: bool = False):
    """One job per episode of every dataset under `paths` (`platforms`: the shipped table if None).

    A dataset whose meta files cannot be read becomes one job that fails with the reason, so it is
    recorded in failures.parquet while the other datasets are ingested.
    """
    platforms = platforms if platforms is not None else load_platforms()
    roots = find_datasets(paths)
    names = dataset_names(roots)
    make = JobFactory(RobocoinJob, workspace, force, platforms=platforms)
    jobs = []
    for root in roots:
        try:
            info = read_info(root)
            entries = [(e, info.data_file(e["episode_index"])) for e in read_episodes(root)]
        except IngestError as exc:  # the whole dataset: one job that fails with the reason
            where = exc.path or root / "meta"
            jobs.append(
                make(
                    where,
                    f"{SOURCE}/{names[root]}",
                    dataset_root=str(root),
                    episode_index=-1,
                    episode_json="{}",
                    planning_error=exc.problem,
                )
            )
            continue
        for entry, parquet in entries:
            index = entry["episode_index"]
            jobs.append(
                make(
                    parquet,
                    episode_id(names[root], index),
                    dataset_root=str(root),
                    episode_index=index,
                    episode_json=json.dumps(entry, sort_keys=True),
                )
            )
    return jobs


CONVERTER = Converter.declare(
    __name__,
    load_settings=load_platforms,
    plan=plan_jobs,
    planning_failure=DatasetLayoutError,
)
