"""`activescale settings SOURCE` (former name `rig`): print a source's shipped settings file."""

import argparse
from typing import Any

HELP = "print a source's shipped settings.toml, to copy and edit"
ALIASES = ("rig",)


def add_parser(subparsers: Any, common: argparse.ArgumentParser) -> None:
    from ingest import SOURCES

    settings = subparsers.add_parser(
        "settings",
        aliases=list(ALIASES),
        parents=[common],
        help=HELP,
        description="Print the shipped settings of SOURCE. Pass an edited copy (only what differs) to "
        "`activescale ingest SOURCE --settings FILE`: it is merged over the shipped file (core.settings).",
    )
    settings.add_argument("source", choices=SOURCES, metavar="SOURCE", help=f"one of {', '.join(SOURCES)}")
    settings.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from ingest.converter import converter

    print(converter(args.source).settings_text(), end="")
    return 0
