"""The top-level parser and the one place a command's error becomes its exit status.

Each command is a module of this package with `HELP`, `add_parser(subparsers, common)` and
`run(args)`. Only the parser of the command being run is built (the others are listed by name and
help), and a command imports its stage inside `run`: `activescale --version` and `--help` load no
stage, no pyarrow and no torch.
"""

import argparse
import importlib
import logging
import sys
from types import ModuleType

from activescale import __version__

COMMANDS = ("ingest", "curate", "view", "train", "infer", "settings", "export", "catalog")  # modules of activescale.cli
DESCRIPTION = "Egocentric human and robot recordings -> one Arrow schema -> sharded LeRobot datasets."
EPILOG = """\
stages talk only through the workspace (default ./workspace, or $ACTIVESCALE_WORKSPACE):
  activescale ingest amp ./bags          ROS bags -> workspace (catalog, frame tables, mp4s)
  activescale ingest agibot ./agibot     AgiBot World release (folders or .tar shards) -> workspace
  activescale curate --filter indoor-household   tag, filter, rank clips -> selections/<name>.parquet
  activescale export lerobot             workspace -> export/<name>/ (LeRobot v3.0 shards + mixture.json)
  activescale view <episode>             one episode as a Rerun recording (.rrd)
  activescale train --mixture export/<name>/mixture.json   the bundled policy on an export
"""


def command_module(name: str) -> ModuleType:
    return importlib.import_module(f"activescale.cli.{name}")


def _named_command(argv: list[str]) -> str | None:
    """The command `argv` names (its first word that is not an option, aliases resolved), if any."""
    word = next((a for a in argv if not a.startswith("-")), None)
    for name in COMMANDS:
        if word == name or word in getattr(command_module(name), "ALIASES", ()):
            return name
    return None


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The parser of every command, or given `argv`, of the command it names only (the rest by name)."""
    parser = argparse.ArgumentParser(
        prog="activescale", description=DESCRIPTION, epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--version", action="version", version=f"activescale {__version__}")
    parser.add_argument("-v", "--verbose", action="store_true", help="log details")
    # -v also after the subcommand (SUPPRESS: a subcommand without it keeps the top-level value)
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("-v", "--verbose", action="store_true", default=argparse.SUPPRESS, help="log details")
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    wanted = None if argv is None else _named_command(argv)
    for name in COMMANDS:
        module = command_module(name)
        if argv is None or name == wanted:
            module.add_parser(subparsers, common)
        else:  # listed in --help, never parsed
            subparsers.add_parser(name, help=module.HELP, aliases=list(getattr(module, "ALIASES", ())))
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run one command; an `ActivescaleError` from any package is one line and exit status 2."""
    from activescale.terminal import (
        BROKEN_PIPE,
        INTERRUPTED,
        environment_error,
        error_line,
        interrupted_line,
        silence_stdout,
    )
    from core.errors import ActivescaleError
    from core.text import printable_logging

    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        args = build_parser(argv).parse_args(argv)  # imports the command's module: a Ctrl-C can land here
    except KeyboardInterrupt:
        print(interrupted_line(None), file=sys.stderr)
        return INTERRUPTED
    printable_logging(logging.INFO if args.verbose else logging.WARNING)  # log lines quoting data escaped
    try:
        return args.handler(args)
    except ActivescaleError as exc:  # every error that crosses a package boundary: one line, exit 2
        print(error_line(exc), file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # Ctrl-C: what was finished is kept (every file is written whole, then renamed)
        print(interrupted_line(args.command), file=sys.stderr)
        return INTERRUPTED
    except BrokenPipeError:  # `activescale … | head`: the reader stopped reading; what was done is kept
        silence_stdout()
        return BROKEN_PIPE
    except OSError as exc:  # read-only filesystem, disk full, no permission: one line; anything else a traceback
        line = environment_error(exc)
        if line is None:
            raise
        print(line, file=sys.stderr)
        return 2
