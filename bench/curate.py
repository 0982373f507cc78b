"""`activescale curate` on a catalog of 100,000 episodes: wall time and peak RSS, one run.

The catalog is the demo samples' (EgoLive, EgoVerse, AgiBot, RoboCOIN: real rows with clips, tags and
camera records) copied under new episode ids up to `--episodes`; their texts were classified once
before (as any rerun finds them), so the times are curation's own: reading the catalog, the preset
checks and --where in Polars, the selection and report. Each command runs in its own process, its
peak RSS measured by GNU time. Target: each query under 10 s on 2 cores.

    .venv/bin/python bench/curate.py [--episodes 100000]
"""

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.append(str(ROOT / "bench"))

from export_memory import peak_rss_of  # noqa: E402

from core.workspace import Workspace  # noqa: E402

QUERIES = {
    "indoor-household": ["--filter", "indoor-household"],
    "where": ["--filter", "valid", "--where", "source = 'egoverse' AND clip_duration_s > 2", "--name", "where"],
}


def main() -> None:
    import pyarrow as pa
    import pyarrow.compute as pc

    from activescale.cli import main as cli
    from samples import agibot, egolive, egoverse, robocoin

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--episodes", type=int, default=100_000)
    args = p.parse_args()
    activescale = str(Path(sys.executable).with_name("activescale"))
    with tempfile.TemporaryDirectory(prefix="activescale-bench-curate-") as tmp:
        tmp = Path(tmp)
        small = tmp / "small"
        for source, module in (
            ("egolive", egolive),
            ("egoverse", egoverse),
            ("agibot", agibot),
            ("robocoin", robocoin),
        ):
            path, options, _ = module.write_demo(tmp / "inputs")
            cli(["ingest", source, str(path), *options, "--workspace", str(small), "--workers", "2", "--no-progress"])
        subprocess.run([activescale, "curate", "--workspace", str(small), "--filter", "valid"], check=True,
                       stdout=subprocess.DEVNULL)  # fmt: skip
        catalog = Workspace(small).episodes()
        copies = -(-args.episodes // catalog.num_rows)
        ids = catalog.column("episode_id")
        big = pa.concat_tables(
            catalog.set_column(0, "episode_id", pc.binary_join_element_wise(ids, pa.scalar(f"~{c:06d}"), ""))
            for c in range(copies)
        ).slice(0, args.episodes)
        ws = tmp / "big"
        Workspace(ws).catalog.episodes.append(big.sort_by("episode_id"))  # one commit, as an ingest's batch
        shutil.copytree(small / "cache", ws / "cache")
        on_disk = sum(f.stat().st_size for f in (ws / "catalog").rglob("*") if f.is_file())
        report = {
            "episodes": big.num_rows,
            "catalog_mib_on_disk": round(on_disk / 2**20, 1),
        }
        for name, query in QUERIES.items():
            wall, rss = peak_rss_of([activescale, "curate", "--workspace", str(ws), *query])
            report[name] = {"wall_s": round(wall, 2), "peak_rss_mib": round(rss / 2**20, 1)}
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
