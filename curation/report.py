"""What `curate` kept and dropped: a text report for the terminal and a self-contained HTML page
(tables and inline SVG histograms, no scripts, no external files)."""

import html
from dataclasses import dataclass

import numpy as np
import polars as pl

from core.text import printable
from curation.quality import window_frames
from curation.select import CurateResult

TOP_TAGS = 10
TOP_CLIPS = 10
TOP_CLIP_COLUMNS = ["episode_id", "clip_start", "clip_end", "priority", "task"]


@dataclass
class Summary:
    per_source: pl.DataFrame  # source, episodes, episodes_kept, clips, clips_kept, hours, hours_kept, hours_dropped
    per_reason: pl.DataFrame  # reason, clips, episodes, hours
    outside_clips_hours: float
    kept_tags: pl.DataFrame  # tag, clips
    dropped_tags: pl.DataFrame
    top_clips: pl.DataFrame


def _tag_counts(frame: pl.DataFrame) -> pl.DataFrame:
    """The most frequent tags of `frame`'s clips (a tag in both lists counts twice). Clips are first
    counted per distinct tag lists, which few combinations make short: no per-clip explode."""
    tags = pl.concat_list(pl.col("scene_tags").fill_null([]), pl.col("activity_tags").fill_null([]))
    combinations = frame.group_by(tags.alias("tag")).agg(count=pl.len())
    return (
        combinations.explode("tag")
        .drop_nulls("tag")
        .group_by("tag")
        .agg(clips=pl.col("count").sum().cast(pl.UInt32))
        .sort(["clips", "tag"], descending=[True, False])
        .head(TOP_TAGS)
    )


def _episode_key(c: pl.DataFrame) -> str:
    """The column naming each candidate's episode: the integer catalog row where curate gave one."""
    return "_row" if "_row" in c.columns else "episode_id"


def _per_episode(c: pl.DataFrame) -> pl.DataFrame:
    """One row per episode: source, duration, hours kept, and the seconds inside its clips."""
    seconds = pl.col("clip_duration_s").fill_null(0)
    return c.group_by(_episode_key(c)).agg(
        source=pl.col("source").first(),
        duration_s=pl.col("duration_s").first(),
        kept=pl.col("kept").any(),
        hours_kept=pl.when("kept").then(seconds).otherwise(0.0).sum() / 3600,
        has_clip=pl.col("has_clip").any(),
        clip_s=pl.when("has_clip").then(seconds).otherwise(0.0).sum(),
    )


def summarize(result: CurateResult) -> Summary:
    c = result.candidates
    episodes = _per_episode(c)
    per_source = (
        episodes.group_by("source")
        .agg(
            episodes=pl.len(),
            episodes_kept=pl.col("kept").sum(),
            hours=pl.col("duration_s").sum() / 3600,
            hours_kept=pl.col("hours_kept").sum(),
        )
        .join(
            c.group_by("source").agg(
                clips=pl.col("has_clip").sum(), clips_kept=(pl.col("kept") & pl.col("has_clip")).sum()
            ),
            on="source",
        )
        .with_columns(hours_dropped=pl.col("hours") - pl.col("hours_kept"))
        .sort("source")
    )
    per_reason = (
        c.filter(~pl.col("kept"))
        .explode("failed")
        .group_by("failed")
        .agg(
            clips=pl.col("has_clip").sum(),
            episodes=pl.col(_episode_key(c)).n_unique(),
            hours=pl.col("clip_duration_s").sum() / 3600,
        )
        .rename({"failed": "reason"})
        .sort(["clips", "reason"], descending=[True, False])
    )
    outside = episodes.filter(pl.col("has_clip")).select((pl.col("duration_s") - pl.col("clip_s")).sum()).item()
    kept = c.filter(pl.col("kept"))
    order = {"by": ["priority", "episode_id", "clip_start"], "descending": [True, False, False]}
    if len(kept) > TOP_CLIPS:  # the top few without sorting every kept clip
        kept_top = kept.filter(pl.col("priority") >= kept.get_column("priority").top_k(TOP_CLIPS).min())
    else:
        kept_top = kept
    return Summary(
        per_source=per_source,
        per_reason=per_reason,
        outside_clips_hours=float(outside or 0.0) / 3600,
        kept_tags=_tag_counts(kept),
        dropped_tags=_tag_counts(c.filter(~pl.col("kept") & pl.col("has_clip"))),
        top_clips=kept_top.sort(**order).head(TOP_CLIPS).select(TOP_CLIP_COLUMNS),
    )


