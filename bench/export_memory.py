"""Export memory and piece bytes at N, 4N and 16N one-minute episodes (human and robot), one run.

Inputs: EgoVerse-style human episodes (1,800 frames each, 64×48 JPEGs: almost all of an export's work
is then statistics and training windows, which is what grows with a corpus) and AgiBot-style robot
episodes (1,800 frames, three 64×48 cameras, videos copied). `--unique` episodes per source are
generated; the rest are byte copies under new ids. Each size is ingested once (two workers), then:
  - `activescale export lerobot` in a child process, its peak RSS read from the kernel (`wait4`);
  - the export's episode stage run alone on the same workspace, and the bytes of its pieces on disk
    measured per frame (the pieces are what a cluster export holds between its two steps), for K = 50
    (the recipe's chunk) and K = 10, to show they do not depend on K;
  - wall time of the export.
Prints JSON and the ratios the issue asks for: RSS(16N) / RSS(N) (target ≤ 1.25, and < 1 GiB at
every N), wall(4N) / wall(N) (≤ 4.4), piece bytes per human frame at K = 50 vs K = 10.

    .venv/bin/python bench/scale.py --memory [--memory-episodes 4] [--unique 2]
"""

import dataclasses
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FRAMES = 1800  # one minute at 30 fps


def _make_human(root: Path, unique: int, sizes: list[int]) -> dict[int, Path]:
    from samples.egoverse import EpisodeSpec, write_sample_episode

    base = [
        write_sample_episode(
            root / "human-base",
            EpisodeSpec(f"2026-03-15-14-00-{i:02d}-000000", frames=FRAMES, width=64, height=48, annotations=()),
        )
        for i in range(unique)
    ]
    out = {}
    for size in sizes:
        for i in range(size):
            name = f"2026-03-16-{i // 3600:02d}-{i // 60 % 60:02d}-{i % 60:02d}-000000.zarr"
            shutil.copytree(base[i % unique], root / f"human-{size}" / name)
        out[size] = root / f"human-{size}"
    return out


def _make_robot(root: Path, unique: int, sizes: list[int]) -> dict[int, Path]:
    sys.path.append(str(ROOT / "bench"))
    from ingest_robot import scaled_release

    from samples.agibot import EpisodeSpec, write_sample_release

    base = write_sample_release(
        root / "robot-base", [EpisodeSpec(390, 648640 + i, FRAMES) for i in range(unique)], width=64, height=48
    )
    return {size: scaled_release(base, root / f"robot-{size}", size // unique) for size in sizes}


def peak_rss_of(cmd: list[str]) -> tuple[float, int]:
    """Wall seconds and peak RSS (bytes) of one command, measured by GNU time (`/usr/bin/time -f %M`).

    Not `wait4` from this process: a child exec'd from a fork inherits the parent's resident size as
    the floor of its peak (Linux keeps the high-water mark across exec), and this process holds the
    libraries the ingests loaded."""
    t0 = time.perf_counter()
    proc = subprocess.run(
        ["/usr/bin/time", "-f", "%M", *cmd], cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
    )
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} exited {proc.returncode}: {proc.stderr.decode()[-2000:]}")
    return wall, int(proc.stderr.decode().strip().splitlines()[-1]) * 1024  # kilobytes


def _piece_bytes(ws_root: Path, out: Path, chunk_length: int) -> tuple[int, int]:
    """Bytes of the export's pieces on disk and the frames they hold, with action chunks of K steps."""
    import export.features
    from core.workspace import Workspace
    from export.ownership import PIECES
    from export.piece import export_episode
    from export.run import plan_export

    saved = export.features.WINDOW
    export.features.WINDOW = dataclasses.replace(saved, chunk_length=chunk_length)
    try:
        plan = plan_export(Workspace(ws_root), out, f"k{chunk_length}")
        for job in plan.jobs:
            export_episode(job)
        pieces = out / f"k{chunk_length}" / PIECES
        total = sum(p.stat().st_size for p in pieces.rglob("*") if p.is_file())
        return total, sum(job.episode.frames for job in plan.jobs)
    finally:
        export.features.WINDOW = saved


def run(n: int, unique: int) -> dict:
    # the project's packages before bench/ (bench/export.py would shadow the `export` package)
    sys.path.insert(0, str(ROOT))
    if "export" in sys.modules and not hasattr(sys.modules["export"], "__path__"):
        del sys.modules["export"]
    from activescale.cli import main as cli

    sizes = [n, 4 * n, 16 * n]
    report: dict = {"frames_per_episode": FRAMES, "sizes": sizes, "sources": {}}
    with tempfile.TemporaryDirectory(prefix="activescale-memory-") as tmp:
        tmp = Path(tmp)
        inputs = {"egoverse": _make_human(tmp, unique, sizes), "agibot": _make_robot(tmp, unique, sizes)}
        for source, by_size in inputs.items():
            rows = {}
            for size, path in by_size.items():
                ws = tmp / f"ws-{source}-{size}"
                args = ["ingest", source, str(path), "--workspace", str(ws), "--workers", "2", "--no-progress"]
                assert cli(args) == 0
                out = tmp / f"export-{source}-{size}"
                command = [str(Path(sys.executable).with_name("activescale")), "export", "lerobot"]
                wall, rss = peak_rss_of([*command, "--workspace", str(ws), "--out", str(out), "--no-progress"])
                row = {"episodes": size, "frames": size * FRAMES, "export_wall_s": round(wall, 2),
                       "export_peak_rss_mib": round(rss / 2**20, 1)}  # fmt: skip
                if size == n:
                    for k in (50, 10):
                        total, frames = _piece_bytes(ws, tmp / f"pieces-{source}", k)
                        row[f"piece_bytes_per_frame_k{k}"] = round(total / frames, 1)
                rows[size] = row
                shutil.rmtree(out)
                shutil.rmtree(ws)
            base, top = rows[n], rows[16 * n]
            report["sources"][source] = {
                "runs": list(rows.values()),
                "rss_16n_over_n": round(top["export_peak_rss_mib"] / base["export_peak_rss_mib"], 3),
                "wall_4n_over_n": round(rows[4 * n]["export_wall_s"] / base["export_wall_s"], 3),
                "max_rss_mib": max(r["export_peak_rss_mib"] for r in rows.values()),
            }
    return report


if __name__ == "__main__":
    import argparse

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--memory-episodes", type=int, default=4, help="N (the runs use N, 4N and 16N)")
    p.add_argument("--unique", type=int, default=2, help="episodes generated per source; the rest are copies")
    a = p.parse_args()
    print(json.dumps(run(a.memory_episodes, a.unique), indent=1))
