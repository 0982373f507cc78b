"""Curation: tags from text (lexicon + semantic fallback), quality figures and clips, `activescale
curate` presets / --where / priority, and the export of a selection, on catalogs whose right answers
are known by construction."""

import json
import re

import numpy as np
import pyarrow.parquet as pq
import pytest

import schemas
from activescale.cli import main as cli
from core.workspace import Workspace
from curation.embed import Embedder
from tagging import EpisodeText, LexiconError, load_lexicon, tag_texts
from tests.helpers import export_lerobot
from transforms.quality import episode_quality, window_frames
from transforms.window import WindowSpec


def lexicon_tags(*texts: EpisodeText, lexicon=None):
    return tag_texts(list(texts), lexicon or load_lexicon(), None)


# -- tags -------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "scene, task, room",
    [
        ("home_service: kitchen", "Put the cup in the sink", "kitchen"),
        ("living-room", "put the remote on the coffee table", "living-room"),
        ("laundry room", "fold the towels", "laundry"),
        ("", "Fold the laundry", "laundry"),  # no scene text: the task places it
    ],
)
def test_home_rooms_are_indoor_household(scene, task, room):
    (result,) = lexicon_tags(EpisodeText(scene, task))
    assert {room, "household", "indoor"} <= set(result.scene_tags)
    assert "manipulation" in result.activity_tags
    why = {r["tag"]: r["reason"] for r in result.reasons}
    assert why[room].startswith("lexicon: ") and ("scene_text" if scene else "task") in why[room]
    assert not result.semantic_pending


@pytest.mark.parametrize(
    "scene, task",
    [
        ("retail: convenience store", "Stock the shelf with drinks"),
        ("", "shelf stocking in aisle 3"),
        ("supermarket", "scan the items at the checkout"),
        ("restaurant kitchen", "plate the pasta"),  # a kitchen, but no home: the venue blocks 'household'
        ("coffee shop", "serve coffee"),
    ],
)
def test_shops_and_restaurants_are_not_household(scene, task):
    (result,) = lexicon_tags(EpisodeText(scene, task))
    assert "household" not in result.scene_tags
    assert {"retail", "restaurant"} & set(result.scene_tags)
    assert "indoor" in result.scene_tags


@pytest.mark.parametrize("scene", ["outdoor: garden", "outdoor kitchen", "a city street", "backyard lawn"])
def test_outdoor_text_is_not_indoor(scene):
    (result,) = lexicon_tags(EpisodeText(scene, "pick up the ball"))
    assert "outdoor" in result.scene_tags and "indoor" not in result.scene_tags


def test_field_labels_are_not_places_and_every_tag_has_its_reason():
    # EgoVerse scene text: "lab" is the contributing lab's key, not a laboratory.
    (result,) = lexicon_tags(EpisodeText("scene: kitchen_A; objects: mug; lab: rl2", "wipe the counter"))
    assert set(result.scene_tags) == {"kitchen", "household", "indoor"}
    assert set(result.activity_tags) == {"cleaning", "manipulation"}
    why = {r["tag"]: r["reason"] for r in result.reasons}
    assert set(why) == set(result.scene_tags) | set(result.activity_tags)
    assert why == {
        "kitchen": "lexicon: 'kitchen' in scene_text",
        "household": "implied by kitchen",
        "indoor": "implied by kitchen",
        "cleaning": "lexicon: 'wipe' in task",
        "manipulation": "lexicon: 'wipe' in task",
    }


def test_lexicon_is_extensible_and_checked(tmp_path):
    extra = tmp_path / "mine.toml"
    extra.write_text('[tag.household]\nwords = ["granny flat"]\n\n[tag.garage]\nkind = "scene"\ngroup = "room"\n'
                     'words = ["garage"]\nimplies = ["household", "indoor"]\n'
                     'description = "In the garage of a house."\n')  # fmt: skip
    lexicon = load_lexicon([extra])
    assert "home" in lexicon.tags["household"].words and "granny flat" in lexicon.tags["household"].words
    flat, garage = lexicon_tags(EpisodeText("granny flat", "tidy up"), EpisodeText("garage", "sweep"), lexicon=lexicon)
    assert "household" in flat.scene_tags
    assert {"garage", "household", "indoor"} <= set(garage.scene_tags)
    assert lexicon.signature != load_lexicon().signature  # the catalog gets re-tagged with it
    bad = tmp_path / "bad.toml"
    bad.write_text('[tag.attic]\nkind = "scene"\ngroup = "room"\nimplies = ["nowhere"]\ndescription = "x"\n')
    with pytest.raises(LexiconError, match="nowhere"):
        load_lexicon([bad])


