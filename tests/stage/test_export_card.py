"""Every shard's dataset card (README.md) is LeRobot's card, states the shard, and is covered by `--check`;
`--push-to-hub` makes the calls LeRobot's push makes, up to the upload (there is no network here)."""

import json
from pathlib import Path

import pytest
import yaml

import schemas
from activescale.cli import main as cli
from export.card import CARD, card_fields, hub_license
from export.errors import ExportError
from export.hub import HubPushError, push_export, repo_id
from schemas.names import SHARD_RECORD
from tests.helpers import command, export_lerobot, ingest_five_sources

SOURCE_LICENSE = {  # the shipped settings' licences, as Hub identifiers (or `other`)
    "agibot": "cc-by-nc-sa-4.0",
    "robocoin": "apache-2.0",
    "egoverse": "cc-by-sa-4.0",
    "egolive": "cc-by-4.0",
}


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    root = tmp_path_factory.mktemp("card")
    ingest_five_sources(root, root / "ws", annotations=())
    assert export_lerobot(root / "ws", root / "export", name="m") == 0
    return root / "export" / "m"


def _shards(root: Path) -> list[Path]:
    return [root / s["path"] for s in json.loads((root / "mixture.json").read_text())["shards"]]


def _front_matter(text: str) -> tuple[dict, str]:
    assert text.startswith("---\n")
    head, body = text[4:].split("\n---\n", 1)
    return yaml.safe_load(head), body


def test_every_card_has_lerobots_front_matter_and_states_the_shard(exported):
    shards = _shards(exported)
    assert len({s.name.split("-")[0] for s in shards}) == 5
    for shard in shards:
        meta, body = _front_matter((shard / CARD).read_text())
        info = json.loads((shard / "meta" / "info.json").read_text())
        source = shard.name.split("-")[0]
        assert meta["license"] == SOURCE_LICENSE.get(source, "other")
        assert meta["tags"][:3] == ["LeRobot", "activescale", source]
        assert meta["task_categories"] == ["robotics"]
        assert meta["configs"] == [{"config_name": "default", "data_files": "data/*/*.parquet"}]
        assert f"**Source:** {source}" in body
        assert f"**Episodes:** {info['total_episodes']}\n" in body
        assert f"**Frames:** {info['total_frames']}\n" in body
        assert f"**FPS:** {info['fps']}\n" in body
        for key, feature in info["features"].items():
            if feature["dtype"] == "video" or key.startswith("valid."):
                assert f"`{key}`" in body
        assert all(f"`{name}`" in body for name in schemas.STATE_NAMES)
        assert "activescale 0." in body and '`--videos` "link"' in body


def test_the_card_is_the_one_lerobots_own_function_writes(exported):
    from lerobot.datasets.utils import create_lerobot_dataset_card

    for shard in _shards(exported):
        record = json.loads((shard / SHARD_RECORD).read_text())
        info = json.loads((shard / "meta" / "info.json").read_text())
        fields = card_fields(record["shard"], _licences(shard), info, _options(shard))
        assert str(create_lerobot_dataset_card(**fields)) == (shard / CARD).read_text()


def _licences(shard: Path) -> list[str | None]:
    """The licence texts the card states (its own line), to rebuild its fields."""
    body = (shard / CARD).read_text()
    line = next(x for x in body.splitlines() if x.startswith("- **Licence as the source states it:**"))
    text = line.split(":**", 1)[1].strip()
    return [None] if text == "none recorded" else [t.strip("`") for t in text.split("; ")]


def _options(shard: Path) -> dict:
    body = (shard / CARD).read_text()
    line = next(x for x in body.splitlines() if "export options: " in x)
    given = line.split("export options: ", 1)[1].split(". Videos are", 1)[0]
    return {p.split(" ", 1)[0].strip("`"): json.loads(p.split(" ", 1)[1]) for p in given.split(", ")}


def test_check_covers_the_card(exported, capsys):
    assert cli(command("export", "lerobot", check=exported)) == 0
    shard = _shards(exported)[0]
    assert CARD in json.loads((shard / SHARD_RECORD).read_text())["files"]
    card = shard / CARD
    text = card.read_text()
    try:
        card.write_text(text.replace("LeRobot", "LeRobotX", 1))
        capsys.readouterr()
        assert cli(command("export", "lerobot", check=exported)) == 1
        assert f"{shard.name}: {CARD} differs from what export wrote" in capsys.readouterr().out
    finally:
        card.write_text(text)


