"""The command line as a new user meets it: one error form, refused bad numbers, `-v` anywhere, one
settings flag (the former names still work) and `activescale settings` for every source."""

import tomllib

import pytest

from activescale.cli import build_parser
from activescale.cli import main as cli
from core.settings import SettingsError, merge, unit_quaternion_pose
from ingest import SOURCES
from ingest.converter import converter
from ingest.robocoin.settings import load_platforms


def test_every_registered_source_has_an_ingest_command_and_its_settings(capsys):
    for source in SOURCES:
        spec = converter(source)
        for command in ("settings", "rig"):  # `rig` is the former name
            assert cli([command, source]) == 0
            assert capsys.readouterr().out == spec.settings_file.read_text()
        tomllib.loads(spec.settings_file.read_text())  # what it prints is a valid settings file to edit
        args = build_parser().parse_args(["ingest", source, "in", "--settings", "mine.toml"])
        assert (args.source, args.paths, args.settings) == (source, ["in"], "mine.toml")


@pytest.mark.parametrize(
    ("source", "former"),
    [
        ("amp", "--rig"),
        ("agibot", "--config"),
        ("egoverse", "--config"),
        ("robocoin", "--platforms"),
        ("egolive", "--layout"),
    ],
)
def test_the_former_settings_flags_still_work(source, former):
    assert build_parser().parse_args(["ingest", source, "in", former, "old.toml"]).settings == "old.toml"


