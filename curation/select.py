"""`activescale curate`: catalog → `selections/<name>.parquet` (one row per kept clip, schemas.SELECTION).

1. The catalog's curation columns are brought up to date: quality figures and clips are recomputed
   from the frame tables where missing (a catalog from before curation existed), cut for another
   window length, or asked for (`recompute_quality`); tags where the lexicon changed, the semantic
   classifier was unavailable at ingest, or asked for (`retag`). Changed rows are written back.
2. Every clip becomes a candidate row: the episode's catalog columns plus `clip_*` columns. Episodes
   without a clip (a human track never valid for one window, a robot episode without actions) are one
   candidate each, always dropped, so the report accounts for them.
3. Presets (`curation/presets.toml`) and `--where` (a Polars SQL predicate over the candidate
   columns) drop clips; every failed check is recorded as a reason.
4. Kept clips are ranked: the cosine similarity of the clip's text (task + the subtasks overlapping
   it) to the nearest downstream task description, clipped to [0, 1], is its `priority`.
"""

import json
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import polars as pl
import pyarrow as pa
import pyarrow.compute as pc
from numpy.typing import NDArray

import schemas
from core.errors import ActivescaleError
from core.settings import read_toml
from core.workspace import Workspace
from curation.embed import Embedder, EmbeddingError
from curation.quality import quality_from_frames, window_frames
from curation.rank import NOT_RANKED_REASON, clip_texts, kept_reasons, priorities
from curation.where import canonical_predicate
from schemas.names import selection_file
from tagging import EpisodeText, Lexicon, load_lexicon, tag_texts, tagger_name

SHIPPED_PRESETS = Path(__file__).with_name("presets.toml")
EMBEDDING_CACHE = "cache/text_embeddings.parquet"
NAME_PATTERN = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._+-]{0,99}$")
EMBODIMENTS = ("human", "robot")
RULES = {
    "require_tags": list,
    "exclude_tags": list,
    "min_camera_valid_fraction": float,
    "max_camera_position_jump_m": float,
    "max_camera_rotation_jump_rad": float,
    "min_wrist_coverage": float,
    "require_action": bool,
    "require_task_text": bool,
    "require_task_or_subtask_text": bool,
    "min_clip_s": float,
}
CLIP_FIELDS = [f.name for f in schemas.CLIP]


class CurationError(ActivescaleError, RuntimeError):
    """Curation cannot run as asked (unknown preset, bad --where, bad files, no catalog)."""


# -- presets ----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Preset:
    name: str
    description: str
    embodiments: tuple[str, ...]
    rules: dict[str, dict]  # embodiment → checks

    def describe(self) -> str:
        lines = [f"{self.name}: {self.description}"]
        for embodiment in self.embodiments:
            checks = self.rules.get(embodiment) or {}
            text = ", ".join(f"{k} = {json.dumps(v)}" for k, v in checks.items()) or "no checks"
            lines.append(f"    {embodiment}: {text}")
        return "\n".join(lines)


@dataclass(frozen=True)
class Presets:
    presets: dict[str, Preset]
    downstream: dict[str, str]  # task family → description (the default --prioritize)


def _preset(name: str, entry: dict, label: str) -> Preset:
    where = f"{label}: preset.{name}"
    if not NAME_PATTERN.match(name):
        raise CurationError(f"{where}: a preset name is letters, digits, '.', '_', '-', '+'")
    embodiments = tuple(entry.get("embodiments", EMBODIMENTS))
    unknown = set(embodiments) - set(EMBODIMENTS)
    if unknown:
        raise CurationError(f"{where}: unknown embodiments {sorted(unknown)} (known: {EMBODIMENTS})")
    extra = set(entry) - {"description", "embodiments", *EMBODIMENTS}
    if extra:
        raise CurationError(f"{where}: unknown keys {sorted(extra)}")
    rules = {}
    for embodiment in EMBODIMENTS:
        checks = dict(entry.get(embodiment, {}))
        bad = set(checks) - set(RULES)
        if bad:
            raise CurationError(f"{where}.{embodiment}: unknown checks {sorted(bad)} (known: {sorted(RULES)})")
        for key, kind in RULES.items():
            if key in checks and not (
                isinstance(checks[key], kind) or (kind is float and isinstance(checks[key], int))
            ):
                raise CurationError(f"{where}.{embodiment}.{key}: expected a {kind.__name__}, got {checks[key]!r}")
        rules[embodiment] = checks
    return Preset(name, str(entry.get("description", "")), embodiments, rules)


