"""AMP (three-arm active-perception robot) ROS bags → workspace episodes.

`plan_jobs` finds the bags and names their episodes; `convert.convert` turns one into an episode.
"""

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from core.workspace import Workspace
from ingest.amp.bag import find_bags
from ingest.amp.errors import BagReadError
from ingest.amp.settings import Rig
from ingest.converter import Converter, EpisodeJob, JobFactory, Option

SOURCE = "amp"


def _label(bag: Path) -> str:
    return bag.name if bag.is_dir() else bag.stem


@dataclass(frozen=True, kw_only=True)
class AmpJob(EpisodeJob):
    rig: Rig
    codec: str = "av1"
    task: str | None = None


def plan_jobs(
    paths: Iterable[str | Path],
    workspace: Workspace,
    rig: Rig,
    *,
    codec: str = "av1",
    force: bool = False,
    task: str | None = None,
) -> list[EpisodeJob]:
    """One job per bag found under `paths`; nothing is read but the folder listings. Ids are
    `amp/<bag name>` (see core.workspace.unique_native_ids): bags that share a name get their parent
    folders prefixed; names that still meet (`x y.bag`, `x_y.mcap`) a hash of their own."""
    make = JobFactory(AmpJob, workspace, force, rig=rig, codec=codec, task=task)
    names = make.native_ids(SOURCE, find_bags(paths), label=_label)
    return [make(bag, f"{SOURCE}/{native}") for bag, native in names.items()]


def _load_rig(path: str | Path | None) -> Rig:
    from ingest.amp.settings import load_rig

    return load_rig(path)


CONVERTER = Converter.declare(
    __name__,
    load_settings=_load_rig,
    plan=plan_jobs,
    options=(
        Option(
            "--codec",
            "video codec (default av1, LeRobot's default; h264 encodes ~3x faster)",
            {"choices": ("av1", "h264"), "default": "av1"},
        ),
        Option("--task", "instruction text stored for every episode of this run"),
    ),
    video_error=BagReadError,
    episodes_in_flight=2,  # pass 1 of the next bag (Python) runs while this one's encoders finish
)
