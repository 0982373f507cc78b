"""`--executor ray` on a real local Ray instance (2 CPUs) gives the workspace `--executor local` gives.

One Ray instance serves the whole module (started by conftest's `ray_session` fixture, which
`executors.run` finds and reuses, and shut down by it before pytest's own exit). Every source is
ingested twice from the same inputs, locally and on Ray, into two workspaces that must then agree:
catalog rows (all columns but `ingested_at`), frame tables (content hash), media (bytes), failures.
AgiBot's videos are copied; EgoVerse's are encoded to AV1 in the worker, so this also checks that
encoding gives the same bytes in a Ray worker as in a local pool process.
"""

import hashlib
import os
import sys

import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import ray  # noqa: F401 -- the ray group (make setup installs it): pip install 'activescale[ray]'

from activescale import executors
from activescale.cli import main as cli
from core.workspace import Workspace
from samples import agibot as agibot
from samples import egoverse as egoverse
from tests.helpers import ingest

AGIBOT = [
    agibot.EpisodeSpec(327, 648642, 40),
    agibot.EpisodeSpec(327, 648643, 40, commanded=(5, 30)),
    agibot.EpisodeSpec(351, 700010, 40, faults=("no_extrinsics",)),
    agibot.EpisodeSpec(352, 700102, 40, faults=("truncated_mp4",)),  # fails: VideoFileError
]
SPANS = (("reach for the shirt", 0, 40), ("fold the left sleeve", 30, 90))
EGOVERSE = [
    egoverse.EpisodeSpec("2026-03-15-14-22-10-000000", frames=90, width=96, height=72, annotations=SPANS),
    egoverse.EpisodeSpec(
        "2026-03-15-14-30-00-000000", frames=90, width=96, height=72, embodiment="aria_bimanual", annotations=SPANS
    ),
    # fails mid-encode, in the worker: ImageDecodeError at frame 10
    egoverse.EpisodeSpec(
        "2026-03-16-00-00-05-000000", frames=70, width=96, height=72, faults=("corrupt_jpeg",), annotations=()
    ),
]
BAD = {"agibot/352-700102": "VideoFileError", "egoverse/2026-03-16-00-00-05-000000": "ImageDecodeError"}


@pytest.fixture(scope="module")
def workspaces(ray_session, tmp_path_factory):
    root = tmp_path_factory.mktemp("executors")
    inputs = {
        "agibot": agibot.write_sample_release(root / "agibot", AGIBOT, width=64, height=48),
        "egoverse": root / "egoverse",
    }
    for spec in EGOVERSE:
        egoverse.write_sample_episode(inputs["egoverse"], spec)
    out, rcs = {}, {}
    # Local with one worker runs in this process (no pool to start): the Ray workers are other
    # processes, so equal bytes also show that encoding does not depend on the process it runs in.
    for executor, workers in (("local", "1"), ("ray", "2")):
        ws = root / f"ws-{executor}"
        for source, path in inputs.items():
            argv = [
                "ingest",
                source,
                str(path),
                "--workspace",
                str(ws),
                "--workers",
                workers,
                "--executor",
                executor,
                "--no-progress",
            ]
            rcs[executor, source] = cli(argv)
        out[executor] = ws
    return out, rcs


def catalog(ws) -> dict[str, dict]:
    rows = Workspace(ws).episodes().drop_columns(["ingested_at"]).to_pylist()
    return {r["episode_id"]: r for r in rows}


def table_hash(path) -> str:
    table = pq.read_table(path).combine_chunks()
    sink = pa.BufferOutputStream()
    with pa.ipc.new_stream(sink, table.schema) as writer:
        writer.write_table(table)
    return hashlib.sha256(sink.getvalue().to_pybytes()).hexdigest()


