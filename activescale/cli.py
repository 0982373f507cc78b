"""The `activescale` command line."""

import argparse
import logging
import os
import sys
from functools import partial
from pathlib import Path

from activescale import __version__, exit_now
from activescale.executors import EXECUTORS, default_workers
from activescale.terminal import INTERRUPTED, environment_error, error_line, interrupted_line, say
from core.errors import ActivescaleError
from core.outputs import checked_output, write_output_text
from core.text import printable_logging
from core.workspace import Workspace
from ingest import SOURCES
from ingest.converter import converter
from trainer.config import FLOW_STEPS, INFER_REPEATS, LOADERS, PRECISIONS
from trainer.config import ModelConfig as _M
from trainer.config import TrainOptions as _T
from transforms.normalize import MODES as NORM_MODES


class UsageError(ActivescaleError):
    """A wrong argument or option: exit status 2, like argparse's own errors."""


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


def positive_int(text: str) -> int:
    """argparse type: an integer ≥ 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def _add_executor(p: argparse.ArgumentParser, workers_default: str | None = None) -> None:
    default = workers_default or f"cores = {default_workers()}"
    p.add_argument(
        "--workers", type=positive_int, default=None, metavar="N", help=f"parallel episodes (default: {default})"
    )
    p.add_argument(
        "--executor",
        choices=EXECUTORS,
        default="local",
        help="where episodes run: local (default) is a process pool; ray makes every episode a Ray task "
        "(pip install 'activescale[ray]')",
    )
    p.add_argument(
        "--ray-address",
        metavar="ADDR",
        help="with --executor ray: the cluster to run on, 'auto' (the cluster this machine belongs to) or "
        "ray://HOST:10001; omitted, a local Ray instance with --workers CPUs is started and stopped again. Cluster "
        "nodes need activescale installed and must see the input and workspace paths (absolute paths on a shared "
        "filesystem, or a workspace URI)",
    )

    def size(text: str) -> int:
        from activescale.executors import parse_memory

        try:
            return parse_memory(text)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    p.add_argument(
        "--ray-task-memory",
        type=size,
        default=None,
        metavar="SIZE",
        help="with --executor ray: memory declared per episode task, e.g. 4GiB (default 2GiB)",
    )

    def cpus(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = 0.0
        if not value > 0:
            raise argparse.ArgumentTypeError(f"CPUs must be a positive number, got {text!r}")
        return value

    p.add_argument(
        "--ray-task-cpus",
        type=cpus,
        default=None,
        metavar="N",
        help="with --executor ray: CPUs declared per episode task (default 1)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _add_ingest(sub, common: argparse.ArgumentParser) -> None:
    """`activescale ingest SOURCE` for every registered converter (ingest.SOURCES)."""
    ingest = sub.add_parser("ingest", help="convert raw recordings into the workspace")
    ingest_sub = ingest.add_subparsers(dest="source", required=True, metavar="SOURCE")
    for name in SOURCES:
        spec = converter(name)
        p = ingest_sub.add_parser(name, parents=[common], help=spec.help, description=spec.description)
        p.add_argument("paths", nargs="+", metavar=spec.inputs_metavar, help=spec.inputs_help)
        _add_workspace(p)
        former = ", ".join(spec.settings_aliases)
        p.add_argument(
            "--settings",
            *spec.settings_aliases,
            dest="settings",
            metavar="FILE",
            help=f"TOML merged over the shipped {spec.settings_file.name} (see `activescale settings {name}`; "
            f"{former} is the former name of this flag)",
        )
        for option in spec.options:
            p.add_argument(option.flag, help=option.help, **option.kwargs)
        p.add_argument("--force", action="store_true", help="re-ingest episodes whose input did not change")
        k = spec.episodes_in_flight
        _add_executor(
            p,
            None
            if k == 1
            else f"one per {k} cores = {_ingest_workers(spec)}; one worker runs {k} episodes side by side on threads",
        )


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="activescale",
        description="Egocentric human and robot recordings -> one Arrow schema -> sharded LeRobot datasets.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"activescale {__version__}")
    parser.add_argument("-v", "--verbose", action="store_true", help="log details")
    # -v also after the subcommand (SUPPRESS: a subcommand without it keeps the top-level value)
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("-v", "--verbose", action="store_true", default=argparse.SUPPRESS, help="log details")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    _add_ingest(sub, common)
    curate = sub.add_parser(
        "curate",
        parents=[common],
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
            '  activescale curate --filter indoor-household --prioritize "open the drawer and take out the cup" '
            "--report hh.html\n"
            "--where columns: every catalog column (source, embodiment, duration_s, task, scene_text, scene_tags,\n"
            "activity_tags, wrist_coverage, has_task_text, ...) and per clip clip_start, clip_end, clip_frames,\n"
            "clip_duration_s, clip_camera_valid_fraction, clip_max_camera_position_jump_m,\n"
            "clip_max_camera_rotation_jump_rad, clip_wrist_coverage, clip_action_coverage, clip_has_subtask_text."
        ),
    )
    _add_workspace(curate)
    curate.add_argument(
        "--filter",
        dest="filters",
        action="append",
        default=[],
        metavar="PRESET",
        help="keep clips that pass this preset (repeatable: all must pass); see --list-presets",
    )
    curate.add_argument(
        "--where", metavar="SQL", help="keep clips where this Polars SQL predicate over catalog and clip columns holds"
    )
    ranking = curate.add_mutually_exclusive_group()
    ranking.add_argument(
        "--prioritize",
        action="append",
        metavar="TEXT",
        help="downstream task description to rank clips by (repeatable; default: the paper's five task families)",
    )
    ranking.add_argument(
        "--prioritize-file",
        metavar="FILE",
        help="task descriptions, one per line ('Name: description'), or TOML [downstream.<name>] description = ...",
    )
    ranking.add_argument(
        "--no-priority", action="store_true", help="do not rank (priority 1 for every clip; loads no model)"
    )
    curate.add_argument("--name", help="selection name (default: the filters joined by '+', else 'curated')")
    curate.add_argument(
        "--report", metavar="FILE.html", help="also write the report with histograms as one self-contained HTML file"
    )
    curate.add_argument(
        "--retag", action="store_true", help="re-derive every episode's tags (else only where the lexicon changed)"
    )
    curate.add_argument(
        "--recompute-quality",
        action="store_true",
        help="recompute quality figures and clips from the frame tables (else only where missing)",
    )
    curate.add_argument(
        "--lexicon",
        action="append",
        default=[],
        metavar="FILE",
        help="lexicon TOML merged over core/lexicon.toml (re-tags the catalog with it)",
    )
    curate.add_argument(
        "--presets", action="append", default=[], metavar="FILE", help="presets TOML merged over curation/presets.toml"
    )
    curate.add_argument("--list-presets", action="store_true", help="print the presets and downstream tasks, and exit")

    view = sub.add_parser(
        "view",
        parents=[common],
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
    view.add_argument(
        "episode_id",
        nargs="?",
        metavar="EPISODE_ID",
        help="workspace episode id <source>/<id> (the episode_id column of catalog/episodes.parquet)",
    )
    _add_workspace(view)
    view.add_argument(
        "--export", metavar="DIR", help="an export folder (export/<name>, holding mixture.json) or one shard folder"
    )
    view.add_argument("--shard", metavar="NAME", help="shard folder inside --export, e.g. amp-0000")
    view.add_argument("--episode", type=int, metavar="N", help="episode_index inside the shard")
    view.add_argument("--window", type=int, metavar="T", help="also show the training window at frame T")
    view.add_argument(
        "--save",
        metavar="FILE.rrd",
        help="where to write the recording (default views/... beside the workspace or export)",
    )
    view.add_argument(
        "--spawn", action="store_true", help="stream into a native Rerun viewer instead of a file (needs a display)"
    )
    view.add_argument(
        "--serve", action="store_true", help="write the .rrd, then serve it over gRPC on 127.0.0.1 only until Ctrl-C"
    )
    view.add_argument("--port", type=int, default=9876, help="port for --serve (default 9876)")
    view.add_argument(
        "--list", action="store_true", help="list the episodes of the workspace (or of --export DIR) and exit"
    )

    train = sub.add_parser(
        "train",
        parents=[common],
        help="train the bundled camera-token policy on an exported mixture",
        description=(
            "Train the small camera-token policy (trainer/) on a mixture.json: shards read with LeRobot and the "
            "manifest's window (front history t-48, t-32, t-16, t; 50-step action chunk), human windows re-anchored, "
            "state/action normalized per source, masked dimensions and padding left out of every loss. "
            "--preset mid co-trains human and robot shards 1:1 with "
            "L = L_subtask^H + 0.2 L_flow^H + L_flow^R + 0.2 L_cam; "
            "--preset post trains on the AMP shards only with L = L_flow + 0.2 L_cam "
            "(--init CKPT starts from a mid run). "
            "The FAST token objective is not implemented. Writes OUT/checkpoints/step-N.pt every --save-every steps "
            "and at the end, OUT/metrics.jsonl (one line per step), OUT/loss_curve.png; "
            "--resume continues a run exactly."
        ),
    )
    train.add_argument(
        "--mixture",
        required=True,
        metavar="FILE",
        help="mixture.json (or its folder) written by `activescale export lerobot`",
    )
    train.add_argument(
        "--preset",
        required=True,
        choices=("mid", "post"),
        help="mid: human+robot co-training 1:1; post: AMP shards only",
    )
    train.add_argument(
        "--steps",
        type=positive_int,
        required=True,
        metavar="N",
        help="optimisation steps in total (a resumed run stops at N too)",
    )
    train.add_argument(
        "--batch-size",
        type=positive_int,
        metavar="B",
        help=f"samples per micro-batch on each rank, split human:robot by the group weights (default {_T.batch_size})",
    )
    train.add_argument(
        "--accumulate",
        type=positive_int,
        metavar="N",
        help="micro-batches whose gradients are averaged into one optimizer step (default "
        f"{_T.accumulate}); the step's batch is B x N x ranks",
    )
    train.add_argument(
        "--device", choices=("cpu", "cuda"), default=_T.device, help=f"where the model runs (default {_T.device})"
    )
    train.add_argument(
        "--precision",
        choices=PRECISIONS,
        help="auto (default): bf16 autocast on CUDA, fp32 on CPU; fp32; bf16 (autocast on either device)",
    )
    train.add_argument(
        "--out",
        required=True,
        metavar="DIR",
        help="run folder: checkpoints/, metrics.jsonl, loss_curve.png, config.json",
    )
    train.add_argument(
        "--init",
        metavar="CKPT",
        help="start from this checkpoint's weights and architecture (e.g. post-training from a mid run)",
    )
    train.add_argument(
        "--resume",
        nargs="?",
        const="latest",
        metavar="CKPT",
        help="continue from CKPT, or (no value) from the newest checkpoint in --out, with its own settings: a flag "
        "that differs from them is refused (but --steps/--device/--workers/--threads/--loader/--save-every); "
        "a larger --steps goes on past the schedule's end at its final rate",
    )
    train.add_argument(
        "--lr",
        type=float,
        help=f"peak AdamW learning rate (default {_T.lr:g}; warm-up, then cosine to 10%%)",
    )
    train.add_argument(
        "--seed",
        type=int,
        help=f"seed of the initialisation, batches and flow noise (default {_T.seed})",
    )
    train.add_argument(
        "--norm",
        choices=NORM_MODES,
        help="state/action normalization from the manifest's per-source stats (default quantile: q01/q99 to -1/+1)",
    )
    train.add_argument(
        "--save-every",
        type=positive_int,
        default=_T.save_every,
        metavar="N",
        help=f"checkpoint every N steps (default {_T.save_every}) and at the end",
    )
    train.add_argument(
        "--workers",
        type=int,
        default=_T.workers,
        metavar="N",
        help=f"data-loading processes per rank (default {_T.workers}; 0 loads in the main process)",
    )
    train.add_argument(
        "--loader",
        choices=LOADERS,
        default=_T.loader,
        help="how shards are read: fast (default; each requested frame decoded once, frame tables as arrays) or "
        "lerobot (LeRobot's own LeRobotDataset, the reference; several times the CPU per sample)",
    )
    train.add_argument(
        "--threads",
        type=int,
        metavar="N",
        help="torch CPU threads (default torch's; 1 is fastest for the tiny default model)",
    )
    train.add_argument(
        "--priority-weighting",
        choices=("on", "off"),
        help="on (default): where the mixture carries curate's clip_priority, draw a shard's clips in proportion to "
        "priority x frames (the shard's share and the human:robot split unchanged); off: frames uniformly",
    )
    train.add_argument("--dim", type=int, help=f"token width (default {_M.dim})")
    train.add_argument("--depth", type=int, help=f"prefix transformer layers (default {_M.depth})")
    train.add_argument("--expert-depth", type=int, help=f"action-expert layers (default {_M.expert_depth})")
    train.add_argument("--heads", type=int, help=f"attention heads (default {_M.heads})")
    train.add_argument(
        "--image-size",
        type=int,
        help=f"every view is resized to this square size (default {_M.image_size})",
    )
    train.add_argument(
        "--patch-size",
        type=int,
        help=f"image patch size (default {_M.patch_size}: {_M().patches} tokens per view at "
        f"{_M.image_size}x{_M.image_size})",
    )
    train.add_argument("--no-progress", action="store_true", help="no progress bar")

    infer = sub.add_parser(
        "infer",
        parents=[common],
        help="predict an action chunk with a trained checkpoint and report action-generation throughput",
        description=(
            "Build the training sample of one frame of an exported episode, generate a 50-step action chunk "
            "(flow matching, Euler steps from noise), de-normalize it with the source's statistics and put it in the "
            "source's frame (robot frame; human chunks mapped back from the anchor camera frame to the recording's "
            "world frame). Then time repeated generations on the device: actions/s = chunk length x chunks / seconds "
            "(the paper's throughput metric)."
        ),
    )
    infer.add_argument(
        "--checkpoint", required=True, metavar="CKPT", help="a checkpoint file, or a run folder (its newest checkpoint)"
    )
    infer.add_argument(
        "--mixture", required=True, metavar="FILE", help="mixture.json (or its folder) holding the episode"
    )
    infer.add_argument(
        "--episode",
        required=True,
        metavar="EPISODE_ID",
        help="episode id as in the manifest's episode_ids, e.g. amp/<name>",
    )
    infer.add_argument(
        "--frame", type=int, metavar="T", help="frame of the episode (default: the first with a full history, 48)"
    )
    infer.add_argument(
        "--device", choices=("cpu", "cuda"), default="cpu", help="where to run and time the model (default cpu)"
    )
    infer.add_argument(
        "--flow-steps",
        type=int,
        default=FLOW_STEPS,
        metavar="N",
        help=f"Euler integration steps (default {FLOW_STEPS})",
    )
    infer.add_argument(
        "--repeats",
        type=int,
        default=INFER_REPEATS,
        metavar="N",
        help=f"timed generations after 2 warm-up ones (default {INFER_REPEATS})",
    )
    infer.add_argument("--seed", type=int, default=0, help="seed of the initial noise (default 0)")
    infer.add_argument(
        "--subtask",
        metavar="TEXT",
        help="condition the chunk on this subtask instead of the one the model predicts (printed either way)",
    )
    infer.add_argument("--threads", type=int, metavar="N", help="torch CPU threads (default torch's)")
    infer.add_argument("--out", metavar="FILE.json", help="also write the chunk, recorded chunk and timing as JSON")

    settings = sub.add_parser(
        "settings",
        aliases=["rig"],
        parents=[common],
        help="print a source's shipped settings file (rig, config, platforms or layout), to copy and edit",
        description="Print the shipped settings of SOURCE. Pass an edited copy (only what differs) to "
        "`activescale ingest SOURCE --settings FILE`: it is merged over the shipped file (core.settings).",
    )
    settings.add_argument("source", choices=SOURCES, metavar="SOURCE", help=f"one of {', '.join(SOURCES)}")

    export = sub.add_parser("export", help="write training datasets from the workspace")
    export_sub = export.add_subparsers(dest="format", required=True, metavar="FORMAT")
    lerobot = export_sub.add_parser(
        "lerobot",
        parents=[common],
        help="LeRobot v3.0 shards + mixture.json",
        description="Write export/<name>/: one LeRobot v3.0 dataset per shard and mixture.json. A shard holds "
        "one source's episodes of one fps and camera layout (roles and sizes), so mixed robots and vendors "
        "export with no flags. Workspace videos are stream-copied, never re-encoded, unless --resize, --fps "
        "or a clip of --selection asks for it.",
    )
    _add_workspace(lerobot)
    lerobot.add_argument(
        "--out",
        default="export",
        metavar="DIR|URI",
        help="export folder or fsspec URI like --workspace (default ./export)",
    )
    lerobot.add_argument("--name", default="mixture", help="name of this export (default mixture)")
    lerobot.add_argument(
        "--selection",
        metavar="NAME",
        help="export only what selections/NAME.parquet lists (written by `activescale curate`), clips included",
    )
    lerobot.add_argument(
        "--resize", metavar="HxW", help="re-encode every camera once to this size, e.g. 224x224 (default: stream copy)"
    )
    lerobot.add_argument(
        "--fps",
        type=int,
        metavar="F",
        help="export at F fps: every k-th frame of sources recorded at k*F fps (video re-encoded once; "
        "next-frame actions recomputed on the kept frames)",
    )
    lerobot.add_argument(
        "--concat-videos",
        action="store_true",
        help="re-mux each camera's episodes into ~200 MB files (LeRobot's default layout, fewer files for the Hub) "
        "instead of one linked file per episode",
    )
    lerobot.add_argument(
        "--videos",
        choices=("link", "copy"),
        default="link",
        help="videos used as they are: hard links to the workspace's media, made read-only (mode 0444, the "
        "workspace's file too: one inode), or writable copies (reflinks where the filesystem has them) (default link)",
    )
    lerobot.add_argument(
        "--shard-frames",
        type=positive_int,
        default=None,
        metavar="N",
        help="frames per shard before a source is split (default 200000)",
    )
    # each episode's piece is a task; one writer per shard merges them
    _add_executor(
        lerobot,
        f"1, in this process, when nothing is re-encoded; cores = {default_workers()} "
        "with --resize, --fps or --selection",
    )
    lerobot.add_argument(
        "--check",
        metavar="DIR",
        help="verify an existing export (a mixture folder or one shard) instead of writing: loads every shard in "
        "LeRobot, decodes sample frames, checks counts, timestamps, stats and the manifest; exit 1 on any mismatch",
    )
    return parser


def _executor_options(args) -> dict:
    """`executors.run` keyword arguments from the executor flags (Ray flags need `--executor ray`)."""
    from activescale.executors import RayOptions

    ray_flags = [
        f
        for f, v in (
            ("--ray-address", args.ray_address),
            ("--ray-task-memory", args.ray_task_memory),
            ("--ray-task-cpus", args.ray_task_cpus),
        )
        if v is not None
    ]
    if ray_flags and args.executor != "ray":
        raise UsageError(f"{', '.join(ray_flags)} go with --executor ray")
    if args.executor != "ray":
        return {}
    given = {"address": args.ray_address, "task_memory": args.ray_task_memory, "task_cpus": args.ray_task_cpus}
    return {"ray_options": RayOptions(**{k: v for k, v in given.items() if v is not None})}


def _ingest_workers(spec) -> int:
    """The local default of `--workers` for a converter: a process per core, or per `episodes_in_flight`
    cores where one process keeps that many episodes' encoders busy (without repeating its imports)."""
    return max(1, default_workers() // spec.episodes_in_flight)


def _ingest(args) -> int:
    """`activescale ingest SOURCE`: plan the converter's jobs, run them, report; exit 1 when any episode failed."""
    from activescale.pipeline import run_ingest

    spec = converter(args.source)
    options = _executor_options(args)
    ws = Workspace(args.workspace)
    settings = spec.load_settings(args.settings)
    jobs = spec.plan(
        args.paths, ws, settings, force=args.force, **{o.dest: getattr(args, o.dest) for o in spec.options}
    )
    if not jobs:
        raise UsageError(spec.nothing_found(args.paths, settings))
    ws.check_writable()  # a read-only workspace: one line now, not a failure per episode
    summary = run_ingest(
        spec.name,
        jobs,
        ws,
        workers=args.workers or (_ingest_workers(spec) if args.executor == "local" else None),
        executor=args.executor,
        progress=not args.no_progress,
        in_flight=spec.episodes_in_flight,
        **options,
    )
    say(summary.report())
    if not summary.ok:
        say(f"failures recorded in {ws.failures_path}", file=sys.stderr)
    return 0 if summary.ok else 1


def _curate(args) -> int:
    from curation.report import html_report, text_report
    from curation.select import curate, load_presets, read_task_descriptions

    if args.list_presets:
        presets = load_presets(args.presets)
        say("\n".join(p.describe() for p in presets.presets.values()))
        say("downstream tasks (default --prioritize):")
        say("\n".join(f"    {name}: {text}" for name, text in presets.downstream.items()))
        return 0
    tasks = None
    if args.prioritize:
        tasks = {text if len(text) <= 40 else text[:39] + "…": text for text in args.prioritize}
    elif args.prioritize_file:
        tasks = read_task_descriptions(args.prioritize_file)
    ws = Workspace(args.workspace)
    keep_out = [("the workspace", ws.root)] if ws.is_local else []
    report = checked_output(args.report, "--report", keep_out) if args.report else None  # before any work
    result = curate(
        ws,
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
    say(text_report(result))
    if report:
        write_output_text(html_report(result), report, "--report", keep_out)
        say(f"report: {args.report}")
    return 0 if result.path is not None else 1


def _export_lerobot(args) -> int:
    if args.check:
        from export.check import check_export

        report = check_export(Path(args.check))
        say(report.text())
        return 0 if report.ok else 1
    from activescale.pipeline import export_lerobot

    options = _executor_options(args)
    resize = None
    if args.resize:
        try:
            h, w = (int(v) for v in args.resize.lower().split("x"))
            assert h > 0 and w > 0 and h % 2 == 0 and w % 2 == 0
        except (ValueError, AssertionError):
            raise UsageError(f"--resize wants HxW with even positive numbers (yuv420p), got {args.resize!r}") from None
        resize = (h, w)
    summary = export_lerobot(
        Workspace(args.workspace),
        args.out,
        args.name,
        shard_frames=args.shard_frames,
        progress=not args.no_progress,
        selection=args.selection,
        resize=resize,
        fps=args.fps,
        concat_videos=args.concat_videos,
        videos=args.videos,
        executor=args.executor,
        workers=args.workers,
        executor_options=options,
    )
    say(summary.report())
    return 0 if summary.ok else 1


def _view(args) -> int:
    from viewer import (
        check_port_free,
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

    if args.list:
        say(list_export(args.export) if args.export else list_workspace(Workspace(args.workspace)))
        return 0
    if args.spawn and (args.save or args.serve):
        raise UsageError("--spawn streams to a viewer; it does not combine with --save or --serve")
    if args.export:
        if args.episode_id:
            raise UsageError("give either EPISODE_ID (workspace) or --export DIR --shard NAME --episode N, not both")
        if args.episode is None:
            raise UsageError("--export needs --episode N (the episode_index inside the shard)")
        default = default_rrd_path(
            export=Path(args.export), shard=args.shard, episode_index=args.episode, window=args.window
        )
        keep_out = [("the export", _export_root(Path(args.export), args.shard))]
        load = partial(load_exported_episode, args.export, args.shard, args.episode)
    else:
        if not args.episode_id:
            raise UsageError(
                "name an episode: activescale view EPISODE_ID [--workspace DIR], "
                "or --export DIR --shard NAME --episode N"
            )
        if args.shard or args.episode is not None:
            raise UsageError("--shard and --episode go with --export DIR")
        ws = Workspace(args.workspace)
        default = default_rrd_path(workspace=ws, episode_id=args.episode_id, window=args.window)
        keep_out = [("the workspace", ws.root)] if ws.is_local else []
        load = partial(load_workspace_episode, ws, args.episode_id)
    if args.serve:
        check_port_free(args.port)  # before anything is written or a URL printed
    target = None if args.spawn else checked_output(args.save or default, "--save" if args.save else "view", keep_out)
    episode = load()
    if args.spawn:
        spawn_viewer(episode, window=args.window)
        say(f"streamed {episode.recording_id} ({episode.frames} frames) to a new Rerun viewer")
        return 0
    path = write_recording(episode, target, window=args.window)
    say(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB): recording {episode.recording_id}, {episode.frames} frames")
    if args.serve:
        say(
            f"serving on {serve_url(args.port)} (loopback only); "
            f"open it with:  rerun {serve_url(args.port)}   (Ctrl-C stops)",
            flush=True,
        )
        return serve_recording(path, args.port)
    say(f"open it with:  rerun {path}")
    return 0


def _export_root(export: Path, shard: str | None) -> Path:
    """The export folder whose files `view` must not overwrite: the mixture folder (a shard's parent
    when DIR is one shard of a mixture)."""
    if shard is None and (export.parent / "mixture.json").exists():
        return export.parent
    return export


# train's flags whose default is None: given or not is known, so --resume and --init can refuse
# a given one that differs from the checkpoint's (trainer.checkpoint.resumed_options)
_CHECKED_TRAIN = ("batch_size", "accumulate", "precision", "lr", "seed", "norm", "priority_weighting")
_CHECKED_MODEL = ("dim", "depth", "expert_depth", "heads", "image_size", "patch_size")


def _train(args) -> int:
    from trainer.train import train

    given = {n for n in (*_CHECKED_TRAIN, *_CHECKED_MODEL) if getattr(args, n) is not None}
    if args.priority_weighting is not None:
        args.priority_weighting = args.priority_weighting == "on"
    chosen = {n: getattr(args, n) for n in given}
    try:
        model = _M(**{n: chosen[n] for n in _CHECKED_MODEL if n in chosen})
    except ValueError as exc:
        raise UsageError(str(exc)) from exc
    options = _T(
        mixture=args.mixture,
        preset=args.preset,
        steps=args.steps,
        save_every=args.save_every,
        workers=args.workers,
        device=args.device,
        threads=args.threads,
        init=args.init,
        loader=args.loader,
        model=model,
        **{n: chosen[n] for n in _CHECKED_TRAIN if n in chosen},
    )
    result = train(options, args.out, resume=args.resume, progress=not args.no_progress, given=given | {"preset"})
    if result.checkpoint is None and int(os.environ.get("RANK", 0)):
        return 0  # a torchrun rank other than 0: rank 0 reports
    print(
        f"trained --preset {args.preset} to step {result.step}: "
        + ", ".join(f"{k} {v:.4f}" for k, v in result.losses.items())
    )
    print(f"  checkpoint {result.checkpoint}\n  metrics    {result.metrics}\n  loss curve {result.loss_curve}")
    return 0


def _infer(args) -> int:
    import json

    import torch

    from trainer.infer import infer

    if args.threads:
        torch.set_num_threads(args.threads)
    if args.flow_steps < 1 or args.repeats < 1:
        raise UsageError("--flow-steps and --repeats must be at least 1")
    r = infer(
        args.checkpoint,
        args.mixture,
        args.episode,
        frame=args.frame,
        device=args.device,
        flow_steps=args.flow_steps,
        repeats=args.repeats,
        seed=args.seed,
        subtask=args.subtask,
    )
    print(f"checkpoint {r['checkpoint']} (step {r['checkpoint_step']}, preset {r['preset']})")
    print(
        f"episode {r['episode']} in {r['shard']} ({r['source']}, {r['group']}), "
        f"frame {r['frame']} of {r['episode_frames']} at {r['fps']} fps"
    )
    recorded = r["recorded_subtask"] or "none"
    say(f"predicted subtask: {r['predicted_subtask'] or 'none'} (recorded: {recorded})")
    say(f"action chunk conditioned on: {r['conditioned_on']} ({r['conditioning']})")
    print(f"action chunk {len(r['action'])} x {len(r['names'])}, de-normalized, in {r['reference_frame']}")
    for k in (0, len(r["action"]) - 1):
        values = (f"{v:+.3f}" if v is not None else "-" for v in r["action"][k])  # -: masked (no supervision)
        print(f"  a[t+{k}]: " + " ".join(f"{name}={v}" for name, v in zip(r["names"], values)))
    if r["mean_abs_error"] is not None:
        print(f"  mean |predicted - recorded| over supervised entries: {r['mean_abs_error']:.4f}")
    print(
        f"action generation: {r['actions_per_second']:.1f} actions/s on {r['device']} "
        f"({r['chunks_timed']} chunks of {len(r['action'])} in {r['seconds']:.3f} s, "
        f"{r['chunk_latency_ms']:.1f} ms per chunk, "
        f"{r['flow_steps']} flow steps, batch 1)"
    )
    if args.out:
        Path(args.out).write_text(json.dumps(r, indent=1))
        print(f"wrote {args.out}")
    return 0


def run() -> None:
    """The console script: `main`, then a clean exit (see `activescale.exit_now`)."""
    exit_now(main())


COMMANDS = {"ingest": _ingest, "curate": _curate, "view": _view, "train": _train, "infer": _infer}


def _settings(args) -> int:
    print(converter(args.source).settings_text(), end="")
    return 0


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    printable_logging(logging.INFO if args.verbose else logging.WARNING)  # log lines quoting data escaped
    if args.command in ("settings", "rig"):
        command = _settings
    elif args.command == "export":
        command = {"lerobot": _export_lerobot}[args.format]
    else:
        command = COMMANDS[args.command]
    try:
        return command(args)
    except ActivescaleError as exc:  # every error that crosses a package boundary: one line, exit 2
        print(error_line(exc), file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # Ctrl-C: what was finished is kept (every file is written whole, then renamed)
        print(interrupted_line(args.command), file=sys.stderr)
        return INTERRUPTED
    except OSError as exc:  # read-only filesystem, disk full, no permission: one line; anything else a traceback
        line = environment_error(exc)
        if line is None:
            raise
        print(line, file=sys.stderr)
        return 2


if __name__ == "__main__":
    run()
