"""Checkpoints of `activescale train`: found, read, and checked whole before anything uses them.

A checkpoint is a `torch.save`d dict read back with `weights_only=True` (no code runs on load). Its
structure is checked against this trainer's: every config dict (`options`, `options.model`,
`sample_settings`) holds exactly its dataclass's keys with values of their types; the normalization
tables hold the statistics normalization uses, one finite value per state dimension; the weights
have the names and shapes of the model the config builds. Anything else is one `TrainerError`
naming the file and the problem, never a `KeyError` or `TypeError` from deep inside the trainer.
"""

import dataclasses
import math
import types
import typing
from pathlib import Path

import torch

import schemas
from trainer.config import ModelConfig, SampleSettings, TrainerError, TrainOptions
from trainer.model import CameraTokenPolicy

CHECKPOINT_FORMAT = "activescale-trainer/2"  # /2: the subtask's words condition the action expert
OLDER_FORMATS = {"activescale-trainer/1": "before the current subtask conditioned the action expert"}
# Options a checkpoint of this format may lack (written before they existed), and what such a run used.
ADDED_OPTIONS = {"schedule_steps": None, "priority_weighting": False}
TOP_KEYS = (
    "format", "step", "options", "model", "optimizer", "rng", "sample_settings", "normalization", "window", "losses"
)  # fmt: skip
STAT_KEYS = ("q01", "q99", "mean", "std", "count")  # what normalization and infer read
NORMALIZED_PARTS = ("state", "action")


def find_checkpoint(path: str | Path) -> Path:
    """A checkpoint file, or the newest one in a run folder or its `checkpoints/` folder."""
    path = Path(path)
    if path.is_file():
        return path
    folder = path / "checkpoints" if (path / "checkpoints").is_dir() else path
    found = sorted(folder.glob("step-*.pt")) if folder.is_dir() else []
    if not found:
        raise TrainerError(f"{path}: no checkpoint (expected a .pt file or a folder holding checkpoints/step-*.pt)")
    return found[-1]


