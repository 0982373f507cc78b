"""`activescale export lerobot`: LeRobot v3.0 shards + mixture.json, or `--check` of an export."""

import argparse
from pathlib import Path
from typing import Any

from activescale.cli.common import UsageError, add_executor, add_workspace, executor_options, positive_int

HELP = "write training datasets from the workspace"
DESCRIPTION = (
    "Write export/<name>/: one LeRobot v3.0 dataset per shard and mixture.json. A shard holds "
    "one source's episodes of one fps and camera layout (roles and sizes), so mixed robots and vendors "
    "export with no flags. Workspace videos are stream-copied, never re-encoded, unless --resize, --fps "
    "or a clip of --selection asks for it."
)
VIDEOS_HELP = (
    "videos used as they are: hard links to the workspace's media, made read-only (mode 0444, the "
    "workspace's file too: one inode), or writable copies (reflinks where the filesystem has them) (default link)"
)
CHECK_HELP = (
    "verify an existing export (a mixture folder or one shard) instead of writing: loads every shard in "
    "LeRobot, decodes sample frames, checks counts, timestamps, stats and the manifest; exit 1 on any mismatch"
)
PUSH_HELP = (
    "after a whole export, upload each shard to the Hugging Face Hub as the dataset repo ORG/<name>-<shard>, "
    "tagged with its codebase version as LeRobot does (needs a network and a token: `hf auth login` or HF_TOKEN); "
    "a failed upload is exit 1 and the export is kept"
)
FLAGS: dict[str, dict[str, Any]] = {
    "--out": {
        "default": "export",
        "metavar": "DIR|URI",
        "help": "export folder or fsspec URI like --workspace (default ./export)",
    },
    "--name": {"default": "mixture", "help": "name of this export (default mixture)"},
    "--selection": {
        "metavar": "NAME",
        "help": "export only what selections/NAME.parquet lists (written by `activescale curate`), clips included",
    },
    "--resize": {
        "metavar": "HxW",
        "help": "re-encode every camera once to this size, e.g. 224x224 (default: stream copy)",
    },
    "--fps": {
        "type": int,
        "metavar": "F",
        "help": "export at F fps: every k-th frame of sources recorded at k*F fps (video re-encoded once; "
        "next-frame actions recomputed on the kept frames)",
    },
    "--concat-videos": {
        "action": "store_true",
        "help": "re-mux each camera's episodes into ~200 MB files (LeRobot's default layout, fewer files for the "
        "Hub) instead of one linked file per episode",
    },
    "--videos": {"choices": ("link", "copy"), "default": "link", "help": VIDEOS_HELP},
    "--catalog-version": {
        "type": int,
        "metavar": "N",
        "help": "export the workspace catalog as it was at Delta version N (mixture.json records the version "
        "every export read: this makes that export again, byte for byte); default: the latest",
    },
    "--format": {
        "choices": ("v3.0", "v2.1"),
        "default": "v3.0",
        "help": "LeRobot codebase version of the shards: v3.0 (LeRobot 0.4 and later, the bundled trainer) or "
        "v2.1 (per-episode files and meta/*.jsonl: what openpi and GR00T read; LeRobot's "
        "convert_dataset_v21_to_v30 converts it)",
    },
    "--shard-frames": {
        "type": positive_int,
        "default": None,
        "metavar": "N",
        "help": "frames per shard before a source is split (default 200000)",
    },
}


def add_parser(subparsers: Any, common: argparse.ArgumentParser) -> None:
    from activescale.executors import default_workers

    export = subparsers.add_parser("export", help=HELP)
    formats = export.add_subparsers(dest="format", required=True, metavar="FORMAT")
    lerobot = formats.add_parser(
        "lerobot", parents=[common], help="LeRobot v3.0 shards + mixture.json", description=DESCRIPTION
    )
    add_workspace(lerobot)
    for flag, settings in FLAGS.items():
        lerobot.add_argument(flag, **settings)
    # each episode's piece is a task; one writer per shard merges them
    add_executor(
        lerobot,
        f"1, in this process, when nothing is re-encoded; cores = {default_workers()} "
        "with --resize, --fps or --selection",
    )
    lerobot.add_argument("--check", metavar="DIR", help=CHECK_HELP)
    lerobot.add_argument("--push-to-hub", metavar="ORG", help=PUSH_HELP)
    lerobot.set_defaults(handler=run)


# flags that are `export_lerobot` keywords of the same name, passed as parsed
PASSED_AS_GIVEN = (
    "shard_frames",
    "selection",
    "fps",
    "concat_videos",
    "videos",
    "format",
    "catalog_version",
    "executor",
    "workers",
)


def parse_resize(text: str) -> tuple[int, int]:
    """`--resize HxW`: even positive height and width (yuv420p halves both for its chroma planes)."""
    try:
        h, w = (int(v) for v in text.lower().split("x"))
    except ValueError:
        h = w = 0
    if not (h > 0 and w > 0 and h % 2 == 0 and w % 2 == 0):
        raise UsageError(f"--resize wants HxW with even positive numbers (yuv420p), got {text!r}")
    return h, w


def _check(folder: str) -> int:
    from activescale.terminal import say
    from export.check import check_export
    from schemas.names import MIXTURE_FILE

    root = Path(folder)
    if not root.is_dir():
        raise UsageError(f"--check {folder}: {'no such folder' if not root.exists() else 'not a folder'}")
    if not (root / "meta" / "info.json").exists() and not (root / MIXTURE_FILE).exists():
        raise UsageError(
            f"--check {folder}: neither a shard (meta/info.json) nor an export (mixture.json); "
            "pass export/<name> or one of its shard folders"
        )
    report = check_export(root)
    say(report.text())
    return 0 if report.ok else 1


def _check_push(args: argparse.Namespace) -> None:
    """`--push-to-hub ORG`: a Hub name, a local --out, not with --check; before anything is exported."""
    from core.storage import is_uri
    from export.hub import check_org

    if args.check:
        raise UsageError("--push-to-hub uploads what this command exports: run it without --check")
    if is_uri(args.out) and not str(args.out).startswith("file://"):
        raise UsageError(f"--push-to-hub uploads local shard folders: --out {args.out!r} is not a local folder")
    check_org(args.push_to_hub)


def _push(summary: Any, name: str, org: str) -> int:
    """Upload the shards of a whole export; a failed upload is one error line and exit 1."""
    import sys

    from huggingface_hub import HfApi

    from activescale.terminal import error_line, say
    from export.hub import HubPushError, push_export

    try:
        repos = push_export(HfApi(), Path(summary.root), name, org, [s["name"] for s in summary.shards])
    except HubPushError as exc:
        print(error_line(exc), file=sys.stderr)
        return 1
    say("\n".join(f"pushed {repo}" for repo in repos))
    return 0


def run(args: argparse.Namespace) -> int:
    """Write the export (exit 1 when an episode failed), or with --check verify one; with --push-to-hub
    upload it."""
    if args.push_to_hub is not None:
        _check_push(args)
    if args.check:
        return _check(args.check)
    from activescale.pipeline import export_lerobot
    from activescale.terminal import say
    from core.workspace import Workspace

    options = executor_options(args)
    as_given = {name: getattr(args, name) for name in PASSED_AS_GIVEN}
    summary = export_lerobot(
        Workspace(args.workspace),
        args.out,
        args.name,
        progress=not args.no_progress,
        resize=parse_resize(args.resize) if args.resize else None,
        executor_options=options,
        **as_given,
    )
    say(summary.report())
    if not summary.ok:
        return 1
    return _push(summary, args.name, args.push_to_hub) if args.push_to_hub is not None else 0
