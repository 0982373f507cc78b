"""Benchmark `activescale ingest amp` against LeRobot's own writer and the bare AV1 encode.

One run, same machine, same frames, same codec settings (AV1 libsvtav1, yuv420p, g=2, crf=30,
preset=12 — LeRobot 0.6.1's defaults):
  (a) `activescale ingest amp` on the bag, end to end (bag read, JPEG decode, sync, FK, encode, write);
  (b) LeRobot's writer: LeRobotDataset.create + add_frame + save_episode + finalize on the decoded frames;
  (c) the bare PyAV encode of the same decoded frames, three streams (the limit).
Also (d) ingest with --codec h264, and (e) peak memory of ingest for a short and a long bag.

(f) Fixed costs end to end (`stripes_end_to_end`): a 20 s three-camera 640×480 JPEG bag of simple
synthetic content (sharp 4-px stripes scrolling, a moving disc, a binary counter; quality 90; rosbags'
ROS 1 writer), ingested through the console script (`.venv/bin/activescale ingest amp BAG` in a fresh
process, wall time from launch to exit: start-up, planning, the worker, everything), against the bare
encode of the same frames and LeRobot's writer, once per repeat, each ratio printed per repeat.
Targets: ≥ 0.8 of the bare encode's speed and ≥ 2.5× LeRobot's writer in every repeat. Run it on a
quiet machine: other load moves every figure.

    .venv/bin/python bench/ingest_amp.py [--frames 600] [--short-min 1] [--long-min 5]
    .venv/bin/python bench/ingest_amp.py --stripes-only --repeats 3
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
os.environ.setdefault("HF_HUB_OFFLINE", "1")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import av  # noqa: E402
import cv2  # noqa: E402
import numpy as np  # noqa: E402
from rosbags.highlevel import AnyReader  # noqa: E402

from samples.amp import TOPICS, SampleSpec, write_sample_bag  # noqa: E402

ROLES = ("front", "left_wrist", "right_wrist")
AV1 = {"g": "2", "crf": "30", "preset": "12"}
CONSOLE = Path(sys.executable).with_name("activescale")  # the console script of this environment
TARGETS = {"ingest_over_bare": 0.8, "ingest_over_lerobot_writer": 2.5}  # item 33 of issue 25


def decoded_frames(bag: Path, limit: int) -> dict[str, list[np.ndarray]]:
    frames = {r: [] for r in ROLES}
    topic_role = {TOPICS[r]: r for r in ROLES}
    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic in topic_role]
        for c, _, raw in reader.messages(connections=conns):
            role = topic_role[c.topic]
            if len(frames[role]) < limit:
                msg = reader.deserialize(raw, c.msgtype)
                frames[role].append(cv2.cvtColor(cv2.imdecode(msg.data, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB))
    n = min(len(v) for v in frames.values())
    return {r: v[:n] for r, v in frames.items()}


def bare_encode(frames: dict[str, list[np.ndarray]], out: Path) -> float:
    """Three streams, encoded one after another like LeRobot's per-camera encode, from rgb24 arrays."""
    t0 = time.perf_counter()
    for role, imgs in frames.items():
        with av.open(str(out / f"{role}.mp4"), "w") as c:
            s = c.add_stream("libsvtav1", rate=30, options=AV1)
            s.width, s.height, s.pix_fmt = imgs[0].shape[1], imgs[0].shape[0], "yuv420p"
            for img in imgs:
                for p in s.encode(av.VideoFrame.from_ndarray(img, format="rgb24")):
                    c.mux(p)
            for p in s.encode():
                c.mux(p)
    return time.perf_counter() - t0


def lerobot_writer(frames: dict[str, list[np.ndarray]], out: Path) -> float:
    from lerobot.datasets import LeRobotDataset

    h, w = frames["front"][0].shape[:2]
    features = {
        f"observation.images.{r}": {"dtype": "video", "shape": (h, w, 3), "names": ["height", "width", "channels"]}
        for r in ROLES
    }
    features["observation.state"] = {"dtype": "float32", "shape": (23,), "names": None}
    t0 = time.perf_counter()
    ds = LeRobotDataset.create("bench/amp", fps=30, features=features, root=out / "lerobot", use_videos=True)
    for k in range(len(frames["front"])):
        ds.add_frame(
            {
                **{f"observation.images.{r}": frames[r][k] for r in ROLES},
                "observation.state": np.zeros(23, np.float32),
                "task": "bench",
            }
        )
    ds.save_episode()
    ds.finalize()
    return time.perf_counter() - t0


