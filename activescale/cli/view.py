"""`activescale view`: one episode (workspace or export) as a Rerun recording."""

import argparse
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

from activescale.cli.common import UsageError, add_workspace

HELP = "inspect one episode (workspace or export) in Rerun"
DESCRIPTION = """\
Log one episode as a Rerun recording (recording id = episode id; timelines frame and time): each camera as its
mp4 with frame references (no re-decoding), the front camera as a pinhole moving with its pose in the
episode's reference frame, end effectors / wrists with trajectories and grippers, base (v, w), all 23 state
and action dimensions as named series (masked values not drawn), task and subtasks as text. Default: save an
.rrd in views/ beside the workspace (or export) folder and print how to open it. --export DIR --shard NAME
--episode N views an exported LeRobot episode instead; --window T adds the training window at frame t as the
trainer sees it (history frames, anchor, action chunk; human sources re-anchored in the anchor camera frame)."""
FLAGS: dict[str, dict[str, Any]] = {
    "--export": {
        "metavar": "DIR",
        "help": "an export folder (export/<name>, holding mixture.json) or one shard folder",
    },
    "--shard": {"metavar": "NAME", "help": "shard folder inside --export, e.g. amp-0000"},
    "--episode": {"type": int, "metavar": "N", "help": "episode_index inside the shard"},
    "--window": {"type": int, "metavar": "T", "help": "also show the training window at frame T"},
    "--save": {
        "metavar": "FILE.rrd",
        "help": "where to write the recording (default views/... beside the workspace or export)",
    },
    "--spawn": {
        "action": "store_true",
        "help": "stream into a native Rerun viewer instead of a file (needs a display)",
    },
    "--serve": {
        "action": "store_true",
        "help": "write the .rrd, then serve it over gRPC on 127.0.0.1 only until Ctrl-C",
    },
    "--port": {"type": int, "default": 9876, "help": "port for --serve (default 9876)"},
    "--list": {"action": "store_true", "help": "list the episodes of the workspace (or of --export DIR) and exit"},
}


def add_parser(subparsers: Any, common: argparse.ArgumentParser) -> None:
    view = subparsers.add_parser("view", parents=[common], help=HELP, description=DESCRIPTION)
    view.add_argument(
        "episode_id",
        nargs="?",
        metavar="EPISODE_ID",
        help="workspace episode id <source>/<id> (the episode_id column of the catalog/episodes table)",
    )
    add_workspace(view)
    for flag, settings in FLAGS.items():
        view.add_argument(flag, **settings)
    view.set_defaults(handler=run)


@dataclass(frozen=True)
class Target:
    """The episode a view loads, where its recording goes by default, and the folder it must not overwrite."""

    load: Callable[[], Any]
    default_path: Path
    keep_out: list[tuple[str, Path]]


def _exported(args: argparse.Namespace) -> Target:
    from viewer import default_rrd_path, load_exported_episode

    if args.episode_id:
        raise UsageError("give either EPISODE_ID (workspace) or --export DIR --shard NAME --episode N, not both")
    if args.episode is None:
        raise UsageError("--export needs --episode N (the episode_index inside the shard)")
    export = Path(args.export)
    default = default_rrd_path(export=export, shard=args.shard, episode_index=args.episode, window=args.window)
    load = partial(load_exported_episode, args.export, args.shard, args.episode)
    return Target(load, default, [("the export", _export_root(export, args.shard))])


def _in_workspace(args: argparse.Namespace) -> Target:
    from core.workspace import Workspace
    from viewer import default_rrd_path, load_workspace_episode

    if not args.episode_id:
        raise UsageError(
            "name an episode: activescale view EPISODE_ID [--workspace DIR], or --export DIR --shard NAME --episode N"
        )
    if args.shard or args.episode is not None:
        raise UsageError("--shard and --episode go with --export DIR")
    ws = Workspace(args.workspace)
    default = default_rrd_path(workspace=ws, episode_id=args.episode_id, window=args.window)
    keep_out = [("the workspace", ws.root)] if ws.is_local else []
    return Target(partial(load_workspace_episode, ws, args.episode_id), default, keep_out)


def _export_root(export: Path, shard: str | None) -> Path:
    """The export folder whose files `view` must not overwrite: the mixture folder (a shard's parent
    when DIR is one shard of a mixture)."""
    from schemas.names import MIXTURE_FILE

    if shard is None and (export.parent / MIXTURE_FILE).exists():
        return export.parent
    return export


def run(args: argparse.Namespace) -> int:
    from activescale.terminal import say
    from core.outputs import checked_output
    from core.workspace import Workspace
    from viewer import (
        check_port_free,
        list_export,
        list_workspace,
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
    target = _exported(args) if args.export else _in_workspace(args)
    if args.serve:
        check_port_free(args.port)  # before anything is written or a URL printed
    chosen = args.save or target.default_path
    save = None if args.spawn else checked_output(chosen, "--save" if args.save else "view", target.keep_out)
    episode = target.load()
    if args.spawn:
        spawn_viewer(episode, window=args.window)
        say(f"streamed {episode.recording_id} ({episode.frames} frames) to a new Rerun viewer")
        return 0
    path = write_recording(episode, save, window=args.window)
    say(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB): recording {episode.recording_id}, {episode.frames} frames")
    if args.serve:
        url = serve_url(args.port)
        say(f"serving on {url} (loopback only); open it with:  rerun {url}   (Ctrl-C stops)", flush=True)
        return serve_recording(path, args.port)
    say(f"open it with:  rerun {path}")
    return 0
