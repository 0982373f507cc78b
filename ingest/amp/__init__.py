"""AMP (three-arm active-perception robot) ROS bags → workspace episodes.

`plan_jobs` finds the bags and names their episodes; `ingest_episode` (in `convert`) is the stage.
"""

from pathlib import Path

from core.workspace import Workspace, unique_native_ids
from ingest.amp.bag import find_bags
from ingest.amp.rig import Rig

SOURCE = "amp"


def episode_ids(bags: list[Path]) -> dict[Path, str]:
    """`amp/<bag name>`; bags that share a name get their parent folders prefixed until unique."""
    names = unique_native_ids(bags, label=lambda b: b.name if b.is_dir() else b.stem)
    return {b: f"{SOURCE}/{names[b]}" for b in bags}


def plan_jobs(paths, workspace: Workspace, rig: Rig, *, codec: str, force: bool, task: str | None):
    from ingest.amp.convert import AmpJob

    bags = find_bags(paths)
    known = workspace.known_hashes()
    return [
        AmpJob(
            input_path=str(bag),
            episode_id=eid,
            workspace=workspace.location,
            rig=rig,
            codec=codec,
            force=force,
            known_hash=known.get(eid),
            task=task,
        )
        for bag, eid in episode_ids(bags).items()
    ]