@pytest.fixture(scope="module")
def embedder():
    return Embedder()


def test_semantic_fallback_places_unseen_phrases(tmp_path, embedder):
    # A lexicon that knows none of the words of "tidying the bedroom dresser".
    own = tmp_path / "small.toml"
    own.write_text(
        '[tag.indoor]\nkind = "scene"\ngroup = "setting"\nsemantic = false\nconflicts = ["outdoor"]\n'
        '[tag.outdoor]\nkind = "scene"\ngroup = "setting"\nplaces = true\nwords = ["outdoor"]\n'
        'description = "Outdoors in the open air: a street, garden, park, yard or field."\n'
        '[tag.household]\nkind = "scene"\ngroup = "venue"\nimplies = ["indoor"]\nwords = ["home"]\n'
        'description = "At home in a house or apartment, doing everyday household chores."\n'
        '[tag.bedroom]\nkind = "scene"\ngroup = "room"\nimplies = ["household", "indoor"]\nwords = ["nightstand"]\n'
        'description = "In a bedroom at home: the bed, pillows, wardrobe, dresser and nightstand."\n'
        '[tag.retail]\nkind = "scene"\ngroup = "venue"\nimplies = ["indoor"]\nwords = ["supermarket"]\n'
        'description = "In a shop, store or supermarket: shelves of products and a checkout counter."\n'
        '[tag.manipulation]\nkind = "activity"\nwords = ["pick"]\n'
        'description = "Using the hands to grasp, pick up, move, place, open or close objects."\n'
    )
    lexicon = load_lexicon([own], shipped=False)
    phrase = EpisodeText("", "tidying the bedroom dresser")
    (unplaced,) = tag_texts([phrase], lexicon, None)
    assert unplaced.scene_tags == [] and unplaced.semantic_pending
    (placed,) = tag_texts([phrase], lexicon, embedder)
    assert placed.scene_tags == ["bedroom", "household", "indoor"] and not placed.semantic_pending
    why = {r["tag"]: r["reason"] for r in placed.reasons}
    assert why["bedroom"].startswith("semantic: ") and "'tidying the bedroom dresser'" in why["bedroom"]
    assert why["household"] == "implied by bedroom"
    # The shipped lexicon has no word of this phrase either: the classifier places it outdoors.
    (garden,) = tag_texts([EpisodeText("", "watering the flowers")], load_lexicon(), embedder)
    assert "outdoor" in garden.scene_tags and "indoor" not in garden.scene_tags
    # Text about nothing in particular stays untagged rather than guessed.
    (nothing,) = tag_texts([EpisodeText("", "Sample task 390")], load_lexicon(), embedder)
    assert nothing.scene_tags == [] and nothing.activity_tags == []


# -- quality and clips ------------------------------------------------------------------------------


