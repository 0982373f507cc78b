"""The column-expression ranking of kept clips equals a row-by-row computation of the same rules."""

import numpy as np
import polars as pl
import pytest

from curation.rank import NO_TEXT_REASON, _fixed, clip_texts, kept_reasons, priorities


def _text_of(task, subtasks, start, end):
    """The rule, one clip at a time: the task and the overlapping subtasks' texts, trimmed of
    whitespace, then of trailing spaces and full stops, each once, joined by ". "."""
    parts = [(task or "").strip()]
    parts += [(s["text"] or "").strip() for s in subtasks or [] if s["start"] < end and s["end"] > start]
    return ". ".join(dict.fromkeys(p.rstrip(" .") for p in parts if p.rstrip(" .")))


SPAN = {"start": pl.Int32, "end": pl.Int32, "text": pl.String, "skill": pl.String}


def _span(start, end, text):
    return {"start": start, "end": end, "text": text, "skill": None}


CLIPS = [
    ("Fold the shirt.", [_span(0, 50, " grasp  ")], 0, 100),
    ("Fold the shirt.", [_span(0, 50, "grasp")], 50, 100),  # no overlap
    (None, [_span(10, 20, "lift.."), _span(15, 30, "lift")], 0, 40),
    ("  ", None, 0, 10),  # nothing: ""
    ("place it", [_span(0, 9, None), _span(5, 9, "place it.")], 0, 9),
    ("a . ", [], 3, 4),
]


def _kept(rows) -> pl.DataFrame:
    return pl.DataFrame(
        [dict(zip(("task", "subtasks", "clip_start", "clip_end"), r)) for r in rows],
        schema={"task": pl.String, "subtasks": pl.List(pl.Struct(SPAN)), "clip_start": pl.Int32, "clip_end": pl.Int32},
    )


def test_clip_texts_follow_the_rule_clip_by_clip():
    got = clip_texts(_kept(CLIPS)).to_list()
    assert got == [_text_of(*r) for r in CLIPS]
    assert got[0] == "Fold the shirt. grasp" and got[1] == "Fold the shirt" and got[3] == ""


class _Embedder:
    """Deterministic unit vectors per text; counts what it was asked to embed."""

    def __init__(self):
        self.asked: list[str] = []

    def embed(self, texts):
        self.asked += texts
        vectors = np.array([[len(t) % 7 + 1.0, t.count("e") + 0.5, 1.0] for t in texts], np.float32)
        return vectors / np.linalg.norm(vectors, axis=1, keepdims=True)


def test_priorities_are_the_nearest_task_similarity_once_per_distinct_text():
    tasks = {"Bag": "put it in the bag", "Towel": "fold the towel neatly"}
    texts = pl.Series(["fold a shirt", "", "fold a shirt", "open the bag please"])
    embedder = _Embedder()
    ranked = priorities(texts, tasks, embedder)
    assert embedder.asked == [*tasks.values(), "fold a shirt", "open the bag please"]  # each text once
    task_vectors = _Embedder().embed(list(tasks.values()))
    for text, priority, reason in zip(texts, ranked["priority"], ranked["priority_reason"]):
        if not text:
            assert (priority, reason) == (0.0, NO_TEXT_REASON)
            continue
        similarity = task_vectors @ _Embedder().embed([text])[0]
        best = int(np.argmax(similarity))
        want = round(float(np.clip(similarity[best], 0.0, 1.0)), 4)
        assert priority == want
        assert reason == f"priority {want:.2f}: nearest downstream task {list(tasks)[best]}"


@pytest.mark.parametrize("decimals", [2, 3])
def test_fixed_decimals_read_as_python_formats_them(decimals):
    values = [0.0, 1.0, 0.5, 0.123456, 12.9996, 0.0004, -0.25, 3.14159, float("nan"), float("inf"), 0.999]
    got = pl.DataFrame({"v": values}).select(_fixed(pl.col("v"), decimals)).to_series().to_list()
    assert got == [f"{v:.{decimals}f}" for v in values]


class _Preset:
    def __init__(self, rules):
        self.rules = rules


def test_kept_reasons_name_the_checks_the_tags_reasons_and_the_quality():
    presets = {
        "home": _Preset({"human": {"require_tags": ["indoor", "kitchen"], "min_wrist_coverage": 0.5}, "robot": {}}),
        "tidy": _Preset({"human": {"require_tags": ["indoor"]}}),
    }
    kept = pl.DataFrame(
        {
            "embodiment": ["human", "robot"],
            "tag_reasons": [[{"tag": "indoor", "reason": "says 'room'"}, {"tag": "indoor", "reason": "last"}], []],
            "clip_start": [0, 5],
            "clip_end": [90, 60],
            "clip_camera_valid_fraction": [1.0, 0.875],
            "clip_max_camera_position_jump_m": [0.0123, 0.5],
            "clip_max_camera_rotation_jump_rad": [0.002, 1.25],
            "clip_wrist_coverage": [0.75, 0.0],
        }
    )
    got = kept.select(kept_reasons(["home", "tidy"], presets, "source = 'x'", ["human", "robot"])).to_series()
    quality = "clip [0, 90): camera valid 1.00, largest camera step 0.012 m / 0.002 rad, wrist coverage 0.75"
    assert got[0].to_list() == [
        "filter home: passed 2 human check(s) (require_tags, min_wrist_coverage)",
        "indoor: last",  # the tagger's last word on a tag
        "kitchen: ?",  # a tag it gave no reason for
        "filter tidy: passed 1 human check(s) (require_tags)",  # "indoor: last" again: said once
        "where source = 'x'",
        quality,
    ]
    assert got[1].to_list()[0] == "filter home: passed 0 robot check(s) (none)"
    assert got[1].to_list()[-1].startswith("clip [5, 60): camera valid 0.88, largest camera step 0.500 m / 1.250 rad")
