"""Flags generated from the dataclass fields of `trainer.config` (a field with a `Flag` in its
metadata is a flag), and the dataclass values read back from parsed arguments."""

import argparse
import dataclasses
import types
import typing
from typing import Any

from activescale.cli.common import at_least

ON_OFF = ("on", "off")


def _value_type(annotation: Any) -> Any:
    """`int | None` → int: the type a flag's text is parsed into."""
    if isinstance(annotation, types.UnionType) or typing.get_origin(annotation) is typing.Union:
        (inner,) = (a for a in typing.get_args(annotation) if a is not type(None))
        return inner
    return annotation


def _defaults(cls: type) -> Any:
    """An instance with every default (for help texts naming `{defaults.NAME}`), or None."""
    try:
        return cls()
    except TypeError:
        return None


def add_flags(parser: argparse.ArgumentParser, cls: type) -> None:
    """One flag per field of `cls` with a `Flag`: `--name-with-dashes`, parsed into the field's type,
    with default None, so `values` knows which were given (the dataclass fills the others)."""
    from trainer.config import flag_of

    defaults = _defaults(cls)
    for f in dataclasses.fields(cls):
        flag = flag_of(f)
        if flag is None:
            continue
        kind = _value_type(f.type)
        default = f.default if f.default is not dataclasses.MISSING else None
        shown = "on" if default is True else "off" if default is False else default
        settings: dict[str, Any] = {
            "dest": f.name,
            "default": None,
            "help": flag.help.format(default=shown, defaults=defaults).replace("%", "%%"),
        }
        if kind is bool:
            settings["choices"] = ON_OFF
        elif flag.choices is not None:
            settings["choices"] = flag.choices
        elif kind is not str:
            settings["type"] = at_least(flag.minimum) if flag.minimum is not None else kind
        if flag.metavar is not None:
            settings["metavar"] = flag.metavar
        if flag.required:
            settings["required"] = True
        parser.add_argument(f"--{f.name.replace('_', '-')}", **settings)


def values(args: argparse.Namespace, cls: type) -> dict[str, Any]:
    """The flags of `cls` that were given, by field name (on/off as bool)."""
    from trainer.config import flag_of

    given = {}
    for f in dataclasses.fields(cls):
        value = getattr(args, f.name, None) if flag_of(f) is not None else None
        if value is not None:
            given[f.name] = value == "on" if _value_type(f.type) is bool else value
    return given