def load_presets(extra: Sequence[str | Path] = ()) -> Presets:
    """The shipped presets and downstream tasks, with each `extra` file's entries replacing or adding."""
    presets, downstream = {}, {}
    for path in (SHIPPED_PRESETS, *map(Path, extra)):
        data = read_toml(path, CurationError, "presets file")
        unknown = set(data) - {"preset", "downstream"}
        if unknown:
            raise CurationError(
                f"{path}: unknown top-level keys {sorted(unknown)} (expected [preset.<name>], [downstream.<name>])"
            )
        for name, entry in data.get("preset", {}).items():
            presets[name] = _preset(name, entry, str(path))
        for name, entry in data.get("downstream", {}).items():
            if not str(entry.get("description", "")).strip():
                raise CurationError(f"{path}: downstream.{name} needs a description")
            downstream[name] = str(entry["description"]).strip()
    return Presets(presets, downstream)


def read_task_descriptions(path: str | Path) -> dict[str, str]:
    """`--prioritize-file`: a TOML file with [downstream.<name>] description = "...", or text with one
    description per line ("Name: description" or just the description; '#' starts a comment)."""
    path = Path(path)
    if path.suffix == ".toml":
        data = read_toml(path, CurationError, "task descriptions file").get("downstream", {})
        out = {name: str(e.get("description", "")).strip() for name, e in data.items()}
    else:
        try:
            lines = path.read_text().splitlines()
        except OSError as exc:
            raise CurationError(f"{path}: cannot read: {exc}") from exc
        out = {}
        for line in lines:
            line = line.split("#", 1)[0].strip()
            if not line:
                continue
            name, sep, text = line.partition(":")
            if sep and text.strip() and len(name) <= 40:
                out[name.strip()] = text.strip()
            else:
                out[_short(line, 40)] = line
    out = {k: v for k, v in out.items() if v}
    if not out:
        raise CurationError(f"{path}: no task descriptions in it")
    return out


def _short(text: str, limit: int = 60) -> str:
    return text if len(text) <= limit else text[: limit - 1] + "…"


# -- catalog refresh --------------------------------------------------------------------------------


# Every catalog column --where may name: all but the per-camera records (media facts and image
# histograms, ≈ 15 kB an episode), which would be most of a large catalog.
CURATED_COLUMNS = [name for name in schemas.EPISODE.names if name != "cameras"]
# What curation itself reads of every episode: the checks', the report's, the ranking's and the
# refresh test's columns (--where adds the ones it names).
EVALUATED_COLUMNS = [
    "source", "embodiment", "duration_s", "frame_count", "fps", "clips", "clip_min_frames", "tagger",
    "scene_tags", "activity_tags", "has_task_text", "task", "tag_reasons", "subtasks",
]  # fmt: skip
REFRESH_COLUMNS = ["clip_min_frames", "tagger"]  # read to find the rows to refresh, not repeated per clip
RANKING_COLUMNS = ["tag_reasons", "subtasks"]  # the kept clips' ranking reads them, nothing else


@dataclass
class Refresh:
    requality: int = 0
    retagged: int = 0
    superseded: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))  # stale rows, read again


def where_columns(where: str | None) -> list[str]:
    """The catalog columns `where` names (clip_* columns come from `clips`)."""
    if not where:
        return []
    named = pl.sql_expr(canonical_predicate(where, candidate_columns())).meta.root_names()
    return [c for c in named if c in CURATED_COLUMNS]


def evaluated_columns(named: Sequence[str] = ()) -> list[str]:
    """The catalog columns a curation reads: EVALUATED_COLUMNS and those its --where names (`named`)."""
    return list(dict.fromkeys(["episode_id", *EVALUATED_COLUMNS, *named]))


def _needs_work(catalog: pa.Table, tagger: str, retag: bool, recompute_quality: bool) -> tuple[NDArray, NDArray]:
    """(quality to recompute, tags to redo) per row, computed in Arrow (no row becomes an object)."""
    n = catalog.num_rows
    requality = np.ones(n, bool) if recompute_quality else (
        pc.is_null(catalog.column("clips")).to_numpy(zero_copy_only=False)
        | ~pc.fill_null(pc.equal(catalog.column("clip_min_frames"), window_frames()), False).to_numpy(
            zero_copy_only=False
        )
    )  # fmt: skip
    stale_tags = np.ones(n, bool) if retag else ~pc.fill_null(
        pc.equal(catalog.column("tagger"), tagger), False
    ).to_numpy(zero_copy_only=False)  # fmt: skip
    return requality, stale_tags


