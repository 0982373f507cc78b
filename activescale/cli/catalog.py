"""`activescale catalog optimize|version`: the workspace catalog's Delta tables (core.catalog)."""

import argparse
from typing import Any

HELP = "the workspace catalog (Delta Lake tables): optimize it, or print its version"


def add_parser(subparsers: Any, common: argparse.ArgumentParser) -> None:
    from activescale.cli.common import add_workspace

    catalog = subparsers.add_parser(
        "catalog",
        parents=[common],
        help=HELP,
        description="The catalog is two Delta Lake tables, catalog/episodes and catalog/failures: ingest appends "
        "a commit per batch of episodes and never rewrites them. `optimize` compacts their small files (Delta's "
        "optimize) and vacuums the files no version younger than --retention-hours needs; `version` prints the "
        "episodes table's version (what an export records in mixture.json).",
    )
    catalog.add_argument("action", choices=("optimize", "version"), help="what to do")
    catalog.add_argument(
        "--retention-hours",
        type=int,
        default=None,
        metavar="H",
        help="optimize: keep the files any version of the last H hours reads (default 168: a week, so no running "
        "reader or --catalog-version of that age breaks)",
    )
    add_workspace(catalog)
    catalog.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from core.catalog import VACUUM_RETENTION_HOURS
    from core.workspace import Workspace

    ws = Workspace(args.workspace)
    if args.action == "version":
        version = ws.catalog_version()
        print("no catalog yet" if version is None else version)
        return 0
    hours = VACUUM_RETENTION_HOURS if args.retention_hours is None else args.retention_hours
    for table in (ws.catalog.episodes, ws.catalog.failures):
        done = table.optimize(retention_hours=hours)
        if done["version"] is None:
            print(f"{done['table']}: no table yet")
            continue
        print(
            f"{done['table']}: version {done['version']}, {done['files_removed']} file(s) compacted into "
            f"{done['files_added']}, {done['files_vacuumed']} removed"
        )
    return 0
