"""The shape issue 26 set for the code: short functions, modules under 700 lines, one home per library.

Measured with `ast` over the project's packages (tests and bench aside), so a change that grows a
function past the limit fails here rather than in review.
"""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("schemas", "transforms", "core", "tagging", "ingest", "curation", "export", "trainer", "viewer", "samples")
PACKAGES += ("activescale",)
MAX_FUNCTION, LONG_FUNCTION, MAX_LONG, MAX_MODULE = 120, 60, 10, 700


def _modules() -> list[Path]:
    return sorted(p for pkg in PACKAGES if (ROOT / pkg).is_dir() for p in (ROOT / pkg).rglob("*.py"))


def _functions() -> list[tuple[int, str]]:
    rows = []
    for path in _modules():
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                rows.append((node.end_lineno - node.lineno + 1, f"{path.relative_to(ROOT)}:{node.lineno} {node.name}"))
    return rows


def _imports(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            names.add(node.module.split(".")[0])
    return names


def test_no_function_is_over_120_lines_and_at_most_ten_over_60() -> None:
    rows = _functions()
    too_long = [where for n, where in rows if n > MAX_FUNCTION]
    long = sorted(((n, where) for n, where in rows if n > LONG_FUNCTION), reverse=True)
    assert not too_long, f"functions over {MAX_FUNCTION} lines: {too_long}"
    assert len(long) <= MAX_LONG, f"{len(long)} functions over {LONG_FUNCTION} lines (at most {MAX_LONG}): {long}"


def test_no_module_is_over_700_lines() -> None:
    sizes = {str(p.relative_to(ROOT)): len(p.read_text(encoding="utf-8").splitlines()) for p in _modules()}
    assert not {k: v for k, v in sizes.items() if v > MAX_MODULE}


@pytest.mark.parametrize(("library", "home"), [("av", "core/video.py"), ("tomllib", "core/settings.py")])
def test_a_library_is_used_in_one_module(library: str, home: str) -> None:
    users = sorted(str(p.relative_to(ROOT)) for p in _modules() if library in _imports(p))
    assert users == [home]


def test_version_and_help_import_no_stage() -> None:
    """`activescale --version` / `--help` load only the CLI: no stage, no heavy library (< 0.5 s)."""
    heavy = ("torch", "av", "pyarrow", "numpy", "scipy", "lerobot", "rerun", "ray", "rosbags", "polars")
    for flag in ("--version", "--help"):
        code = (
            "import sys\nfrom activescale.cli import main\n"
            f"try:\n    main([{flag!r}])\nexcept SystemExit:\n    pass\n"
            f"print(sorted({{m.split('.')[0] for m in sys.modules}} & set({heavy!r})))"
        )
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True)
        assert out.stdout.strip().splitlines()[-1] == "[]", (flag, out.stdout[-500:])
