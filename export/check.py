"""`activescale export lerobot --check DIR`: re-open an export and verify it, shard by shard.

For each shard: it loads with `LeRobotDataset` (offline, PyAV); `info.json` totals equal the episode
table and the data rows; each episode's rows have frame_index 0..n-1 and timestamp = frame_index/fps;
each camera's mp4 holds exactly `length` packets between the episode's from/to timestamps and a
sample of frames decodes through LeRobot; `stats.json` and every episode's `stats/*` columns equal
statistics recomputed from the data.

LeRobot's own validation paths run too, so a shard LeRobot's tools reject never passes: the stats
validation its aggregation runs (`aggregate_stats`) on `stats.json` and on the per-episode columns its
delete / split / merge tools rebuild `stats.json` from; the pre-processor a policy builds from the
shard's features and stats (ACT's, as `lerobot-train` makes it) on a batch; and, for a mixture,
`MultiLeRobotDataset` over every shard. For the mixture: every listed shard exists with the frames and
episodes the manifest says, and the weights sum to 1. Returns the problems found (empty = healthy).

A v2.1 shard (`--format v2.1`) is first converted by LeRobot's own converter into a temporary folder
(export/legacy.py `lerobot_views`); LeRobot's loader and the checks of its files run on that conversion,
the record, values, statistics files and v2.1's own tables on the shard itself.
"""

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

import schemas
from core.video import VideoError, packets_between
from export.groot import shard_modality_problems
from export.legacy import lerobot_views, v21_problems, v21_stats_as_lerobot
from export.openpi import norm_stats_problems
from export.stats import window_arrays
from export.verify import check_against_record, check_manifest, check_values, manifest_shards, shard_data
from schemas.arrow import list_rows
from schemas.manifest import Manifest, ManifestError, ShardEntry, read_manifest
from schemas.names import MIXTURE_FILE
from transforms.sketch import QUANTILE_KEYS, quantiles_within_bound
from transforms.stats import STAT_KEYS, feature_stats, fill_unsupervised, vector_stats

DECODE_SAMPLES = 3  # frames per camera decoded through LeRobot


@dataclass
class CheckReport:
    root: Path
    shards: list[str] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems

    def text(self) -> str:
        head = f"checked {len(self.shards)} shard(s) in {self.root}: " + (
            "OK" if self.ok else f"{len(self.problems)} problem(s)"
        )
        return "\n".join([head, *(f"  PROBLEM {p}" for p in self.problems)])


def check_shard(shard: Path, report: CheckReport, view: Path | None = None) -> dict[str, Any] | None:
    """Check one shard (the module's list); returns its frame and episode counts, None where it does
    not load. `view`: the shard as LeRobot opens it where that is another folder (a v2.1 shard's
    conversion to v3.0); LeRobot's loader, meta/episodes and the videos are read there."""
    view = view or shard
    opened = _open_shard(view, report.problems)
    if opened is None:
        return None
    info, ds = opened
    name, problems = shard.name, report.problems
    episodes = ds.meta.episodes.to_pandas() if hasattr(ds.meta.episodes, "to_pandas") else ds.meta.episodes
    table = shard_data(shard)
    check_against_record(shard, table, problems)  # what export recorded: files, episodes' rows and tasks
    check_values(shard, table, problems)  # no NaN marked valid; the valid counts
    own_features = json.loads((shard / "meta/info.json").read_text())["features"]
    problems += shard_modality_problems(shard, own_features, table.column_names)  # GR00T's modality.json
    problems += v21_problems(shard, table) if view != shard else []
    data = table.to_pandas()
    lengths = [int(x) for x in episodes["length"]]
    _check_totals(name, info, lengths, len(data), problems)
    for _, row in episodes.iterrows():
        _check_episode(view, info, row, data, problems)
    _check_decodes(ds, info, episodes, lengths, len(data), problems)
    stats = json.loads((shard / "meta/stats.json").read_text())  # ours: a conversion aggregates its own
    if view != shard:  # v2.1: counts per dimension, for GR00T
        stats = v21_stats_as_lerobot(name, stats, problems)
    _check_policy_inputs(ds, problems)
    missing = [k for k in schemas.EXPORT_FEATURES.values() if k not in info["features"]]
    _check_lerobot_stats(view, info, stats, data if not missing else None, problems)
    if missing:
        problems.append(f"{name}: has no feature {', '.join(missing)} (an export of another activescale version?)")
    else:
        _check_vector_stats(shard, info, stats, data, problems)
        _check_image_stats(view, info, stats, problems)
    report.shards.append(name)
    return {"frames": len(data), "episodes": len(lengths), "lengths": lengths}


