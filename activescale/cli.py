"""The `activescale` command line."""

import argparse
import logging
import sys
from pathlib import Path

from activescale import __version__, exit_now
from activescale.executors import EXECUTORS, ExecutorError, default_workers
from core.workspace import Workspace

EPILOG = """\
stages talk only through the workspace (default ./workspace, or $ACTIVESCALE_WORKSPACE):
  activescale ingest amp ./bags          ROS bags -> workspace (catalog, frame tables, mp4s)
  activescale ingest agibot ./agibot     AgiBot World release (folders or .tar shards) -> workspace
  activescale curate --filter indoor-household   tag, filter, rank clips -> selections/<name>.parquet
  activescale export lerobot             workspace -> export/<name>/ (LeRobot v3.0 shards + mixture.json)
  activescale view <episode>             one episode as a Rerun recording (.rrd)
  activescale train --mixture export/<name>/mixture.json   the bundled policy on an export
"""


def _add_workspace(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--workspace",
        metavar="DIR|URI",
        help="workspace folder or fsspec URI (file://, s3://bucket/ws with s3fs installed, memory:// with --workers 1; "
        "default ./workspace or $ACTIVESCALE_WORKSPACE)",
    )


def _add_executor(p: argparse.ArgumentParser, workers_default: str | None = None) -> None:
    default = workers_default or f"cores = {default_workers()}"
    p.add_argument("--workers", type=int, default=None, metavar="N", help=f"parallel episodes (default: {default})")
    p.add_argument("--executor", choices=EXECUTORS, default="local", help="where episodes run: local (default) is a process pool; ray makes every episode a Ray task (pip install 'activescale[ray]')")
    p.add_argument(
        "--ray-address",
        metavar="ADDR",
        help="with --executor ray: the cluster to run on, 'auto' (the cluster this machine belongs to) or ray://HOST:10001; "
        "omitted, a local Ray instance with --workers CPUs is started and stopped again. Cluster nodes need activescale "
        "installed and must see the input and workspace paths (absolute paths on a shared filesystem, or a workspace URI)",
    )

    def size(text: str) -> int:
        from activescale.executors import parse_memory

        try:
            return parse_memory(text)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    p.add_argument("--ray-task-memory", type=size, default=None, metavar="SIZE", help="with --executor ray: memory declared per episode task, e.g. 4GiB (default 2GiB)")

    def cpus(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = 0.0
        if not value > 0:
            raise argparse.ArgumentTypeError(f"CPUs must be a positive number, got {text!r}")
        return value

    p.add_argument("--ray-task-cpus", type=cpus, default=None, metavar="N", help="with --executor ray: CPUs declared per episode task (default 1)")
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

    curate = sub.add_parser(
        "curate",
        help="tag, filter and rank clips of the workspace into selections/<name>.parquet",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=(
            "Choose the clips to train on. A clip is a run of valid camera poses at least one training window\n"
            "long (human; a lost track makes two clips) or a whole robot episode with actions.\n\n"
            "Each episode carries scene tags (indoor, outdoor, household, kitchen, retail, ...) and activity tags\n"
            "(manipulation, navigation, ...) derived at ingest from its scene/task/subtask text by the lexicon\n"
            "(core/lexicon.toml; text it cannot place goes to a local all-MiniLM-L6-v2 compared with tag\n"
            "descriptions), each with its reason, and quality figures per episode and clip. Catalogs from before\n"
            "curation, or tagged with another lexicon, are brought up to date first.\n\n"
            "--filter PRESET (curation/presets.toml; repeat to require several) and --where SQL drop clips. Kept\n"
            "clips get a priority in [0, 1]: the similarity of their task/subtask text to the nearest downstream\n"
            "task (default: the paper's Bag, Drawer, Table, Pot, Box). Writes selections/NAME.parquet (for\n"
            "`activescale export lerobot --selection NAME`) and prints what was kept and dropped, per source and\n"
            "reason, and the top tags. Exit 1 when nothing is kept (no selection is written then)."
        ),
        epilog=(
            "examples:\n"
            "  activescale curate --filter indoor-household\n"
            "  activescale curate --filter indoor-household --where \"source = 'egoverse' AND duration_s > 10\"\n"
            "  activescale curate --filter valid --where \"array_contains(scene_tags, 'kitchen')\" --name kitchen\n"
            "  activescale curate --filter indoor-household --prioritize \"open the drawer and take out the cup\" --report hh.html\n"
            "--where columns: every catalog column (source, embodiment, duration_s, task, scene_text, scene_tags,\n"
            "activity_tags, wrist_coverage, has_task_text, ...) and per clip clip_start, clip_end, clip_frames,\n"
            "clip_duration_s, clip_camera_valid_fraction, clip_max_camera_position_jump_m,\n"
            "clip_max_camera_rotation_jump_rad, clip_wrist_coverage, clip_action_coverage, clip_has_subtask_text."
        ),
    )
    _add_workspace(curate)
    curate.add_argument("--filter", dest="filters", action="append", default=[], metavar="PRESET", help="keep clips that pass this preset (repeatable: all must pass); see --list-presets")
    curate.add_argument("--where", metavar="SQL", help="keep clips where this Polars SQL predicate over catalog and clip columns holds")
    ranking = curate.add_mutually_exclusive_group()
    ranking.add_argument("--prioritize", action="append", metavar="TEXT", help="downstream task description to rank clips by (repeatable; default: the paper's five task families)")
    ranking.add_argument("--prioritize-file", metavar="FILE", help="task descriptions, one per line ('Name: description'), or TOML [downstream.<name>] description = ...")
    ranking.add_argument("--no-priority", action="store_true", help="do not rank (priority 1 for every clip; loads no model)")
    curate.add_argument("--name", help="selection name (default: the filters joined by '+', else 'curated')")
    curate.add_argument("--report", metavar="FILE.html", help="also write the report with histograms as one self-contained HTML file")
    curate.add_argument("--retag", action="store_true", help="re-derive every episode's tags (else only where the lexicon changed)")
    curate.add_argument("--recompute-quality", action="store_true", help="recompute quality figures and clips from the frame tables (else only where missing)")
    curate.add_argument("--lexicon", action="append", default=[], metavar="FILE", help="lexicon TOML merged over core/lexicon.toml (re-tags the catalog with it)")
    curate.add_argument("--presets", action="append", default=[], metavar="FILE", help="presets TOML merged over curation/presets.toml")
    curate.add_argument("--list-presets", action="store_true", help="print the presets and downstream tasks, and exit")

    view = sub.add_parser(
        "view",
        help="inspect one episode (workspace or export) in Rerun",
        description=(
            "Log one episode as a Rerun recording (recording id = episode id; timelines frame and time): each camera "
            "as its mp4 with frame references (no re-decoding), the front camera as a pinhole moving with its pose in "
            "the episode's reference frame, end effectors / wrists with trajectories and grippers, base (v, w), all "
            "23 state and action dimensions as named series (masked values not drawn), task and subtasks as text. "
            "Default: save an .rrd in views/ beside the workspace (or export) folder and print how to open it. "
            "--export DIR --shard NAME --episode N views an exported LeRobot episode instead; --window T adds the "
            "training window at frame t as the trainer sees it (history frames, anchor, action chunk; human "
            "sources re-anchored in the anchor camera frame)."
        ),
    )
    view.add_argument("episode_id", nargs="?", metavar="EPISODE_ID", help="workspace episode id <source>/<id> (the episode_id column of catalog/episodes.parquet)")
    _add_workspace(view)
    view.add_argument("--export", metavar="DIR", help="an export folder (export/<name>, holding mixture.json) or one shard folder")
    view.add_argument("--shard", metavar="NAME", help="shard folder inside --export, e.g. amp-0000")
    view.add_argument("--episode", type=int, metavar="N", help="episode_index inside the shard")
    view.add_argument("--window", type=int, metavar="T", help="also show the training window at frame T")
    view.add_argument("--save", metavar="FILE.rrd", help="where to write the recording (default views/... beside the workspace or export)")
    view.add_argument("--spawn", action="store_true", help="stream into a native Rerun viewer instead of a file (needs a display)")
    view.add_argument("--serve", action="store_true", help="write the .rrd, then serve it over gRPC on 127.0.0.1 only until Ctrl-C")
    view.add_argument("--port", type=int, default=9876, help="port for --serve (default 9876)")
    view.add_argument("--list", action="store_true", help="list the episodes of the workspace (or of --export DIR) and exit")

    train = sub.add_parser(
        "train",
        help="train the bundled camera-token policy on an exported mixture",
        description=(
            "Train the small camera-token policy (trainer/) on a mixture.json: shards read with LeRobot and the manifest's "
            "window (front history t-48, t-32, t-16, t; 50-step action chunk), human windows re-anchored, state/action "
            "normalized per source, masked dimensions and padding left out of every loss. "
            "--preset mid co-trains human and robot shards 1:1 with L = L_subtask^H + 0.2 L_flow^H + L_flow^R + 0.2 L_cam; "
            "--preset post trains on the AMP shards only with L = L_flow + 0.2 L_cam (--init CKPT starts from a mid run). "
            "The FAST token objective is not implemented. Writes OUT/checkpoints/step-N.pt every --save-every steps and "
            "at the end, OUT/metrics.jsonl (one line per step), OUT/loss_curve.png; --resume continues a run exactly."
        ),
    )
    train.add_argument("--mixture", required=True, metavar="FILE", help="mixture.json (or its folder) written by `activescale export lerobot`")
    train.add_argument("--preset", required=True, choices=("mid", "post"), help="mid: human+robot co-training 1:1; post: AMP shards only")
    train.add_argument("--steps", type=int, required=True, metavar="N", help="optimisation steps in total (a resumed run stops at N too)")
    train.add_argument("--batch-size", type=int, default=8, metavar="B", help="samples per step (default 8)")
    train.add_argument("--device", choices=("cpu", "cuda"), default="cpu", help="where the model runs (default cpu)")
    train.add_argument("--out", required=True, metavar="DIR", help="run folder: checkpoints/, metrics.jsonl, loss_curve.png, config.json")
    train.add_argument("--init", metavar="CKPT", help="start from this checkpoint's weights and architecture (e.g. post-training from a mid run)")
    train.add_argument("--resume", nargs="?", const="latest", metavar="CKPT", help="continue from CKPT, or (no value) from the newest checkpoint in --out; the run keeps its saved options but --steps/--device/--workers")
    train.add_argument("--lr", type=float, default=3e-4, help="peak AdamW learning rate (default 3e-4; warm-up, then cosine to 10%%)")
    train.add_argument("--seed", type=int, default=0, help="seed of the initialisation, batches and flow noise (default 0)")
    train.add_argument("--norm", choices=("quantile", "mean_std"), default="quantile", help="state/action normalization from the manifest's per-source stats (default quantile: q01/q99 to -1/+1)")
    train.add_argument("--save-every", type=int, default=500, metavar="N", help="checkpoint every N steps (default 500) and at the end")
    train.add_argument("--workers", type=int, default=2, metavar="N", help="data-loading processes (default 2; 0 loads in the main process)")
    train.add_argument("--threads", type=int, metavar="N", help="torch CPU threads (default torch's; 1 is fastest for the tiny default model)")
    train.add_argument("--dim", type=int, default=64, help="token width (default 64)")
    train.add_argument("--depth", type=int, default=2, help="prefix transformer layers (default 2)")
    train.add_argument("--expert-depth", type=int, default=2, help="action-expert layers (default 2)")
    train.add_argument("--heads", type=int, default=4, help="attention heads (default 4)")
    train.add_argument("--image-size", type=int, default=32, help="every view is resized to this square size (default 32)")
    train.add_argument("--patch-size", type=int, default=8, help="image patch size (default 8: 16 tokens per view at 32x32)")
    train.add_argument("--no-progress", action="store_true", help="no progress bar")

    infer = sub.add_parser(
        "infer",
        help="predict an action chunk with a trained checkpoint and report action-generation throughput",
        description=(
            "Build the training sample of one frame of an exported episode, generate a 50-step action chunk (flow matching, "
            "Euler steps from noise), de-normalize it with the source's statistics and put it in the source's frame (robot "
            "frame; human chunks mapped back from the anchor camera frame to the recording's world frame). Then time "
            "repeated generations on the device: actions/s = chunk length x chunks / seconds (the paper's throughput metric)."
        ),
    )
    infer.add_argument("--checkpoint", required=True, metavar="CKPT", help="a checkpoint file, or a run folder (its newest checkpoint)")
    infer.add_argument("--mixture", required=True, metavar="FILE", help="mixture.json (or its folder) holding the episode")
    infer.add_argument("--episode", required=True, metavar="EPISODE_ID", help="episode id as in the manifest's episode_ids, e.g. amp/<name>")
    infer.add_argument("--frame", type=int, metavar="T", help="frame of the episode (default: the first with a full history, 48)")
    infer.add_argument("--device", choices=("cpu", "cuda"), default="cpu", help="where to run and time the model (default cpu)")
    infer.add_argument("--flow-steps", type=int, default=10, metavar="N", help="Euler integration steps (default 10)")
    infer.add_argument("--repeats", type=int, default=20, metavar="N", help="timed generations after 2 warm-up ones (default 20)")
    infer.add_argument("--seed", type=int, default=0, help="seed of the initial noise (default 0)")
    infer.add_argument("--threads", type=int, metavar="N", help="torch CPU threads (default torch's)")
    infer.add_argument("--out", metavar="FILE.json", help="also write the chunk, recorded chunk and timing as JSON")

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
    lerobot.add_argument("--out", default="export", metavar="DIR|URI", help="export folder or fsspec URI like --workspace (default ./export)")
    lerobot.add_argument("--name", default="mixture", help="name of this export (default mixture)")
    lerobot.add_argument("--selection", metavar="NAME", help="export only what selections/NAME.parquet lists (written by `activescale curate`), clips included")
    lerobot.add_argument("--resize", metavar="HxW", help="re-encode every camera once to this size, e.g. 224x224 (default: stream copy)")
    lerobot.add_argument("--fps", type=int, metavar="F", help="export at F fps: every k-th frame of sources recorded at k*F fps (video re-encoded once; next-frame actions recomputed on the kept frames)")
    lerobot.add_argument("--concat-videos", action="store_true", help="re-mux each camera's episodes into ~200 MB files (LeRobot's default layout, fewer files for the Hub) instead of one linked file per episode")
    lerobot.add_argument("--shard-frames", type=int, default=None, metavar="N", help="frames per shard before a source is split (default 200000)")
    # each episode's piece is a task; one writer per shard merges them
    _add_executor(lerobot, f"1, in this process, when nothing is re-encoded; cores = {default_workers()} with --resize, --fps or --selection")
    lerobot.add_argument(
        "--check",
        metavar="DIR",
        help="verify an existing export (a mixture folder or one shard) instead of writing: loads every shard in "
        "LeRobot, decodes sample frames, checks counts, timestamps, stats and the manifest; exit 1 on any mismatch",
    )
    return parser


def _executor_options(args) -> dict | None:
    """`executors.run` keyword arguments from the executor flags; None (after an error message) when
    Ray flags come without `--executor ray`."""
    from activescale.executors import RayOptions

    ray_flags = [f for f, v in (("--ray-address", args.ray_address), ("--ray-task-memory", args.ray_task_memory), ("--ray-task-cpus", args.ray_task_cpus)) if v is not None]
    if ray_flags and args.executor != "ray":
        print(f"activescale: error: {', '.join(ray_flags)} go with --executor ray", file=sys.stderr)
        return None
    if args.executor != "ray":
        return {}
    given = {"address": args.ray_address, "task_memory": args.ray_task_memory, "task_cpus": args.ray_task_cpus}
    return {"ray_options": RayOptions(**{k: v for k, v in given.items() if v is not None})}


def _run_ingest(source: str, stage, jobs: list, ws: Workspace, args) -> int:
    """Run a converter's jobs with the executor options and report; exit 1 when any episode failed."""
    from ingest.runner import run_ingest

    options = _executor_options(args)
    if options is None:
        return 2
    # an ExecutorError (no ray, a task that fits no node) ends in main's handler: exit 2
    summary = run_ingest(source, stage, jobs, ws, workers=args.workers, executor=args.executor, progress=not args.no_progress, **options)
    print(summary.report())
    if not summary.ok:
        print(f"failures recorded in {ws.failures_path}", file=sys.stderr)
    return 0 if summary.ok else 1


def _ingest_amp(args) -> int:
    from ingest.amp import SOURCE, plan_jobs
    from ingest.amp.convert import ingest_episode
    from ingest.amp.rig import load_rig
    ws = Workspace(args.workspace)
    rig = load_rig(args.rig)
    jobs = plan_jobs(args.paths, ws, rig, codec=args.codec, force=args.force, task=args.task)
    if not jobs:
        print(f"no bags found under {' '.join(args.paths)}", file=sys.stderr)
        return 1
    return _run_ingest(SOURCE, ingest_episode, jobs, ws, args)


def _ingest_agibot(args) -> int:
    from ingest.agibot import SOURCE, plan_jobs
    from ingest.agibot.config import load_config
    from ingest.agibot.convert import ingest_episode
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
    return _run_ingest(SOURCE, ingest_episode, jobs, ws, args)


def _ingest_egoverse(args) -> int:
    from ingest.egoverse import SOURCE, plan_jobs
    from ingest.egoverse.config import load_config
    from ingest.egoverse.convert import ingest_episode
    ws = Workspace(args.workspace)
    jobs = plan_jobs(args.paths, ws, load_config(args.config), force=args.force)
    if not jobs:
        print(f"no EgoVerse episodes (*.zarr groups) found under {' '.join(args.paths)}", file=sys.stderr)
        return 1
    return _run_ingest(SOURCE, ingest_episode, jobs, ws, args)


def _ingest_robocoin(args) -> int:
    from ingest.robocoin import SOURCE, plan_jobs
    from ingest.robocoin.convert import ingest_episode
    ws = Workspace(args.workspace)
    jobs = plan_jobs(args.paths, ws, force=args.force, platforms_file=args.platforms)
    if not jobs:
        print(f"no RoboCOIN datasets (folders with meta/info.json) found under {' '.join(args.paths)}", file=sys.stderr)
        return 1
    return _run_ingest(SOURCE, ingest_episode, jobs, ws, args)


def _ingest_egolive(args) -> int:
    from ingest.egolive import SOURCE, plan_jobs
    from ingest.egolive.convert import ingest_episode
    from ingest.egolive.layout import load_layout
    ws = Workspace(args.workspace)
    layout = load_layout(args.layout)
    jobs = plan_jobs(args.paths, ws, layout, force=args.force)
    if not jobs:
        print(f"no EgoLive episode folders ({layout.folder_glob}) found under {' '.join(args.paths)}", file=sys.stderr)
        return 1
    return _run_ingest(SOURCE, ingest_episode, jobs, ws, args)


def _curate(args) -> int:
    from curation.report import html_report, text_report
    from curation.select import CurationError, curate, load_presets, read_task_descriptions

    try:
        if args.list_presets:
            presets = load_presets(args.presets)
            print("\n".join(p.describe() for p in presets.presets.values()))
            print("downstream tasks (default --prioritize):")
            print("\n".join(f"    {name}: {text}" for name, text in presets.downstream.items()))
            return 0
        tasks = None
        if args.prioritize:
            tasks = {text if len(text) <= 40 else text[:39] + "…": text for text in args.prioritize}
        elif args.prioritize_file:
            tasks = read_task_descriptions(args.prioritize_file)
        result = curate(
            Workspace(args.workspace),
            filters=args.filters,
            where=args.where,
            tasks=tasks,
            prioritize_clips=not args.no_priority,
            name=args.name,
            retag=args.retag,  # a --lexicon other than the catalog's re-tags by itself
            recompute_quality=args.recompute_quality,
            lexicon_files=args.lexicon,
            preset_files=args.presets,
        )
    except CurationError as exc:
        print(f"activescale: error: {exc}", file=sys.stderr)
        return 2
    print(text_report(result))
    if args.report:
        from core.workspace import atomic_write_text

        atomic_write_text(html_report(result), Path(args.report))
        print(f"report: {args.report}")
    return 0 if result.path is not None else 1


def _export_lerobot(args) -> int:
    if args.check:
        from export.check import check_export

        report = check_export(Path(args.check))
        print(report.text())
        return 0 if report.ok else 1
    from export.lerobot import DEFAULT_SHARD_FRAMES, export_lerobot

    options = _executor_options(args)
    if options is None:
        return 2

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
        args.out,
        args.name,
        shard_frames=args.shard_frames or DEFAULT_SHARD_FRAMES,
        progress=not args.no_progress,
        selection=args.selection,
        resize=resize,
        fps=args.fps,
        concat_videos=args.concat_videos,
        executor=args.executor,
        workers=args.workers,
        executor_options=options,
    )
    print(summary.report())
    return 0 if summary.ok else 1


