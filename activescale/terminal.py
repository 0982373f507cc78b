"""What the command line prints, and how a command ends that did not end well.

- `say`: reports that quote input data (task texts, ids, file names, failure reasons) are printed
  with every control character escaped (core.text.printable), line by line.
- `error_line`: the one-line `activescale: error: …`, escaped the same way: the last line of defence
  for a message that quotes input data.
- `environment_error`: an `OSError` the machine caused (read-only filesystem, disk full, no
  permission, a file where a folder should be) as one line; anything else keeps its traceback.
- `interrupted_line`: Ctrl-C as one line (exit status 130, the shell's for SIGINT).
- `silence_stdout`: output piped into a reader that stopped reading (`| head`) ends quietly, exit 141.
"""

import errno
import os
import re
import sys
from typing import TextIO

from core.text import printable

INTERRUPTED = 130  # 128 + SIGINT
BROKEN_PIPE = 141  # 128 + SIGPIPE: what `cmd | head` gives a command killed by it
RESUMABLE = ("ingest", "export")  # commands whose rerun skips what was finished
_TEMPORARY = re.compile(r"\.(.+)\.[0-9a-f]{32}\.tmp")
# read-only filesystem, disk full, quota, no permission, a file where a folder should be (or the reverse)
_ENVIRONMENT = {errno.EROFS, errno.ENOSPC, errno.EDQUOT, errno.EACCES, errno.EPERM, errno.ENOTDIR, errno.EISDIR}


def say(text: object, file: TextIO | None = None, flush: bool = False) -> None:
    """Print `text` with control characters escaped in each line (newlines between lines kept)."""
    print("\n".join(printable(line) for line in str(text).split("\n")), file=file or sys.stdout, flush=flush)


def error_line(exc: BaseException) -> str:
    return f"activescale: error: {printable(exc)}"


def environment_error(exc: OSError) -> str | None:
    """One line for an OSError of the environment (naming the file), None for any other."""
    if exc.errno not in _ENVIRONMENT:
        return None
    where = _final_name(exc.filename) if exc.filename is not None else ""
    also = f" -> {exc.filename2}" if exc.filename2 is not None else ""
    return f"activescale: error: {printable(where)}{printable(also)}: {printable(exc.strerror or exc)}"


def _final_name(filename) -> str:
    """A temporary `.NAME.<hex>.tmp` (how every file is written before its rename) shown as NAME."""
    text = os.fspath(filename)
    match = _TEMPORARY.fullmatch(os.path.basename(text))
    return os.path.join(os.path.dirname(text), match.group(1)) if match else text


def silence_stdout() -> None:
    """After a BrokenPipeError (the reader of stdout went away, as `| head` does): stdout goes to
    /dev/null, so the interpreter's flush at exit raises nothing more."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())
    os.close(devnull)


def interrupted_line(command: str | None) -> str:
    if command in RESUMABLE:
        return "activescale: interrupted; rerun the same command to resume"
    return "activescale: interrupted"
