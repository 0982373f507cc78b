"""EgoLive (JD.com egocentric human recordings) → workspace episodes, one per episode folder.

EgoLive's on-disk format is NOT public (reference/ego_formats.md §2.3). The layout this converter
reads — folder pattern, file names, keys, columns, quaternion order, frames — is THE PROJECT'S
ASSUMPTION, held in one data file, `ingest/egolive/settings.toml`, which a user overrides with
`--settings FILE` once the real release is in hand (`activescale settings egolive`
prints it).

`plan_jobs` finds the episode folders (the layout's `folder_glob`, searched recursively under each
root) and names them `egolive/<folder name>`; `convert.convert` turns one into an episode.
"""

from collections.abc import Iterable
from dataclasses import dataclass
from fnmatch import fnmatch
from pathlib import Path

from core.paths import PathEscapeError, resolved_inside
from core.workspace import Workspace
from ingest.converter import Converter, EpisodeJob, JobFactory
from ingest.egolive.errors import UnsafePathError
from ingest.egolive.settings import Layout, load_layout
from ingest.errors import InputNotFoundError

SOURCE = "egolive"


def find_episode_folders(
    paths: Iterable[str | Path], layout: Layout, refused: dict[Path, str] | None = None
) -> list[Path]:
    """Folders matching the layout's pattern: each root itself if it matches, else under it. A folder
    that is a link to outside its ROOT is not read: it goes to `refused` (folder -> why), if given."""
    found: dict[Path, Path] = {}
    for root in map(Path, paths):
        if not root.is_dir():
            raise InputNotFoundError(f"{root}: no such folder")
        candidates = [root] if fnmatch(root.name, layout.folder_glob) else sorted(root.rglob(layout.folder_glob))
        for folder in candidates:
            if not folder.is_dir():
                continue
            try:
                resolved_inside(root, folder, "episode folder")
            except PathEscapeError as exc:
                if refused is not None:
                    refused[folder] = f"{exc}; it is not read (ingest its target as a ROOT of its own)"
                continue
            found.setdefault(folder.resolve(), folder)
    return sorted(found.values())


@dataclass(frozen=True, kw_only=True)
class EgoliveJob(EpisodeJob):
    layout: Layout


def plan_jobs(
    paths: Iterable[str | Path], workspace: Workspace, layout: Layout, *, force: bool = False
) -> list[EpisodeJob]:
    refused: dict[Path, str] = {}
    folders = find_episode_folders(paths, layout, refused)
    return JobFactory(EgoliveJob, workspace, force, layout=layout).jobs(SOURCE, folders, refused)


CONVERTER = Converter.declare(
    __name__,
    load_settings=load_layout,
    plan=plan_jobs,
    planning_failure=UnsafePathError,
)