def test_licence_text_to_hub_identifier():
    assert hub_license(["CC BY-NC-SA 4.0", "CC BY-NC-SA 4.0"]) == "cc-by-nc-sa-4.0"
    assert hub_license(["apache-2.0"]) == "apache-2.0"
    assert hub_license(["CC-BY-4.0"]) == "cc-by-4.0"
    assert hub_license([""]) == hub_license([None]) == "other"
    assert hub_license(["CC-BY-4.0", "apache-2.0"]) == "other"  # two licences in one shard
    assert hub_license(["per release: see the recording's licence"]) == "other"


class FakeApi:
    """huggingface_hub.HfApi's calls a push makes, recorded; `fail` raises on that call."""

    def __init__(self, fail: str | None = None) -> None:
        self.calls: list[tuple] = []
        self.fail = fail

    def _call(self, name: str, *args, **kwargs):
        self.calls.append((name, args, kwargs))
        if name == self.fail:
            raise ConnectionError("[Errno -3] Temporary failure in name resolution")

    def create_repo(self, *args, **kwargs):
        return self._call("create_repo", *args, **kwargs)

    def upload_folder(self, *args, **kwargs):
        return self._call("upload_folder", *args, **kwargs)

    def delete_tag(self, *args, **kwargs):
        import httpx
        from huggingface_hub.errors import RevisionNotFoundError

        self._call("delete_tag", *args, **kwargs)  # a new repo has no tag yet: the Hub answers 404
        response = httpx.Response(404, request=httpx.Request("DELETE", "https://huggingface.co"))
        raise RevisionNotFoundError("no such tag", response=response)

    def create_tag(self, *args, **kwargs):
        return self._call("create_tag", *args, **kwargs)


def test_push_makes_lerobots_calls_for_every_shard(exported):
    names = [s.name for s in _shards(exported)]
    api = FakeApi()
    repos = push_export(api, exported, "m", "my-org", names)
    assert repos == [f"my-org/m-{n}" for n in names]
    want = []
    for repo, name in zip(repos, names, strict=True):
        want += [
            ("create_repo", (repo,), {"repo_type": "dataset", "exist_ok": True}),
            ("upload_folder", (), {"repo_id": repo, "folder_path": exported / name, "repo_type": "dataset"}),
            ("delete_tag", (repo,), {"tag": "v3.0", "repo_type": "dataset"}),
            ("create_tag", (repo,), {"tag": "v3.0", "repo_type": "dataset"}),
        ]
    assert api.calls == want


def test_a_failed_upload_is_one_error_naming_the_repo(exported):
    name = _shards(exported)[0].name
    with pytest.raises(HubPushError, match=rf"uploading .*{name} to o/m-{name} failed: ConnectionError") as info:
        push_export(FakeApi(fail="upload_folder"), exported, "m", "o", [name])
    assert "\n" not in str(info.value) and "export is whole and kept" in str(info.value)


def test_push_from_the_command_line_exit_1_and_the_export_kept(exported, tmp_path, capsys, monkeypatch):
    import huggingface_hub

    calls = []

    class Offline(FakeApi):
        def __init__(self) -> None:
            super().__init__(fail="create_repo")
            calls.append(self)

    monkeypatch.setattr(huggingface_hub, "HfApi", Offline)
    ws = exported.parent.parent / "ws"
    out = exported.parent
    capsys.readouterr()
    assert export_lerobot(ws, out, name="m", push_to_hub="my-org") == 1
    captured = capsys.readouterr()
    assert "exported " in captured.out
    err = [line for line in captured.err.splitlines() if line]
    assert len(err) == 1 and err[0].startswith("activescale: error: --push-to-hub: uploading ")
    assert calls and calls[0].calls[0][1][0].startswith("my-org/m-")
    assert cli(command("export", "lerobot", check=exported)) == 0  # the export is kept, whole


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--push-to-hub", "bad org"], "--push-to-hub 'bad org': a Hub user or organisation name"),
        (["--push-to-hub", "a--b"], "no '--' or '..'"),
        (["--push-to-hub", "o", "--check", "x"], "run it without --check"),
        (["--push-to-hub", "o", "--out", "memory://e"], "is not a local folder"),
    ],
)
def test_bad_push_options_are_refused_before_anything_is_exported(tmp_path, capsys, argv, message):
    assert cli(["export", "lerobot", "--workspace", str(tmp_path / "none"), *argv, "--no-progress"]) == 2
    assert message in capsys.readouterr().err


def test_a_repo_name_the_hub_refuses_is_refused_before_the_first_upload():
    with pytest.raises(ExportError, match="export with a shorter --name"):
        repo_id("o", "n" * 90, "amp-0000")
