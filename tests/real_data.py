"""Where the real files of other projects are: `../shared/real-data/` beside the repository (see its
SOURCES.md), or the folder named by ACTIVESCALE_REAL_DATA. Tests that read them are skipped, saying
so, where it is absent; they are never copied into the repository."""

import os
from pathlib import Path

import pytest

REAL = Path(os.environ.get("ACTIVESCALE_REAL_DATA") or Path(__file__).resolve().parents[2] / "shared" / "real-data")
needs_real_data = pytest.mark.skipif(
    not REAL.is_dir(), reason=f"the real-data folder {REAL} is absent (set ACTIVESCALE_REAL_DATA to use another)"
)
