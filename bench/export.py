"""Benchmark `activescale export lerobot` on a workspace whose media needs no re-encode, against `cp -r`.

One run, same machine, same bytes: a sample AgiBot task (`--episodes` × `--seconds` s at 30 fps, three
exported 640×480 AV1 cameras) is ingested once into a workspace, then
  (a) the workspace's `frames/` and `media/` are copied with `cp -r` (the baseline: moving the bytes once);
  (b) `activescale export lerobot` writes the LeRobot v3.0 shard + mixture.json (stream copy, stats);
  (c) the same export again: every shard is unchanged, so it is kept (the resume path);
  (d) `activescale export lerobot --format v2.1`: the same shard in v2.1's per-episode layout.
(a), (b) and (d) alternate `--repeats` times (each export into a fresh folder, each copy to a fresh
one) and the medians are compared, so a burst of load on the machine moves all or none. It prints
seconds and the ratios (b) / (a) (target ≤ 3×) and (d) / (b) (target ≤ 1.5×).

    .venv/bin/python bench/export.py [--seconds 30] [--episodes 3] [--repeats 5]
"""

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("SVT_LOG", "1")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from activescale.cli import main as cli  # noqa: E402
from samples.agibot import EpisodeSpec, write_sample_release  # noqa: E402


def timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def folder_bytes(*paths: Path) -> int:
    return sum(p.stat().st_size for root in paths for p in root.rglob("*") if p.is_file())


def _export(ws: Path, out: Path, *options: str) -> float:
    """Seconds of `activescale export lerobot` of `ws` into `out` (in this process)."""
    return timed(
        lambda: cli(["export", "lerobot", "--workspace", str(ws), "--out", str(out), "--no-progress", *options])
    )


def _alternate(tmp: Path, ws: Path, repeats: int) -> tuple[list[float], list[float], list[float]]:
    """`cp -r` of the workspace's frames and media, the v3.0 export and the v2.1 export, alternating."""
    exported = [ws / "frames", ws / "media"]
    copies, exports, legacy = [], [], []
    for i in range(repeats):
        (tmp / f"copy{i}").mkdir()
        copies.append(
            timed(lambda i=i: subprocess.run(["cp", "-r", *map(str, exported), str(tmp / f"copy{i}")], check=True))
        )
        exports.append(_export(ws, tmp / f"export{i}"))
        legacy.append(_export(ws, tmp / f"export{i}", "--name", "v21", "--format", "v2.1"))
        shutil.rmtree(tmp / f"copy{i}")
    return copies, exports, legacy


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seconds", type=float, default=30.0)
    p.add_argument("--episodes", type=int, default=3)
    p.add_argument("--repeats", type=int, default=5)
    args = p.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="activescale-bench-export-"))
    try:
        frames = int(args.seconds * 30)
        release = write_sample_release(
            tmp / "release", [EpisodeSpec(390, 648640 + i, frames) for i in range(args.episodes)]
        )
        ws = tmp / "ws"
        if cli(["ingest", "agibot", str(release), "--workspace", str(ws), "--no-progress"]) != 0:
            raise SystemExit("ingest failed")
        size = folder_bytes(ws / "frames", ws / "media")
        subprocess.run(["sync"], check=False)
        copies, exports, legacy = _alternate(tmp, ws, args.repeats)
        t_cp, t_export, t_v21 = statistics.median(copies), statistics.median(exports), statistics.median(legacy)
        t_resume = _export(ws, tmp / f"export{args.repeats - 1}")
        report = {
            "cpu_cores": os.cpu_count(),
            "episodes": args.episodes,
            "frames_per_episode": frames,
            "workspace_mib": round(size / 2**20, 1),
            "repeats": args.repeats,
            "cp_r_s": round(t_cp, 3),
            "export_s": round(t_export, 3),
            "cp_r_runs_s": [round(t, 3) for t in copies],
            "export_runs_s": [round(t, 3) for t in exports],
            "export_over_cp": round(t_export / t_cp, 2),
            "export_v21_s": round(t_v21, 3),
            "export_v21_runs_s": [round(t, 3) for t in legacy],
            "v21_over_v30": round(t_v21 / t_export, 2),
            "rerun_unchanged_s": round(t_resume, 3),
        }
        print(json.dumps(report, indent=2))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
