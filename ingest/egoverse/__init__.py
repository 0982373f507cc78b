"""EgoVerse (Zarr v3 episodes, one `<episode_hash>.zarr` group each) → workspace episodes.

`plan_jobs` finds the groups and names their episodes `egoverse/<episode_hash>`; `ingest_episode`
(in `convert`) is the stage.
"""

from pathlib import Path

from core.workspace import Workspace, safe_native_id
from ingest.egoverse.config import EgoverseConfig

SOURCE = "egoverse"


def find_episodes(paths) -> list[Path]:
    """Every `*.zarr` group (a folder with zarr.json) at or under each path."""
    found: list[Path] = []
    for p in map(Path, paths):
        if not p.exists():
            raise FileNotFoundError(f"{p}: no such file or folder")
        if p.suffix == ".zarr" and (p / "zarr.json").exists():
            found.append(p)
            continue
        found += sorted(z for z in p.rglob("*.zarr") if (z / "zarr.json").exists() and not any(q.suffix == ".zarr" for q in z.parents))
    return sorted(set(found))


def plan_jobs(paths, workspace: Workspace, config: EgoverseConfig, *, force: bool = False):
    from ingest.egoverse.convert import EgoverseJob

    known = workspace.known_hashes()
    jobs = []
    for path in find_episodes(paths):
        eid = f"{SOURCE}/{safe_native_id(path.stem)}"
        jobs.append(EgoverseJob(str(path), eid, workspace.location, config, force, known.get(eid)))
    return jobs
