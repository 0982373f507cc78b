"""`core.video.sample_frames` lands on the keyframe at or before each index, exactly: a float quotient
k / fps / time_base one tick short of frame k's pts would land on the keyframe before (at 15 fps in
the mp4's 1/15360 time base, frame 246)."""

from fractions import Fraction

import av
import numpy as np

from core.video import StreamEncoder, codec_by_name, sample_frames

FPS, N = 15, 250


def _level(k: int) -> int:
    return (k * 37) % 256  # neighbouring keyframes get far-apart grey levels


def test_a_sampled_frame_is_the_keyframe_of_its_own_index(tmp_path):
    path = tmp_path / "grey.mp4"
    enc = StreamEncoder(path, 32, 32, FPS, codec_by_name("h264"))  # a keyframe every 2 frames
    for k in range(N):
        enc.write(np.full((32, 32, 3), _level(k), np.uint8))
    enc.close()
    with av.open(str(path)) as c:
        stream = c.streams.video[0]
        tb = Fraction(stream.time_base)
        packets = sorted((p for p in c.demux(stream) if p.size and p.pts is not None), key=lambda p: p.pts)
        assert len(packets) == N
        keyframes = [k for k, p in enumerate(packets) if p.is_keyframe]
    short = [k for k in keyframes if int(float(k) / FPS / tb) != k / FPS / tb]
    assert short, f"no keyframe whose float seek target falls short in time base {tb}: the test would prove nothing"
    frames = sample_frames(path, short, FPS, 32)
    assert len(frames) == len(short)
    for k, frame in zip(short, frames):
        assert abs(float(frame.mean()) - _level(k)) < 4, (k, frame.mean(), _level(k))
