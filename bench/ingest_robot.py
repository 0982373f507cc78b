"""Benchmark AgiBot ingest + export against a plain `cp -r` of the same release.

One run, same machine, same bytes: a sample AgiBot task (three episodes of `--seconds` s at 30 fps, four
640×480 AV1 streams each, proprio_stats.h5, camera JSONs) is
  (a) copied with `cp -r` (the baseline: the speed of moving the bytes once);
  (b) ingested with `activescale ingest agibot` (videos placed without decoding or encoding);
  (c) exported with `activescale export lerobot` (videos stream-copied into LeRobot v3.0 files).
It prints seconds for each and the ratio (b + c) / (a). Target: ≤ 3×.

Python start-up work (imports of pyarrow/h5py/PyAV/pandas, ~0.5 s per command) does not scale with
the data, so the run is repeated on a release `--scale` times larger (the same episodes copied under
new ids) and the marginal ratio, Δ(ingest + export) / Δ(cp), is printed too: what a terabyte costs.

    .venv/bin/python bench/ingest_robot.py [--seconds 30] [--episodes 3] [--scale 4]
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
from samples.agibot import EpisodeSpec, write_sample_release  # noqa: E402


def folder_bytes(path: Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


def scaled_release(src: Path, dst: Path, scale: int) -> Path:
    """`src` with every episode copied `scale` times under new episode ids (same bytes, new names)."""
    shutil.copytree(src, dst)
    for info_path in (dst / "task_info").glob("task_*.json"):
        task = info_path.stem.split("_", 1)[1]
        entries = json.loads(info_path.read_text())
        out = list(entries)
        for copy in range(1, scale):
            for e in entries:
                new_id = e["episode_id"] + copy * 100_000
                for kind in ("observations", "proprio_stats", "parameters"):
                    shutil.copytree(dst / kind / task / str(e["episode_id"]), dst / kind / task / str(new_id))
                out.append({**e, "episode_id": new_id})
        info_path.write_text(json.dumps(out))
    return dst


def run_once(release: Path, work: Path, workers: list[str]) -> dict[str, float]:
    subprocess.run(["sync"], check=False)
    t_cp = timed(lambda: subprocess.run(["cp", "-r", str(release), str(work / "copy")], check=True))
    rc = {}
    ws, out = work / "ws", work / "export"
    t_ingest = timed(
        lambda: rc.update(
            ingest=cli(["ingest", "agibot", str(release), "--workspace", str(ws), "--no-progress", *workers])
        )
    )
    t_export = timed(
        lambda: rc.update(export=cli(["export", "lerobot", "--workspace", str(ws), "--out", str(out), "--no-progress"]))
    )
    if rc != {"ingest": 0, "export": 0}:
        raise SystemExit(f"ingest/export failed: {rc}")
    return {"bytes": folder_bytes(release), "cp": t_cp, "ingest": t_ingest, "export": t_export}


def timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seconds", type=float, default=30.0)
    p.add_argument("--episodes", type=int, default=3)
    p.add_argument("--workers", type=int, default=None)
    p.add_argument("--scale", type=int, default=4, help="episode multiplier of the second run (default 4)")
    args = p.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="activescale-bench-robot-"))
    try:
        frames = int(args.seconds * 30)
        t_gen = timed(
            lambda: write_sample_release(
                tmp / "release", [EpisodeSpec(390, 648640 + i, frames) for i in range(args.episodes)]
            )
        )
        workers = ["--workers", str(args.workers)] if args.workers else []
        (tmp / "run1").mkdir()
        small = run_once(tmp / "release", tmp / "run1", workers)
        big_release = scaled_release(tmp / "release", tmp / "release_big", args.scale)
        (tmp / "run2").mkdir()
        big = run_once(big_release, tmp / "run2", workers)
        work = lambda r: r["ingest"] + r["export"]  # noqa: E731
        results = {
            "cpu_cores": os.cpu_count(),
            "episodes": args.episodes,
            "frames_per_episode": frames,
            "release_mib": round(small["bytes"] / 2**20, 1),
            "generate_s": round(t_gen, 2),
            "cp_r_s": round(small["cp"], 3),
            "ingest_s": round(small["ingest"], 3),
            "export_s": round(small["export"], 3),
            "ingest_plus_export_over_cp": round(work(small) / small["cp"], 2),
            f"x{args.scale}_release_mib": round(big["bytes"] / 2**20, 1),
            f"x{args.scale}_cp_r_s": round(big["cp"], 3),
            f"x{args.scale}_ingest_s": round(big["ingest"], 3),
            f"x{args.scale}_export_s": round(big["export"], 3),
            f"x{args.scale}_ingest_plus_export_over_cp": round(work(big) / big["cp"], 2),
            "marginal_ratio": round((work(big) - work(small)) / max(big["cp"] - small["cp"], 1e-9), 2),
        }
        print(json.dumps(results, indent=2))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
