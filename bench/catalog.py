"""Benchmark the workspace catalog (Delta Lake tables) at N episodes: ingest, curate, export planning.

    .venv/bin/python bench/catalog.py --episodes N --workspace WS

1. Builds WS (or tops it up) so its catalog holds N episodes through the real write path: the sample
   EgoVerse, EgoLive, AgiBot and RoboCOIN demo episodes are ingested into WS, then their catalog rows
   are appended again under new ids (`<id>~<copy>`), a Delta commit per `--batch` rows as an ingest's
   journal commits them (the samples curated once first, so their texts are classified, as on any
   rerun). The copies share the samples' frame tables and media, so WS stays small.
2. Measures, each command in a fresh process (wall seconds, peak RSS by GNU time):
   - `ingest agibot` of 3 new episodes into WS, and the same into an empty workspace (the baseline);
   - `curate --filter indoor-household` on WS, right after that ingest (it classifies the new texts
     and writes their rows back) and again (the query alone);
   - export planning (`export.run.plan_export`, nothing exported) of a 1,000-episode selection;
   - the catalog's bytes on disk.
Targets at N = 1,000,000 (issue 29): ingest ≤ 1.5× the empty one + 2 s with ≤ 1 GiB; curate ≤ 10 s
with ≤ 4 GiB; planning ≤ 10 s; bytes on disk linear in N. Prints one JSON object.
"""

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.append(str(ROOT / "bench"))
os.environ.setdefault("SVT_LOG", "1")

from export_memory import peak_rss_of  # noqa: E402

PLAN = """
import sys, time
from core.workspace import Workspace
from export.run import plan_export
t = time.perf_counter()
export = plan_export(Workspace(sys.argv[1]), sys.argv[2], "bench", selection="bench1000")
export.close()
print(time.perf_counter() - t, len(export.jobs))
"""


def _seed(ws: Path, inputs: Path) -> None:
    """The sample episodes of four sources, ingested into `ws` (the rows every copy repeats)."""
    from activescale.cli import main as cli
    from samples import agibot, egolive, egoverse, robocoin

    for source, module in (("egolive", egolive), ("egoverse", egoverse), ("agibot", agibot), ("robocoin", robocoin)):
        path, options, _ = module.write_demo(inputs)
        code = cli(["ingest", source, str(path), *options, "--workspace", str(ws), "--workers", "2", "--no-progress"])
        if code != 0:
            raise SystemExit(f"ingest {source} failed")
    if cli(["curate", "--workspace", str(ws), "--filter", "valid"]) != 0:  # texts classified once,
        raise SystemExit("curate failed")  # as on any rerun: the copies carry their tags


def build(ws_root: Path, episodes: int, batch: int) -> float:
    """Top the catalog of `ws_root` up to `episodes` rows; returns the seconds it took."""
    import pyarrow as pa
    import pyarrow.compute as pc

    from core.workspace import Workspace

    began = time.perf_counter()
    ws = Workspace(ws_root)
    if ws.catalog_version() is None:
        with tempfile.TemporaryDirectory(prefix="activescale-bench-catalog-") as tmp:
            _seed(ws_root, Path(tmp))
    ids = ws.episodes([]).column("episode_id")
    have, copy = len(ids), 0
    if have < episodes:  # the sample rows (ids without "~"), read by id: never the whole catalog
        seeds = ws.episodes(ids=pc.filter(ids, pc.invert(pc.match_substring(ids, "~"))).to_pylist())
    while have < episodes:
        rows = []
        while sum(r.num_rows for r in rows) < min(batch, episodes - have):
            ids = pc.binary_join_element_wise(seeds.column("episode_id"), pa.scalar(f"~{have + copy:08d}"), "")
            rows.append(seeds.set_column(0, "episode_id", ids))
            copy += 1
        table = pa.concat_tables(rows).slice(0, episodes - have)
        ws.catalog.episodes.append(table)  # one commit, as the ingest journal commits a batch
        have += table.num_rows
    return time.perf_counter() - began


def _selection(ws_root: Path, count: int) -> None:
    import pyarrow as pa

    import schemas
    from core.workspace import Workspace

    ws = Workspace(ws_root)
    ids = ws.episodes([]).column("episode_id").to_pylist()
    step = max(1, len(ids) // count)
    blank = {"clip_start": None, "clip_end": None, "priority": 1.0, "reasons": []}
    rows = [{"episode_id": i, **blank} for i in ids[::step]]
    ws.write_table(pa.Table.from_pylist(rows[:count], schema=schemas.SELECTION), "selections/bench1000.parquet")


def _agibot_release(root: Path):
    from samples.agibot import EpisodeSpec, write_sample_release

    first = int(time.time()) % 10_000_000 * 3  # new episode ids every run: the ingest of new episodes
    return write_sample_release(root, [EpisodeSpec(391, first + i, 30) for i in range(3)], width=64, height=48)


def measure(ws_root: Path, ingest_only: bool = False) -> dict:
    activescale = str(Path(sys.executable).with_name("activescale"))
    out: dict = {}
    with tempfile.TemporaryDirectory(prefix="activescale-bench-catalog-") as tmp:
        tmp_path = Path(tmp)
        release = _agibot_release(tmp_path / "release")
        ingest = [activescale, "ingest", "agibot", str(release), "--no-progress", "--workers", "1", "--force"]
        out["ingest_empty"] = _run([*ingest, "--workspace", str(tmp_path / "empty")])
        out["ingest_into_ws"] = _run([*ingest, "--workspace", str(ws_root)])
        if ingest_only:
            return out
        curate = [activescale, "curate", "--workspace", str(ws_root), "--filter", "indoor-household"]
        out["curate_after_ingest"] = _run(curate)  # classifies the 3 new texts, writes their rows back
        out["curate"] = _run(curate)  # nothing to refresh: the query alone
        _selection(ws_root, 1000)
        out["plan_1000"] = _run([sys.executable, "-c", PLAN, str(ws_root), str(tmp_path / "export")])
    catalog = ws_root / "catalog"
    out["catalog_mib_on_disk"] = round(sum(f.stat().st_size for f in catalog.rglob("*") if f.is_file()) / 2**20, 1)
    return out


def _run(cmd: list[str]) -> dict:
    wall, rss = peak_rss_of(cmd)
    return {"wall_s": round(wall, 2), "peak_rss_mib": round(rss / 2**20, 1)}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--episodes", type=int, required=True, help="catalog rows to reach (N)")
    p.add_argument("--workspace", type=Path, required=True, help="the workspace to build or top up (WS)")
    p.add_argument("--batch", type=int, default=100_000, help="rows per Delta commit while building")
    p.add_argument("--build-only", action="store_true", help="build or top up WS, measure nothing")
    p.add_argument("--ingest-only", action="store_true", help="measure the two ingests alone (no curate, planning)")
    args = p.parse_args()
    built = build(args.workspace, args.episodes, args.batch)
    if args.build_only:
        print(json.dumps({"episodes": args.episodes, "build_s": round(built, 1)}))
        return
    report = {"episodes": args.episodes, "build_s": round(built, 1), **measure(args.workspace, args.ingest_only)}
    base = report["ingest_empty"]["wall_s"]
    report["ingest_target_s"] = round(1.5 * base + 2, 2)
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
