"""The `activescale` command line: one module per command (`ingest`, `curate`, `export`, `view`,
`train`, `infer`, `settings`), the top-level parser and error handling in `app`, the flags shared by
several commands in `common`, and the train/infer flags generated from `trainer.config` in `options`.
"""

from activescale import exit_now
from activescale.cli.app import build_parser, main
from activescale.cli.common import UsageError

__all__ = ["UsageError", "build_parser", "main", "run"]


def run() -> None:
    """The console script: `main`, then a clean exit (see `activescale.exit_now`)."""
    exit_now(main())