def refresh_catalog(
    ws: Workspace,
    lexicon: Lexicon,
    embedder: Embedder,
    *,
    columns: Sequence[str] = tuple(EVALUATED_COLUMNS),
    retag: bool = False,
    recompute_quality: bool = False,
) -> tuple[pa.Table, Refresh]:
    """The catalog's `columns` (in its files' order) with up-to-date curation columns: the rows that
    needed work are recomputed, written back and read again; the others are read once."""
    wanted = list(dict.fromkeys(["episode_id", *columns, "clips", "clip_min_frames", "tagger"]))
    catalog = ws.episodes(columns=wanted, sort=False)
    if catalog.num_rows == 0:
        raise CurationError(f"{ws.episodes_path}: no episodes to curate (run `activescale ingest` first)")
    done = Refresh()
    tagger = tagger_name(lexicon)
    requality, stale_tags = _needs_work(catalog, tagger, retag, recompute_quality)
    todo = np.flatnonzero(requality | stale_tags)
    if not len(todo):
        return catalog, done
    ids = catalog.column("episode_id").take(pa.array(todo)).to_pylist()
    rows = ws.episodes(ids=ids).to_pylist()  # whole rows (they are written back), only these read
    by_id = dict(zip(ids, todo))
    changed: dict[str, dict] = {}
    for row in rows:
        if requality[by_id[row["episode_id"]]]:
            with ws.local_path(row["frames_path"]) as frames:
                row.update(quality_from_frames(frames, row))
            changed[row["episode_id"]] = row
            done.requality += 1
    stale = [row for row in rows if stale_tags[by_id[row["episode_id"]]]]
    if stale:
        texts = [EpisodeText.of(r.get("scene_text"), r.get("task"), r.get("subtasks")) for r in stale]
        try:
            results = tag_texts(texts, lexicon, embedder)
        except EmbeddingError as exc:
            raise CurationError(f"cannot re-tag {len(stale)} episode(s): {exc}") from exc
        for row, result in zip(stale, results):
            row.update(result.catalog_fields(tagger))
            changed[row["episode_id"]] = row
        done.retagged = len(stale)
    ws.upsert_episodes(changed.values())
    # the rows read again follow the others; the stale ones stay (a filter would copy every column)
    # and are left out of the candidates (`superseded`)
    fresh = ws.episodes(columns=wanted, ids=list(changed), sort=False)
    done.superseded = todo.astype(np.int64)
    return pa.concat_tables([catalog, fresh.select(catalog.column_names).cast(catalog.schema)]), done


# -- candidates and checks --------------------------------------------------------------------------


def candidate_columns() -> list[str]:
    """The columns of `candidate_clips`' rows, known before any catalog is read (for --where)."""
    clip = [f"clip_{name}" for name in CLIP_FIELDS if name not in ("start", "end")]
    return [c for c in CURATED_COLUMNS if c != "clips"] + clip + [
        "clip_start", "clip_end", "clip_frames", "clip_duration_s", "has_clip"
    ]  # fmt: skip


