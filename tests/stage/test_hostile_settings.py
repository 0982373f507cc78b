"""Hostile settings files (issue 25, items 12 and 20): refused up front, in one line, exit 2, naming the
file and the key; every numeric setting of every source has a documented finite range."""

import math
import tomllib

import pytest

from activescale.cli import main as cli
from core.settings import Range, check_ranges
from ingest import SOURCES
from ingest.agibot.settings import RANGES as AGIBOT
from ingest.amp.settings import RANGES as AMP
from ingest.aria.settings import RANGES as ARIA
from ingest.converter import converter
from ingest.egolive.settings import RANGES as EGOLIVE
from ingest.egoverse.settings import RANGES as EGOVERSE
from ingest.lerobot.settings import RANGES as LEROBOT
from ingest.robocoin.settings import RANGES as ROBOCOIN

RANGES = {"amp": AMP, "agibot": AGIBOT, "egoverse": EGOVERSE, "robocoin": ROBOCOIN, "egolive": EGOLIVE}
RANGES |= {"aria": ARIA, "lerobot": LEROBOT}


def run_with_settings(tmp_path, source: str, text: str, capsys) -> tuple[int, str]:
    settings = tmp_path / "mine.toml"
    settings.write_text(text)
    (tmp_path / "in").mkdir(exist_ok=True)
    rc = cli(["ingest", source, str(tmp_path / "in"), "--settings", str(settings), "--workspace", str(tmp_path / "ws")])
    return rc, capsys.readouterr().err


DEEP = {
    "array": "x = " + "[" * 5000 + "]" * 5000 + "\n",  # tomllib itself recurses: RecursionError
    "dotted_keys": "x." + ".".join(["a"] * 5000) + " = 1\n",  # parsed; merging or a message would recurse
    "inline_tables": "x = " + "{a = " * 500 + "1" + "}" * 500 + "\n",
}


@pytest.mark.parametrize("shape", DEEP)
@pytest.mark.parametrize("source", SOURCES)
def test_a_settings_file_nested_5000_deep_is_one_settings_error(tmp_path, capsys, source, shape):
    """Item 12: nesting thousands deep (which tomllib, merging or an error message would recurse
    through) is the source's settings error: one line, exit 2, naming the file."""
    rc, err = run_with_settings(tmp_path, source, DEEP[shape], capsys)
    assert rc == 2
    assert err.startswith("activescale: error: ") and err.count("\n") == 1
    assert str(tmp_path / "mine.toml") in err and "nest too deeply" in err
    assert not (tmp_path / "ws").exists()  # refused before anything is written


@pytest.mark.parametrize(
    ("source", "text", "words"),
    [
        # the cases
        ("amp", "[sync]\nfps = 1e17\n", "sync.fps = 1e+17: MUST [1, 1000] Hz"),
        ("amp", "[joints]\nposition_scale = nan\n", "joints.position_scale = nan: MUST [0.001, 1000]"),
        ("amp", "[joints]\nlimit_tolerance = nan\n", "joints.limit_tolerance = nan: MUST [0, 0.5]"),
        ("amp", "[sync]\nmin_duration_s = nan\n", "sync.min_duration_s = nan: MUST [0, 86400]"),
        ("amp", "[sync]\nimage_tolerance_ms = -1\n", "sync.image_tolerance_ms = -1: MUST [0.1, 1000]"),
        ("amp", "[sync]\nmax_gap_s = 0\n", "sync.max_gap_s = 0: MUST [0.01, 3600] s"),
        ("amp", "[arms.left]\nbase_pose = [0, 0, inf, 0, 0, 0, 1]\n", "arms.left.base_pose[2] = inf"),
        # every other source's numeric keys
        ("agibot", "fps = 0\n", "fps = 0: MUST [1, 1000] Hz"),
        ("agibot", "[gripper]\nfull_opening_mm = inf\n", "gripper.full_opening_mm = inf: MUST [1, 1000] mm"),
        ("agibot", "[tool]\nleft_pose = [nan, 0, 0, 0, 0, 0, 1]\n", "tool.left_pose[0] = nan"),
        ("egoverse", "sentinel_threshold = nan\n", "sentinel_threshold = nan: MUST [100, 1e+30]"),
        ("egolive", "[timing]\nmax_gap_source_frames = nan\n", "timing.max_gap_source_frames = nan"),
        ("egolive", "[timing]\ntarget_fps = 100000\n", "timing.target_fps = 100000: MUST [1, 1000]"),
        ("egolive", "[camera_pose]\nheader = false\nposition = [1, 2, -3]\n", "camera_pose.position[2] = -3"),
        ("robocoin", "[platform.piper]\nlicence = 5\n", "platform.piper.licence = 5: no number is expected here"),
    ],
)
def test_a_numeric_setting_outside_its_range_is_refused_naming_the_key(tmp_path, capsys, source, text, words):
    """Item 20: NaN, inf or a value outside the documented range: exit 2, one line naming the file, the
    key, the value and the range, before any episode runs."""
    rc, err = run_with_settings(tmp_path, source, text, capsys)
    assert rc == 2
    assert err.startswith("activescale: error: ") and err.count("\n") == 1
    assert str(tmp_path / "mine.toml") in err and words.replace("MUST", "must be a finite number in") in err
    assert not (tmp_path / "ws").exists()


def _numbers(data, key=""):
    """(dotted key, number) for every number of a TOML document (array elements under their key)."""
    if isinstance(data, dict):
        for k, v in data.items():
            yield from _numbers(v, f"{key}.{k}" if key else k)
    elif isinstance(data, list):
        for v in data:
            yield from _numbers(v, key)
    elif isinstance(data, int | float) and not isinstance(data, bool):
        yield key, data


@pytest.mark.parametrize("source", SOURCES)
def test_every_numeric_setting_has_a_documented_finite_range(source):
    """The shipped values lie in their ranges (checked on every load), each range is finite, and the
    shipped TOML (what `activescale settings <source>` prints) states each range."""
    spec = converter(source)
    text = spec.settings_file.read_text()
    shipped = tomllib.loads(text)
    ranges = RANGES[source]
    check_ranges(shipped, ranges, label=source)  # raises on a number with no range or outside it
    for pattern, rule in ranges.items():
        assert isinstance(rule, Range) and math.isfinite(rule.lo) and math.isfinite(rule.hi) and rule.lo < rule.hi
        assert f"[{rule.lo:g}, {rule.hi:g}]" in text, f"{source}: the range of {pattern} is not documented"
    assert spec.load_settings(None) is not None
    if source != "robocoin":
        assert list(_numbers(shipped)), "a source with numeric settings"