def ingest(bag: Path, ws: Path, codec: str, workers: int = 1) -> tuple[float, int, float]:
    """Run the CLI in a fresh process (`bag`: a bag or a folder of them); returns (seconds from the
    command's start to its end, frames of every episode, peak RSS MiB)."""
    code = (
        "import sys, time\n"
        "from activescale.cli import main\n"
        "t = time.perf_counter()\n"
        f"rc = main(['ingest', 'amp', {str(bag)!r}, '--workspace', {str(ws)!r}, '--workers', '{workers}', "
        f"'--codec', {codec!r}, '--no-progress', '--force'])\n"
        "dt = time.perf_counter() - t\n"
        "from core.workspace import Workspace\n"
        f"n = sum(Workspace({str(ws)!r}).episodes(columns=['frame_count']).column('frame_count').to_pylist())\n"
        # VmHWM, not ru_maxrss: the child's ru_maxrss starts from this (large) process's RSS at fork.
        "hwm = next(int(l.split()[1]) for l in open('/proc/self/status') if l.startswith('VmHWM'))\n"
        "print('RESULT', dt, n, hwm / 1024)\n"
        "sys.exit(rc)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    line = next(ln for ln in out.stdout.splitlines() if ln.startswith("RESULT"))
    _, dt, n, rss = line.split()
    return float(dt), int(n), float(rss)


def console_ingest(bag: Path, ws: Path) -> float:
    """`activescale ingest amp BAG` through the console script in a fresh process, into a fresh
    workspace, with the defaults a user gets (workers, codec); wall seconds from launch to exit."""
    shutil.rmtree(ws, ignore_errors=True)
    t0 = time.perf_counter()
    subprocess.run(
        [str(CONSOLE), "ingest", "amp", str(bag), "--workspace", str(ws), "--no-progress"],
        cwd=ROOT,
        check=True,
        capture_output=True,
    )
    return time.perf_counter() - t0


def console_startup() -> float:
    """Wall seconds of `activescale settings amp` (start-up, argument parsing, printing; no work)."""
    t0 = time.perf_counter()
    subprocess.run([str(CONSOLE), "settings", "amp"], cwd=ROOT, check=True, capture_output=True)
    return time.perf_counter() - t0


def stripes_end_to_end(tmp: Path, repeats: int = 3, lerobot: bool = True) -> dict:
    """(f) above: per repeat, the console-script ingest, the bare encode and LeRobot's writer of the
    same frames, alternating (the machine's speed drifts between minutes); ratios are speed ratios
    (bare / ingest seconds, LeRobot / ingest seconds), each checked against `TARGETS`."""
    spec = SampleSpec(duration_s=20.0, scene="stripes", drop_probability=0.0, jpeg_quality=90, seed=9)
    bag = write_sample_bag(tmp / "stripes20" / "stripes20.bag", "ros1", spec)
    frames = decoded_frames(bag, 10**9)
    n = len(frames["front"])
    per_repeat: list[dict] = []
    for k in range(repeats):
        row = {"startup_s": console_startup(), "ingest_s": console_ingest(bag, tmp / "ws_stripes20")}
        row["bare_encode_s"] = bare_encode(frames, tmp)
        row["ingest_over_bare"] = row["bare_encode_s"] / row["ingest_s"]
        if lerobot:
            row["lerobot_writer_s"] = lerobot_writer(frames, tmp / "lr_stripes20")
            shutil.rmtree(tmp / "lr_stripes20", ignore_errors=True)
            row["ingest_over_lerobot_writer"] = row["lerobot_writer_s"] / row["ingest_s"]
        misses = [key for key, target in TARGETS.items() if key in row and row[key] < target]
        row["meets_targets"] = not misses
        per_repeat.append({key: round(v, 3) if isinstance(v, float) else v for key, v in row.items()})
        ratios = ", ".join(f"{key} {row[key]:.2f} (target {TARGETS[key]:g})" for key in TARGETS if key in row)
        print(
            f"stripes20 repeat {k + 1}/{repeats}: ingest {row['ingest_s']:.2f} s, bare encode "
            f"{row['bare_encode_s']:.2f} s, start-up {row['startup_s']:.2f} s; {ratios}"
            + ("" if not misses else f"; MISSES {', '.join(misses)}"),
            file=sys.stderr,
        )
    return {
        "stripes20_frames_per_camera": n,
        "stripes20_repeats": per_repeat,
        "stripes20_meets_targets_every_repeat": all(r["meets_targets"] for r in per_repeat),
    }


def fixed_costs(tmp: Path, lerobot: bool = True, repeats: int = 1) -> dict:
    """Short smooth-frame bags (three 640×480 JPEG cameras of gradients and soft blobs, cheap to encode),
    where the per-run and per-episode costs show: a 20 s bag, and a run of ten 3 s bags, each against
    the bare encode of the same frames (and LeRobot's writer for the 20 s bag), in one run. With
    `repeats`, ingest and the bare encode alternate that many times and each ratio is reported per
    repeat (the machine's speed drifts by ±15 % between minutes)."""
    out: dict[str, object] = {}
    long_bag = write_sample_bag(
        tmp / "smooth20" / "b20.bag", "ros1", SampleSpec(duration_s=20.0, scene="smooth", seed=8)
    )
    bags = [
        write_sample_bag(
            tmp / "smooth3x10" / f"b{i:02d}.bag", "ros1", SampleSpec(duration_s=3.0, scene="smooth", seed=i)
        )
        for i in range(10)
    ]
    ratios: dict[str, list[float]] = {}
    for _ in range(repeats):
        t, n, _ = ingest(long_bag, tmp / "ws_smooth20", "av1")
        frames = decoded_frames(long_bag, n)
        bare = bare_encode(frames, tmp)
        ratios.setdefault("smooth20_ingest_over_bare", []).append(bare / t)
        out.update(smooth20_ingest_s=t, smooth20_bare_encode_s=bare)
        if lerobot:
            ratios.setdefault("smooth20_ingest_over_lerobot_writer", []).append(
                lerobot_writer(frames, tmp / "lr20") / t
            )
            shutil.rmtree(tmp / "lr20", ignore_errors=True)
        del frames
        bare_total = 0.0
        for b in bags:
            with AnyReader([b]) as r:
                count = min(c.msgcount for c in r.connections if c.topic in (TOPICS[x] for x in ROLES))
            bare_total += bare_encode(decoded_frames(b, count), tmp)
        for workers in (1, 2):
            t, n, _ = ingest(bags[0].parent, tmp / f"ws_smooth3x10_{workers}", "av1", workers)
            out[f"ten_3s_ingest_s_workers{workers}"] = t
            ratios.setdefault(f"ten_3s_ingest_over_bare_workers{workers}", []).append(bare_total / t)
        out["ten_3s_bare_encode_s"] = bare_total
    for key, values in ratios.items():
        out[key] = values[0] if repeats == 1 else [round(v, 3) for v in values]
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--frames", type=int, default=600)
    p.add_argument("--short-min", type=float, default=1.0)
    p.add_argument("--long-min", type=float, default=5.0)
    p.add_argument("--skip-memory", action="store_true")
    p.add_argument("--skip-lerobot", action="store_true")
    p.add_argument("--memory-only", action="store_true", help="only the short/long peak-memory comparison")
    p.add_argument("--fixed-costs-only", action="store_true", help="only the short smooth-frame bags (fixed costs)")
    p.add_argument(
        "--stripes-only", action="store_true", help="only (f): the 20 s stripes bag through the console script"
    )
    p.add_argument("--repeats", type=int, default=1, help="alternate ingest and bare encode this often (fixed costs)")
    args = p.parse_args()
    if args.stripes_only:
        tmp = Path(tempfile.mkdtemp(prefix="activescale-bench-"))
        try:
            result = stripes_end_to_end(tmp, repeats=max(1, args.repeats), lerobot=not args.skip_lerobot)
            print(json.dumps(result, indent=2))
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        return
    if args.fixed_costs_only:
        tmp = Path(tempfile.mkdtemp(prefix="activescale-bench-"))
        try:
            print(json.dumps(fixed_costs(tmp, lerobot=not args.skip_lerobot, repeats=args.repeats), indent=2))
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        return
    tmp = Path(tempfile.mkdtemp(prefix="activescale-bench-"))
    results: dict[str, object] = {"cpu_cores": os.cpu_count(), "frames_per_camera": args.frames}
    try:
        if args.memory_only:
            args.frames = 0
        bag = (
            None
            if args.memory_only
            else write_sample_bag(
                tmp / "bench.bag", "ros1", SampleSpec(duration_s=args.frames / 30 + 0.5, drop_probability=0.0, seed=5)
            )
        )
        if bag is not None:
            t_ingest, n, rss = ingest(bag, tmp / "ws_av1", "av1")
            frames = decoded_frames(bag, n)
            t_bare = bare_encode(frames, tmp)
            t_h264, n_h264, _ = ingest(bag, tmp / "ws_h264", "h264")
            results.update(
                ingest_av1_fps=n / t_ingest,
                bare_av1_encode_fps=n / t_bare,
                ingest_h264_fps=n_h264 / t_h264,
                ingest_over_bare_encode=(n / t_ingest) / (n / t_bare),
            )
            if not args.skip_lerobot:
                t_lerobot = lerobot_writer(frames, tmp)
                results.update(
                    lerobot_writer_fps=n / t_lerobot, ingest_over_lerobot_writer=(n / t_ingest) / (n / t_lerobot)
                )
            del frames
        if not args.memory_only:
            results.update(fixed_costs(tmp / "fixed", lerobot=not args.skip_lerobot, repeats=args.repeats))
            results.update(
                stripes_end_to_end(tmp / "stripes", repeats=max(1, args.repeats), lerobot=not args.skip_lerobot)
            )
        if not args.skip_memory:
            for label, minutes in (("short", args.short_min), ("long", args.long_min)):
                b = write_sample_bag(tmp / f"{label}.bag", "ros1", SampleSpec(duration_s=minutes * 60, seed=6))
                dt, n_mem, rss = ingest(b, tmp / f"ws_{label}", "h264")
                results[f"peak_rss_mib_{label}_{minutes:g}min"] = rss
                results[f"frames_{label}"] = n_mem
                b.unlink()
        print(json.dumps(results, indent=2))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