def candidate_clips(
    catalog: pa.Table,
    leave_out: Sequence[str] = (),
    row_index: str | None = None,
    skip: NDArray[np.int64] | None = None,
) -> pl.DataFrame:
    """One row per clip (episode columns + clip_*), plus one row per episode without a clip, sorted
    by episode and clip start; `leave_out`: episode columns not repeated per clip; `row_index`: a
    column of that name holds each candidate's row in `catalog`; `skip`: rows of `catalog` that are
    no candidates (superseded by a later row). The gathers are Arrow's (Polars' gather of nested
    lists is several times slower)."""
    clips = catalog.column("clips").combine_chunks()
    lengths = pc.fill_null(pc.list_value_length(clips), 0).to_numpy(zero_copy_only=False)
    parents = pc.list_parent_indices(clips).to_numpy(zero_copy_only=False)
    flat = pc.list_flatten(clips)
    without = np.flatnonzero(lengths == 0)
    rows = np.concatenate([parents, without]).astype(np.int64)  # each candidate's episode row
    has_clip = np.arange(len(rows)) < len(parents)
    if skip is not None and len(skip):
        wanted = ~np.isin(rows, skip)
        clip_rows = np.flatnonzero(wanted[: len(parents)])  # positions in `flat` of the clips kept
        rows, has_clip, without = rows[wanted], has_clip[wanted], without[~np.isin(without, skip)]
        flat = flat.take(pa.array(clip_rows))
    fields = {}
    for name in CLIP_FIELDS:
        values = flat.field(name) if len(flat) else pa.array([], schemas.CLIP.field(name).type)
        fields[name] = pa.concat_arrays([values, pa.nulls(len(without), values.type)])
    frame_count = catalog.column("frame_count").to_numpy().astype(np.int64)[rows]
    start = np.where(has_clip, fields["start"].fill_null(0).to_numpy(zero_copy_only=False), 0)
    end = np.where(has_clip, fields["end"].fill_null(0).to_numpy(zero_copy_only=False), frame_count)
    ids = pc.take(catalog.column("episode_id"), pa.array(rows))
    keys = pl.DataFrame({"id": pl.from_arrow(ids), "start": start})
    order = keys.with_row_index("i").sort(["id", "start"]).get_column("i").to_numpy()
    base = catalog.drop_columns(["clips", *(c for c in leave_out if c in catalog.column_names)])
    table = base.take(pa.array(rows[order]))
    for name in CLIP_FIELDS:
        if name not in ("start", "end"):
            table = table.append_column(f"clip_{name}", fields[name].take(pa.array(order)))
    start, end, fps = start[order], end[order], table.column("fps").to_numpy(zero_copy_only=False).astype(np.float64)
    table = (
        table.append_column("clip_start", pa.array(start.astype(np.int32)))
        .append_column("clip_end", pa.array(end.astype(np.int32)))
        .append_column("clip_frames", pa.array((end - start).astype(np.int64)))
        .append_column("clip_duration_s", pa.array((end - start) / fps))
        .append_column("has_clip", pa.array(has_clip[order]))
    )
    if row_index is not None:
        table = table.append_column(row_index, pa.array(rows[order]))
    return pl.from_arrow(table)


def _checks(preset: str, embodiment: str, rules: dict) -> list[tuple[pl.Expr, str]]:
    """(passes, reason when it does not) for each check of a preset's embodiment section."""

    def tagged(tag: str) -> pl.Expr:  # in either list (no concatenated copy of both per check)
        return pl.any_horizontal(pl.col(c).list.contains(tag).fill_null(False) for c in ("scene_tags", "activity_tags"))

    out = []
    for tag in rules.get("require_tags", []):
        out.append((tagged(tag), f"not {tag}"))
    for tag in rules.get("exclude_tags", []):
        out.append((~tagged(tag), f"{tag}"))
    limits = {
        "min_camera_valid_fraction": (lambda v: pl.col("clip_camera_valid_fraction") >= v, "camera valid < {:g}"),
        "max_camera_position_jump_m": (
            lambda v: pl.col("clip_max_camera_position_jump_m") <= v,
            "camera jump > {:g} m",
        ),
        "max_camera_rotation_jump_rad": (
            lambda v: pl.col("clip_max_camera_rotation_jump_rad") <= v,
            "camera rotation jump > {:g} rad",
        ),
        "min_wrist_coverage": (lambda v: pl.col("clip_wrist_coverage") >= v, "wrist coverage < {:g}"),
        "min_clip_s": (lambda v: pl.col("clip_duration_s") >= v, "clip < {:g} s"),
    }
    # A check of the clip's own values cannot fail a row without a clip (its clip_* values are null):
    # that row is dropped, and reported, as "no clip"; the checks it can fail still name themselves.
    has_clip = pl.col("has_clip").fill_null(False)

    def of_clip(passes: pl.Expr) -> pl.Expr:
        return passes.fill_null(False) | ~has_clip

    for key, (passes, reason) in limits.items():
        if key in rules:
            out.append((of_clip(passes(float(rules[key]))), reason.format(float(rules[key]))))
    if rules.get("require_action"):
        out.append((of_clip(pl.col("clip_action_coverage") > 0), "no action"))
    if rules.get("require_task_text"):
        out.append((pl.col("has_task_text"), "no task text"))
    if rules.get("require_task_or_subtask_text"):
        subtask_text = (has_clip & pl.col("clip_has_subtask_text")).fill_null(False)
        out.append((pl.col("has_task_text") | subtask_text, "no task or subtask text"))
    return [(ok.fill_null(False), f"{preset}: {reason}") for ok, reason in out]