def load_checkpoint(path: str | Path) -> dict:
    """The checkpoint at `path` (see `find_checkpoint`), checked whole; `ckpt["path"]` is its file."""
    file = find_checkpoint(path)
    try:
        ckpt = torch.load(file, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for a damaged or foreign file
        raise TrainerError(
            f"{file}: cannot be read as a checkpoint, damaged or not written by `activescale train` "
            f"({type(exc).__name__})"
        ) from exc
    if isinstance(ckpt, dict) and ckpt.get("format") in OLDER_FORMATS:
        raise TrainerError(
            f"{file}: written by an older trainer ({ckpt['format']}, {OLDER_FORMATS[ckpt['format']]}); "
            "its model has another architecture: train a new run"
        )
    if not isinstance(ckpt, dict) or ckpt.get("format") != CHECKPOINT_FORMAT:
        raise TrainerError(f"{file}: not an activescale trainer checkpoint (format {CHECKPOINT_FORMAT!r})")
    problem = structure_problem(ckpt)
    if problem:
        raise TrainerError(f"{file}: not a usable checkpoint: {problem}")
    ckpt["options"] = {**ADDED_OPTIONS, **ckpt["options"]}
    ckpt["path"] = str(file)
    return ckpt


def structure_problem(ckpt: dict) -> str | None:
    """What is wrong with a checkpoint dict's structure (the first problem found), or None."""
    keys = _keys_problem("the checkpoint", ckpt, TOP_KEYS)
    if keys:
        return keys
    step = ckpt["step"]
    if not _accepts(int, step) or step < 0:
        return f"step is {step!r}, not a count of steps"
    options = ckpt["options"]
    problem = _dataclass_problem("options", options, TrainOptions, optional=ADDED_OPTIONS)
    if problem is None:
        problem = _dataclass_problem("options.model", options["model"], ModelConfig)
    if problem is None:
        problem = _dataclass_problem("sample_settings", ckpt["sample_settings"], SampleSettings)
    if problem is None:
        problem = _built_problem(ckpt)
    if problem is None:
        problem = normalization_problem(ckpt["normalization"], "normalization")
    if problem is None:
        problem = _state_problem(ckpt)
    return problem


def normalization_problem(tables: object, where: str) -> str | None:
    """What is wrong with per-source normalization tables ({source: {state|action: statistics}}), or
    None: each statistic normalization reads must be a list of STATE_DIM finite numbers."""
    if not isinstance(tables, dict):
        return f"{where} is a {type(tables).__name__}, not a table per source"
    for source, parts in tables.items():
        if not isinstance(parts, dict):
            return f"{where}[{source!r}] is a {type(parts).__name__}, not state and action statistics"
        for part in NORMALIZED_PARTS:
            stats = parts.get(part)
            if not isinstance(stats, dict):
                return f"{where}[{source!r}] has no {part} statistics"
            missing = [k for k in STAT_KEYS if k not in stats]
            if missing:
                return f"{where}[{source!r}].{part} has no {', '.join(missing)}"
            for key in STAT_KEYS:
                values = stats[key]
                ok = isinstance(values, list) and len(values) == schemas.STATE_DIM
                ok = ok and all(_accepts(float, v) for v in values)
                if not ok:
                    return f"{where}[{source!r}].{part}.{key} is not a list of {schemas.STATE_DIM} finite numbers"
                if key in ("count", "std") and min(values) < 0:
                    return f"{where}[{source!r}].{part}.{key} has a negative value"
    return None


def _keys_problem(what: str, d: object, required, optional=()) -> str | None:
    if not isinstance(d, dict):
        return f"{what} is a {type(d).__name__}, not a dict"
    missing = [k for k in required if k not in d]
    unknown = sorted(str(k) for k in d if k not in required and k not in optional)
    if missing:
        return f"{what} has no {', '.join(missing)}"
    if unknown:
        return f"{what} has unknown key(s) {', '.join(unknown)}"
    return None


def _dataclass_problem(what: str, d: object, cls, optional=()) -> str | None:
    """Exactly the dataclass's fields (but `optional`), each of its annotated type."""
    fields = {f.name: f.type for f in dataclasses.fields(cls)}
    problem = _keys_problem(what, d, [n for n in fields if n not in optional], optional)
    if problem:
        return problem
    for name, value in d.items():
        kind = fields[name]
        if dataclasses.is_dataclass(kind):
            continue  # checked on its own
        if not _accepts(kind, value):
            return f"{what}.{name} is {_short(value)}, not {_type_name(kind)}"
    return None


def _accepts(kind, value) -> bool:
    """Whether a checkpoint value (as `torch.load` gives it back) has a field's type."""
    if isinstance(kind, types.UnionType) or typing.get_origin(kind) is typing.Union:
        return any(_accepts(k, value) for k in typing.get_args(kind))
    if kind is type(None):
        return value is None
    if typing.get_origin(kind) is tuple:
        (item, *_) = typing.get_args(kind)
        return isinstance(value, (list, tuple)) and all(_accepts(item, v) for v in value)
    if kind is bool:
        return isinstance(value, bool)
    if kind is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if kind is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    return isinstance(value, kind)


def _type_name(kind) -> str:
    return getattr(kind, "__name__", None) or str(kind)


def _short(value) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _built_problem(ckpt: dict) -> str | None:
    """The configs build (their own checks pass), and the samples fit the model they were built for."""
    try:
        options = TrainOptions.from_dict({**ADDED_OPTIONS, **ckpt["options"]})
        settings = SampleSettings(**ckpt["sample_settings"])
    except (TrainerError, ValueError, TypeError) as exc:
        return f"its options do not build: {exc}"
    if settings != SampleSettings.of(options.model, options.norm):
        return f"sample_settings {dataclasses.asdict(settings)} do not match options.model and options.norm"
    window = ckpt["window"]
    offsets = window.get("history_offsets") if isinstance(window, dict) else None
    if not isinstance(offsets, list) or not all(_accepts(int, k) for k in offsets):
        return "window has no history_offsets list"
    if (len(offsets), window.get("chunk_length")) != (options.model.history, options.model.chunk_length):
        return f"window {window} does not match the model's {options.model.history} frames and chunk length"
    return None


def _state_problem(ckpt: dict) -> str | None:
    """The weights are the model's (names and shapes); the optimizer and RNG states are dicts of theirs."""
    weights = ckpt["model"]
    if not isinstance(weights, dict) or not all(isinstance(v, torch.Tensor) for v in weights.values()):
        return "model is not a dict of tensors"
    with torch.device("meta"):  # shapes only: no memory, no initialisation
        expected = CameraTokenPolicy(ModelConfig.from_dict(ckpt["options"]["model"])).state_dict()
    missing = [n for n in expected if n not in weights]
    unknown = [n for n in weights if n not in expected]
    shaped = [n for n in expected if n in weights and tuple(weights[n].shape) != tuple(expected[n].shape)]
    for label, names in (("lacks", missing), ("has unknown", unknown), ("has mis-shaped", shaped)):
        if names:
            more = f" and {len(names) - 3} more" if len(names) > 3 else ""
            return f"its model {label} weight(s) {', '.join(names[:3])}{more} for options.model"
    optimizer = ckpt["optimizer"]
    if not isinstance(optimizer, dict) or not {"state", "param_groups"} <= set(optimizer):
        return "optimizer is not an optimizer state (state, param_groups)"
    rng = ckpt["rng"]
    generator = rng.get("torch") if isinstance(rng, dict) else None
    if not isinstance(generator, torch.Tensor) or generator.dtype != torch.uint8 or generator.dim() != 1:
        return "rng has no torch generator state"
    losses = ckpt["losses"]
    if not isinstance(losses, dict) or not all(isinstance(v, (int, float)) for v in losses.values()):
        return "losses is not a dict of numbers"
    return None


# -- continuing from a checkpoint -------------------------------------------------------------------

# What a resumed run takes from the command line: where and how it runs, how far, what it reads.
RESUME_TAKES = ("mixture", "steps", "device", "workers", "save_every", "threads", "loader")
NOT_COMPARED = ("init", "schedule_steps", "model")  # --init is moot on resume; the horizon is the checkpoint's
DERIVED_MODEL = ("history", "chunk_length", "subtask_vocab")  # set from the mixture, never by a flag


def _flag(name: str, value) -> str:
    if isinstance(value, bool):
        shown = "on" if value else "off"
    else:
        shown = f"{value:g}" if isinstance(value, float) else value
    return f"--{name.replace('_', '-')} {shown}"


def _differing(chosen: dict, saved: dict, names, given) -> list[str]:
    return [
        f"{_flag(n, chosen[n])} (checkpoint: {_flag(n, saved[n]).split(' ', 1)[1]})"
        for n in names
        if (given is None or n in given) and chosen[n] != saved[n]
    ]


def _model_names() -> list[str]:
    return [f.name for f in dataclasses.fields(ModelConfig) if f.name not in DERIVED_MODEL]


def resumed_options(options: TrainOptions, ckpt: dict, given) -> TrainOptions:
    """The options a run resumed from `ckpt` continues with: the checkpoint's own, but `RESUME_TAKES`
    from `options`. Any other option in `given` (the names the caller set; None: all of them) that
    differs from the checkpoint's is refused, in one line naming them, rather than silently dropped.
    The schedule's horizon stays the checkpoint's: a larger --steps goes on at its final rate."""
    saved = TrainOptions.from_dict(ckpt["options"])
    chosen, kept = dataclasses.asdict(options), dataclasses.asdict(saved)
    compared = [n for n in chosen if n not in RESUME_TAKES and n not in NOT_COMPARED]
    differ = _differing(chosen, kept, compared, given)
    differ += _differing(chosen["model"], kept["model"], _model_names(), given)
    if differ:
        raise TrainerError(
            f"{ckpt['path']}: --resume continues the run with its own settings, but {', '.join(differ)}: "
            "drop these flags, or start a new run from its weights with --init"
        )
    takes = {n: getattr(options, n) for n in RESUME_TAKES}
    return dataclasses.replace(saved, **takes, schedule_steps=saved.horizon)


def initialised_model(options: TrainOptions, init: dict, given) -> ModelConfig:
    """The architecture of a run started with --init: the checkpoint's. A model flag in `given` (None:
    every model option) that differs from it is refused, naming it."""
    chosen, kept = dataclasses.asdict(options.model), init["options"]["model"]
    differ = _differing(chosen, {**chosen, **kept}, _model_names(), given)
    if differ:
        raise TrainerError(
            f"{init['path']}: --init takes the checkpoint's architecture, but {', '.join(differ)}: drop these flags"
        )
    return ModelConfig.from_dict(kept)
