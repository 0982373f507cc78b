"""The same frames encode to the same bytes whatever the machine's core count (so `--executor ray`
nodes, pool workers and a laptop agree): AV1 by itself, h264 because x264's threads are pinned."""

import dataclasses
import hashlib
import os

import numpy as np
import pytest

from core.video import StreamEncoder, codec_by_name

CORES = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []


def encoded_sha(tmp_path, codec, cores) -> str:
    rng = np.random.default_rng(0)
    before = os.sched_getaffinity(0)
    os.sched_setaffinity(0, cores)  # what an encoder sees as "the machine's cores"
    try:
        out = tmp_path / f"{codec.name}-{len(cores)}-{hashlib.sha1(repr(codec.extra).encode()).hexdigest()[:6]}.mp4"
        encoder = StreamEncoder(out, 160, 120, 30, codec)
        for _ in range(24):
            encoder.write(np.clip(rng.normal(128, 50, (120, 160, 3)), 0, 255).astype(np.uint8))
        encoder.close()
    finally:
        os.sched_setaffinity(0, before)
    return hashlib.sha256(out.read_bytes()).hexdigest()


@pytest.mark.skipif(len(CORES) < 2, reason="needs two cores to compare one with two")
@pytest.mark.parametrize("name", ["av1", "h264"])
def test_encoding_does_not_depend_on_the_core_count(tmp_path, name):
    codec = codec_by_name(name)
    assert encoded_sha(tmp_path, codec, CORES[:1]) == encoded_sha(tmp_path, codec, CORES[:2])


@pytest.mark.skipif(len(CORES) < 2, reason="needs two cores to compare one with two")
def test_unpinned_x264_would_differ(tmp_path):
    """Why h264 pins its threads: left to follow the cores, x264 writes different bytes."""
    codec = dataclasses.replace(codec_by_name("h264"), extra={})
    assert encoded_sha(tmp_path, codec, CORES[:1]) != encoded_sha(tmp_path, codec, CORES[:2])


@pytest.mark.parametrize("threads", [1, 3])
def test_sized_svt_threads_write_the_same_bytes(tmp_path, threads):
    """Encoders sized to their task's share of the cores (`threads`) write what an unsized one does."""
    rng = np.random.default_rng(1)
    frames = [np.clip(rng.normal(128, 50, (96, 128, 3)), 0, 255).astype(np.uint8) for _ in range(12)]
    digests = []
    for name, sized in (("free", None), ("sized", threads)):
        out = tmp_path / f"{name}.mp4"
        encoder = StreamEncoder(out, 128, 96, 30, codec_by_name("av1"), threads=sized)
        for frame in frames:
            encoder.write(frame)
        encoder.close()
        digests.append(hashlib.sha256(out.read_bytes()).hexdigest())
    assert digests[0] == digests[1]


def test_executors_tell_each_task_its_share_of_the_cores(monkeypatch):
    from core.video import CORES_PER_TASK_ENV, cores_per_task

    monkeypatch.setenv(CORES_PER_TASK_ENV, "3")
    assert cores_per_task() == 3
    monkeypatch.setenv(CORES_PER_TASK_ENV, "not a number")
    assert cores_per_task() == len(os.sched_getaffinity(0))
