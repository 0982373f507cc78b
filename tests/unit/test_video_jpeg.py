"""`core.video.JpegDecoder`: a 4:2:0 JPEG becomes the limited-range yuv420p frame that decoding it to
RGB and converting back would give (within rounding), and the encoder takes that frame as it is."""

import av
import cv2
import numpy as np
import pytest

from core.video import CODECS, JpegDecoder, StreamEncoder, VideoError


def _smooth_image(h: int, w: int, seed: int = 0) -> np.ndarray:
    noise = np.random.default_rng(seed).integers(0, 256, (h, w, 3), dtype=np.uint8)
    return cv2.GaussianBlur(noise, (0, 0), 4)


@pytest.mark.parametrize(("h", "w"), [(480, 640), (240, 322)])  # 322: rows padded in the frame's planes
def test_yuv_from_the_jpeg_planes_equals_rgb_decode_then_convert(h, w):
    ok, jpeg = cv2.imencode(".jpg", _smooth_image(h, w), [cv2.IMWRITE_JPEG_QUALITY, 90])
    assert ok
    frame = JpegDecoder().decode(jpeg)
    assert frame is not None and frame.format.name == "yuv420p" and (frame.height, frame.width) == (h, w)
    ours = frame.to_ndarray().astype(int)
    via_rgb = cv2.cvtColor(cv2.imdecode(jpeg, cv2.IMREAD_COLOR), cv2.COLOR_BGR2YUV_I420).astype(int)
    diff = np.abs(ours - via_rgb)
    assert diff.max() <= 3 and diff.mean() < 0.5
    assert 16 <= ours[:h].min() and ours[:h].max() <= 235  # limited range luma


def test_jpegs_it_does_not_take_go_to_the_rgb_path():
    decoder = JpegDecoder()
    ok, gray = cv2.imencode(".jpg", np.full((48, 64), 128, np.uint8))
    ok444, full_chroma = cv2.imencode(
        ".jpg",
        _smooth_image(48, 64),
        [cv2.IMWRITE_JPEG_SAMPLING_FACTOR, cv2.IMWRITE_JPEG_SAMPLING_FACTOR_444],
    )
    assert ok and ok444
    assert decoder.decode(gray) is None
    assert decoder.decode(full_chroma) is None
    assert decoder.decode(b"\xff\xd8 not a jpeg") is None
    ok, odd = cv2.imencode(".jpg", _smooth_image(51, 64))
    assert decoder.decode(odd) is None  # odd height: no whole 4:2:0 chroma row


def test_encoder_takes_decoded_frames_and_checks_their_size(tmp_path):
    images = [_smooth_image(96, 128, seed) for seed in range(6)]
    decoder = JpegDecoder()
    enc = StreamEncoder(tmp_path / "v.mp4", 128, 96, 30, CODECS["av1"])
    for img in images:
        frame = decoder.decode(cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 95])[1])
        enc.write_deferred(lambda frame=frame: (frame, "frame"))
    assert enc.close() == 6
    with av.open(str(tmp_path / "v.mp4")) as c:
        decoded = [f.to_ndarray(format="bgr24") for f in c.decode(video=0)]
    assert len(decoded) == 6
    for got, want in zip(decoded, images, strict=True):
        assert np.abs(got.astype(int) - want).mean() < 4  # lossy twice, but the same picture

    wrong = StreamEncoder(tmp_path / "w.mp4", 64, 48, 30, CODECS["av1"])
    frame = decoder.decode(cv2.imencode(".jpg", images[0])[1])
    wrong.write_deferred(lambda: (frame, "frame"))
    with pytest.raises(VideoError, match="128x96"):
        wrong.close()
