"""Exports against the Delta catalog's versions (issue 29): mixture.json records the version read, and
`export lerobot --catalog-version N` makes that export again byte for byte after later ingests;
`activescale catalog version|optimize`."""

import hashlib
import json
import os

from activescale.cli import main as cli
from core.workspace import Workspace
from samples.egoverse import EpisodeSpec, write_sample_episode
from tests.helpers import export_lerobot, ingest


def _digests(root):
    out = {}
    for folder, _, files in os.walk(root):
        for name in files:
            path = os.path.join(folder, name)
            if ".lock" not in name:
                out[os.path.relpath(path, root)] = hashlib.sha256(open(path, "rb").read()).hexdigest()
    return out


def _episode(root, second: int):
    spec = EpisodeSpec(f"2026-03-15-14-22-{second:02d}-000000", frames=20, width=64, height=48, annotations=())
    return write_sample_episode(root, spec)


def test_catalog_version_reproduces_an_export_byte_for_byte(tmp_path, capsys):
    ws = tmp_path / "ws"
    _episode(tmp_path / "day1", 1)
    assert ingest("egoverse", tmp_path / "day1", ws, workers=1) == 0
    version = Workspace(ws).catalog_version()
    assert export_lerobot(ws, tmp_path / "first", name="mix") == 0
    manifest = json.loads((tmp_path / "first" / "mix" / "mixture.json").read_text())
    assert manifest["catalog_version"] == version

    _episode(tmp_path / "day2", 2)  # a later ingest: the latest catalog has two episodes
    assert ingest("egoverse", tmp_path / "day2", ws, workers=1) == 0
    assert Workspace(ws).catalog_version() > version
    assert export_lerobot(ws, tmp_path / "latest", name="mix") == 0
    assert json.loads((tmp_path / "latest" / "mix" / "mixture.json").read_text())["shards"][0]["episodes"] == 2

    assert export_lerobot(ws, tmp_path / "again", name="mix", catalog_version=version) == 0
    first, again = _digests(tmp_path / "first" / "mix"), _digests(tmp_path / "again" / "mix")
    assert first and first == again

    capsys.readouterr()
    assert cli(["catalog", "version", "--workspace", str(ws)]) == 0
    assert capsys.readouterr().out.strip() == str(Workspace(ws).catalog_version())
    before = Workspace(ws).episodes()
    assert cli(["catalog", "optimize", "--workspace", str(ws)]) == 0
    assert "catalog/episodes: version" in capsys.readouterr().out
    assert Workspace(ws).episodes().equals(before)
    assert export_lerobot(ws, tmp_path / "bad", name="mix", catalog_version=999) == 2
    err = capsys.readouterr().err
    latest = Workspace(ws).catalog_version()
    assert f"has no version 999 (its versions are 0 to {latest})\n" in err and "missing" not in err
