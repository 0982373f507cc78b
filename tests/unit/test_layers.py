"""The import contracts of ARCHITECTURE.md §1 hold, and they catch a stage importing another stage or
the app (import-linter, configured in pyproject.toml; `make test` runs it before pytest too)."""

import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
LINT_IMPORTS = Path(sys.executable).with_name("lint-imports")
PACKAGES = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["importlinter"]["root_packages"]


def _lint(tree: Path) -> subprocess.CompletedProcess:
    # PYTHONPATH first: the copy's packages shadow the installed (editable) ones
    return subprocess.run(
        [str(LINT_IMPORTS), "--config", str(REPO / "pyproject.toml"), "--no-cache"],
        cwd=tree,
        env={"PYTHONPATH": str(tree), "PATH": "/usr/bin:/bin"},
        capture_output=True,
        text=True,
        timeout=300,
    )


@pytest.fixture(scope="module")
def tree_copy(tmp_path_factory):
    """The repository's packages, copied so a test can add an import without touching the real tree."""
    root = tmp_path_factory.mktemp("layers")
    for package in PACKAGES:
        shutil.copytree(REPO / package, root / package, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    return root


def test_the_tree_keeps_its_layers():
    run = _lint(REPO)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-2000:]
    assert "1 kept, 0 broken" in run.stdout


@pytest.mark.parametrize(
    ("module", "line"),
    [
        ("ingest/writer.py", "import export.lerobot"),  # a stage importing another stage
        ("curation/select.py", "from ingest.converter import Outcome"),  # and the other way round
        ("export/check.py", "import activescale.cli"),  # a stage importing the app
        ("core/storage.py", "import ingest"),  # the ground importing a stage
        ("core/workspace.py", "import tagging"),  # the ground importing the tagging layer above it
        ("transforms/se3.py", "import core.errors"),  # math importing the ground
    ],
)
def test_a_forbidden_import_breaks_the_contract(tree_copy, module, line):
    path = tree_copy / module
    original = path.read_text()
    path.write_text(f"{original}\n{line}  # injected by the test\n")
    try:
        run = _lint(tree_copy)
    finally:
        path.write_text(original)
    assert run.returncode == 1, run.stdout[-3000:]
    assert "BROKEN" in run.stdout
    assert module.removesuffix(".py").replace("/", ".") in run.stdout
