"""RoboCOIN (LeRobot v2.1 releases, one folder per robot and task) → workspace episodes.

`plan_jobs` finds every dataset folder (one holding `meta/info.json`) and makes one job per episode of
its `meta/episodes.jsonl`; `convert.convert` turns one into an episode. What a release cannot say
about its robot (camera roles, arms, pose columns) comes from `platforms.toml`, which a user extends
with `--settings FILE` (or `--platforms FILE`).
"""

import json
from pathlib import Path

from core.workspace import Workspace, safe_native_id, unique_native_ids
from ingest.converter import Converter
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


def plan_jobs(paths, workspace: Workspace, platforms: Platforms | None = None, *, force: bool = False):
    """One job per episode of every dataset under `paths` (`platforms`: the shipped table if None).

    A dataset whose meta files cannot be read becomes one job that fails with the reason, so it is
    recorded in failures.parquet while the other datasets are ingested.
    """
    from ingest.robocoin.convert import RobocoinJob

    platforms = platforms if platforms is not None else load_platforms()
    roots = find_datasets(paths)
    names = dataset_names(roots)
    known = workspace.known_hashes()
    jobs = []
    for root in roots:
        try:
            info = read_info(root)
            entries = [(e, info.data_file(e["episode_index"])) for e in read_episodes(root)]
        except IngestError as exc:
            jobs.append(
                RobocoinJob(
                    input_path=str(exc.path or root / "meta"),
                    episode_id=f"{SOURCE}/{names[root]}",
                    workspace=workspace.location,
                    dataset_root=str(root),
                    episode_index=-1,
                    episode_json="{}",
                    platforms=platforms,
                    planning_error=exc.problem,
                )
            )
            continue
        for entry, parquet in entries:
            eid = episode_id(names[root], entry["episode_index"])
            jobs.append(
                RobocoinJob(
                    input_path=str(parquet),
                    episode_id=eid,
                    workspace=workspace.location,
                    dataset_root=str(root),
                    episode_index=entry["episode_index"],
                    episode_json=json.dumps(entry, sort_keys=True),
                    platforms=platforms,
                    force=force,
                    known_hash=known.get(eid),
                )
            )
    return jobs


CONVERTER = Converter.declare(
    __name__,
    load_settings=load_platforms,
    plan=plan_jobs,
    planning_failure=DatasetLayoutError,
)