def media(ws) -> dict[str, str]:
    base = ws / "media"
    return {
        str(p.relative_to(base)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(base.rglob("*"))
        if p.is_file()
    }


def test_ray_run_reports_like_the_local_run(workspaces):
    _, rcs = workspaces
    assert rcs == {(e, s): 1 for e in ("local", "ray") for s in ("agibot", "egoverse")}  # one bad episode each


def test_same_catalog(workspaces):
    ws, _ = workspaces
    local, on_ray = catalog(ws["local"]), catalog(ws["ray"])
    good = {f"agibot/{s.task_id}-{s.episode_id}" for s in AGIBOT} | {f"egoverse/{s.episode_hash}" for s in EGOVERSE}
    assert set(local) == good - set(BAD)  # the other episodes still land
    assert on_ray == local


def test_same_frame_tables(workspaces):
    ws, _ = workspaces
    rows = catalog(ws["local"])
    assert rows
    for eid, row in rows.items():
        assert table_hash(ws["ray"] / row["frames_path"]) == table_hash(ws["local"] / row["frames_path"]), eid


def test_byte_identical_media_copied_and_encoded(workspaces):
    ws, _ = workspaces
    local = media(ws["local"])
    assert any(k.startswith("agibot/") for k in local) and any(k.startswith("egoverse/") for k in local)
    assert media(ws["ray"]) == local


def test_same_failures(workspaces):
    ws, _ = workspaces

    def failures(w):
        keep = ("source", "input_path", "episode_id", "stage", "error", "reason")
        return sorted(tuple(r[k] for k in keep) for r in Workspace(w).failures().to_pylist())

    local = failures(ws["local"])
    assert {(r[2], r[4]) for r in local} == set(BAD.items())
    assert failures(ws["ray"]) == local


def test_dead_worker_fails_only_its_job(ray_session):
    def stage(x):
        if x == 2:
            os._exit(3)  # the worker process dies, as under the OOM killer
        if x == 3:
            raise ValueError("three is bad")
        return x * 10

    opts = executors.RayOptions(max_retries=0, task_memory=256 * executors.MiB)
    out = {
        job: (res, err)
        for job, res, err in executors.run(stage, range(5), workers=2, executor="ray", progress=False, ray_options=opts)
    }
    assert {j: r for j, (r, e) in out.items() if e is None} == {0: 0, 1: 10, 4: 40}
    assert out[2][1].kind == "WorkerCrashedError" and out[2][1].reason.startswith("2: WorkerCrashedError")
    assert (out[3][1].kind, out[3][1].reason) == ("ValueError", "3: ValueError: three is bad")  # as locally
    assert ray_session.is_initialized()  # a session it did not start is left running


def test_a_task_that_fits_no_node_is_refused(ray_session):
    assert executors._unfit(ray_session, executors.RayOptions()) is None  # 1 CPU, 2 GiB fit
    problem = executors._unfit(ray_session, executors.RayOptions(task_memory=1 << 50))
    assert "fits no node" in problem and "--ray-task-memory" in problem
    assert "fits no node" in executors._unfit(ray_session, executors.RayOptions(task_cpus=3))


def test_missing_ray_says_how_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    with pytest.raises(executors.ExecutorError, match=r"pip install 'activescale\[ray\]'"):
        list(executors.run(str, [1], executor="ray", progress=False))


def test_ray_flags_need_the_ray_executor(tmp_path, capsys):
    release = agibot.write_sample_release(tmp_path / "r", AGIBOT[:1], width=64, height=48)
    assert ingest("agibot", release, tmp_path / "ws", ray_address="auto") == 2
    assert "--ray-address go with --executor ray" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli(["ingest", "agibot", str(release), "--executor", "ray", "--ray-task-memory", "lots"])
    assert "memory must be a positive size" in capsys.readouterr().err


def test_parse_memory():
    assert executors.parse_memory("2GiB") == 2 << 30
    assert executors.parse_memory("512MiB") == 512 << 20
    assert executors.parse_memory("1.5G") == 1_500_000_000
    assert executors.parse_memory("4096") == 4096
    for bad in ("", "-1G", "two", "3 parsecs"):
        with pytest.raises(ValueError):
            executors.parse_memory(bad)