def _drop_rules(presets: Presets, filters: Sequence[str], where: str | None, candidates: pl.DataFrame):
    """(fails, reason) per rule: a boolean expression and the reason it gives a clip it drops."""
    no_clip = ~pl.col("has_clip")
    human = pl.col("embodiment") == "human"
    rules = [
        (no_clip & human, pl.lit(f"no clip: no valid camera run of {window_frames()} frames")),
        (no_clip & ~human.fill_null(False), pl.lit("no clip: no action")),
    ]
    for name in filters:
        preset = presets.presets.get(name)
        if preset is None:
            raise CurationError(
                f"no preset named {name!r} (have {', '.join(sorted(presets.presets))}; see --list-presets)"
            )
        outside = ~pl.col("embodiment").is_in(list(preset.embodiments))
        rules.append((outside, pl.format(f"{name}: {{}} episodes not kept", pl.col("embodiment"))))
        for embodiment in preset.embodiments:
            for ok, reason in _checks(name, embodiment, preset.rules.get(embodiment, {})):
                rules.append(((pl.col("embodiment") == embodiment) & ~ok, pl.lit(reason)))
    if where:
        rules.append((~where_predicate(where, candidates).fill_null(False), pl.lit(f"where: {where}")))
    return [(fails.fill_null(False), reason) for fails, reason in rules]


def evaluate(candidates: pl.DataFrame, presets: Presets, filters: Sequence[str], where: str | None) -> pl.DataFrame:
    """Adds `kept` and `failed` (every reason a clip is dropped; empty for the kept ones), the kept
    clips first, each part in the candidates' order. The reasons are built for dropped clips only."""
    rules = _drop_rules(presets, filters, where, candidates)
    try:
        judged = candidates.with_columns(kept=~pl.any_horizontal([fails for fails, _ in rules]))
        dropped = judged.filter(~pl.col("kept")).with_columns(
            failed=pl.concat_list([pl.when(fails).then(reason) for fails, reason in rules]).list.drop_nulls()
        )
    except pl.exceptions.PolarsError as exc:
        if not where:
            raise
        # Polars' message can quote row values (a failed cast lists them): name only its kind
        raise CurationError(
            f"--where {where!r}: cannot be evaluated on the catalog's values ({type(exc).__name__})"
        ) from exc
    kept = judged.filter(pl.col("kept")).with_columns(failed=pl.lit([], dtype=pl.List(pl.String)))
    return pl.concat([kept, dropped.select(kept.columns)])


def _type_name(dtype: pl.DataType) -> str:
    """`String`, `List(String)`, `Struct` (a struct's fields left out: the message stays one short line)."""
    if isinstance(dtype, pl.List) and not dtype.inner.is_nested():
        return str(dtype)
    return str(dtype.base_type() if dtype.is_nested() else dtype)


def where_predicate(where: str, candidates: pl.DataFrame) -> pl.Expr:
    """`--where` as a Polars expression: parsed and re-written by `curation.where` (no subquery, table
    function or unknown name gets through), then tried on the candidates' schema alone (no rows), so
    a type error is reported with Polars' words but can never quote a value."""
    canonical = canonical_predicate(where, candidates.columns)
    try:
        predicate = pl.sql_expr(canonical)
        candidates.clear().select(predicate.fill_null(False))
    except pl.exceptions.PolarsError as exc:
        first = str(exc).strip().splitlines()[0]
        types = ", ".join(f"{name} {_type_name(dtype)}" for name, dtype in candidates.schema.items())
        raise CurationError(f"--where {where!r}: {first} (columns: {types})") from exc
    return predicate


# -- the command ------------------------------------------------------------------------------------


@dataclass
class CurateResult:
    name: str
    path: Path | str | None  # None when nothing was kept (no selection written); a URI string off local disk
    candidates: pl.DataFrame  # every candidate with failed, kept, priority, reasons
    filters: list[str]
    where: str | None
    tasks: dict[str, str] | None  # None: --no-priority
    refresh: Refresh
    presets: Presets

    @property
    def kept(self) -> pl.DataFrame:
        return self.candidates.filter(pl.col("kept"))


@dataclass
class _Request:
    filters: list[str]
    where: str | None
    tasks: dict[str, str] | None
    presets: Presets