def _view(args) -> int:
    from viewer import (
        ViewError,
        default_rrd_path,
        list_export,
        list_workspace,
        load_exported_episode,
        load_workspace_episode,
        serve_recording,
        serve_url,
        spawn_viewer,
        write_recording,
    )

    def usage(message: str) -> int:
        print(f"activescale view: error: {message}", file=sys.stderr)
        return 2

    if args.list:
        print(list_export(args.export) if args.export else list_workspace(Workspace(args.workspace)))
        return 0
    if args.spawn and (args.save or args.serve):
        return usage("--spawn streams to a viewer; it does not combine with --save or --serve")
    try:
        if args.export:
            if args.episode_id:
                return usage("give either EPISODE_ID (workspace) or --export DIR --shard NAME --episode N, not both")
            if args.episode is None:
                return usage("--export needs --episode N (the episode_index inside the shard)")
            episode = load_exported_episode(args.export, args.shard, args.episode)
            default = default_rrd_path(export=Path(args.export), shard=args.shard, episode_index=args.episode, window=args.window)
        else:
            if not args.episode_id:
                return usage("name an episode: activescale view EPISODE_ID [--workspace DIR], or --export DIR --shard NAME --episode N")
            if args.shard or args.episode is not None:
                return usage("--shard and --episode go with --export DIR")
            ws = Workspace(args.workspace)
            episode = load_workspace_episode(ws, args.episode_id)
            default = default_rrd_path(workspace=ws, episode_id=args.episode_id, window=args.window)
        if args.spawn:
            spawn_viewer(episode, window=args.window)
            print(f"streamed {episode.recording_id} ({episode.frames} frames) to a new Rerun viewer")
            return 0
        path = write_recording(episode, Path(args.save) if args.save else default, window=args.window)
    except ViewError as exc:
        return usage(str(exc))
    print(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB): recording {episode.recording_id}, {episode.frames} frames")
    if args.serve:
        print(f"serving on {serve_url(args.port)} (loopback only); open it with:  rerun {serve_url(args.port)}   (Ctrl-C stops)", flush=True)
        return serve_recording(path, args.port)
    print(f"open it with:  rerun {path}")
    return 0


