"""The kept clips' priority and reasons, as column expressions over every kept clip at once.

A selection of a million clips is built without a Python object per clip: the clip's text (task and
the subtasks overlapping it), its similarity to the downstream tasks (one embedding per distinct
text), and the reasons it was kept (the checks it passed, the reasons of the tags they needed, its
quality figures) are Polars expressions and joins.
"""

from collections.abc import Mapping, Sequence
from typing import Protocol

import numpy as np
import polars as pl

NO_TEXT_REASON = "priority 0: no task or subtask text"
NOT_RANKED_REASON = "priority 1: not ranked (--no-priority)"


class Embeds(Protocol):
    def embed(self, texts: list[str]) -> np.ndarray: ...


class Checks(Protocol):
    """A preset's rules per embodiment (curation.select.Preset)."""

    rules: dict


def _part(text: pl.Expr) -> pl.Expr:
    """One piece of a clip's text: trimmed, without trailing spaces and full stops."""
    return text.fill_null("").str.strip_chars().str.strip_chars_end(" .")


def clip_texts(kept: pl.DataFrame) -> pl.Series:
    """Per kept clip (row order): its task and the texts of the subtasks overlapping [clip_start,
    clip_end), in order, each once, joined by ". " ("" when there is none)."""
    span = pl.element().struct
    overlapping = pl.col("subtasks").list.eval(
        _part(
            pl.element()
            .filter((span.field("start") < pl.col("clip_end")) & (span.field("end") > pl.col("clip_start")))
            .struct.field("text")
        )
    )
    parts = pl.concat_list(_part(pl.col("task")), overlapping.fill_null([]))
    text = parts.list.eval(pl.element().filter(pl.element() != "")).list.unique(maintain_order=True).list.join(". ")
    return kept.select(text.alias("text")).get_column("text").fill_null("")


def priorities(texts: pl.Series, tasks: Mapping[str, str], embedder: Embeds) -> pl.DataFrame:
    """`priority` in [0, 1] (the similarity of each text to its nearest task description, rounded to
    4 places) and `priority_reason`, per text in order; one embedding per distinct text."""
    names = list(tasks)
    distinct = texts.filter(texts != "").unique(maintain_order=True).to_list()
    task_vectors = embedder.embed([tasks[n] for n in names])
    if distinct:
        similarity = np.asarray(embedder.embed(distinct)) @ np.asarray(task_vectors).T
        best = np.argmax(similarity, axis=1)
        nearest = np.clip(similarity[np.arange(len(distinct)), best], 0.0, 1.0).astype(np.float64)
        value = np.array([round(float(v), 4) for v in nearest])  # Python's rounding, once per distinct text
    else:
        best, value = np.zeros(0, np.int64), np.zeros(0)
    per_text = pl.DataFrame(
        {
            "text": distinct,
            "priority": value.astype(np.float64),
            "priority_reason": [f"priority {v:.2f}: nearest downstream task {names[b]}" for v, b in zip(value, best)],
        },
        schema={"text": pl.String, "priority": pl.Float64, "priority_reason": pl.String},
    )
    ranked = pl.DataFrame({"text": texts}).join(per_text, on="text", how="left", maintain_order="left")
    return ranked.select(pl.col("priority").fill_null(0.0), pl.col("priority_reason").fill_null(NO_TEXT_REASON))


def _fixed(value: pl.Expr, decimals: int) -> pl.Expr:
    """`value` as text with `decimals` places, as Python's `f"{value:.{decimals}f}"` writes it
    (halves rounded away from zero: a tie reads one last digit up where Python rounds to even)."""
    scale = 10**decimals
    scaled = (value * scale).round(0)
    digits = scaled.abs().cast(pl.Int64)
    sign = pl.when(scaled < 0).then(pl.lit("-")).otherwise(pl.lit(""))
    text = pl.format("{}{}.{}", sign, digits // scale, (digits % scale).cast(pl.String).str.zfill(decimals))
    return (
        pl.when(value.is_nan())
        .then(pl.lit("nan"))
        .when(value.is_infinite())
        .then(pl.when(value > 0).then(pl.lit("inf")).otherwise(pl.lit("-inf")))
        .otherwise(text)
    )


def _tag_reason(tag: str) -> pl.Expr:
    """The reason the episode's tagger gave for `tag` ("?" when it gave none)."""
    found = (
        pl.col("tag_reasons")
        .list.eval(pl.element().filter(pl.element().struct.field("tag") == tag).struct.field("reason"))
        .list.last()
    )
    return pl.format("{}: {}", pl.lit(tag), found.fill_null("?"))


def _filter_reasons(name: str, embodiment: str, checks: dict) -> list[pl.Expr]:
    listed = ", ".join(checks) or "none"
    head = pl.lit(f"filter {name}: passed {len(checks)} {embodiment} check(s) ({listed})")
    return [head, *(_tag_reason(tag) for tag in checks.get("require_tags", []))]


def kept_reasons(
    filters: Sequence[str], presets: Mapping[str, Checks], where: str | None, embodiments: Sequence[str]
) -> pl.Expr:
    """Why each kept clip is in the selection: per filter the checks its embodiment passed and the
    reasons of the tags they needed, the --where, and its quality figures; each reason once."""
    per_embodiment: list[tuple[str, list[pl.Expr]]] = []
    for embodiment in embodiments:
        parts: list[pl.Expr] = []
        for name in filters:
            parts += _filter_reasons(name, embodiment, presets[name].rules.get(embodiment, {}))
        per_embodiment.append((embodiment, parts))
    quality = pl.format(
        "clip [{}, {}): camera valid {}, largest camera step {} m / {} rad, wrist coverage {}",
        pl.col("clip_start"),
        pl.col("clip_end"),
        _fixed(pl.col("clip_camera_valid_fraction"), 2),
        _fixed(pl.col("clip_max_camera_position_jump_m"), 3),
        _fixed(pl.col("clip_max_camera_rotation_jump_rad"), 3),
        _fixed(pl.col("clip_wrist_coverage"), 2),
    )
    tail = [*([pl.lit(f"where {where}")] if where else []), quality]
    only_tail = pl.concat_list(tail)
    if not filters or not per_embodiment:
        return only_tail.list.unique(maintain_order=True)
    # a kept clip's embodiment is one every filter keeps (the others fail the filter)
    (first, first_parts), *others = per_embodiment
    chosen = pl.when(pl.col("embodiment") == first).then(pl.concat_list([*first_parts, *tail]))
    for embodiment, parts in others:
        chosen = chosen.when(pl.col("embodiment") == embodiment).then(pl.concat_list([*parts, *tail]))
    return chosen.otherwise(only_tail).list.unique(maintain_order=True)
