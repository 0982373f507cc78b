"""Project Aria recordings (a `.vrs` and its MPS outputs) → workspace episodes.

`plan_jobs` finds every `.vrs` under the inputs and names its episode `aria/<folder>` (the recording
folder's name; `<folder>-<stem>` where a folder holds several `.vrs`); `convert.convert` turns one
into an episode. Nothing here imports projectaria_tools: planning stays cheap.
"""

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from core.workspace import Workspace
from ingest.aria.errors import UnsafePathError
from ingest.aria.settings import AriaConfig, load_config
from ingest.converter import Converter, EpisodeJob, JobFactory
from ingest.errors import InputNotFoundError

SOURCE = "aria"


@dataclass(frozen=True, kw_only=True)
class AriaJob(EpisodeJob):
    config: AriaConfig
    root: str  # the ROOT the recording was found under: every file it reads must resolve inside it
    mps_folder: str  # where its MPS outputs are searched (the recording folder, or mps_<stem>_vrs/)


def find_recordings(paths: Iterable[str | Path], refused: dict[Path, str]) -> dict[Path, Path]:
    """Every `.vrs` file at or under each path → the ROOT it was found under. One that is a link to
    outside its ROOT is not read: it goes to `refused` (file -> why)."""
    found: dict[Path, Path] = {}
    for p in map(Path, paths):
        if not p.exists():
            raise InputNotFoundError(f"{p}: no such file or folder")
        root = p.parent if p.is_file() else p
        candidates = [p] if p.is_file() else sorted(p.rglob("*.vrs"))
        for vrs in (c for c in candidates if c.suffix == ".vrs" and c.is_file()):
            if not vrs.resolve().is_relative_to(root.resolve()):
                refused[vrs] = f"{vrs} is a link to {vrs.resolve()}, outside {root.resolve()}: not read"
            found.setdefault(vrs, root)
    return found


def mps_folder(vrs: Path) -> Path:
    """Where a recording's MPS outputs are: `mps_<stem>_vrs/` (MPS's own folder name) where it exists,
    else the recording folder."""
    own = vrs.parent / f"mps_{vrs.stem}_vrs"
    return own if own.is_dir() else vrs.parent


def _label(vrs: Path) -> str:
    shared = sum(1 for _ in vrs.parent.glob("*.vrs")) > 1
    return f"{vrs.parent.name}-{vrs.stem}" if shared else vrs.parent.name


def plan_jobs(
    paths: Iterable[str | Path], workspace: Workspace, config: AriaConfig, *, force: bool = False
) -> list[EpisodeJob]:
    refused: dict[Path, str] = {}
    recordings = find_recordings(paths, refused)
    make = JobFactory(AriaJob, workspace, force, config=config)
    ids = make.native_ids(SOURCE, recordings, label=_label)
    return [
        make(
            vrs,
            f"{SOURCE}/{ids[vrs]}",
            root=str(recordings[vrs]),
            mps_folder=str(mps_folder(vrs)),
            planning_error=refused.get(vrs),
        )
        for vrs in sorted(ids)
    ]


CONVERTER = Converter.declare(
    __name__,
    load_settings=load_config,
    plan=plan_jobs,
    planning_failure=UnsafePathError,
)
