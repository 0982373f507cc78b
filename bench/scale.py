"""Benchmark scale-out: ingest with 1 and 2 workers, `--executor local` and a local Ray, N and 4N
episodes; and the export of the N- and 4N-episode workspaces, locally and on Ray.

One run, same machine, same generated inputs, every ingest into a fresh workspace:
  - AgiBot sample release (videos copied, never re-encoded: hashing, h5 reading, pose math, demux
    checks; ≈0.1 s of work per episode): N = `--agibot-episodes` episodes of `--seconds` s at 30 fps,
    three 320×240 cameras, and 4N;
  - EgoVerse sample episodes (320×240 JPEG frames encoded to AV1 in the worker: CPU-bound), N =
    `--egoverse-episodes` and 4N, unless `--sources agibot`.
`--unique` episodes per source are generated, the rest are byte copies under new ids (generating is
slower than ingesting). For each source: local with 1 worker (the baseline), local with 2, Ray with
1 and 2 CPUs at N, then local and Ray with 2 workers at 4N. Ray's instance start and the first start
of its workers (their imports) happen once per CPU count, outside the timed ingests (which find and
reuse the instance), and are reported apart: a cluster pays them once. Local runs include starting
their spawned pool, as every command does.
Each 2-worker workspace is then exported 3 times (`export lerobot`, stream copy: local runs
in-process, Ray with 2 CPUs; the median counts), so the export's wall(4N) / wall(N) is reported too.
Prints JSON: episodes/s, frames/s, ratios to the baseline, and wall(4N) / wall(N) (target ≤ 4.4).

    .venv/bin/python bench/scale.py [--agibot-episodes 24] [--egoverse-episodes 8] [--seconds 10]
    .venv/bin/python bench/scale.py --memory [--memory-episodes 4]   # export memory at N, 4N, 16N
"""

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("SVT_LOG", "1")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from ingest_robot import scaled_release  # noqa: E402

from activescale import executors  # noqa: E402
from activescale.cli import main as cli  # noqa: E402
from core.workspace import Workspace  # noqa: E402

FPS = 30


def timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def make_agibot(root: Path, unique: int, n: int, frames: int) -> dict[int, Path]:
    from samples.agibot import EpisodeSpec, write_sample_release

    base = write_sample_release(
        root / "agibot", [EpisodeSpec(390, 648640 + i, frames) for i in range(unique)], width=320, height=240
    )
    return {size: scaled_release(base, root / f"agibot-{size}", size // unique) for size in (n, 4 * n)}


def make_egoverse(root: Path, unique: int, n: int, frames: int) -> dict[int, Path]:
    from samples.egoverse import EpisodeSpec, write_sample_episode

    base = [
        write_sample_episode(
            root / "egoverse", EpisodeSpec(f"2026-03-15-14-00-{i:02d}-000000", frames=frames, annotations=())
        )
        for i in range(unique)
    ]
    out = {}
    for size in (n, 4 * n):
        for i in range(size):  # the same bytes under new episode names
            shutil.copytree(
                base[i % unique],
                root / f"egoverse-{size}" / f"2026-03-16-{i // 3600:02d}-{i // 60 % 60:02d}-{i % 60:02d}-000000.zarr",
            )
        out[size] = root / f"egoverse-{size}"
    return out


def marginal(episodes: int, extra_s: float) -> float | None:
    return round(episodes / extra_s, 2) if extra_s > 0 else None  # None: 4N ran no slower than N (noise)


def _warm(_) -> None:
    """Runs in a Ray worker: the imports an ingest task needs (pyarrow, PyAV, h5py, zarr, …)."""
    import ingest.agibot.convert  # noqa: F401
    import ingest.egoverse.convert  # noqa: F401

    time.sleep(0.5)  # so every worker gets one


def ingest(source: str, inputs: Path, ws: Path, executor: str, workers: int) -> dict:
    rc = {}
    wall = timed(
        lambda: rc.update(
            rc=cli(
                [
                    "ingest",
                    source,
                    str(inputs),
                    "--workspace",
                    str(ws),
                    "--no-progress",
                    "--executor",
                    executor,
                    "--workers",
                    str(workers),
                ]
            )
        )
    )
    rows = Workspace(ws).episodes().to_pylist()
    if rc["rc"] != 0:
        raise SystemExit(f"ingest {source} --executor {executor} --workers {workers} failed")
    frames = sum(r["frame_count"] for r in rows)
    return {
        "episodes": len(rows),
        "frames": frames,
        "wall_s": round(wall, 3),
        "episodes_per_s": round(len(rows) / wall, 3),
        "frames_per_s": round(frames / wall, 1),
    }


def export(ws: Path, out: Path, executor: str, workers: int, repeats: int = 3) -> dict:
    """Median wall time of `repeats` exports of `ws`, each into a fresh folder (an export takes about a
    second, so one burst of load on a shared machine would otherwise decide the ratio)."""
    import statistics

    walls = []
    for i in range(repeats):
        argv = [
            "export",
            "lerobot",
            "--workspace",
            str(ws),
            "--out",
            f"{out}-{i}",
            "--no-progress",
            "--executor",
            executor,
        ]
        if executor == "ray":
            argv += ["--workers", str(workers)]
        rc = {}
        walls.append(timed(lambda rc=rc, argv=argv: rc.update(rc=cli(argv))))
        if rc["rc"] != 0:
            raise SystemExit(f"export of {ws} --executor {executor} failed")
    return {"wall_s": round(statistics.median(walls), 3), "runs_s": [round(w, 3) for w in walls]}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--agibot-episodes", type=int, default=24, help="N for AgiBot (the second size is 4N)")
    p.add_argument("--egoverse-episodes", type=int, default=8, help="N for EgoVerse (the second size is 4N)")
    p.add_argument(
        "--unique", type=int, default=2, help="episodes generated per source; the rest are copies under new ids"
    )
    p.add_argument("--seconds", type=float, default=10.0, help="length of each episode")
    p.add_argument("--sources", default="agibot,egoverse")
    p.add_argument(
        "--memory",
        action="store_true",
        help="instead: export peak RSS, wall time and piece bytes at N, 4N, 16N one-minute episodes (export_memory.py)",
    )
    p.add_argument("--memory-episodes", type=int, default=4, help="N for --memory")
    args = p.parse_args()
    if args.memory:
        from export_memory import run

        print(json.dumps(run(args.memory_episodes, args.unique), indent=1))
        return
    import ray

    load_before = os.getloadavg()[0]
    tmp = Path(tempfile.mkdtemp(prefix="activescale-bench-scale-"))
    frames = int(args.seconds * FPS)
    makers = {"agibot": make_agibot, "egoverse": make_egoverse}
    sources = [s.strip() for s in args.sources.split(",") if s.strip()]
    sizes = {"agibot": args.agibot_episodes, "egoverse": args.egoverse_episodes}
    for source, size in sizes.items():
        if size % args.unique:
            p.error(f"--{source}-episodes must be a multiple of --unique")
    try:
        inputs = {}
        generate_s = timed(lambda: inputs.update({s: makers[s](tmp, args.unique, sizes[s], frames) for s in sources}))
        runs: dict[str, dict] = {s: {} for s in sources}
        count = iter(range(1000))

        exports: dict[str, dict] = {s: {} for s in sources}

        def one(source, size, executor, workers):
            ws = tmp / f"ws{next(count)}"
            runs[source][f"{executor}_w{workers}_{size}ep"] = ingest(
                source, inputs[source][size], ws, executor, workers
            )
            if workers == 2:
                exports[source][f"{executor}_{size}ep"] = export(ws, tmp / f"export-{ws.name}", executor, workers)

        for source in sources:
            one(source, sizes[source], "local", 1)
            one(source, sizes[source], "local", 2)
            one(source, 4 * sizes[source], "local", 2)
        ray_start = {}
        for cpus in (1, 2):
            ray_start[f"{cpus}cpu_instance"] = round(timed(lambda cpus=cpus: executors.start_local_ray(cpus)), 2)
            ray_start[f"{cpus}cpu_workers_warm"] = round(
                timed(
                    lambda cpus=cpus: list(
                        executors.run(_warm, range(2 * cpus), workers=cpus, executor="ray", progress=False)
                    )
                ),
                2,
            )
            try:
                for source in sources:
                    one(source, sizes[source], "ray", cpus)
                    if cpus == 2:
                        one(source, 4 * sizes[source], "ray", 2)
            finally:
                ray.shutdown()
        summary = {}
        for source in sources:
            r, n, big = runs[source], sizes[source], 4 * sizes[source]
            base = r[f"local_w1_{n}ep"]["frames_per_s"]
            summary[source] = {
                "throughput_over_local_w1": {k: round(v["frames_per_s"] / base, 2) for k, v in r.items()},
                "wall_4N_over_N_local_w2": round(r[f"local_w2_{big}ep"]["wall_s"] / r[f"local_w2_{n}ep"]["wall_s"], 2),
                "wall_4N_over_N_ray_w2": round(r[f"ray_w2_{big}ep"]["wall_s"] / r[f"ray_w2_{n}ep"]["wall_s"], 2),
                # (4N - N) episodes over the extra wall time: per-episode cost without the fixed start-up
                "marginal_episodes_per_s": {
                    e: marginal(3 * n, r[f"{e}_w2_{big}ep"]["wall_s"] - r[f"{e}_w2_{n}ep"]["wall_s"])
                    for e in ("local", "ray")
                },
                "export_wall_4N_over_N": {
                    e: round(exports[source][f"{e}_{big}ep"]["wall_s"] / exports[source][f"{e}_{n}ep"]["wall_s"], 2)
                    for e in ("local", "ray")
                },
            }
        print(
            json.dumps(
                {
                    "cpu_cores": executors.default_workers(),
                    "ray": ray.__version__,
                    "episodes_N": sizes,
                    "unique_episodes": args.unique,
                    "load_average_1min_before_after": [round(load_before, 1), round(os.getloadavg()[0], 1)],
                    "frames_per_episode": frames,
                    "generate_s": round(generate_s, 1),
                    "ray_start_s": ray_start,
                    "runs": runs,
                    "exports": exports,
                    "summary": summary,
                },
                indent=2,
            )
        )
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
