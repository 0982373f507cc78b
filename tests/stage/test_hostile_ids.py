"""Issue 25 items 1 and 21c: two inputs never share an episode id.

Names made safe can meet (`x y` and `x_y` both become `x_y`), a stem can be shared by two files of one
folder, an episode hash can appear under two roots. Each case writes a release with the source's sample
writer where two inputs meet, ingests it, and checks: two catalog rows with distinct ids, one per input,
each equal (frame table and media bytes) to ingesting that input alone; a rerun ingests nothing again.
"""

import logging
import time
from pathlib import Path

import pytest

from core.workspace import Workspace, unique_native_ids
from samples import amp, egolive, egoverse, robocoin
from tests.stage.hostile import frames, ingest, same_episode

SMALL_BAG = amp.SampleSpec(duration_s=1.2, width=64, height=48, drop_probability=0)


def amp_case(root: Path):
    folder = root / "bags"
    a = amp.write_sample_bag(folder / "x y.bag", "ros1", SMALL_BAG)
    b = amp.write_sample_bag(folder / "x_y.mcap", "mcap", amp.SampleSpec(**{**SMALL_BAG.__dict__, "seed": 3}))
    return [folder], [a, b], []


def egoverse_case(root: Path):
    spec = dict(frames=40, width=64, height=48, sentinel_frames=(5, 8), zero_frames=(10, 12), annotations=())
    egoverse.write_sample_episode(root / "r", egoverse.EpisodeSpec("a b", **spec))
    egoverse.write_sample_episode(root / "r", egoverse.EpisodeSpec("a_b", **spec, faults=()))
    return [root / "r"], [root / "r" / "a b.zarr", root / "r" / "a_b.zarr"], []


def egoverse_roots_case(root: Path):
    spec = dict(frames=40, width=64, height=48, sentinel_frames=(5, 8), zero_frames=(10, 12), annotations=())
    days = [root / "dayA", root / "dayB"]
    egoverse.write_sample_episode(days[0], egoverse.EpisodeSpec("e0", **spec))
    egoverse.write_sample_episode(days[1], egoverse.EpisodeSpec("e0", **{**spec, "frames": 44}))
    return days, [d / "e0.zarr" for d in days], []


def egolive_case(root: Path):
    egolive.write_sample_release(
        root / "r", [egolive.EpisodeSpec("episode 1", 40), egolive.EpisodeSpec("episode_1", 44)]
    )
    settings = root / "layout.toml"
    settings.write_text('[episode]\nfolder_glob = "episode*"\n')
    return [root / "r"], [root / "r" / "episode 1", root / "r" / "episode_1"], ["--settings", str(settings)]


def robocoin_case(root: Path):
    names = ["alpha_bot_2_press x", "alpha_bot_2_press_x"]
    for seed, name in enumerate(names):
        robocoin.write_sample_dataset(root / "r" / name, episodes=1, frames=30, fps=10, seed=seed)
    return [root / "r"], [root / "r" / n for n in names], []