def _open_shard(shard: Path, problems: list[str]) -> tuple[dict[str, Any], Any] | None:
    """info.json and the shard as `LeRobotDataset` (offline, PyAV), or None with the problem noted."""
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    from lerobot.datasets import LeRobotDataset

    name = shard.name
    missing = _missing_files(shard)
    if missing:  # LeRobot would turn these into a Hub download attempt ("OfflineModeIsEnabled")
        problems.append(
            f"{name}: missing file(s) {', '.join(missing[:5])}"
            + (f" and {len(missing) - 5} more" if len(missing) > 5 else "")
        )
        return None
    try:
        info = json.loads((shard / "meta/info.json").read_text())
        ds = LeRobotDataset(f"activescale/{name}", root=shard, video_backend="pyav")
    except Exception as exc:  # any failure to open is the finding
        problems.append(f"{name}: does not load in LeRobotDataset: {type(exc).__name__}: {exc}")
        return None
    return info, ds


def _check_totals(name: str, info: dict[str, Any], lengths: list[int], rows: int, problems: list[str]) -> None:
    if info["total_frames"] != sum(lengths) or rows != sum(lengths):
        problems.append(
            f"{name}: info.json says {info['total_frames']} frames, episodes sum to {sum(lengths)}, "
            f"data has {rows} rows"
        )
    if info["total_episodes"] != len(lengths):
        problems.append(f"{name}: info.json says {info['total_episodes']} episodes, meta/episodes has {len(lengths)}")


def _video_keys(info: dict[str, Any]) -> list[str]:
    return [k for k, f in info["features"].items() if f.get("dtype") == "video"]


def _check_episode(shard: Path, info: dict[str, Any], row: Any, data: Any, problems: list[str]) -> None:
    """One episode's rows (frame_index 0..n-1, timestamp = frame_index / fps) and each camera's
    packets between its from/to timestamps."""
    name, fps = shard.name, info["fps"]
    ep = int(row["episode_index"])
    rows = data[data["episode_index"] == ep]
    n = int(row["length"])
    frame_index = rows["frame_index"].to_numpy()
    if len(rows) != n or not np.array_equal(frame_index, np.arange(n)):
        problems.append(f"{name}: episode {ep}: {len(rows)} rows / frame_index not 0..{n - 1}")
        return
    if not np.allclose(rows["timestamp"].to_numpy(), frame_index / fps, atol=1e-4):
        problems.append(f"{name}: episode {ep}: timestamps are not frame_index / {fps}")
    for key in _video_keys(info):
        path = shard / info["video_path"].format(
            video_key=key,
            chunk_index=int(row[f"videos/{key}/chunk_index"]),
            file_index=int(row[f"videos/{key}/file_index"]),
        )
        start, end = float(row[f"videos/{key}/from_timestamp"]), float(row[f"videos/{key}/to_timestamp"])
        try:
            count = packets_between(path, start, end)
        except (VideoError, OSError, ValueError) as exc:  # ValueError: e.g. metadata that is not UTF-8
            problems.append(f"{name}: episode {ep}: {key}: {path.name} unreadable ({exc})")
            continue
        if count != n:
            problems.append(
                f"{name}: episode {ep}: {key} has {count} frames in [{start:.3f}, {end:.3f}) s, the episode {n}"
            )


