"""Curation (ARCHITECTURE.md §3): scene/activity tags from text, quality figures and clips, filter
presets, semantic priority, and the `selections/<name>.parquet` that export reads.

- tags come from `tagging` (the lexicon, shared with ingest); `embed` is its semantic fallback
  (all-MiniLM-L6-v2, offline)
- `quality`: clips and quality figures read back from frame tables (computed by `transforms.quality`,
  as ingest does)
- `select`: `activescale curate` (presets in `presets.toml`, --where, --prioritize)
- `report`: the text and HTML reports
"""
