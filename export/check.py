"""`activescale export lerobot --check DIR`: re-open an export and verify it, shard by shard.

For each shard: it loads with `LeRobotDataset` (offline, PyAV); `info.json` totals equal the episode
table and the data rows; each episode's rows have frame_index 0..n-1 and timestamp = frame_index/fps;
each camera's mp4 holds exactly `length` packets between the episode's from/to timestamps and a
sample of frames decodes through LeRobot; `stats.json` equals statistics recomputed from the data.
For the mixture: every listed shard exists with the frames and episodes the manifest says, and the
weights sum to 1. Returns the problems found (empty = healthy).
"""

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import av
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from export.stats import vector_stats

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
        head = f"checked {len(self.shards)} shard(s) in {self.root}: " + ("OK" if self.ok else f"{len(self.problems)} problem(s)")
        return "\n".join([head, *(f"  PROBLEM {p}" for p in self.problems)])


def _packets_between(path: Path, start: float, end: float) -> int:
    with av.open(str(path)) as c:
        stream = c.streams.video[0]
        tb = float(stream.time_base)
        eps = 0.5 / float(stream.average_rate or 30)
        return sum(1 for p in c.demux(stream) if p.size and p.pts is not None and start - eps <= p.pts * tb < end - eps)


def check_shard(shard: Path, report: CheckReport) -> dict | None:
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    from lerobot.datasets import LeRobotDataset

    name = shard.name
    problems = report.problems
    try:
        info = json.loads((shard / "meta/info.json").read_text())
        ds = LeRobotDataset(f"activescale/{name}", root=shard, video_backend="pyav")
    except Exception as exc:  # any failure to open is the finding
        problems.append(f"{name}: does not load in LeRobotDataset: {type(exc).__name__}: {exc}")
        return None
    fps = info["fps"]
    episodes = ds.meta.episodes.to_pandas() if hasattr(ds.meta.episodes, "to_pandas") else ds.meta.episodes
    data = pa.concat_tables([pq.read_table(p) for p in sorted((shard / "data").rglob("*.parquet"))]).to_pandas()
    lengths = [int(x) for x in episodes["length"]]
    if info["total_frames"] != sum(lengths) or len(data) != sum(lengths):
        problems.append(f"{name}: info.json says {info['total_frames']} frames, episodes sum to {sum(lengths)}, data has {len(data)} rows")
    if info["total_episodes"] != len(lengths):
        problems.append(f"{name}: info.json says {info['total_episodes']} episodes, meta/episodes has {len(lengths)}")
    video_keys = [k for k, f in info["features"].items() if f.get("dtype") == "video"]
    for _, row in episodes.iterrows():
        ep = int(row["episode_index"])
        rows = data[data["episode_index"] == ep]
        n = int(row["length"])
        frame_index = rows["frame_index"].to_numpy()
        if len(rows) != n or not np.array_equal(frame_index, np.arange(n)):
            problems.append(f"{name}: episode {ep}: {len(rows)} rows / frame_index not 0..{n - 1}")
            continue
        if not np.allclose(rows["timestamp"].to_numpy(), frame_index / fps, atol=1e-4):
            problems.append(f"{name}: episode {ep}: timestamps are not frame_index / {fps}")
        for key in video_keys:
            path = shard / info["video_path"].format(
                video_key=key, chunk_index=int(row[f"videos/{key}/chunk_index"]), file_index=int(row[f"videos/{key}/file_index"])
            )
            start, end = float(row[f"videos/{key}/from_timestamp"]), float(row[f"videos/{key}/to_timestamp"])
            try:
                count = _packets_between(path, start, end)
            except (av.FFmpegError, OSError) as exc:
                problems.append(f"{name}: episode {ep}: {key}: {path.name} unreadable ({exc})")
                continue
            if count != n:
                problems.append(f"{name}: episode {ep}: {key} has {count} frames in [{start:.3f}, {end:.3f}) s, the episode {n}")
    first = [int(x) for x in episodes["dataset_from_index"]]
    for pick in sorted({first[0], first[-1] + lengths[-1] - 1, len(data) // 2})[:DECODE_SAMPLES]:
        try:
            item = ds[pick]
            for key in video_keys:
                h, w = info["features"][key]["shape"][:2]
                if tuple(item[key].shape) != (3, h, w):
                    problems.append(f"{name}: frame {pick}: {key} decodes as {tuple(item[key].shape)}, expected (3, {h}, {w})")
        except Exception as exc:
            problems.append(f"{name}: frame {pick} does not decode: {type(exc).__name__}: {exc}")
    stats = json.loads((shard / "meta/stats.json").read_text())
    for key, mask_key in (("observation.state", "observation.state_mask"), ("action", "action_mask")):
        values = np.stack(data[key].to_numpy()).astype(np.float64)
        mask = np.stack(data[mask_key].to_numpy()).astype(bool)
        want = vector_stats(values, mask)
        for stat in ("mean", "std", "min", "max", "q01", "q99"):
            if not np.allclose(stats[key][stat], want[stat], atol=1e-5, rtol=1e-5):
                problems.append(f"{name}: stats.json {key}.{stat} differs from the data")
                break
    report.shards.append(name)
    return {"frames": len(data), "episodes": len(lengths)}


def check_export(root: Path) -> CheckReport:
    root = Path(root)
    report = CheckReport(root)
    manifest_path = root / "mixture.json"
    if (root / "meta" / "info.json").exists():  # a single shard
        check_shard(root, report)
        return report
    if not manifest_path.exists():
        report.problems.append(f"{root}: neither a shard (meta/info.json) nor a mixture (mixture.json)")
        return report
    manifest = json.loads(manifest_path.read_text())
    for entry in manifest.get("shards", []):
        shard = root / entry["path"]
        if not (shard / "meta" / "info.json").exists():
            report.problems.append(f"{entry['name']}: listed in mixture.json but {shard} is missing")
            continue
        found = check_shard(shard, report)
        if found and (found["frames"] != entry["frames"] or found["episodes"] != entry["episodes"]):
            report.problems.append(
                f"{entry['name']}: mixture.json says {entry['episodes']} episodes / {entry['frames']} frames, "
                f"the shard has {found['episodes']} / {found['frames']}"
            )
    total = sum(s.get("weight", 0.0) for s in manifest.get("shards", []))
    if manifest.get("shards") and abs(total - 1.0) > 1e-6:
        report.problems.append(f"mixture.json: shard weights sum to {total:.6f}, not 1")
    return report
