"""Curation (ARCHITECTURE.md §3): scene/activity tags from text, quality figures and clips, filter
presets, semantic priority, and the `selections/<name>.parquet` that export reads.

- `tags`: lexicon (`lexicon.toml`) and the semantic fallback (`embed`: all-MiniLM-L6-v2, offline)
- `quality`: clips and quality figures from the frame arrays (ingest and `curate` alike)
- `select`: `activescale curate` (presets in `presets.toml`, --where, --prioritize)
- `report`: the text and HTML reports
"""
