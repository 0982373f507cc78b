"""AMP (three-arm active-perception robot) ROS bags → workspace episodes.

`plan_jobs` finds the bags and names their episodes; `ingest_episode` (in `convert`) is the stage.
"""

from pathlib import Path

from activescale.workspace import Workspace, safe_native_id
from ingest.amp.bag import find_bags
from ingest.amp.rig import Rig

SOURCE = "amp"


def episode_ids(bags: list[Path]) -> dict[Path, str]:
    """`amp/<bag name>`; bags that share a name get their parent folders prefixed until unique."""
    def name(path: Path, depth: int) -> str:
        stem = path.name if path.is_dir() else path.stem
        parents = [p.name for p in path.parents][:depth][::-1]
        return safe_native_id("-".join([*parents, stem]))

    ids: dict[Path, str] = {}
    depth = {b: 0 for b in bags}
    while True:
        names = {b: name(b, depth[b]) for b in bags}
        clashes = {n for n in names.values() if list(names.values()).count(n) > 1}
        if not clashes or all(depth[b] > len(b.parents) for b in bags if names[b] in clashes):
            break
        for b in bags:
            if names[b] in clashes:
                depth[b] += 1
    for b in bags:
        ids[b] = f"{SOURCE}/{names[b]}"
    return ids


def plan_jobs(paths, workspace: Workspace, rig: Rig, *, codec: str, force: bool, task: str | None):
    from ingest.amp.convert import AmpJob

    bags = find_bags(paths)
    known = workspace.known_hashes()
    return [
        AmpJob(
            input_path=str(bag),
            episode_id=eid,
            workspace=str(workspace.root),
            rig=rig,
            codec=codec,
            force=force,
            known_hash=known.get(eid),
            task=task,
        )
        for bag, eid in episode_ids(bags).items()
    ]