def _check_decodes(
    ds: Any, info: dict[str, Any], episodes: Any, lengths: list[int], rows: int, problems: list[str]
) -> None:
    """A sample of frames decodes through LeRobot at the size info.json says."""
    name = ds.root.name
    first = [int(x) for x in episodes["dataset_from_index"]]
    for pick in sorted({first[0], first[-1] + lengths[-1] - 1, rows // 2})[:DECODE_SAMPLES]:
        try:
            item = ds[pick]
            for key in _video_keys(info):
                h, w = info["features"][key]["shape"][:2]
                if tuple(item[key].shape) != (3, h, w):
                    problems.append(
                        f"{name}: frame {pick}: {key} decodes as {tuple(item[key].shape)}, expected (3, {h}, {w})"
                    )
        except Exception as exc:
            problems.append(f"{name}: frame {pick} does not decode: {type(exc).__name__}: {exc}")


def _check_vector_stats(
    shard: Path, info: dict[str, Any], stats: dict[str, Any], data: Any, problems: list[str]
) -> None:
    """stats.json against statistics recomputed from the data, every statistic of every vector feature."""
    rank_error = _rank_error(_stats_notes(shard).get("quantile_method"))
    for key in _vector_features(info, data):
        want, _ = _recompute(data, key)
        got = stats.get(key, {})
        bad = [s for s in MOMENT_KEYS if not np.allclose(got.get(s, np.nan), want[s], atol=1e-5, rtol=1e-5)]
        if not bad:
            values, valid = _values(data, key)
            bad = (
                quantiles_within_bound(values, got, rank_error, valid)
                if all(k in got for k in QUANTILE_KEYS)
                else ["q01"]
            )
        if bad:
            problems.append(f"{shard.name}: stats.json {key}.{bad[0]} differs from the data")


def _vector_features(info: dict, data) -> list[str]:
    return [k for k in _stat_features(info) if info["features"][k]["dtype"] not in ("video", "image") and k in data]


MOMENT_KEYS = ("min", "max", "mean", "std", "count")


def _values(rows, key: str) -> tuple[np.ndarray, np.ndarray | None]:
    """`key`'s values in `rows` (a DataFrame of the shard's data) and its validity, [N, D] each."""
    column = rows[key].to_numpy()
    values = np.stack(column).astype(np.float64) if column.dtype == object else column.astype(np.float64)
    values = values.reshape(len(values), -1)
    mask_key = schemas.EXPORT_VALIDITY.get(key)
    if mask_key is None:
        return values, None
    flags = rows[mask_key].to_numpy()
    valid = (np.stack(flags) if flags.dtype == object else flags).astype(bool).reshape(len(values), -1)
    return values, np.repeat(valid[:, :1], values.shape[1], axis=1) if valid.shape[1] != values.shape[1] else valid


def _recompute(rows, key: str) -> tuple[dict, list[int] | None]:
    """`key`'s statistics over `rows` (a DataFrame of the shard's data), masked values excluded."""
    return feature_stats(*_values(rows, key))


def _stats_notes(shard: Path) -> dict:
    try:
        return json.loads((shard / "meta" / "activescale_stats.json").read_text())
    except (OSError, ValueError):
        return {}


def _rank_error(note: dict | None) -> dict | float:
    """The rank error a statistics file states for its quantiles (0 where they are exact)."""
    note = note or {}
    return note.get("rank_error", 0.0) if note.get("quantiles") not in (None, "exact") else 0.0


def _check_image_stats(shard: Path, info: dict, stats: dict, problems: list[str]) -> None:
    """Each camera's statistics, per episode (meta/episodes) and for the shard (stats.json), against the
    frames of the exported video sampled as export samples them: an edited image stat, or videos swapped
    between episodes, shows up here."""
    from core.video import sample_frames
    from transforms.stats import IMAGE_STAT_WIDTH, histogram_stats, image_histogram, image_sample_indices

    fps = info["fps"]
    columns = pa.concat_tables([pq.read_table(p) for p in sorted((shard / "meta" / "episodes").rglob("*.parquet"))])
    rows = columns.to_pylist()
    for key in [k for k, f in info["features"].items() if f["dtype"] == "video"]:
        total, frames = np.zeros((3, 256), dtype=np.int64), 0
        for row in rows:
            path = shard / info["video_path"].format(
                video_key=key, chunk_index=row[f"videos/{key}/chunk_index"], file_index=row[f"videos/{key}/file_index"]
            )
            offset = round(float(row[f"videos/{key}/from_timestamp"]) * fps)
            picks = image_sample_indices(int(row["length"])) + offset
            try:
                samples = sample_frames(path, picks, fps, IMAGE_STAT_WIDTH)
            except Exception as exc:  # reported by the frame counts above
                problems.append(f"{shard.name}: episode {row['episode_index']}: {key}: cannot sample frames ({exc})")
                return
            counts = image_histogram(samples)
            total += counts
            frames += len(samples)
            want = histogram_stats(counts, len(samples))
            bad = [
                s
                for s in STAT_KEYS
                if f"stats/{key}/{s}" in row and not np.allclose(row[f"stats/{key}/{s}"], want[s], atol=1e-6)
            ]
            if bad:
                problems.append(
                    f"{shard.name}: episode {row['episode_index']}: {key} stats/{bad[0]} differs from its video's "
                    "frames (an edited statistic, or another episode's video)"
                )
        want = histogram_stats(total, frames)
        bad = [s for s in STAT_KEYS if not np.allclose(stats.get(key, {}).get(s, np.nan), want[s], atol=1e-6)]
        if bad:
            problems.append(f"{shard.name}: stats.json {key}.{bad[0]} differs from the videos' frames")


_WINDOW_COLUMNS = [
    schemas.EXPORT_FEATURES[c]
    for c in ("state", "state_mask", "action", "action_mask", "camera_pose", "camera_pose_valid")
]


def _source_windows(root: Path, shards: list[ShardEntry], source: str, reanchor: set[str]) -> dict[str, list[Any]]:
    """The training windows of every episode of `source`'s shards, as export computes them:
    part -> (values, mask, weights) per episode."""
    parts: dict[str, list[Any]] = {"state": [], "action": []}
    for entry in shards:
        if entry["source"] != source or not (root / entry["path"] / "data").is_dir():
            continue
        files = sorted((root / entry["path"] / "data").rglob("*.parquet"))
        table = pa.concat_tables([pq.read_table(p, columns=["episode_index", *_WINDOW_COLUMNS]) for p in files])
        episode = table.column("episode_index").to_numpy()
        for e in np.unique(episode):
            rows = table.filter(pa.array(episode == e))
            arrays = window_arrays(
                {key: list_rows(rows.column(key)) for key in _WINDOW_COLUMNS}, entry["group"] in reanchor
            )
            for part in parts:
                weight = arrays.get(f"{part}_weight")
                n = len(arrays[part])
                parts[part].append(
                    (arrays[part], arrays[f"{part}_mask"], np.ones(n, np.int64) if weight is None else weight)
                )
    return parts


def _check_normalization(root: Path, manifest: Manifest, problems: list[str]) -> None:
    """mixture.json's per-source normalization (what the trainer normalizes with) against the training
    windows recomputed from the shards, the way export computes them."""
    reanchor = set(manifest["window"].get("reanchor_groups", ["human"]))
    for source, wanted in sorted(manifest.get("normalization", {}).items()):
        parts = _source_windows(root, manifest["shards"], source, reanchor)
        rank_error = _rank_error(wanted.get("method"))
        for part, pieces in parts.items():
            if not pieces:
                continue
            values, mask, weights = (np.concatenate([p[i] for p in pieces]) for i in range(3))
            exact = vector_stats(values, mask, weights)
            stored = wanted.get(part, {})
            bad = [k for k in MOMENT_KEYS if not np.allclose(stored.get(k, np.nan), exact[k], atol=1e-5, rtol=1e-5)]
            if not bad:
                bad = (
                    quantiles_within_bound(values, stored, rank_error, mask, weights)
                    if all(k in stored for k in QUANTILE_KEYS)
                    else ["q01"]
                )
            if bad:
                problems.append(
                    f"mixture.json: normalization[{source}].{part}.{bad[0]} differs from the shards' training windows"
                )


def _missing_files(shard: Path) -> list[str]:
    """The files a shard's metadata names that are not there (relative to the shard)."""
    for rel in ("meta/info.json", "meta/stats.json", "meta/tasks.parquet"):
        if not (shard / rel).is_file():
            return [rel]
    episodes_files = sorted((shard / "meta" / "episodes").rglob("*.parquet"))
    if not episodes_files:
        return ["meta/episodes/chunk-000/file-000.parquet"]
    try:
        info = json.loads((shard / "meta/info.json").read_text())
        rows = pa.concat_tables([pq.read_table(p) for p in episodes_files]).to_pylist()
    except (ValueError, OSError, pa.ArrowException):
        return []  # unreadable, not missing: LeRobot's load reports it
    keys = [k for k, f in info.get("features", {}).items() if f.get("dtype") == "video"]
    wanted = set()
    for row in rows:
        if "data/chunk_index" in row:
            wanted.add(info["data_path"].format(chunk_index=row["data/chunk_index"], file_index=row["data/file_index"]))
        for key in keys:
            if f"videos/{key}/chunk_index" in row and info.get("video_path"):
                wanted.add(
                    info["video_path"].format(
                        video_key=key,
                        chunk_index=row[f"videos/{key}/chunk_index"],
                        file_index=row[f"videos/{key}/file_index"],
                    )
                )
    return sorted(rel for rel in wanted if not (shard / rel).is_file())


def _stat_features(info: dict) -> list[str]:
    """The features LeRobot keeps statistics of (all but text)."""
    return [k for k, f in info["features"].items() if f["dtype"] not in ("string", "language")]


def _check_lerobot_stats(shard: Path, info: dict, stats: dict, data, problems: list[str]) -> None:
    """stats.json and meta/episodes' stats/* columns through LeRobot's own validation, and (given the
    shard's rows as `data`) the per-episode state/action statistics against each episode's rows."""
    from lerobot.datasets.compute_stats import aggregate_stats
    from lerobot.datasets.io_utils import cast_stats_to_numpy

    name = shard.name
    for key in _stat_features(info):
        missing = [s for s in STAT_KEYS if s not in stats.get(key, {})]
        if missing:
            problems.append(f"{name}: stats.json has no {', '.join(missing)} for {key} (LeRobot normalizes from them)")
    try:
        aggregate_stats([cast_stats_to_numpy(stats)])
    except (ValueError, TypeError, KeyError) as exc:
        problems.append(f"{name}: stats.json is rejected by LeRobot's stats validation: {exc}")
    episodes = pa.concat_tables([pq.read_table(p) for p in sorted((shard / "meta" / "episodes").rglob("*.parquet"))])
    columns = set(episodes.column_names)
    absent = [f"stats/{k}/{s}" for k in _stat_features(info) for s in STAT_KEYS if f"stats/{k}/{s}" not in columns]
    if absent:
        problems.append(
            f"{name}: meta/episodes lacks {len(absent)} per-episode statistics column(s), e.g. {absent[0]} "
            "(LeRobot's delete / split / merge rebuild stats.json from them)"
        )
        return
    rows = episodes.to_pylist()
    per_episode = [{k: {s: row[f"stats/{k}/{s}"] for s in STAT_KEYS} for k in _stat_features(info)} for row in rows]
    try:
        aggregate_stats([cast_stats_to_numpy(e) for e in per_episode])
    except (ValueError, TypeError, KeyError) as exc:
        problems.append(f"{name}: meta/episodes statistics are rejected by LeRobot's stats validation: {exc}")
        return
    if data is None:  # the features to recompute from are not there (reported by the caller)
        return
    for row, ep_stats in zip(rows, per_episode):
        rows_of = data[data["episode_index"] == row["episode_index"]]
        for key in _vector_features(info, data):
            want, valid = _recompute(rows_of, key)
            if valid is not None:
                want = fill_unsupervised(want, valid, stats[key])
            bad = [s for s in STAT_KEYS if not np.allclose(ep_stats[key][s], want[s], atol=1e-5, rtol=1e-5)]
            if bad:
                problems.append(
                    f"{name}: episode {row['episode_index']}: meta/episodes stats/{key}/{bad[0]} differs from its rows"
                )
                break


def _check_policy_inputs(ds, problems: list[str]) -> None:
    """The shard's features as a LeRobot policy takes them: every STATE/ACTION feature numeric, and the
    pre-/post-processor `lerobot-train` builds (ACT's: normalize inputs, unnormalize actions) running
    on a batch of two frames with the shard's stats."""
    import torch
    from lerobot.configs.types import FeatureType
    from lerobot.policies import make_pre_post_processors
    from lerobot.policies.act.configuration_act import ACTConfig
    from lerobot.utils.collate import lerobot_collate_fn
    from lerobot.utils.feature_utils import dataset_to_policy_features

    name = ds.root.name
    features = dataset_to_policy_features(ds.meta.features)
    for key, feature in features.items():
        dtype = ds.meta.features[key]["dtype"]
        if feature.type in (FeatureType.STATE, FeatureType.ACTION) and dtype not in ("float32", "float64", "float16"):
            problems.append(
                f"{name}: feature {key} ({dtype}) is a policy {feature.type.value} input by its name, "
                "and LeRobot's normalizer cannot take it (masks belong outside observation.* / action*)"
            )
    actions = [k for k, f in features.items() if f.type is FeatureType.ACTION]
    if actions != ["action"]:
        problems.append(f"{name}: policies need exactly one action feature named 'action', the shard has {actions}")
    try:
        config = ACTConfig(device="cpu", pretrained_backbone_weights=None)
        config.output_features = {k: f for k, f in features.items() if f.type is FeatureType.ACTION}
        config.input_features = {k: f for k, f in features.items() if k not in config.output_features}
        config.validate_features()
        preprocess, postprocess = make_pre_post_processors(config, dataset_stats=ds.meta.stats)
        batch = preprocess(lerobot_collate_fn([ds[0], ds[len(ds) - 1]]))
        for key in config.input_features:
            if key in batch and isinstance(batch[key], torch.Tensor) and not torch.isfinite(batch[key].float()).all():
                problems.append(f"{name}: {key} is not finite after LeRobot's normalization")
        postprocess(batch["action"])
    except Exception as exc:  # whatever LeRobot raises is the finding
        problems.append(f"{name}: LeRobot's policy pre-processor fails on the shard: {type(exc).__name__}: {exc}")


def _check_multi_dataset(root: Path, paths: list[str], problems: list[str]) -> None:
    """`MultiLeRobotDataset` over every shard (it aggregates their stats.json the way merges do)."""
    import logging

    from lerobot.datasets import MultiLeRobotDataset

    # it warns once per shard that cameras not in every shard are left out: expected in a mixture
    logging.getLogger("lerobot.datasets.multi_dataset").setLevel(logging.ERROR)
    try:
        multi = MultiLeRobotDataset(paths, root=root, video_backend="pyav")
        multi[len(multi) - 1]
    except Exception as exc:  # whatever LeRobot raises is the finding
        problems.append(f"mixture: MultiLeRobotDataset over its {len(paths)} shards fails: {type(exc).__name__}: {exc}")


def check_export(root: Path) -> CheckReport:
    """Check an export folder (its manifest and every shard it lists) or one shard folder."""
    root = Path(root)
    report = CheckReport(root)
    manifest_path = root / MIXTURE_FILE
    if (root / "meta" / "info.json").exists():  # a single shard
        with lerobot_views([root], report.problems) as views:
            if root in views:
                check_shard(root, report, views[root])
        return report
    if not manifest_path.exists():
        report.problems.append(f"{root}: neither a shard (meta/info.json) nor a mixture (mixture.json)")
        return report
    try:
        manifest = read_manifest(manifest_path)
    except ManifestError as exc:
        report.problems.append(str(exc))
        return report
    shards = manifest_shards(root, manifest, report.problems)  # each path inside the export folder
    check_manifest(root, shards, manifest, report.problems)
    manifest = {**manifest, "shards": [entry for entry, _ in shards]}
    present = [shard for _, shard in shards if (shard / "meta" / "info.json").exists()]
    with lerobot_views(present, report.problems) as views:
        _check_listed_shards(root, shards, views, manifest, report)
    _check_normalization(root, manifest, report.problems)
    total = sum(s.get("weight", 0.0) for s in manifest.get("shards", []))
    if manifest.get("shards") and abs(total - 1.0) > 1e-6:
        report.problems.append(f"mixture.json: shard weights sum to {total:.6f}, not 1")
    return report


def _check_listed_shards(
    root: Path, shards: list[tuple[ShardEntry, Path]], views: dict[Path, Path], manifest: Manifest, report: CheckReport
) -> None:
    """Every shard mixture.json lists (`views`: each as LeRobot opens it), their norm stats, and
    `MultiLeRobotDataset` over them all."""
    for entry, shard in shards:
        if not (shard / "meta" / "info.json").exists():
            report.problems.append(f"{entry['name']}: listed in mixture.json but {shard} is missing")
            continue
        if shard not in views:  # a v2.1 shard LeRobot's converter rejects (the problem is noted)
            continue
        found = check_shard(shard, report, views[shard])
        if found and (found["frames"] != entry["frames"] or found["episodes"] != entry["episodes"]):
            report.problems.append(
                f"{entry['name']}: mixture.json says {entry['episodes']} episodes / {entry['frames']} frames, "
                f"the shard has {found['episodes']} / {found['frames']}"
            )
        if found and "clip_frames" in entry and entry["clip_frames"] != found["lengths"]:
            report.problems.append(f"{entry['name']}: mixture.json clip_frames differ from the shard's episode lengths")
    for _, shard in shards:  # openpi's norm_stats.json of each shard against its stats.json
        report.problems += norm_stats_problems(root, shard) if (shard / "meta" / "info.json").exists() else []
    opened = [views[shard] for _, shard in shards if shard in views]
    if opened and all(view.parent == opened[0].parent for view in opened):  # shards side by side, as exported
        _check_multi_dataset(opened[0].parent, [view.name for view in opened], report.problems)
