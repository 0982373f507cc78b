"""EgoVerse (Zarr v3 episodes, one `<episode_hash>.zarr` group each) → workspace episodes.

`plan_jobs` finds the groups and names their episodes `egoverse/<episode_hash>`; `convert.convert`
turns one into an episode.
"""

from dataclasses import dataclass
from pathlib import Path

from core.workspace import Workspace, unique_native_ids
from ingest.converter import Converter, EpisodeJob, JobFactory
from ingest.egoverse.config import EgoverseConfig, load_config
from ingest.errors import InputNotFoundError

SOURCE = "egoverse"


def find_episodes(paths) -> list[Path]:
    """Every `*.zarr` group (a folder with zarr.json) at or under each path."""
    found: list[Path] = []
    for p in map(Path, paths):
        if not p.exists():
            raise InputNotFoundError(f"{p}: no such file or folder")
        if p.suffix == ".zarr" and (p / "zarr.json").exists():
            found.append(p)
            continue
        found += sorted(
            z
            for z in p.rglob("*.zarr")
            if (z / "zarr.json").exists() and not any(q.suffix == ".zarr" for q in z.parents)
        )
    return sorted(set(found))


@dataclass(frozen=True, kw_only=True)
class EgoverseJob(EpisodeJob):
    config: EgoverseConfig


def plan_jobs(paths, workspace: Workspace, config: EgoverseConfig, *, force: bool = False):
    make = JobFactory(EgoverseJob, workspace, force, config=config)
    paths = find_episodes(paths)
    # `<episode_hash>.zarr`; the same hash under two roots (dayA/, dayB/) gets its folder prefixed
    ids = unique_native_ids(paths, label=lambda p: p.stem, held=make.held(SOURCE))
    return [make(path, f"{SOURCE}/{ids[path]}") for path in paths]


CONVERTER = Converter.declare(
    __name__,
    load_settings=load_config,
    plan=plan_jobs,
)
