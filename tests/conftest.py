import os

import pytest

os.environ.setdefault("HF_HUB_OFFLINE", "1")  # an incomplete local export must fail, not download
os.environ.setdefault("SVT_LOG", "1")


@pytest.fixture(scope="session")
def sample_root(tmp_path_factory):
    return tmp_path_factory.mktemp("amp")


@pytest.fixture(scope="module")
def ray_session():
    """A real local Ray instance (2 CPUs) for a test module; `executors.run` reuses it. Shut down after
    the module, so later tests (the trainer's forked data loaders) do not run beside Ray's threads."""
    import ray

    from activescale import executors

    executors.start_local_ray(num_cpus=2)
    yield ray
    ray.shutdown()  # before pytest_unconfigure below ends the process


_EXIT_STATUS = {}


def pytest_sessionfinish(session, exitstatus):
    _EXIT_STATUS["code"] = int(exitstatus)


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config):
    # After the report is printed: end without C++ static teardown, where pyarrow's reader threads
    # can abort a finished run (see activescale.exit_now).
    if "code" in _EXIT_STATUS:
        from activescale import exit_now

        exit_now(_EXIT_STATUS["code"])