def _ranked(kept: pl.DataFrame, request: _Request, embedder: Embedder) -> pl.DataFrame:
    """`kept` with `priority` and `reasons` (why it is kept, then why it ranks where it does)."""
    if request.tasks:
        try:
            ranked = priorities(clip_texts(kept), request.tasks, embedder)
        except EmbeddingError as exc:
            raise CurationError(f"cannot rank clips (--no-priority skips it): {exc}") from exc
    else:
        ranked = pl.DataFrame(
            {"priority": np.ones(len(kept)), "priority_reason": [NOT_RANKED_REASON] * len(kept)},
            schema={"priority": pl.Float64, "priority_reason": pl.String},
        )
    embodiments = sorted({e for f in request.filters for e in request.presets.presets[f].embodiments})
    why = kept_reasons(request.filters, request.presets.presets, request.where, embodiments)
    return (
        kept.with_columns(ranked)
        .with_columns(reasons=pl.concat_list(why, pl.col("priority_reason")))
        .drop("priority_reason")
    )


def _write_selection(ws: Workspace, name: str, kept: pl.DataFrame) -> Path | str:
    """`selections/<name>.parquet` (schemas.SELECTION); its local path, or its URI off local disk."""
    columns = kept.select(schemas.SELECTION.names).to_arrow()
    selection = pa.table([columns.column(f.name).cast(f.type) for f in schemas.SELECTION], schema=schemas.SELECTION)
    rel = selection_file(name)
    try:
        ws.write_table(selection, rel)
    except OSError as exc:  # a read-only workspace, a full disk: one line naming the selection
        raise CurationError(f"{ws.join(rel)}: cannot write the selection ({exc.strerror or exc})") from exc
    return ws.path(rel) if ws.is_local else ws.join(rel)


def _checked_request(
    name: str | None, filters: Sequence[str], where: str | None, preset_files: Sequence[str | Path]
) -> tuple[str, Presets]:
    """The selection's name and the presets, refused (before any work) when a name, preset or --where is wrong."""
    name = name or ("+".join(filters) if filters else "curated")
    if not NAME_PATTERN.match(name):
        raise CurationError(f"invalid selection name {name!r}: letters, digits, '.', '_', '-', '+' (at most 100)")
    if where:
        canonical_predicate(where, candidate_columns())  # a query or unknown name is refused before any work
    presets = load_presets(preset_files)
    for f in filters:
        if f not in presets.presets:
            raise CurationError(
                f"no preset named {f!r} (have {', '.join(sorted(presets.presets))}; see --list-presets)"
            )
    return name, presets


def curate(
    ws: Workspace,
    *,
    filters: Sequence[str] = (),
    where: str | None = None,
    tasks: dict[str, str] | None = None,
    prioritize_clips: bool = True,
    name: str | None = None,
    retag: bool = False,
    recompute_quality: bool = False,
    lexicon_files: Sequence[str | Path] = (),
    preset_files: Sequence[str | Path] = (),
) -> CurateResult:
    """Refresh the catalog, filter its clips, rank the kept ones and write `selections/<name>.parquet`."""
    name, presets = _checked_request(name, filters, where, preset_files)
    try:
        lexicon = load_lexicon(lexicon_files)
    except ValueError as exc:
        raise CurationError(str(exc)) from exc
    # The embedding cache is a local file: a workspace elsewhere keeps its vectors in memory only.
    embedder = Embedder(ws.root / EMBEDDING_CACHE if ws.is_local else None)
    named = where_columns(where)
    catalog, refresh = refresh_catalog(
        ws, lexicon, embedder, columns=evaluated_columns(named), retag=retag, recompute_quality=recompute_quality
    )
    # the ranking's columns join the kept clips only (a gather of every candidate's lists costs seconds)
    ranking = [c for c in RANKING_COLUMNS if c not in named]
    refresh_only = [c for c in REFRESH_COLUMNS if c not in named]
    candidates = candidate_clips(
        catalog, leave_out=[*ranking, *refresh_only], row_index="_row", skip=refresh.superseded
    )
    candidates = evaluate(candidates, presets, filters, where)
    kept = candidates.filter(pl.col("kept"))
    if ranking:  # the kept clips' rows of those columns, gathered by Arrow
        texts = catalog.select(ranking).take(kept.get_column("_row").to_arrow())
        kept = kept.hstack(pl.from_arrow(texts).get_columns())
    del catalog  # candidates keep `_row`: the report's integer episode key
    request = _Request(list(filters), where, (tasks or presets.downstream) if prioritize_clips else None, presets)
    kept = _ranked(kept, request, embedder)
    embedder.save()
    candidates = candidates.join(
        kept.select(["episode_id", "clip_start", "priority", "reasons"]),
        on=["episode_id", "clip_start"],
        how="left",
        maintain_order="left",
    )
    path = _write_selection(ws, name, kept) if len(kept) else None
    return CurateResult(name, path, candidates, list(filters), where, request.tasks, refresh, presets)
