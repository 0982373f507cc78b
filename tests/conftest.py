import os

import pytest

os.environ.setdefault("HF_HUB_OFFLINE", "1")  # an incomplete local export must fail, not download
os.environ.setdefault("SVT_LOG", "1")


@pytest.fixture(scope="session")
def sample_root(tmp_path_factory):
    return tmp_path_factory.mktemp("amp")