def _train(args) -> int:
    from trainer.data import TrainerError
    from trainer.model import ModelConfig
    from trainer.train import TrainOptions, train

    for flag, value in (("--steps", args.steps), ("--batch-size", args.batch_size), ("--save-every", args.save_every)):
        if value < 1:
            print(f"activescale: error: {flag} must be at least 1, got {value}", file=sys.stderr)
            return 2
    try:
        model = ModelConfig(dim=args.dim, depth=args.depth, expert_depth=args.expert_depth, heads=args.heads, image_size=args.image_size, patch_size=args.patch_size)
    except ValueError as exc:
        print(f"activescale: error: {exc}", file=sys.stderr)
        return 2
    options = TrainOptions(
        mixture=args.mixture, preset=args.preset, steps=args.steps, batch_size=args.batch_size, lr=args.lr, seed=args.seed, norm=args.norm,
        save_every=args.save_every, workers=args.workers, device=args.device, threads=args.threads, init=args.init, model=model,
    )
    try:
        result = train(options, args.out, resume=args.resume, progress=not args.no_progress)
    except TrainerError as exc:
        print(f"activescale: error: {exc}", file=sys.stderr)
        return 2
    print(f"trained --preset {args.preset} to step {result.step}: " + ", ".join(f"{k} {v:.4f}" for k, v in result.losses.items()))
    print(f"  checkpoint {result.checkpoint}\n  metrics    {result.metrics}\n  loss curve {result.loss_curve}")
    return 0