@pytest.mark.parametrize(
    "argv",
    [
        ["ingest", "amp", "in", "--workers", "0"],
        ["export", "lerobot", "--workers", "-1"],
        ["export", "lerobot", "--shard-frames", "-5"],
        ["export", "lerobot", "--shard-frames", "many"],
    ],
)
def test_non_positive_counts_are_refused(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        build_parser().parse_args(argv)
    assert exc.value.code == 2
    assert "must be" in capsys.readouterr().err


def test_verbose_goes_before_or_after_the_subcommand():
    parser = build_parser()
    assert parser.parse_args(["-v", "settings", "amp"]).verbose is True
    assert parser.parse_args(["settings", "amp", "-v"]).verbose is True
    assert parser.parse_args(["ingest", "egoverse", "in", "-v"]).verbose is True
    assert parser.parse_args(["settings", "amp"]).verbose is False


def test_an_input_with_nothing_to_ingest_is_a_usage_error(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    for source in SOURCES:
        assert cli(["ingest", source, str(tmp_path / "empty"), "--workspace", str(tmp_path / "ws")]) == 2
        err = capsys.readouterr().err
        assert err.startswith("activescale: error: ") and str(tmp_path / "empty") in err and err.count("\n") == 1


def test_errors_from_any_package_print_one_line(tmp_path, capsys):
    assert cli(["ingest", "amp", str(tmp_path / "missing")]) == 2  # ingest: no such input
    assert cli(["export", "lerobot", "--workspace", str(tmp_path / "ws"), "--out", str(tmp_path / "x")]) == 2  # export
    bad = tmp_path / "bad.toml"
    bad.write_text("[sync\n")
    assert cli(["ingest", "amp", str(tmp_path), "--settings", str(bad)]) == 2  # settings
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 3 and all(line.startswith("activescale: error: ") for line in lines)
    assert "no such file" in lines[0] and "no episodes to export" in lines[1] and "not valid TOML" in lines[2]


def test_check_of_a_folder_that_is_no_export_is_a_usage_error(tmp_path, capsys):
    (tmp_path / "plain").mkdir()
    (tmp_path / "file").write_text("x")
    for target, words in (("missing", "no such folder"), ("file", "not a folder"), ("plain", "neither a shard")):
        assert cli(["export", "lerobot", "--check", str(tmp_path / target)]) == 2
        err = capsys.readouterr().err
        assert err.startswith("activescale: error: --check ") and words in err and err.count("\n") == 1, err


def test_the_merge_rule_and_whole_tables():
    base = {"a": {"x": 1, "y": {"p": 1, "q": 2}}, "cams": {"front": "f", "left": "l"}, "list": [1, 2]}
    user = {"a": {"y": {"q": 3}}, "cams": {"front": "F"}, "list": [9]}
    merged = merge(base, user)
    assert merged == {"a": {"x": 1, "y": {"p": 1, "q": 3}}, "cams": {"front": "F", "left": "l"}, "list": [9]}
    assert merge(base, user, whole=("cams",))["cams"] == {"front": "F"}  # replaced: "left" is gone
    assert base["cams"] == {"front": "f", "left": "l"}  # inputs untouched


def test_a_user_platform_table_replaces_the_shipped_cameras(tmp_path):
    name = "Split_aloha"
    shipped = next(p for p in load_platforms().entries if p.name == name)
    assert len(shipped.cameras) > 1
    user = tmp_path / "mine.toml"
    user.write_text(f'[platform.{name}]\ncameras = {{ front = "observation.images.cam_high" }}\n')
    mine = next(p for p in load_platforms(user).entries if p.name == name)
    assert mine.cameras == (("front", ("observation.images.cam_high",)),)  # the wrist roles are removed
    assert mine.arms == shipped.arms  # what the user did not name stays as shipped


def test_one_pose_check_for_every_settings_file():
    assert unit_quaternion_pose([0, 0, 0, 0, 0, 0, 1.0005], "p") == (0, 0, 0, 0, 0, 0, 1.0)  # within 1e-3: normalized
    with pytest.raises(SettingsError, match="norm 1.0100"):
        unit_quaternion_pose([0, 0, 0, 0, 0, 0, 1.01], "p")
    with pytest.raises(SettingsError, match="7 finite numbers"):
        unit_quaternion_pose([0, 0, 0, 0, 0, float("nan"), 1], "p")


@pytest.mark.parametrize(
    ("source", "text", "words"),
    [
        ("amp", '[sync]\nfps = "thirty"\n', ["sync.fps = 'thirty'", "expected a whole number"]),
        ("amp", "topics = 5\n", ["topics = 5", "expected a table"]),
        ("amp", "[sync]\nfpz = 30\n", ["sync.fpz: unknown key", "fps"]),
        ("agibot", "gripper = 5\n", ["gripper = 5", "expected a table"]),
        ("agibot", '[gripper]\nfull_opening_mm = "wide"\n', ["gripper.full_opening_mm = 'wide'", "expected a number"]),
        ("egoverse", 'sentinel_threshold = "x"\n', ["sentinel_threshold = 'x'", "expected a number"]),
        ("robocoin", 'platform = "x"\n', ["platform must be a table"]),
        ("egolive", "[timing]\ntarget_fps = 30.5\n", ["timing.target_fps = 30.5", "expected a whole number"]),
        ("amp", "[arms.left]\nbase_pose = [0, 0, 0, 0, 0, 0, 2]\n", ["arms.left.base_pose", "has norm 2.0000"]),
        ("amp", "[sync]\nfps = 0\n", ["sync.fps = 0", "range: `activescale settings SOURCE`"]),
    ],
)
def test_a_wrong_typed_settings_key_is_one_clean_line(tmp_path, capsys, source, text, words):
    settings = tmp_path / "mine.toml"
    settings.write_text(text)
    (tmp_path / "in").mkdir()
    assert (
        cli(["ingest", source, str(tmp_path / "in"), "--settings", str(settings), "--workspace", str(tmp_path / "ws")])
        == 2
    )
    err = capsys.readouterr().err
    assert err.startswith("activescale: error: ") and err.count("\n") == 1 and str(settings) in err
    for w in words:
        assert w in err


@pytest.mark.parametrize("make", ["folder", "binary"])
def test_a_settings_file_that_is_not_text_is_refused(tmp_path, capsys, make):
    settings = tmp_path / "mine.toml"
    settings.mkdir() if make == "folder" else settings.write_bytes(b"\xff\xfe\x00")
    assert cli(["ingest", "amp", str(tmp_path), "--settings", str(settings)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("activescale: error: rig file ") and err.count("\n") == 1


@pytest.mark.parametrize(
    ("source", "text", "words"),
    [
        ("agibot", "[gripper]\nfull_opening_mm = inf\n", "full_opening_mm = inf: must be a finite number in [1, 1000]"),
        ("agibot", "[gripper]\nfull_opening_mm = 0.0\n", "full_opening_mm = 0.0: must be a finite number in [1, 1000]"),
        ("egoverse", "sentinel_threshold = -1.0\n", "sentinel_threshold = -1.0: must be a finite number in [100"),
    ],
)
def test_settings_that_would_make_every_value_invalid_are_refused(tmp_path, capsys, source, text, words):
    settings = tmp_path / "mine.toml"
    settings.write_text(text)
    (tmp_path / "in").mkdir()
    assert cli(["ingest", source, str(tmp_path / "in"), "--settings", str(settings)]) == 2
    assert words in capsys.readouterr().err


def test_output_into_a_reader_that_stopped_is_a_quiet_exit_not_a_traceback():
    """`activescale curate --list-presets | head -1`: the reader is gone when the command writes."""
    import subprocess
    import sys

    child = subprocess.Popen(
        [sys.executable, "-m", "activescale.cli", "curate", "--list-presets"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    assert child.stdout is not None and child.stderr is not None
    child.stdout.close()  # before the child has started: its first write finds no reader
    err = child.stderr.read().decode()
    assert child.wait(timeout=120) == 141
    assert err == ""
