"""The `activescale` command line."""

import argparse
import logging
import sys
from pathlib import Path

from activescale import __version__, exit_now
from activescale.executors import EXECUTORS, default_workers
from activescale.workspace import Workspace

EPILOG = """\
stages talk only through the workspace (default ./workspace, or $ACTIVESCALE_WORKSPACE):
  activescale ingest amp ./bags          ROS bags -> workspace (catalog, frame tables, mp4s)
  activescale ingest agibot ./agibot     AgiBot World release (folders or .tar shards) -> workspace
  activescale export lerobot             workspace -> export/<name>/ (LeRobot v3.0 shards + mixture.json)
"""


def _add_workspace(p: argparse.ArgumentParser) -> None:
    p.add_argument("--workspace", metavar="DIR", help="workspace folder (default ./workspace or $ACTIVESCALE_WORKSPACE)")


def _add_executor(p: argparse.ArgumentParser) -> None:
    p.add_argument("--workers", type=int, default=None, metavar="N", help=f"parallel episodes (default: cores = {default_workers()})")
    p.add_argument("--executor", choices=EXECUTORS, default="local", help="where episodes run (default local process pool)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="activescale",
        description="Egocentric human and robot recordings -> one Arrow schema -> sharded LeRobot datasets.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"activescale {__version__}")
    parser.add_argument("-v", "--verbose", action="store_true", help="log details")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    ingest = sub.add_parser("ingest", help="convert raw recordings into the workspace")
    ingest_sub = ingest.add_subparsers(dest="source", required=True, metavar="SOURCE")
    amp = ingest_sub.add_parser(
        "amp",
        help="AMP ROS bags (ROS 1 .bag, ROS 2 folders, .mcap, .db3)",
        description=(
            "Ingest AMP ROS bags: one bag (or rosbag2 folder) = one episode. Cameras are synchronised to the "
            "rig's fps grid and encoded once into media/amp/<episode>/<camera>.mp4; joints are interpolated, "
            "poses computed by Piper forward kinematics in F_U and stored as the 23-D state/action. "
            "Episodes already ingested from the same bytes are skipped unless --force."
        ),
    )
    amp.add_argument("paths", nargs="+", metavar="PATH", help="bag files, rosbag2 folders, or folders holding them (searched recursively)")
    _add_workspace(amp)
    amp.add_argument("--rig", metavar="FILE", help="rig TOML merged over the shipped default (see `activescale rig amp`)")
    amp.add_argument("--codec", choices=("av1", "h264"), default="av1", help="video codec (default av1, LeRobot's default; h264 encodes ~3x faster)")
    amp.add_argument("--task", help="instruction text stored for every episode of this run")
    amp.add_argument("--force", action="store_true", help="re-ingest episodes whose input did not change")
    _add_executor(amp)

    agibot = ingest_sub.add_parser(
        "agibot",
        help="AgiBot World Alpha/Beta releases (extracted folders or the Hub's .tar shards)",
        description=(
            "Ingest an AgiBot World release: task_info/, observations/, proprio_stats/, parameters/ (either "
            "parameters nesting), extracted or as the published .tar shards (members are read in place; names "
            "that are absolute or climb out with '..' are refused). Flange poses (xyzw) and the head camera's "
            "aligned extrinsics become the 23-D state; commands placed by their action/*/index arrays become the "
            "action, masked where never sent. head_color/hand_left_color/hand_right_color are copied (never "
            "re-encoded) as front/left_wrist/right_wrist; other streams are listed in the catalog. "
            "Simulation (DigitalWorld) files and episodes whose action is longer than their state are refused."
        ),
    )
    agibot.add_argument("paths", nargs="+", metavar="ROOT", help="release folder(s) or .tar shard(s)")
    _add_workspace(agibot)
    agibot.add_argument("--tasks", metavar="ID,...", help="only these task ids (comma separated)")
    agibot.add_argument("--config", metavar="FILE", help="TOML merged over the shipped defaults (see `activescale rig agibot`)")
    agibot.add_argument("--force", action="store_true", help="re-ingest episodes whose input did not change")
    _add_executor(agibot)

    egoverse = ingest_sub.add_parser(
        "egoverse",
        help="EgoVerse human episodes (Zarr v3 <episode_hash>.zarr groups)",
        description=(
            "Ingest EgoVerse episodes: every <episode_hash>.zarr group under each ROOT is one episode "
            "egoverse/<episode_hash>. Arrays are cut to attrs.total_frames; poses (xyz + wxyz on disk) become "
            "xyzw; 1e9-sentinel and all-zero rows are 'not tracked' and masked. State = left/right wrist (or "
            "palm, see --config) and the head camera in the SLAM world frame, grippers masked; action = the "
            "next frame's poses. The JPEG frames are encoded once into media/egoverse/<episode>/front.mp4. "
            "annotation_v1 spans become subtasks (end exclusive, per the EgoVerse spec)."
        ),
    )
    egoverse.add_argument("paths", nargs="+", metavar="ROOT", help=".zarr groups, or folders holding them (searched recursively)")
    _add_workspace(egoverse)
    egoverse.add_argument("--config", metavar="FILE", help="TOML merged over the shipped defaults (see `activescale rig egoverse`)")
    egoverse.add_argument("--force", action="store_true", help="re-ingest episodes whose input did not change")
    _add_executor(egoverse)

    robocoin = ingest_sub.add_parser(
        "robocoin",
        help="RoboCOIN releases (LeRobot v2.1 dataset folders, one per robot and task)",
        description=(
            "Ingest RoboCOIN datasets: every folder holding meta/info.json under each ROOT (searched recursively), "
            "one workspace episode per line of its meta/episodes.jsonl, id robocoin/<folder>-<episode:06d>. "
            "The unified end-effector poses (eef_sim_pose_*, xyz + extrinsic xyz Euler) become xyz + xyzw "
            "quaternions of the 23-D state/action, gripper_open_scale_* (1 = open) the gripper openings; the "
            "camera pose is masked (RoboCOIN has none), and so is an absent action column. Subtask and scene "
            "indices become spans and texts from annotations/*.jsonl. mp4s are copied without re-encoding "
            "(a codec LeRobot cannot decode is re-encoded once to AV1). Which video key is front/left_wrist/"
            "right_wrist and which arms exist comes from the robot_type's entry in the shipped "
            "ingest/robocoin/platforms.toml; add or override entries with --platforms FILE. "
            "Episodes already ingested from the same bytes are skipped unless --force."
        ),
    )
    robocoin.add_argument("paths", nargs="+", metavar="ROOT", help="dataset folders, or folders holding them")
    _add_workspace(robocoin)
    robocoin.add_argument(
        "--platforms", metavar="FILE", help="TOML with [platform.<robot_type>] tables, merged over the shipped platforms.toml"
    )
    robocoin.add_argument("--force", action="store_true", help="re-ingest episodes whose input did not change")
    _add_executor(robocoin)

    egolive = ingest_sub.add_parser(
        "egolive",
        help="EgoLive episode folders, read with the project's ASSUMED layout (ingest/egolive/layout.toml)",
        description=(
            "Ingest EgoLive episode folders (the layout's folder_glob, default episode_*, searched under each ROOT), "
            "id egolive/<folder>. EgoLive's on-disk format is NOT public: file names, keys, columns, quaternion "
            "order and frames come from the project's assumed layout, ingest/egolive/layout.toml "
            "(`activescale rig egolive` prints it); pass your edited copy with --layout FILE once the real "
            "release is known. 60 fps becomes 30 by taking every 2nd left-video frame (encoded once to AV1 as "
            "front; the right camera is listed in the catalog only); wrist and camera poses (world/SLAM frame, "
            "xyzw) are interpolated at those frames' times, masked where tracking dropped out; grippers masked; "
            "action = next frame. Episodes already ingested from the same bytes and layout are skipped unless --force."
        ),
    )
    egolive.add_argument("paths", nargs="+", metavar="ROOT", help="episode folders, or folders holding them")
    _add_workspace(egolive)
    egolive.add_argument("--layout", metavar="FILE", help="layout TOML merged over the shipped assumption (see `activescale rig egolive`)")
    egolive.add_argument("--force", action="store_true", help="re-ingest episodes whose input did not change")
    _add_executor(egolive)

    rig = sub.add_parser("rig", help="print the default rig file of a source, to copy and edit")
    rig.add_argument("source", choices=("amp", "agibot", "egoverse", "egolive"))

    export = sub.add_parser("export", help="write training datasets from the workspace")
    export_sub = export.add_subparsers(dest="format", required=True, metavar="FORMAT")
    lerobot = export_sub.add_parser(
        "lerobot",
        help="LeRobot v3.0 shards + mixture.json",
        description="Write export/<name>/: one LeRobot v3.0 dataset per shard (per source) and mixture.json. "
        "Workspace videos are stream-copied, never re-encoded.",
    )
    _add_workspace(lerobot)
    lerobot.add_argument("--out", default="export", metavar="DIR", help="export folder (default ./export)")
    lerobot.add_argument("--name", default="mixture", help="name of this export (default mixture)")
    lerobot.add_argument("--selection", metavar="NAME", help="export only what selections/NAME.parquet lists (written by `activescale curate`), clips included")
    lerobot.add_argument("--resize", metavar="HxW", help="re-encode every camera once to this size, e.g. 224x224 (default: stream copy)")
    lerobot.add_argument("--fps", type=int, metavar="F", help="export at F fps: every k-th frame of sources recorded at k*F fps (video re-encoded once; next-frame actions recomputed on the kept frames)")
    lerobot.add_argument("--concat-videos", action="store_true", help="re-mux each camera's episodes into ~200 MB files (LeRobot's default layout, fewer files for the Hub) instead of one linked file per episode")
    lerobot.add_argument("--shard-frames", type=int, default=None, metavar="N", help="frames per shard before a source is split (default 200000)")
    lerobot.add_argument("--no-progress", action="store_true", help="no progress bar")
    lerobot.add_argument(
        "--check",
        metavar="DIR",
        help="verify an existing export (a mixture folder or one shard) instead of writing: loads every shard in "
        "LeRobot, decodes sample frames, checks counts, timestamps, stats and the manifest; exit 1 on any mismatch",
    )
    return parser


def _ingest_amp(args) -> int:
    from ingest.amp import SOURCE, plan_jobs
    from ingest.amp.convert import ingest_episode
    from ingest.amp.rig import load_rig
    from ingest.runner import run_ingest

    ws = Workspace(args.workspace)
    rig = load_rig(args.rig)
    jobs = plan_jobs(args.paths, ws, rig, codec=args.codec, force=args.force, task=args.task)
    if not jobs:
        print(f"no bags found under {' '.join(args.paths)}", file=sys.stderr)
        return 1
    summary = run_ingest(SOURCE, ingest_episode, jobs, ws, workers=args.workers, executor=args.executor, progress=not args.no_progress)
    print(summary.report())
    if not summary.ok:
        print(f"failures recorded in {ws.failures_path}", file=sys.stderr)
    return 0 if summary.ok else 1


def _ingest_agibot(args) -> int:
    from ingest.agibot import SOURCE, plan_jobs
    from ingest.agibot.config import load_config
    from ingest.agibot.convert import ingest_episode
    from ingest.runner import run_ingest

    ws = Workspace(args.workspace)
    try:
        tasks = {int(t) for t in args.tasks.split(",") if t.strip()} if args.tasks else None
    except ValueError:
        print(f"activescale: error: --tasks must be comma-separated integers, got {args.tasks!r}", file=sys.stderr)
        return 2
    jobs = plan_jobs(args.paths, ws, load_config(args.config), tasks=tasks, force=args.force)
    if not jobs:
        print(f"no AgiBot episodes found under {' '.join(args.paths)}", file=sys.stderr)
        return 1
    summary = run_ingest(SOURCE, ingest_episode, jobs, ws, workers=args.workers, executor=args.executor, progress=not args.no_progress)
    print(summary.report())
    if not summary.ok:
        print(f"failures recorded in {ws.failures_path}", file=sys.stderr)
    return 0 if summary.ok else 1


def _ingest_egoverse(args) -> int:
    from ingest.egoverse import SOURCE, plan_jobs
    from ingest.egoverse.config import load_config
    from ingest.egoverse.convert import ingest_episode
    from ingest.runner import run_ingest

    ws = Workspace(args.workspace)
    jobs = plan_jobs(args.paths, ws, load_config(args.config), force=args.force)
    if not jobs:
        print(f"no EgoVerse episodes (*.zarr groups) found under {' '.join(args.paths)}", file=sys.stderr)
        return 1
    summary = run_ingest(SOURCE, ingest_episode, jobs, ws, workers=args.workers, executor=args.executor, progress=not args.no_progress)
    print(summary.report())
    if not summary.ok:
        print(f"failures recorded in {ws.failures_path}", file=sys.stderr)
    return 0 if summary.ok else 1


def _ingest_robocoin(args) -> int:
    from ingest.robocoin import SOURCE, plan_jobs
    from ingest.robocoin.convert import ingest_episode
    from ingest.runner import run_ingest

    ws = Workspace(args.workspace)
    jobs = plan_jobs(args.paths, ws, force=args.force, platforms_file=args.platforms)
    if not jobs:
        print(f"no RoboCOIN datasets (folders with meta/info.json) found under {' '.join(args.paths)}", file=sys.stderr)
        return 1
    summary = run_ingest(SOURCE, ingest_episode, jobs, ws, workers=args.workers, executor=args.executor, progress=not args.no_progress)
    print(summary.report())
    if not summary.ok:
        print(f"failures recorded in {ws.failures_path}", file=sys.stderr)
    return 0 if summary.ok else 1


def _ingest_egolive(args) -> int:
    from ingest.egolive import SOURCE, plan_jobs
    from ingest.egolive.convert import ingest_episode
    from ingest.egolive.layout import load_layout
    from ingest.runner import run_ingest

    ws = Workspace(args.workspace)
    layout = load_layout(args.layout)
    jobs = plan_jobs(args.paths, ws, layout, force=args.force)
    if not jobs:
        print(f"no EgoLive episode folders ({layout.folder_glob}) found under {' '.join(args.paths)}", file=sys.stderr)
        return 1
    summary = run_ingest(SOURCE, ingest_episode, jobs, ws, workers=args.workers, executor=args.executor, progress=not args.no_progress)
    print(summary.report())
    if not summary.ok:
        print(f"failures recorded in {ws.failures_path}", file=sys.stderr)
    return 0 if summary.ok else 1


def _export_lerobot(args) -> int:
    if args.check:
        from export.check import check_export

        report = check_export(Path(args.check))
        print(report.text())
        return 0 if report.ok else 1
    from export.lerobot import DEFAULT_SHARD_FRAMES, export_lerobot

    resize = None
    if args.resize:
        try:
            h, w = (int(v) for v in args.resize.lower().split("x"))
            assert h > 0 and w > 0 and h % 2 == 0 and w % 2 == 0
        except (ValueError, AssertionError):
            print(f"activescale: error: --resize wants HxW with even positive numbers (yuv420p), got {args.resize!r}", file=sys.stderr)
            return 2
        resize = (h, w)
    summary = export_lerobot(
        Workspace(args.workspace),
        Path(args.out),
        args.name,
        shard_frames=args.shard_frames or DEFAULT_SHARD_FRAMES,
        progress=not args.no_progress,
        selection=args.selection,
        resize=resize,
        fps=args.fps,
        concat_videos=args.concat_videos,
    )
    print(summary.report())
    return 0


def run() -> None:
    """The console script: `main`, then a clean exit (see `activescale.exit_now`)."""
    exit_now(main())


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    from export.lerobot import ExportError
    from ingest.errors import IngestError
    from activescale.workspace import WorkspaceError

    try:
        if args.command == "ingest" and args.source == "amp":
            return _ingest_amp(args)
        if args.command == "ingest" and args.source == "agibot":
            return _ingest_agibot(args)
        if args.command == "ingest" and args.source == "egoverse":
            return _ingest_egoverse(args)
        if args.command == "ingest" and args.source == "robocoin":
            return _ingest_robocoin(args)
        if args.command == "ingest" and args.source == "egolive":
            return _ingest_egolive(args)
        if args.command == "rig" and args.source == "egolive":
            from ingest.egolive.layout import default_layout_text

            print(default_layout_text(), end="")
            return 0
        if args.command == "rig" and args.source == "egoverse":
            from ingest.egoverse.config import default_config_text

            print(default_config_text(), end="")
            return 0
        if args.command == "rig" and args.source == "agibot":
            from ingest.agibot.config import default_config_text

            print(default_config_text(), end="")
            return 0
        if args.command == "rig":
            from ingest.amp.rig import default_rig_text

            print(default_rig_text(), end="")
            return 0
        if args.command == "export" and args.format == "lerobot":
            return _export_lerobot(args)
    except (IngestError, ExportError, WorkspaceError, FileNotFoundError) as exc:
        print(f"activescale: error: {exc}", file=sys.stderr)
        return 2
    raise AssertionError(f"unhandled command {args}")


if __name__ == "__main__":
    run()