def _infer(args) -> int:
    import json

    import torch

    from trainer.data import TrainerError
    from trainer.infer import infer

    if args.threads:
        torch.set_num_threads(args.threads)
    if args.flow_steps < 1 or args.repeats < 1:
        print("activescale: error: --flow-steps and --repeats must be at least 1", file=sys.stderr)
        return 2
    try:
        r = infer(args.checkpoint, args.mixture, args.episode, frame=args.frame, device=args.device, flow_steps=args.flow_steps, repeats=args.repeats, seed=args.seed)
    except TrainerError as exc:
        print(f"activescale: error: {exc}", file=sys.stderr)
        return 2
    print(f"checkpoint {r['checkpoint']} (step {r['checkpoint_step']}, preset {r['preset']})")
    print(f"episode {r['episode']} in {r['shard']} ({r['source']}, {r['group']}), frame {r['frame']} of {r['episode_frames']} at {r['fps']} fps")
    print(f"action chunk {len(r['action'])} x {len(r['names'])}, de-normalized, in {r['reference_frame']}")
    for k in (0, len(r["action"]) - 1):
        print(f"  a[t+{k}]: " + " ".join(f"{r['names'][d]}={r['action'][k][d]:+.3f}" for d in r["supervised_dims"]))
    if r["mean_abs_error"] is not None:
        print(f"  mean |predicted - recorded| over supervised entries: {r['mean_abs_error']:.4f}")
    print(
        f"action generation: {r['actions_per_second']:.1f} actions/s on {r['device']} "
        f"({r['chunks_timed']} chunks of {len(r['action'])} in {r['seconds']:.3f} s, {r['chunk_latency_ms']:.1f} ms per chunk, "
        f"{r['flow_steps']} flow steps, batch 1)"
    )
    if args.out:
        Path(args.out).write_text(json.dumps(r, indent=1))
        print(f"wrote {args.out}")
    return 0


def run() -> None:
    """The console script: `main`, then a clean exit (see `activescale.exit_now`)."""
    exit_now(main())


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    from export.lerobot import ExportError
    from ingest.errors import IngestError
    from core.storage import StorageError
    from core.workspace import WorkspaceError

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
        if args.command == "train":
            return _train(args)
        if args.command == "infer":
            return _infer(args)
        if args.command == "curate":
            return _curate(args)
        if args.command == "export" and args.format == "lerobot":
            return _export_lerobot(args)
        if args.command == "view":
            return _view(args)
    except (IngestError, ExportError, WorkspaceError, StorageError, ExecutorError, FileNotFoundError) as exc:
        print(f"activescale: error: {exc}", file=sys.stderr)
        return 2
    raise AssertionError(f"unhandled command {args}")


if __name__ == "__main__":
    run()
