"""EgoVerse (Zarr v3 episodes, one `<episode_hash>.zarr` group each) → workspace episodes.

`plan_jobs` finds the groups and names their episodes `egoverse/<episode_hash>`; `convert.convert`
turns one into an episode.
"""

from pathlib import Path

from core.workspace import Workspace, safe_native_id
from ingest.converter import Converter
from ingest.errors import InputNotFoundError
from ingest.egoverse.config import EgoverseConfig, load_config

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
        found += sorted(z for z in p.rglob("*.zarr") if (z / "zarr.json").exists() and not any(q.suffix == ".zarr" for q in z.parents))
    return sorted(set(found))


def plan_jobs(paths, workspace: Workspace, config: EgoverseConfig, *, force: bool = False):
    from ingest.egoverse.convert import EgoverseJob

    known = workspace.known_hashes()
    jobs = []
    for path in find_episodes(paths):
        eid = f"{SOURCE}/{safe_native_id(path.stem)}"
        jobs.append(EgoverseJob(input_path=str(path), episode_id=eid, workspace=workspace.location, config=config,
                                force=force, known_hash=known.get(eid)))
    return jobs


def _convert(job):
    from ingest.egoverse.convert import convert

    return convert(job)


CONVERTER = Converter(
    name=SOURCE,
    help="EgoVerse human episodes (Zarr v3 <episode_hash>.zarr groups)",
    description=(
        "Ingest EgoVerse episodes: every <episode_hash>.zarr group under each ROOT is one episode "
        "egoverse/<episode_hash>. Arrays are cut to attrs.total_frames; poses (xyz + wxyz on disk) become "
        "xyzw; 1e9-sentinel and all-zero rows are 'not tracked' and masked. State = left/right wrist (or "
        "palm, see --settings) and the head camera in the SLAM world frame, grippers masked; action = the "
        "next frame's poses. The JPEG frames are encoded once into media/egoverse/<episode>/front.mp4. "
        "annotation_v1 spans become subtasks (end exclusive, per the EgoVerse spec)."
    ),
    inputs_metavar="ROOT",
    inputs_help=".zarr groups, or folders holding them (searched recursively)",
    settings_file=Path(__file__).with_name("default_egoverse.toml"),
    settings_aliases=("--config",),
    load_settings=load_config,
    plan=plan_jobs,
    convert=_convert,
    nothing_found=lambda paths, config: f"no EgoVerse episodes (*.zarr groups) found under {' '.join(map(str, paths))}",
)
