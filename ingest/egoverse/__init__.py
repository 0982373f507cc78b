"""EgoVerse (Zarr v3 episodes, one `<episode_hash>.zarr` group each) → workspace episodes.

`plan_jobs` finds the groups and names their episodes `egoverse/<episode_hash>`; `convert.convert`
turns one into an episode.
"""

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from core.workspace import Workspace
from ingest.converter import Converter, EpisodeJob, JobFactory
from ingest.egoverse.errors import UnsafePathError
from ingest.egoverse.settings import EgoverseConfig, load_config
from ingest.errors import InputNotFoundError

SOURCE = "egoverse"


def find_episodes(paths: Iterable[str | Path], refused: dict[Path, str] | None = None) -> list[Path]:
    """Every `*.zarr` group (a folder with zarr.json) at or under each path. A group that is a link to
    outside its ROOT is not read: it goes to `refused` (group -> why), if given."""
    found: list[Path] = []
    for p in map(Path, paths):
        if not p.exists():
            raise InputNotFoundError(f"{p}: no such file or folder")
        if p.suffix == ".zarr" and (p / "zarr.json").exists():
            found.append(p)
            continue
        base = p.resolve()
        for z in sorted(p.rglob("*.zarr")):
            if not (z / "zarr.json").exists() or any(q.suffix == ".zarr" for q in z.parents):
                continue
            if z.resolve().is_relative_to(base):
                found.append(z)
            elif refused is not None:
                refused[z] = f"{z} is a link to {z.resolve()}, outside {base}: not read (ingest it as a ROOT itself)"
    unique: dict[Path, Path] = {}  # a link inside ROOT to a group inside ROOT: the group, read once
    for z in sorted(set(found)):
        unique.setdefault(z.resolve(), z)
    return sorted(unique.values())


@dataclass(frozen=True, kw_only=True)
class EgoverseJob(EpisodeJob):
    config: EgoverseConfig


def plan_jobs(
    paths: Iterable[str | Path], workspace: Workspace, config: EgoverseConfig, *, force: bool = False
) -> list[EpisodeJob]:
    refused: dict[Path, str] = {}
    groups = find_episodes(paths, refused)
    # `<episode_hash>.zarr`; the same hash under two roots (dayA/, dayB/) gets its folder prefixed
    return JobFactory(EgoverseJob, workspace, force, config=config).jobs(SOURCE, groups, refused, lambda p: p.stem)


CONVERTER = Converter.declare(
    __name__,
    load_settings=load_config,
    plan=plan_jobs,
    planning_failure=UnsafePathError,
)
