"""Benchmark `activescale view` on a long three-camera episode (target: 5 minutes logged in < 10 s on 2 cores).

Builds the episode once with the project's own tools: a sample AMP bag of `--minutes` (three cameras at
`--width`×`--height`, 200 Hz joints, base), ingested with `--codec h264` (the fast encoder; the viewer
never decodes, so the codec does not change its work). With `--workdir DIR` the bag and workspace are
kept there and reused by later runs; without it they go to a temporary folder that is removed.

Then, on that episode:
  (a) in-process: read the catalog row and frame table (`load_workspace_episode`);
  (b) in-process: log everything and write the .rrd (`write_recording`), without and with `--window`;
  (c) the whole command in a fresh process, `python -m activescale.cli view EPISODE --save FILE`
      (interpreter start and imports included: what a person waits for);
and checks every file with `rerun rrd verify`.

    .venv/bin/python bench/view.py [--minutes 5] [--width 320 --height 240] [--workdir DIR] [--repeat 3]

Measured 2026-12-12 on the 2-core development machine (load average 1.9), 5 min, 9000 frames, three
320×240 h264 cameras (96.8 MB of mp4, 110.6 MB .rrd), best / median of 5: log + write 0.76 / 0.92 s,
the whole command in a fresh process 1.85 / 2.20 s (≈2.2 CPU-seconds, ≈1 s of it imports).
"""

import argparse
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("CI", "1")  # the rerun CLI (rrd verify) skips analytics

from activescale.cli import main as cli  # noqa: E402
from core.workspace import Workspace  # noqa: E402
from samples.amp import SampleSpec, bag_path_for, write_sample_bag  # noqa: E402
from viewer import load_workspace_episode, write_recording  # noqa: E402

EPISODE = "amp/view_bench"


def build(workdir: Path, minutes: float, width: int, height: int) -> Workspace:
    ws = Workspace(workdir / f"ws-{minutes:g}min-{width}x{height}")
    if EPISODE in ws.known_hashes():
        print(f"reusing {ws.root}")
        return ws
    t0 = time.perf_counter()
    bag = write_sample_bag(
        bag_path_for(workdir / "bags", EPISODE.split("/")[1], "ros1"),
        "ros1",
        SampleSpec(duration_s=minutes * 60, width=width, height=height, seed=1, drop_probability=0.0),
    )
    t1 = time.perf_counter()
    if (
        cli(
            [
                "ingest",
                "amp",
                str(bag),
                "--workspace",
                str(ws.root),
                "--codec",
                "h264",
                "--workers",
                "1",
                "--no-progress",
            ]
        )
        != 0
    ):
        raise SystemExit("ingest failed")
    print(f"built {ws.root}: bag {t1 - t0:.0f} s, ingest {time.perf_counter() - t1:.0f} s")
    return ws


def cpu_seconds() -> float:
    """CPU time of this process (all its threads, rerun's encoder threads included) and its finished children."""
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def timed(fn):
    """(wall seconds, CPU seconds, result): on a shared machine the wall time moves with the load, CPU time much
    less."""
    c0, t0 = cpu_seconds(), time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, cpu_seconds() - c0, out


def verify(path: Path) -> None:
    subprocess.run([sys.executable, "-m", "rerun", "rrd", "verify", str(path)], check=True, capture_output=True)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--minutes", type=float, default=5.0)
    p.add_argument("--width", type=int, default=320)
    p.add_argument("--height", type=int, default=240)
    p.add_argument(
        "--workdir", type=Path, help="keep the bag and workspace here and reuse them (default: a temporary folder)"
    )
    p.add_argument(
        "--repeat", type=int, default=3, help="runs of each measurement; the best and the median are printed"
    )
    args = p.parse_args()
    workdir = args.workdir or Path(tempfile.mkdtemp(prefix="activescale-bench-view-"))
    workdir.mkdir(parents=True, exist_ok=True)
    try:
        ws = build(workdir, args.minutes, args.width, args.height)
        out = workdir / "views"
        rows = []
        load_before = f"{os.getloadavg()[0]:.2f}"

        def measure(name, fn):
            runs = sorted(timed(fn)[:2] for _ in range(args.repeat))  # by wall time
            rows.append((name, runs[0][0], runs[len(runs) // 2][0], runs[len(runs) // 2][1]))

        _, _, episode = timed(lambda: load_workspace_episode(ws, EPISODE))
        media = sum(c.video_path.stat().st_size for c in episode.cameras)
        measure("(a) load catalog row + frame table", lambda: load_workspace_episode(ws, EPISODE))
        measure("(b) log + write .rrd", lambda: write_recording(load_workspace_episode(ws, EPISODE), out / "a.rrd"))
        t = episode.frames // 2
        measure(
            f"(b) log + write .rrd, --window {t}",
            lambda: write_recording(load_workspace_episode(ws, EPISODE), out / "w.rrd", window=t),
        )
        command = [
            sys.executable,
            "-m",
            "activescale.cli",
            "view",
            EPISODE,
            "--workspace",
            str(ws.root),
            "--save",
            str(out / "c.rrd"),
        ]
        measure("(c) whole command, fresh process", lambda: subprocess.run(command, check=True, capture_output=True))
        for name in ("a.rrd", "w.rrd", "c.rrd"):
            verify(out / name)

        print(
            f"\nepisode {EPISODE}: {episode.frames} frames ({episode.frames / episode.fps / 60:.1f} min), "
            f"{len(episode.cameras)} cameras {args.width}x{args.height}, media {media / 1e6:.1f} MB, "
            f".rrd {(out / 'a.rrd').stat().st_size / 1e6:.1f} MB; {os.cpu_count()} cores; "
            f"best / median of {args.repeat}"
        )
        print(f"load average before the run: {load_before}, after: {os.getloadavg()[0]:.2f}")
        print(
            f"| {'what':<40} | best wall s | median wall s | median CPU s |\n"
            f"|{'-' * 42}|-------------|---------------|--------------|"
        )
        for name, best, median, cpu in rows:
            print(f"| {name:<40} | {best:11.2f} | {median:13.2f} | {cpu:12.2f} |")
    finally:
        if args.workdir is None:
            shutil.rmtree(workdir, ignore_errors=True)


if __name__ == "__main__":
    main()