CASES = {
    "amp": amp_case,
    "egoverse": egoverse_case,
    "egoverse-roots": egoverse_roots_case,
    "egolive": egolive_case,
    "robocoin": robocoin_case,
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_two_inputs_that_meet_in_one_id_get_distinct_ids(tmp_path, case, capsys):
    source = case.split("-")[0]
    roots, inputs, extra = CASES[case](tmp_path / "release")
    ws = Workspace(tmp_path / "ws")
    assert ingest(source, roots, ws.root, extra) == 0
    rows = ws.episodes().to_pylist()
    assert len(rows) == 2 and len({r["episode_id"] for r in rows}) == 2, [r["episode_id"] for r in rows]
    by_input = {Path(r["input_path"]) if source != "robocoin" else Path(r["input_path"]).parents[2]: r for r in rows}
    assert set(by_input) == set(inputs)
    for i, path in enumerate(inputs):  # each equals that input ingested alone
        alone = Workspace(tmp_path / f"alone{i}")
        assert ingest(source, [path], alone.root, extra) == 0
        (alone_row,) = alone.episodes().to_pylist()
        same_episode(ws, by_input[path], alone, alone_row)
    capsys.readouterr()
    assert ingest(source, roots, ws.root, extra) == 0  # a rerun: both skipped, none overwritten
    assert "ingested 0, skipped 2" in capsys.readouterr().out
    assert ws.episodes().to_pylist() == rows


def test_ids_are_deterministic_and_the_clean_name_keeps_its_id():
    bags = [Path("f/x y.bag"), Path("f/x_y.mcap"), Path("f/ep.bag"), Path("f/ep.mcap")]
    ids = unique_native_ids(bags, label=lambda p: p.stem)
    assert ids[Path("f/x_y.mcap")] == "x_y" and ids[Path("f/x y.bag")].startswith("x_y-")
    assert ids[Path("f/ep.bag")] != ids[Path("f/ep.mcap")] and all(ids[b].startswith("ep-") for b in bags[2:])
    assert unique_native_ids(list(reversed(bags)), label=lambda p: p.stem) == ids
    # the input the catalog already holds an id for keeps it
    held = unique_native_ids(bags[:2], label=lambda p: p.stem, held={"x_y": "f/x y.bag"})
    assert held[Path("f/x y.bag")] == "x_y" and held[Path("f/x_y.mcap")].startswith("x_y-")
    # different folders: parent names prefixed, as before
    assert unique_native_ids([Path("a/shelf/ep1"), Path("b/kitchen/ep1")]) == {
        Path("a/shelf/ep1"): "shelf-ep1",
        Path("b/kitchen/ep1"): "kitchen-ep1",
    }


def test_many_inputs_are_named_in_linear_time():
    # 200,000 episodes, each name in 100 day folders, some meeting only once made safe
    paths = [Path(f"/data/day{i % 100}/ep{' ' if i % 7 == 0 else '_'}{i // 100}") for i in range(200_000)]
    [hash(p) for p in paths]  # pathlib parses a path on its first hash: not the function's cost
    began = time.process_time()  # CPU time: the test machine may be shared
    ids = unique_native_ids(paths)
    took = time.process_time() - began
    assert len(set(ids.values())) == len(ids) == len(paths)
    assert ids[Path("/data/day1/ep_0")] == "day1-ep_0"
    assert took < 10, took  # quadratic (values.count in a loop): hours


def test_a_bag_failure_and_a_good_bag_of_one_folder_keep_distinct_ids(tmp_path):
    """21c: `ep.bag` (truncated) next to `ep.mcap` (good): the failure row carries its own id, not the
    good bag's; the good bag's row equals ingesting it alone."""
    folder = tmp_path / "bags"
    good = amp.write_sample_bag(folder / "ep.mcap", "mcap", SMALL_BAG)
    bad = amp.write_sample_bag(folder / "ep.bag", "ros1", SMALL_BAG)
    bad.write_bytes(bad.read_bytes()[:2000])
    ws = Workspace(tmp_path / "ws")
    assert ingest("amp", [folder], ws.root) == 1
    (row,) = ws.episodes().to_pylist()
    (failure,) = ws.failures().to_pylist()
    assert row["input_path"] == str(good) and failure["input_path"] == str(bad)
    assert failure["episode_id"] != row["episode_id"] and failure["error"] == "BagReadError"
    alone = Workspace(tmp_path / "alone")
    assert ingest("amp", [good], alone.root) == 0
    (alone_row,) = alone.episodes().to_pylist()
    assert frames(ws, row) == frames(alone, alone_row)


def test_a_new_input_whose_id_the_catalog_holds_for_another_gets_its_own(tmp_path, caplog):
    """A later run: `x y.bag` maps to `amp/x_y`, which the catalog holds for `x_y.mcap` (still there):
    the new bag is ingested under a hashed id with a warning, the old episode is kept. A moved input
    (the recorded one gone) keeps its id, and is skipped when its bytes are the same."""
    first, second = tmp_path / "one", tmp_path / "two"
    old = amp.write_sample_bag(first / "x_y.mcap", "mcap", SMALL_BAG)
    new = amp.write_sample_bag(second / "x y.bag", "ros1", SMALL_BAG)
    ws = Workspace(tmp_path / "ws")
    assert ingest("amp", [old], ws.root) == 0
    (kept,) = ws.episodes().to_pylist()
    with caplog.at_level(logging.WARNING):
        assert ingest("amp", [new], ws.root) == 0
    rows = {r["episode_id"]: r for r in ws.episodes().to_pylist()}
    assert len(rows) == 2 and rows["amp/x_y"] == kept
    (other,) = set(rows) - {"amp/x_y"}
    assert other.startswith("amp/x_y-") and rows[other]["input_path"] == str(new)
    assert f"ingested as {other}" in caplog.text
    moved = tmp_path / "moved" / "x_y.mcap"
    moved.parent.mkdir()
    old.rename(moved)
    assert ingest("amp", [moved], ws.root) == 0
    assert {r["episode_id"] for r in ws.episodes().to_pylist()} == set(rows)
