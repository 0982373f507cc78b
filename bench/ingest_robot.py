"""Benchmark AgiBot ingest + export against a plain `cp -r` of the same release.

One run, same machine, same bytes: a sample AgiBot task (three episodes of `--seconds` s at 30 fps, four
640×480 AV1 streams each, proprio_stats.h5, camera JSONs) is
  (a) copied with `cp -r` (the baseline: the speed of moving the bytes once);
  (b) ingested with `activescale ingest agibot` (videos placed without decoding or encoding);
  (c) exported with `activescale export lerobot` (videos stream-copied into LeRobot v3.0 files).
It prints seconds for each and the ratio (b + c) / (a). Target: ≤ 3×.

    .venv/bin/python bench/ingest_robot.py [--seconds 30] [--episodes 3]
"""

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("SVT_LOG", "1")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from activescale.cli import main as cli  # noqa: E402
from ingest.agibot.sample import EpisodeSpec, write_sample_release  # noqa: E402


def folder_bytes(path: Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


def timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seconds", type=float, default=30.0)
    p.add_argument("--episodes", type=int, default=3)
    p.add_argument("--workers", type=int, default=None)
    args = p.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="activescale-bench-robot-"))
    try:
        frames = int(args.seconds * 30)
        t_gen = timed(
            lambda: write_sample_release(
                tmp / "release", [EpisodeSpec(390, 648640 + i, frames) for i in range(args.episodes)]
            )
        )
        size = folder_bytes(tmp / "release")
        subprocess.run(["sync"], check=False)
        t_cp = timed(lambda: subprocess.run(["cp", "-r", str(tmp / "release"), str(tmp / "copy")], check=True))
        workers = ["--workers", str(args.workers)] if args.workers else []
        ws, out = tmp / "ws", tmp / "export"
        rc = {}
        t_ingest = timed(lambda: rc.update(ingest=cli(["ingest", "agibot", str(tmp / "release"), "--workspace", str(ws), "--no-progress", *workers])))
        t_export = timed(lambda: rc.update(export=cli(["export", "lerobot", "--workspace", str(ws), "--out", str(out), "--no-progress"])))
        if rc != {"ingest": 0, "export": 0}:
            raise SystemExit(f"ingest/export failed: {rc}")
        results = {
            "cpu_cores": os.cpu_count(),
            "episodes": args.episodes,
            "frames_per_episode": frames,
            "release_mib": round(size / 2**20, 1),
            "generate_s": round(t_gen, 2),
            "cp_r_s": round(t_cp, 3),
            "ingest_s": round(t_ingest, 3),
            "export_s": round(t_export, 3),
            "ingest_plus_export_over_cp": round((t_ingest + t_export) / t_cp, 2),
            "export_mib": round(folder_bytes(out) / 2**20, 1),
        }
        print(json.dumps(results, indent=2))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
