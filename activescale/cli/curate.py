"""`activescale curate`: tag, filter and rank clips into selections/<name>.parquet."""

import argparse
from typing import Any

from activescale.cli.common import add_workspace

HELP = "tag, filter and rank clips of the workspace into selections/<name>.parquet"
DESCRIPTION = """\
Choose the clips to train on. A clip is a run of valid camera poses at least one training window
long (human; a lost track makes two clips) or a whole robot episode with actions.

Each episode carries scene tags (indoor, outdoor, household, kitchen, retail, ...) and activity tags
(manipulation, navigation, ...) derived at ingest from its scene/task/subtask text by the lexicon
(tagging/lexicon.toml; text it cannot place goes to a local all-MiniLM-L6-v2 compared with tag
descriptions), each with its reason, and quality figures per episode and clip. Catalogs from before
curation, or tagged with another lexicon, are brought up to date first.

--filter PRESET (curation/presets.toml; repeat to require several) and --where SQL drop clips. Kept
clips get a priority in [0, 1]: the similarity of their task/subtask text to the nearest downstream
task (default: the paper's Bag, Drawer, Table, Pot, Box). Writes selections/NAME.parquet (for
`activescale export lerobot --selection NAME`) and prints what was kept and dropped, per source and
reason, and the top tags. Exit 1 when nothing is kept (no selection is written then)."""
EPILOG = """\
examples:
  activescale curate --filter indoor-household
  activescale curate --filter indoor-household --where "source = 'egoverse' AND duration_s > 10"
  activescale curate --filter valid --where "array_contains(scene_tags, 'kitchen')" --name kitchen
  activescale curate --filter indoor-household --prioritize "open the drawer and take out the cup" --report hh.html
--where columns: every catalog column (source, embodiment, duration_s, task, scene_text, scene_tags,
activity_tags, wrist_coverage, has_task_text, ...) and per clip clip_start, clip_end, clip_frames,
clip_duration_s, clip_camera_valid_fraction, clip_max_camera_position_jump_m,
clip_max_camera_rotation_jump_rad, clip_wrist_coverage, clip_action_coverage, clip_has_subtask_text."""


def add_parser(subparsers: Any, common: argparse.ArgumentParser) -> None:
    curate = subparsers.add_parser(
        "curate",
        parents=[common],
        help=HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=DESCRIPTION,
        epilog=EPILOG,
    )
    add_workspace(curate)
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
    _add_ranking(curate.add_mutually_exclusive_group())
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
        help="lexicon TOML merged over tagging/lexicon.toml (re-tags the catalog with it)",
    )
    curate.add_argument(
        "--presets", action="append", default=[], metavar="FILE", help="presets TOML merged over curation/presets.toml"
    )
    curate.add_argument("--list-presets", action="store_true", help="print the presets and downstream tasks, and exit")
    curate.set_defaults(handler=run)


def _add_ranking(ranking: Any) -> None:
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


def _list_presets(files: list[str]) -> int:
    from activescale.terminal import say
    from curation.select import load_presets

    presets = load_presets(files)
    say("\n".join(p.describe() for p in presets.presets.values()))
    say("downstream tasks (default --prioritize):")
    say("\n".join(f"    {name}: {text}" for name, text in presets.downstream.items()))
    return 0


def _tasks(args: argparse.Namespace) -> dict[str, str] | None:
    """The downstream tasks clips are ranked by: --prioritize texts (named by their start), a file, or
    None (curation's defaults)."""
    from curation.select import read_task_descriptions

    if args.prioritize:
        return {text if len(text) <= 40 else text[:39] + "…": text for text in args.prioritize}
    if args.prioritize_file:
        return read_task_descriptions(args.prioritize_file)
    return None


def run(args: argparse.Namespace) -> int:
    from activescale.terminal import say
    from core.outputs import checked_output, write_output_text
    from core.workspace import Workspace
    from curation.report import html_report, text_report
    from curation.select import curate

    if args.list_presets:
        return _list_presets(args.presets)
    tasks = _tasks(args)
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
