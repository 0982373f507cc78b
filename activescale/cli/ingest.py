"""`activescale ingest SOURCE`: one subcommand per registered converter (`ingest.SOURCES`)."""

import argparse
import sys
from typing import Any

from activescale.cli.common import UsageError, add_executor, add_workspace, executor_options

HELP = "convert raw recordings into the workspace"


def add_parser(subparsers: Any, common: argparse.ArgumentParser) -> None:
    from ingest import SOURCES
    from ingest.converter import converter

    ingest = subparsers.add_parser("ingest", help=HELP)
    sources = ingest.add_subparsers(dest="source", required=True, metavar="SOURCE")
    for name in SOURCES:
        spec = converter(name)
        p = sources.add_parser(name, parents=[common], help=spec.help, description=spec.description)
        p.add_argument("paths", nargs="+", metavar=spec.inputs_metavar, help=spec.inputs_help)
        add_workspace(p)
        p.add_argument(
            "--settings",
            *spec.settings_aliases,
            dest="settings",
            metavar="FILE",
            help=f"TOML merged over the shipped {spec.settings_file.name} (see `activescale settings {name}`"
            + (
                f"; {', '.join(spec.settings_aliases)} is the former name of this flag)"
                if spec.settings_aliases
                else ")"
            ),
        )
        for option in spec.options:
            p.add_argument(option.flag, help=option.help, **option.kwargs)
        p.add_argument("--force", action="store_true", help="re-ingest episodes whose input did not change")
        k = spec.episodes_in_flight
        side_by_side = (
            f"one per {k} cores = {ingest_workers(spec)}; one worker runs {k} episodes side by side on threads"
        )
        add_executor(p, None if k == 1 else side_by_side)
        p.set_defaults(handler=run)


def ingest_workers(spec: Any) -> int:
    """The local default of `--workers` for a converter: a process per core, or per `episodes_in_flight`
    cores where one process keeps that many episodes' encoders busy (without repeating its imports)."""
    from activescale.executors import default_workers

    return max(1, default_workers() // spec.episodes_in_flight)


def run(args: argparse.Namespace) -> int:
    """Plan the converter's jobs, run them, report; exit 1 when any episode failed."""
    from activescale.pipeline import run_ingest
    from activescale.terminal import say
    from core.workspace import Workspace
    from ingest.converter import converter

    spec = converter(args.source)
    options = executor_options(args)
    ws = Workspace(args.workspace)
    settings = spec.load_settings(args.settings)
    run_options = {o.dest: getattr(args, o.dest) for o in spec.options}
    jobs = spec.plan(args.paths, ws, settings, force=args.force, **run_options)
    if not jobs:
        raise UsageError(spec.nothing_found(args.paths, settings))
    ws.check_writable()  # a read-only workspace: one line now, not a failure per episode
    local_workers = ingest_workers(spec) if args.executor == "local" else None
    summary = run_ingest(
        spec.name,
        jobs,
        ws,
        workers=args.workers or local_workers,
        executor=args.executor,
        progress=not args.no_progress,
        in_flight=spec.episodes_in_flight,
        **options,
    )
    say(summary.report())
    if not summary.ok:
        say(f"failures recorded in {ws.failures_path}", file=sys.stderr)
    return 0 if summary.ok else 1