def _human_arrays(n: int, camera_valid: np.ndarray, jump_at: int | None = None):
    t = np.arange(n) / 30
    camera = np.zeros((n, 9))
    camera[:, 0] = 0.01 * np.arange(n)  # 1 cm per frame
    camera[:, 6] = 1.0
    if jump_at is not None:
        camera[jump_at:, 1] += 0.5
    camera[:, 3:7] = np.stack([np.sin(0.01 * t), np.zeros(n), np.zeros(n), np.cos(0.01 * t)], axis=1)
    state_mask = np.zeros((n, 23), dtype=bool)
    state_mask[:, 14:21] = camera_valid[:, None]
    state_mask[: n // 2, 0:7] = True  # left wrist tracked in the first half only
    return camera, state_mask


def test_a_track_dropout_splits_an_episode_into_two_clips():
    assert window_frames(WindowSpec()) == 98 == 48 + 50
    assert window_frames(WindowSpec((-20, -10, 0), 30)) == 50
    n = 300
    valid = np.ones(n, dtype=bool)
    valid[120:130] = False  # a lost track: two clips, not one dropped episode
    valid[250:280] = False  # ... and then a 20-frame run, too short for a window: no clip
    camera, state_mask = _human_arrays(n, valid)
    action_mask = np.roll(state_mask, -1, axis=0)
    spans = [{"start": 0, "end": 60, "text": "reach for the cup"}, {"start": 200, "end": 220, "text": ""}]
    q = episode_quality(
        embodiment="human", state_mask=state_mask, action_mask=action_mask, camera_pose=camera,
        camera_pose_valid=valid, task="", subtasks=spans,
    )  # fmt: skip
    assert [(c["start"], c["end"]) for c in q["clips"]] == [(0, 120), (130, 250)]
    assert q["longest_valid_run"] == 120 and q["clip_min_frames"] == 98
    assert q["camera_pose_valid_fraction"] == pytest.approx((120 + 120 + 20) / 300)
    assert q["max_camera_position_jump_m"] == pytest.approx(0.01, abs=1e-9)
    first, second = q["clips"]
    assert first["wrist_coverage"] == pytest.approx(1.0) and second["wrist_coverage"] == pytest.approx(20 / 120)
    assert first["has_subtask_text"] and not second["has_subtask_text"]  # the second span has no text
    assert q["has_subtask_text"] and not q["has_task_text"] and q["has_action"]
    assert q["wrist_coverage"] == pytest.approx(0.5)


def test_jumps_are_measured_per_clip_and_robots_keep_whole_episodes():
    n = 200
    valid = np.ones(n, dtype=bool)
    camera, state_mask = _human_arrays(n, valid, jump_at=150)
    q = episode_quality(
        embodiment="human", state_mask=state_mask, action_mask=state_mask, camera_pose=camera,
        camera_pose_valid=valid, task="x", subtasks=[],
    )  # fmt: skip
    (clip,) = q["clips"]
    assert clip["max_camera_position_jump_m"] == pytest.approx(np.hypot(0.01, 0.5))
    assert clip["max_camera_rotation_jump_rad"] == pytest.approx(0.02 / 30, rel=1e-3)
    robot = dict(embodiment="robot", camera_pose=None, camera_pose_valid=None, task="x", subtasks=[])
    short = np.ones((40, 23), dtype=bool)
    assert [(c["start"], c["end"]) for c in episode_quality(state_mask=short, action_mask=short, **robot)["clips"]] == [
        (0, 40)
    ]
    assert episode_quality(state_mask=short, action_mask=np.zeros_like(short), **robot)["clips"] == []


# -- the command, end to end ------------------------------------------------------------------------

EGOLIVE = {
    # name: (frames at 60 fps, domain, scene, task, camera dropout s, faults)
    "episode_bag": (
        500,
        "home_service",
        "kitchen",
        "Take the bottle out of the backpack and put it on the table",
        (3.4, 3.8),
        (),
    ),
    "episode_shirt": (400, "home_service", "laundry room", "Fold a shirt", None, ()),
    "episode_store": (400, "retail", "convenience store", "Stock the shelf with drinks", None, ()),
    "episode_garden": (400, "", "outdoor garden", "Pick up the watering can", None, ()),
    "episode_jump": (400, "home_service", "living room", "Put the cushion on the sofa", None, ("camera_jump",)),
    "episode_short": (150, "home_service", "kitchen", "Put the cup in the sink", None, ()),  # 75 frames < 98
}


@pytest.fixture(scope="module")
def workspace(tmp_path_factory):
    from samples.agibot import EpisodeSpec as AgibotSpec
    from samples.agibot import write_sample_release as write_agibot
    from samples.egolive import EpisodeSpec, write_sample_release

    root = tmp_path_factory.mktemp("curation")
    specs = [
        EpisodeSpec(name, frames=f, domain=d, scene=s, task=t, camera_dropout_s=drop, faults=faults)
        for name, (f, d, s, t, drop, faults) in EGOLIVE.items()
    ]
    egolive = write_sample_release(root / "egolive", specs, size=32)
    agibot = write_agibot(root / "agibot", [AgibotSpec(390, 1, 40)], width=64, height=48)
    ws = root / "ws"
    for source, path in (("egolive", egolive), ("agibot", agibot)):
        assert cli(["ingest", source, str(path), "--workspace", str(ws), "--workers", "1", "--no-progress"]) == 0
    return Workspace(ws)


def _selection(ws: Workspace, name: str) -> list[dict]:
    return pq.read_table(ws.root / "selections" / f"{name}.parquet").to_pylist()


def test_ingest_stores_tags_quality_figures_and_clips(workspace):
    catalog = {e["episode_id"]: e for e in workspace.episodes().to_pylist()}
    bag = catalog["egolive/episode_bag"]
    valid = pq.read_table(workspace.path(bag["frames_path"]), columns=["camera_pose_valid"]).column(0).to_numpy()
    lost = np.flatnonzero(~valid)
    assert 95 < lost[0] and lost[-1] < 120  # the camera dropout at 3.4–3.8 s (30 fps)
    assert [(c["start"], c["end"]) for c in bag["clips"]] == [
        (0, int(lost[0])),
        (int(lost[-1]) + 1, bag["frame_count"]),
    ]
    assert bag["longest_valid_run"] == bag["frame_count"] - lost[-1] - 1
    assert {"kitchen", "household", "indoor"} <= set(bag["scene_tags"]) and "manipulation" in bag["activity_tags"]
    assert catalog["egolive/episode_short"]["clips"] == []  # 75 frames: no window fits
    assert catalog["egolive/episode_jump"]["max_camera_position_jump_m"] > 0.3
    assert catalog["egolive/episode_shirt"]["max_camera_position_jump_m"] < 0.05
    robot = catalog["agibot/390-1"]
    assert [(c["start"], c["end"]) for c in robot["clips"]] == [(0, 40)] and robot["has_action"]
    assert robot["tagger"].endswith("semantic-pending")  # "Sample task 390" waits for curate's classifier


def test_indoor_household_keeps_household_clips_and_says_why_the_rest_went(workspace, tmp_path, capsys):
    report = tmp_path / "hh.html"
    assert (
        cli(["curate", "--workspace", str(workspace.root), "--filter", "indoor-household", "--report", str(report)])
        == 0
    )
    out = capsys.readouterr().out
    rows = _selection(workspace, "indoor-household")
    bag = next(e for e in workspace.episodes().to_pylist() if e["episode_id"] == "egolive/episode_bag")
    bag_clips = [(c["start"], c["end"]) for c in bag["clips"]]
    assert [(r["episode_id"], r["clip_start"], r["clip_end"]) for r in rows] == [
        ("agibot/390-1", 0, 40),  # robots pass on their own checks (actions)
        *(("egolive/episode_bag", s, e) for s, e in bag_clips),  # both clips around the lost track
        ("egolive/episode_shirt", 0, 200),
    ]
    assert pq.read_schema(workspace.root / "selections/indoor-household.parquet").equals(schemas.SELECTION)
    assert all(0.0 <= r["priority"] <= 1.0 for r in rows)
    shirt = next(r for r in rows if r["episode_id"] == "egolive/episode_shirt")
    assert shirt["reasons"][0].startswith(
        "filter indoor-household: passed 8 human check(s) (require_tags, exclude_tags, "
    )
    assert shirt["reasons"][1:4] == [
        "indoor: implied by household",
        "household: lexicon: 'home service' in scene_text",
        "manipulation: lexicon: 'fold' in task",
    ]
    assert shirt["reasons"][4].startswith("clip [0, 200): camera valid 1.00, largest camera step 0.0")
    assert re.fullmatch(r"priority 0\.\d\d: nearest downstream task \w+", shirt["reasons"][5])
    # The report: per source, per reason (the jumpy trajectory, the shop, the garden, the short one).
    assert re.search(r"\negolive +2/6 +3/6 ", out)  # episodes kept/all, clips kept/all (the short one has none)
    for reason in ("indoor-household: retail", "indoor-household: not household", "indoor-household: not indoor",
                   "indoor-household: outdoor", "indoor-household: camera jump > 0.15 m",
                   "no clip: no valid camera run of 98 frames"):  # fmt: skip
        assert reason in out
    # Each reason counts the clips that fail it: the short episode (no clip, null clip figures) fails
    # only "no clip" and the checks it can fail, not every check of a clip it does not have.
    counts = {m[1].strip(): (int(m[2]), int(m[3])) for m in re.finditer(r"\n  (\S.*?) +(\d+) +(\d+) +[\d.]+", out)}
    assert counts["no clip: no valid camera run of 98 frames"] == (0, 1)  # an episode, no clip
    assert counts["indoor-household: camera jump > 0.15 m"] == (1, 1)  # the jumpy episode's one clip
    assert not any(k.startswith("indoor-household: wrist coverage") for k in counts), counts
    assert "top tags, kept clips: " in out
    html = report.read_text()
    assert html.startswith("<!DOCTYPE html>") and html.count("<svg") == 4 and "camera jump &gt; 0.15 m" in html
    # Every tag the catalog holds says why, and the pending robot text has been classified now.
    for episode in workspace.episodes().to_pylist():
        assert {r["tag"] for r in episode["tag_reasons"]} == set(episode["scene_tags"]) | set(episode["activity_tags"])
        assert episode["tagger"].endswith("all-MiniLM-L6-v2")


def test_where_filters_on_catalog_and_clip_columns(workspace, capsys):
    where = "source = 'egolive' AND clip_duration_s > 4 AND NOT array_contains(scene_tags, 'retail')"
    assert cli(["curate", "--workspace", str(workspace.root), "--where", where, "--name", "long", "--no-priority"]) == 0
    rows = _selection(workspace, "long")
    kept = {(r["episode_id"], r["clip_start"]) for r in rows}
    assert kept == {
        ("egolive/episode_bag", rows[0]["clip_start"]),
        ("egolive/episode_shirt", 0),
        ("egolive/episode_garden", 0),
        ("egolive/episode_jump", 0),
    }
    assert rows[0]["clip_start"] > 0  # of the bag's clips only the 136-frame one is over 4 s
    assert all(r["priority"] == 1.0 for r in rows)
    assert f"where: {where}" in capsys.readouterr().out
    assert cli(["curate", "--workspace", str(workspace.root), "--where", "no_such_column > 1", "--no-priority"]) == 2
    assert "no_such_column" in capsys.readouterr().err
    assert cli(["curate", "--workspace", str(workspace.root), "--filter", "nope"]) == 2
    assert "no preset named 'nope'" in capsys.readouterr().err
    assert (
        cli(
            [
                "curate",
                "--workspace",
                str(workspace.root),
                "--where",
                "source = 'nowhere'",
                "--no-priority",
                "--name",
                "empty",
            ]
        )
        == 1
    )
    assert not (workspace.root / "selections/empty.parquet").exists()


def test_priority_ranks_the_bag_task_above_folding(workspace):
    bag_task = "Retrieve a bottle from inside a backpack and place it on the table."
    assert (
        cli(
            [
                "curate",
                "--workspace",
                str(workspace.root),
                "--filter",
                "indoor-household",
                "--prioritize",
                bag_task,
                "--name",
                "bag",
            ]
        )
        == 0
    )
    priority = {(r["episode_id"], r["clip_start"]): r["priority"] for r in _selection(workspace, "bag")}
    bottle = [p for (e, _), p in priority.items() if e == "egolive/episode_bag"]
    shirt = priority[("egolive/episode_shirt", 0)]
    assert len(bottle) == 2 and min(bottle) > shirt + 0.1
    # The default ranks by the paper's five task families; the bottle clip's nearest one is Bag.
    rows = _selection(workspace, "indoor-household")
    bottle_row = next(r for r in rows if r["episode_id"] == "egolive/episode_bag")
    assert bottle_row["reasons"][-1].endswith("nearest downstream task Bag")
    assert bottle_row["priority"] > next(r for r in rows if r["episode_id"] == "egolive/episode_shirt")["priority"]


def test_an_old_catalog_is_brought_up_to_date_from_the_frame_tables(workspace, tmp_path, capsys):
    import shutil

    ws = tmp_path / "old"
    shutil.copytree(workspace.root, ws)
    catalog = workspace.episodes()  # as an older activescale kept it: a parquet file, fewer columns
    shutil.rmtree(ws / "catalog")
    (ws / "catalog").mkdir()
    curation_columns = ["activity_tags", "tag_reasons", "tagger", "max_camera_position_jump_m",
                        "max_camera_rotation_jump_rad", "longest_valid_run", "wrist_coverage", "has_task_text",
                        "has_subtask_text", "has_action", "clip_min_frames", "clips"]  # fmt: skip
    pq.write_table(catalog.drop_columns(curation_columns), ws / "catalog/episodes.parquet")
    assert cli(["curate", "--workspace", str(ws), "--filter", "indoor-household", "--no-priority"]) == 0
    assert "7 episode(s) re-tagged, 7 with quality figures recomputed" in capsys.readouterr().out
    fresh = {e["episode_id"]: e for e in Workspace(ws).episodes().to_pylist()}
    for episode in workspace.episodes().to_pylist():
        again = fresh[episode["episode_id"]]
        assert [(c["start"], c["end"]) for c in again["clips"]] == [(c["start"], c["end"]) for c in episode["clips"]]
        assert again["scene_tags"] == episode["scene_tags"]
        assert again["max_camera_position_jump_m"] == pytest.approx(
            episode["max_camera_position_jump_m"], abs=1e-5
        )  # float32 on disk
    kept = [(r["episode_id"], r["clip_start"]) for r in _selection(Workspace(ws), "indoor-household")]
    assert kept == [(r["episode_id"], r["clip_start"]) for r in _selection(workspace, "indoor-household")]


def test_export_of_a_selection_holds_exactly_its_clips(workspace, tmp_path):
    from lerobot.datasets import LeRobotDataset

    rows = _selection(workspace, "indoor-household")
    out = tmp_path / "export"
    assert export_lerobot(workspace.root, out, name="hh", selection="indoor-household") == 0
    manifest = json.loads((out / "hh/mixture.json").read_text())
    exported = [
        (e, *clip, p)
        for s in manifest["shards"]
        for e, clip, p in zip(s["episode_ids"], s["clips"], s["clip_priority"])
    ]
    assert sorted(exported) == sorted((r["episode_id"], r["clip_start"], r["clip_end"], r["priority"]) for r in rows)
    shard = next(s for s in manifest["shards"] if s["source"] == "egolive")
    ds = LeRobotDataset("activescale/egolive-0000", root=out / "hh" / shard["name"], video_backend="pyav")
    human = [r for r in rows if r["episode_id"].startswith("egolive/")]
    assert [int(n) for n in ds.meta.episodes["length"]] == [r["clip_end"] - r["clip_start"] for r in human]
    second = human[1]  # the bag's clip after the lost track
    frames = pq.read_table(
        workspace.path(f"frames/egolive/{second['episode_id'].split('/')[1]}.parquet"), columns=["state"]
    )
    state = np.asarray(frames.column("state").to_pylist())
    first_of_second = human[0]["clip_end"] - human[0]["clip_start"]
    np.testing.assert_allclose(ds[first_of_second]["observation.state"].numpy(), state[second["clip_start"]], atol=1e-6)
    assert cli(["export", "lerobot", "--check", str(out / "hh")]) == 0


def test_a_selection_exported_at_a_lower_fps_states_each_clips_rows_and_trains_by_priority(workspace, tmp_path):
    """`--fps 15` keeps every second frame of each clip: the manifest's `clips` stay source frames, its
    `clip_frames` are the shard's rows, which the trainer's priority draw and `--check` read."""
    from trainer.data import BalancedBatches

    out = tmp_path / "export"
    assert export_lerobot(workspace.root, out, name="hh15", selection="indoor-household", fps=15) == 0
    manifest = json.loads((out / "hh15/mixture.json").read_text())
    for s in manifest["shards"]:
        meta = out / "hh15" / s["name"] / "meta/episodes/chunk-000/file-000.parquet"
        lengths = pq.read_table(meta, columns=["length"]).column(0).to_pylist()
        assert s["clip_frames"] == lengths and sum(lengths) == s["frames"]
        assert lengths == [-(-(end - start) // 2) for start, end in s["clips"]]  # ceil: frames start, start+2, …
    assert any(sum(e - b for b, e in s["clips"]) != s["frames"] for s in manifest["shards"])  # spans are not rows
    batches = BalancedBatches(manifest["shards"], 8, seed=0, group_weights=manifest["group_weights"])
    drawn = [batches.draw(step) for step in range(20)]
    assert all(0 <= frame < manifest["shards"][shard]["frames"] for batch in drawn for shard, frame in batch)
    assert cli(["export", "lerobot", "--check", str(out / "hh15"), "--no-progress"]) == 0
    manifest["shards"][0]["clip_frames"][0] += 1
    (out / "hh15/mixture.json").write_text(json.dumps(manifest))
    assert cli(["export", "lerobot", "--check", str(out / "hh15"), "--no-progress"]) == 1


def test_a_large_catalog_gives_the_replicated_selection_without_building_rows(workspace, tmp_path, monkeypatch):
    """5,000 episodes (the fixture's 7, copied under new ids): `--filter indoor-household` and a --where
    query select exactly the copies of what they select on the 7, and curation reads no camera records
    (≈ 15 kB an episode). bench/curate.py times 100,000."""
    import pyarrow as pa
    import pyarrow.compute as pc

    import curation.select as select

    assert cli(["curate", "--workspace", str(workspace.root), "--filter", "indoor-household", "--name", "small"]) == 0
    small = _selection(workspace, "small")
    catalog = workspace.episodes()
    copies = 5000 // catalog.num_rows + 1
    big_root = tmp_path / "big"
    (big_root / "catalog").mkdir(parents=True)
    ids = catalog.column("episode_id")
    parts = [
        catalog.set_column(0, "episode_id", pc.binary_join_element_wise(ids, pa.scalar(f"~{c:04d}"), ""))
        for c in range(copies)
    ]
    pq.write_table(pa.concat_tables(parts).sort_by("episode_id"), big_root / "catalog" / "episodes.parquet")
    (big_root / "cache").mkdir()
    if (workspace.root / "cache").is_dir():  # the texts are the same: their embeddings too
        for f in (workspace.root / "cache").iterdir():
            (big_root / "cache" / f.name).write_bytes(f.read_bytes())
    reads = []
    original = Workspace.episodes
    monkeypatch.setattr(
        Workspace,
        "episodes",
        lambda self, columns=None, **kw: reads.append((columns, kw.get("ids"))) or original(self, columns, **kw),
    )
    assert cli(["curate", "--workspace", str(big_root), "--filter", "indoor-household", "--name", "big"]) == 0
    monkeypatch.undo()
    whole = [c for c, ids in reads if ids is None]  # reads of every row: only the columns curation evaluates
    assert whole and all(set(c) == {"episode_id", *select.EVALUATED_COLUMNS} for c in whole)
    assert all(c is not None or len(ids) < 10 for c, ids in reads)  # whole rows: only those refreshed
    big = pq.read_table(big_root / "selections" / "big.parquet").to_pylist()
    want = sorted((r["episode_id"] + f"~{c:04d}", r["clip_start"], r["clip_end"]) for r in small for c in range(copies))
    assert sorted((r["episode_id"], r["clip_start"], r["clip_end"]) for r in big) == want
    assert sorted(r["reasons"][0] for r in big) == sorted(r["reasons"][0] for r in small for _ in range(copies))
    assert "cameras" not in select.CURATED_COLUMNS
    where = "source = 'egolive' AND clip_duration_s > 4"
    assert cli(["curate", "--workspace", str(big_root), "--where", where, "--name", "w", "--no-priority"]) == 0
    kept = pq.read_table(big_root / "selections" / "w.parquet").column("episode_id").to_pylist()
    assert cli(["curate", "--workspace", str(workspace.root), "--where", where, "--name", "w", "--no-priority"]) == 0
    assert len(kept) == len(_selection(workspace, "w")) * copies
