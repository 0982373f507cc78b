"""`activescale export lerobot`: workspace → `export/<name>/`, LeRobot v3.0 shards and `mixture.json`.

Written with pyarrow and core.video directly (ARCHITECTURE.md §5): frame tables become `data/`
parquet, workspace mp4s are stream-copied into `videos/` (no decode, no encode) and `meta/` follows
the v3.0 layout `lerobot.datasets.LeRobotDataset` reads. Modules, by role:

- `plan`: episodes → shards (`ExportEpisode`, `ShardPlan`, names, groups, signatures, selections);
- `piece`: the per-episode stage task (`EpisodeExportJob`, `export_episode`), any executor;
- `videos`: placing, stream-copying and re-encoding a camera's mp4 (through core.video);
- `stats`: shard, episode and training-window statistics;
- `shard`: the single writer that assembles one dataset from its pieces;
- `manifest`: `mixture.json` (schemas.manifest) and its digest;
- `card`, `hub`: each shard's dataset card (`README.md`, LeRobot's template), `--push-to-hub`'s uploads;
- `openpi`, `groot`: openpi's `openpi/<shard>/norm_stats.json`, GR00T's `meta/modality.json` and tags;
- `run`: `plan_export` and `LeRobotExport` (collect, finish), no executor names;
- `check`, `verify`: `--check`; `features`: the LeRobot feature table; `options`, `ownership`,
  `integrity`, `errors`: options, the export folder, digests and rules, errors.
"""
