"""Text that came from input data, made safe to print on a terminal.

A task text or a file name can hold ESC sequences (colours, an OSC window title, clear-screen) that a
terminal would act on. Everything printed from input data goes through `printable`: control
characters become visible escapes (`\\x1b`), the rest of the text is kept as it is.
"""

import re

# C0 controls, DEL and the C1 block (0x80-0x9f: CSI, OSC... on terminals that read them).
_CONTROL = re.compile(r"[\x00-\x1f\x7f-\x9f]")


def _escape(match: re.Match[str]) -> str:
    return f"\\x{ord(match.group()):02x}"


def printable(text: object, limit: int | None = None) -> str:
    """`text` with every control character (newline and tab included) shown as `\\xNN`; cut to
    `limit` characters with an ellipsis when given."""
    out = _CONTROL.sub(_escape, str(text))
    if limit is not None and len(out) > limit:
        out = out[: max(limit - 1, 0)] + "…"
    return out