def _headline(result: CurateResult, s: Summary) -> list[str]:
    c = result.candidates
    kept_clips = int(c.get_column("kept").sum())
    dropped_clips = int((~c.get_column("kept") & c.get_column("has_clip")).sum())
    kept_eps, all_eps = int(s.per_source["episodes_kept"].sum()), int(s.per_source["episodes"].sum())
    kept_h, all_h = float(s.per_source["hours_kept"].sum()), float(s.per_source["hours"].sum())
    where = f"; where: {result.where}" if result.where else ""
    ranked = f"priority: nearest of {', '.join(result.tasks)}" if result.tasks else "priority: not ranked"
    lines = [
        f"selection {result.name}: kept {kept_clips} clip(s) of {kept_eps} episode(s), {kept_h:.3f} h; "
        f"dropped {dropped_clips} clip(s), {all_eps - kept_eps} episode(s) entirely, "
        f"{all_h - kept_h:.3f} h",
        f"  -> {result.path}" if result.path else "  nothing kept: no selection written",
        f"  filters: {', '.join(result.filters) or 'none'}{where}; {ranked}",
    ]
    if result.refresh.retagged or result.refresh.requality:
        lines.append(
            f"  catalog updated: {result.refresh.retagged} episode(s) re-tagged, "
            f"{result.refresh.requality} with quality figures recomputed from their frame tables"
        )
    return lines


def text_report(result: CurateResult) -> str:
    s = summarize(result)
    lines = _headline(result, s)
    lines += [
        "",
        f"{'source':<12}{'episodes kept/all':>19}{'clips kept/all':>16}{'hours kept':>12}{'hours dropped':>15}",
    ]
    for r in s.per_source.iter_rows(named=True):
        lines.append(
            f"{r['source']:<12}{r['episodes_kept']:>10}/{r['episodes']:<8}{r['clips_kept']:>8}/{r['clips']:<7}"
            f"{r['hours_kept']:>12.3f}{r['hours_dropped']:>15.3f}"
        )
    if len(s.per_reason) or s.outside_clips_hours:
        lines += ["", f"{'dropped, per reason (a clip may have several)':<64}{'clips':>7}{'episodes':>10}{'hours':>9}"]
        for r in s.per_reason.iter_rows(named=True):
            lines.append(f"  {r['reason']:<62}{r['clips']:>7}{r['episodes']:>10}{r['hours']:>9.3f}")
        label = f"outside every clip (invalid camera pose, runs < {window_frames()} frames)"
        lines.append(f"  {label:<62}{'-':>7}{'-':>10}{s.outside_clips_hours:>9.3f}")
    for title, tags in (("top tags, kept clips", s.kept_tags), ("top tags, dropped clips", s.dropped_tags)):
        if len(tags):
            lines += ["", f"{title}: " + ", ".join(f"{t} {n}" for t, n in tags.iter_rows())]
    if len(s.top_clips) and result.tasks:
        lines += ["", "highest priority:"]
        for r in s.top_clips.iter_rows(named=True):
            lines.append(
                f"  {r['priority']:.2f}  {r['episode_id']} [{r['clip_start']}, {r['clip_end']})  "
                f"{(r['task'] or '')[:60]}"
            )
    # Task texts, ids, tags and reasons come from the input data: no ESC sequence reaches the terminal.
    return "\n".join(printable(line) for line in lines)


# -- HTML -------------------------------------------------------------------------------------------

COLOURS = {"kept": "#2a9d8f", "dropped": "#e76f51"}


