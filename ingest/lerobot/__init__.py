"""LeRobot datasets (codebase v2.0, v2.1, v3.0) → workspace episodes, joint space through forward kinematics.

`plan_jobs` finds every dataset folder (one holding `meta/info.json`) and makes one job per episode
(v2.x: of meta/episodes.jsonl; v3.0: of the meta/episodes parquet rows); `convert.convert` turns one
into an episode. What a dataset cannot say about its robot (URDF, tool frame, joint of each index,
units, gripper, camera roles) comes from `settings.toml`, keyed by robot_type, which a user extends
with `--settings FILE`. A dataset whose robot is unknown, or has no URDF, fails alone saying how to add it.
"""

import json
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from core.workspace import Workspace, safe_native_id, unique_native_ids
from ingest.converter import Converter, EpisodeJob, JobFactory, JobSpec
from ingest.errors import IngestError
from ingest.lerobot.dataset import find_datasets, read_episodes, read_info
from ingest.lerobot.errors import DatasetLayoutError
from ingest.lerobot.settings import Robots, load_robots

SOURCE = "lerobot"
NATIVE_ID_MAX = 200


@dataclass(frozen=True, kw_only=True)
class LerobotJob(EpisodeJob):
    """`input_path`: the episode's parquet (v2.x) or the data file holding its rows (v3.0)."""

    dataset_root: str
    episode_json: str  # the dataset.Episode, as JSON
    robots: Robots


def episode_id(dataset_name: str, episode_index: int) -> str:
    suffix = f"-{episode_index:06d}"
    return f"{SOURCE}/{safe_native_id(dataset_name[: NATIVE_ID_MAX - len(suffix)] + suffix)}"


def plan_jobs(
    paths: Iterable[str | Path], workspace: Workspace, robots: Robots | None = None, *, force: bool = False
) -> list[EpisodeJob]:
    """One job per episode of every dataset under `paths`; a dataset whose metadata cannot be read is one
    job that fails with the reason (the other datasets are ingested)."""
    robots = robots if robots is not None else load_robots()
    refused: dict[Path, str] = {}
    roots = find_datasets(paths, refused)
    make = JobFactory(LerobotJob, workspace, force, robots=robots)
    names = unique_native_ids([*roots, *refused], held=make.held_datasets(SOURCE))

    def failed(root: Path, where, problem: str) -> JobSpec:
        fields = {"dataset_root": str(root), "episode_json": "{}", "planning_error": problem}
        return JobSpec(where, f"{SOURCE}/{names[root]}", fields)

    specs = [failed(link, link, why) for link, why in sorted(refused.items())]
    for root in roots:
        try:
            info = read_info(root)
            for episode in read_episodes(info):
                text = json.dumps(episode.described(), sort_keys=True)
                fields = {"dataset_root": str(root), "episode_json": text}
                specs.append(JobSpec(episode.data_file, episode_id(names[root], episode.index), fields))
        except IngestError as exc:
            specs.append(failed(root, exc.path or root / "meta", exc.problem))
        except Exception as exc:  # noqa: BLE001 -- hostile metadata must fail its dataset alone, whatever it is
            specs.append(failed(root, root / "meta", f"unreadable metadata ({type(exc).__name__}: {exc})"))
    return make.make_all(specs)


CONVERTER = Converter.declare(__name__, load_settings=load_robots, plan=plan_jobs, planning_failure=DatasetLayoutError)
