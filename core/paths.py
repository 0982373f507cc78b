"""Paths named by input data (a settings file, a manifest, a dataset's metadata) kept inside their root.

One rule everywhere: the name is relative, has no `..` part, and — links resolved — the file it
reaches lies inside the root. A symlink inside the root that points outside is refused like `..`.
LeRobot's `data_path` / `video_path` templates, which name a dataset's files, are checked here too.
"""

import os
import re
import string
from collections.abc import Iterable
from pathlib import Path, PurePosixPath

from core.errors import ActivescaleError


class PathEscapeError(ActivescaleError, ValueError):
    """A path named by input data that is absolute, climbs with `..`, or resolves outside its root."""


def confined(root: str | os.PathLike[str], name: str | os.PathLike[str], what: str) -> Path:
    """`root / name`, refused (`PathEscapeError` naming `what`) when `name` is absolute, holds `..`
    or a NUL, or resolves (links followed) outside `root`."""
    text = os.fspath(name)
    if not text or "\x00" in text:
        raise PathEscapeError(f"{what}: {text!r} is not a file name")
    parts = PurePosixPath(text.replace("\\", "/")).parts
    if PurePosixPath(text).is_absolute() or os.path.isabs(text) or ".." in parts:
        raise PathEscapeError(f"{what}: {text!r} must be a relative path inside {root} without '..'")
    base = Path(root).resolve()
    path = Path(root, text)
    if not path.resolve().is_relative_to(base):
        raise PathEscapeError(f"{what}: {text!r} resolves to {path.resolve()}, outside {base}")
    return path


def resolved_inside(root: str | os.PathLike[str], path: str | os.PathLike[str], what: str) -> Path:
    """`path` itself (not a name under `root`), refused when it resolves outside `root`: a folder
    or file met while walking `root` that is a link to somewhere else."""
    base = Path(root).resolve()
    real = Path(path).resolve()
    if not real.is_relative_to(base):
        raise PathEscapeError(f"{what}: {path} is a link to {real}, outside {base}")
    return Path(path)


# ---- LeRobot's path templates ------------------------------------------------------------------
# `info.json` names its files by `str.format` templates (`data_path`, `video_path`). A template comes
# from the dataset, so it is data, not code: Python's format mini-language would evaluate attribute and
# index access (`{episode_index.__class__.__mro__[1]}`) and pad to any width (`{episode_index:0400000000d}`
# allocates gigabytes). Only the named fields LeRobot defines may appear, each bare or with a small
# integer format, and nothing else. Every reader of a LeRobot dataset (ingest, trainer, viewer) uses this.

# v2.x: episode_chunk, episode_index, video_key; v3.0: chunk_index, file_index (and video_key)
TEMPLATE_FIELDS = ("episode_chunk", "episode_index", "video_key", "chunk_index", "file_index")
TEXT_FIELDS = ("video_key",)
MAX_WIDTH = 20  # digits of a padded integer field: 0-padding past any index a dataset could hold
MAX_TEMPLATE_CHARS = 1024
_INTEGER_SPEC = re.compile(r"0?(\d{1,2})?d?")


class PathTemplateError(ActivescaleError, ValueError):
    """A `data_path` / `video_path` template of info.json that is not one LeRobot writes: a field it
    does not define, attribute or index access, a conversion, or a format other than a small integer
    width."""


def check_path_template(template: str, what: str, fields: Iterable[str] = TEMPLATE_FIELDS) -> str:
    """`template` itself when every replacement field in it is one of `fields` (LeRobot's), bare or
    with an integer format of at most `MAX_WIDTH` digits (`:03d`, `:06d`); else `PathTemplateError`
    naming `what` (e.g. "meta/info.json data_path") and the offending field."""
    fields = tuple(fields)
    if not isinstance(template, str) or not template:
        raise PathTemplateError(f"{what}: {template!r} is not a path template")
    if "\x00" in template or len(template) > MAX_TEMPLATE_CHARS:
        raise PathTemplateError(
            f"{what}: template {template[:80]!r} holds a NUL or is longer than {MAX_TEMPLATE_CHARS} characters"
        )
    try:
        parts = list(string.Formatter().parse(template))
    except ValueError as exc:  # an unmatched brace
        raise PathTemplateError(f"{what}: template {template!r} is not a format string ({exc})") from exc
    for _, name, spec, conversion in parts:
        if name is None:
            continue
        shown = "{" + name + (f"!{conversion}" if conversion else "") + (f":{spec}" if spec else "") + "}"
        if name not in fields or conversion is not None:
            raise PathTemplateError(
                f"{what}: template {template!r} has field {shown}; only {', '.join(fields)} may appear, "
                "without attribute or index access or a conversion"
            )
        if not _allowed_spec(name, spec or ""):
            raise PathTemplateError(
                f"{what}: template {template!r} formats {name} as {spec!r}; only an integer width of at most "
                f"{MAX_WIDTH} digits (e.g. ':03d', ':06d') may be given"
                + (" and none for a text field" if name in TEXT_FIELDS else "")
            )
    return template


def _allowed_spec(name: str, spec: str) -> bool:
    if not spec:
        return True
    if name in TEXT_FIELDS:
        return False
    match = _INTEGER_SPEC.fullmatch(spec)
    return match is not None and int(match[1] or 0) <= MAX_WIDTH


def format_path_template(template: str, what: str, **values: object) -> str:
    """`template` (checked by `check_path_template` against the fields given) filled with `values`."""
    check_path_template(template, what, values)
    return template.format(**values)


def template_file(root: str | os.PathLike[str], template: str, what: str, **values: object) -> Path:
    """The file a dataset's path template names for `values`, checked (`format_path_template`) and
    confined to `root` (`confined`)."""
    return confined(root, format_path_template(template, what, **values), what)
