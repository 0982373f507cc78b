"""EgoLive (JD.com egocentric human recordings) → workspace episodes, one per episode folder.

EgoLive's on-disk format is NOT public (reference/ego_formats.md §2.3). The layout this converter
reads — folder pattern, file names, keys, columns, quaternion order, frames — is THE PROJECT'S
ASSUMPTION, held in one data file, `ingest/egolive/layout.toml`, which a user overrides with
`--settings FILE` (or `--layout FILE`) once the real release is in hand (`activescale settings egolive`
prints it).

`plan_jobs` finds the episode folders (the layout's `folder_glob`, searched recursively under each
root) and names them `egolive/<folder name>`; `convert.convert` turns one into an episode.
"""

from fnmatch import fnmatch
from pathlib import Path

from core.workspace import Workspace, unique_native_ids
from ingest.converter import Converter
from ingest.egolive.layout import Layout, load_layout
from ingest.errors import InputNotFoundError

SOURCE = "egolive"


def find_episode_folders(paths, layout: Layout) -> list[Path]:
    """Folders matching the layout's pattern: each root itself if it matches, else under it."""
    found: dict[Path, Path] = {}
    for root in map(Path, paths):
        if not root.is_dir():
            raise InputNotFoundError(f"{root}: no such folder")
        candidates = [root] if fnmatch(root.name, layout.folder_glob) else sorted(root.rglob(layout.folder_glob))
        for folder in candidates:
            if folder.is_dir():
                found.setdefault(folder.resolve(), folder)
    return sorted(found.values())


def native_ids(folders: list[Path]) -> dict[Path, str]:
    """Folder name as the id; folders sharing a name get parent names prefixed until unique."""
    return unique_native_ids(folders)


def plan_jobs(paths, workspace: Workspace, layout: Layout, *, force: bool = False):
    from ingest.egolive.convert import EgoliveJob

    folders = find_episode_folders(paths, layout)
    ids = native_ids(folders)
    known = workspace.known_hashes()
    jobs = []
    for folder in folders:
        episode_id = f"{SOURCE}/{ids[folder]}"
        jobs.append(
            EgoliveJob(
                input_path=str(folder),
                episode_id=episode_id,
                workspace=workspace.location,
                layout=layout,
                force=force,
                known_hash=known.get(episode_id),
            )
        )
    return jobs


CONVERTER = Converter.declare(
    __name__,
    load_settings=load_layout,
    plan=plan_jobs,
)