def svg_histogram(title: str, series: dict[str, np.ndarray], bins: np.ndarray, unit: str = "") -> str:
    """Side-by-side bars per bin for each labelled series (counts), as inline SVG."""
    width, height, pad, bottom = 520, 200, 36, 34
    counts = {label: np.histogram(np.clip(v, bins[0], bins[-1]), bins=bins)[0] for label, v in series.items()}
    top = max([int(c.max()) for c in counts.values() if len(c)] + [1])
    slot = (width - 2 * pad) / (len(bins) - 1)
    bar = slot / (len(series) + 1)
    parts = [
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" role="img" '
        f'aria-label="{html.escape(title)}">'
    ]
    parts.append(f'<text x="{pad}" y="16" font-size="13" font-weight="bold">{html.escape(title)}</text>')
    base = height - bottom
    parts.append(f'<line x1="{pad}" y1="{base}" x2="{width - pad}" y2="{base}" stroke="#444"/>')
    for k, (label, c) in enumerate(counts.items()):
        for i, n in enumerate(c):
            h = (base - 28) * n / top
            x = pad + i * slot + (k + 0.5) * bar
            parts.append(
                f'<rect x="{x:.1f}" y="{base - h:.1f}" width="{bar:.1f}" height="{h:.1f}" '
                f'fill="{COLOURS.get(label, "#888")}">'
                f"<title>{html.escape(label)}: {n} in [{bins[i]:.3g}, {bins[i + 1]:.3g}){html.escape(unit)}"
                "</title></rect>"
            )
        parts.append(
            f'<text x="{width - pad - 120 + 60 * k}" y="16" font-size="11" fill="{COLOURS.get(label, "#888")}">'
            f"■ {html.escape(label)}</text>"
        )
    for i in range(0, len(bins), max(1, (len(bins) - 1) // 5)):
        parts.append(
            f'<text x="{pad + i * slot:.1f}" y="{base + 14}" font-size="10" text-anchor="middle">{bins[i]:.3g}</text>'
        )
    parts.append(
        f'<text x="{width / 2}" y="{height - 4}" font-size="10" text-anchor="middle">{html.escape(unit.strip())}</text>'
    )
    parts.append(f'<text x="{pad - 4}" y="{base - (base - 28):.1f}" font-size="10" text-anchor="end">{top}</text>')
    parts.append("</svg>")
    return "".join(parts)


def _table(frame: pl.DataFrame, floats: int = 3) -> str:
    head = "".join(f"<th>{html.escape(c)}</th>" for c in frame.columns)
    body = []
    for row in frame.iter_rows():
        cells = []
        for v in row:
            text = f"{v:.{floats}f}" if isinstance(v, float) else ("" if v is None else str(v))
            cells.append(f"<td>{html.escape(text)}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    return f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>"


STYLE = (
    "body{font-family:system-ui,sans-serif;margin:2em;max-width:1100px;color:#222}"
    "table{border-collapse:collapse;margin:0.5em 0 1.5em}"
    "td,th{border:1px solid #ccc;padding:3px 8px;text-align:left}"
    "th{background:#f2f2f2}.figs{display:flex;flex-wrap:wrap;gap:12px}pre{background:#f7f7f7;padding:8px}"
)


def _figures(result: CurateResult) -> list[str]:
    """The report's histograms (SVG) of the clips: priority of the kept ones, kept vs dropped otherwise."""
    c = result.candidates.filter(pl.col("has_clip"))
    kept, dropped = c.filter(pl.col("kept")), c.filter(~pl.col("kept"))

    def both(column: str) -> dict[str, np.ndarray]:
        return {"kept": kept[column].fill_null(0).to_numpy(), "dropped": dropped[column].fill_null(0).to_numpy()}

    longest = float(max(c["clip_duration_s"].max() or 1.0, 1.0))
    jump_top = float(max(c["clip_max_camera_position_jump_m"].max() or 0.0, 0.2))
    return [
        svg_histogram(
            "priority of kept clips", {"kept": kept["priority"].fill_null(0).to_numpy()}, np.linspace(0, 1, 11)
        ),
        svg_histogram("clip duration", both("clip_duration_s"), np.linspace(0, longest, 11), " s"),
        svg_histogram(
            "largest camera step per clip", both("clip_max_camera_position_jump_m"), np.linspace(0, jump_top, 11), " m"
        ),
        svg_histogram("wrist coverage per clip", both("clip_wrist_coverage"), np.linspace(0, 1, 11)),
    ]


def html_report(result: CurateResult) -> str:
    """The curate report as one self-contained HTML page (tables and SVG histograms, no script)."""
    s = summarize(result)
    outside = pl.DataFrame(
        {
            "reason": [f"outside every clip (invalid camera pose, runs < {window_frames()} frames)"],
            "clips": [None],
            "episodes": [None],
            "hours": [s.outside_clips_hours],
        },
        schema=s.per_reason.schema,
    )
    top_clips = s.top_clips.with_columns(pl.col("task").fill_null("").str.slice(0, 80))
    sections = [
        f"<h1>activescale curate: {html.escape(result.name)}</h1>",
        "<pre>" + html.escape("\n".join(_headline(result, s))) + "</pre>",
        "<h2>Per source</h2>",
        _table(s.per_source),
        "<h2>Dropped, per reason</h2><p>A clip may fail several checks; each is counted.</p>",
        _table(pl.concat([s.per_reason, outside])),
        "<h2>Histograms</h2>",
        '<div class="figs">' + "".join(_figures(result)) + "</div>",
        "<h2>Top tags</h2><h3>kept clips</h3>",
        _table(s.kept_tags),
        "<h3>dropped clips</h3>",
        _table(s.dropped_tags),
    ]
    if result.tasks:
        tasks = pl.DataFrame({"task family": list(result.tasks), "description": list(result.tasks.values())})
        sections += ["<h2>Highest priority</h2>", _table(top_clips), "<h3>downstream tasks</h3>", _table(tasks)]
    filters = [result.presets.presets[f].describe() for f in result.filters]
    if filters:
        sections += ["<h2>Filters</h2>", "<pre>" + html.escape("\n".join(filters)) + "</pre>"]
    body = "\n".join(sections)
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        f"<title>curate {html.escape(result.name)}</title><style>{STYLE}</style></head>\n"
        f"<body>\n{body}\n</body></html>\n"
    )
