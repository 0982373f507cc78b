"""Video encoding and stream copy with PyAV.

`VideoCodec` names the settings (defaults match LeRobot 0.6.1's: AV1 via libsvtav1, yuv420p, g=2,
crf=30, preset=12). `StreamEncoder` encodes frames as they come, in a background thread behind a
bounded queue: the producer blocks when the encoder falls behind, so no frame is dropped and at most
`queue_size` frames are held. `write_deferred` queues a function that makes the frame (a JPEG decode
on the camera's own thread). `append_stream_copy` concatenates mp4 files without re-encoding.
"""

import functools
import logging
import os
import queue
import threading
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path
from typing import IO, Any

import av
import cv2
import numpy as np
from av.video.codeccontext import VideoCodecContext
from av.video.stream import VideoStream
from numpy.typing import NDArray

from core.digest import file_sha256
from core.errors import ActivescaleError

logging.getLogger("libav").setLevel(logging.ERROR)
# SVT-AV1 prints its banner straight to stderr unless told otherwise (1 = errors only).
os.environ.setdefault("SVT_LOG", "1")


class VideoError(ActivescaleError, RuntimeError):
    """A video that cannot be encoded, opened or copied."""


@dataclass(frozen=True)
class VideoCodec:
    name: str  # the stream's codec as LeRobot's info.json reports it ("av1", "h264")
    encoder: str  # the FFmpeg encoder PyAV opens
    pix_fmt: str = "yuv420p"
    g: int = 2
    crf: int = 30
    preset: str | int | None = 12
    extra: dict[str, str] = field(default_factory=dict)

    def options(self) -> dict[str, str]:
        opts = {"g": str(self.g), "crf": str(self.crf)}
        if self.preset is not None:
            opts["preset"] = str(self.preset)
        return {**opts, **self.extra}

    def lerobot_info(self) -> dict[str, object]:
        """The encoder-derived `video.*` keys LeRobot 0.6 writes into info.json."""
        return {
            "video.g": self.g,
            "video.crf": self.crf,
            "video.preset": self.preset,
            "video.fast_decode": 0,
            "video.video_backend": "pyav",
            "video.extra_options": dict(self.extra),
        }


CODECS: dict[str, VideoCodec] = {
    # LeRobot's default: small files, slow to encode on CPUs.
    "av1": VideoCodec(name="av1", encoder="libsvtav1", g=2, crf=30, preset=12),
    # ~3× faster to encode and much faster to decode, ~2× larger files.
    # x264's output depends on its thread count, which by default follows the machine's cores: pinned,
    # so the same frames give the same bytes on every machine (a laptop, a pool worker, a Ray node).
    "h264": VideoCodec(name="h264", encoder="libx264", g=2, crf=23, preset="veryfast", extra={"threads": "4"}),
}


CORES_PER_TASK_ENV = "ACTIVESCALE_CORES_PER_TASK"  # set by the executors for each task they run


@dataclass(frozen=True)
class FrameLimits:
    """The frame sizes an encoder takes (pixels)."""

    min_width: int
    min_height: int
    even: bool  # both sides even (chroma subsampled by 2 and the encoder will not pad)


# Measured with PyAV's FFmpeg: SVT-AV1 dies of SIGFPE (the whole process) at widths ≤ 24 and refuses heights
# < 4 (32x8 leaves a margin); x264 refuses odd sides in yuv420p. Refused before the encoder opens.
ENCODER_LIMITS = {
    "libsvtav1": FrameLimits(min_width=32, min_height=8, even=False),
    "libx264": FrameLimits(min_width=2, min_height=2, even=True),
}


def check_frame_size(codec: "VideoCodec", width: int, height: int, what: str = "video") -> None:
    """Raise VideoError (naming `what`, the size and the limit) for a frame size `codec`'s encoder cannot take."""
    limits = ENCODER_LIMITS.get(codec.encoder)
    if limits is None:
        return
    if width < limits.min_width or height < limits.min_height:
        raise VideoError(
            f"{what}: frames of {width}x{height} (WxH) are too small for the {codec.name} encoder "
            f"({codec.encoder} takes at least {limits.min_width}x{limits.min_height})"
        )
    if limits.even and (width % 2 or height % 2):
        raise VideoError(
            f"{what}: frames of {width}x{height} (WxH): {codec.encoder} needs even sides in {codec.pix_fmt}"
        )


# JPEG (JFIF) is full-range BT.601 YCbCr; the encoder's yuv420p is limited range: 16–235 luma,
# 16–240 chroma. As lookup tables, exact to rounding.
_Y_FULL_TO_LIMITED = np.round(16 + np.arange(256) * 219 / 255).astype(np.uint8)
_C_FULL_TO_LIMITED = np.round(128 + (np.arange(256) - 128) * 224 / 255).astype(np.uint8)


class JpegDecoder:
    """JPEG bytes → a limited-range yuv420p `av.VideoFrame`, straight from the JPEG's own 4:2:0 planes.

    It skips what decoding to RGB and converting back costs (chroma upsampling, two colour
    conversions): 0.55 ms per 640×480 frame against 0.9 ms, the same BT.601 values within 2 levels
    and the same encoded size. `decode` returns None for a JPEG that is not 4:2:0 with even sides
    (grayscale, 4:2:2, 4:4:4, CMYK), for the caller's RGB path. One decoder per thread; EXIF
    orientation is not applied (camera drivers do not write it)."""

    def __init__(self) -> None:
        decoder = av.CodecContext.create("mjpeg", "r")
        if not isinstance(decoder, VideoCodecContext):  # PyAV's stubs cannot tell from the name
            raise VideoError("PyAV's mjpeg codec is not a video decoder")
        self._decoder = decoder
        self._decoder.thread_type = "NONE"
        self._decoder.thread_count = 1

    def decode(self, data: bytes | bytearray | memoryview) -> av.VideoFrame | None:
        try:
            frames = self._decoder.decode(av.Packet(bytes(data)))
        except av.FFmpegError:
            return None  # the caller's decoder reports what is wrong with the bytes
        if len(frames) != 1:
            return None
        src = frames[0]
        full_range = src.format.name == "yuvj420p" or (src.format.name == "yuv420p" and src.color_range == 2)
        if not full_range or src.width % 2 or src.height % 2:
            return None
        out = av.VideoFrame(src.width, src.height, "yuv420p")
        for k, lut in enumerate((_Y_FULL_TO_LIMITED, _C_FULL_TO_LIMITED, _C_FULL_TO_LIMITED)):
            h, w = (src.height, src.width) if k == 0 else (src.height // 2, src.width // 2)
            cv2.LUT(_plane(src.planes[k], h, w), lut, dst=_plane(out.planes[k], h, w))
        return out


def _plane(plane: av.video.plane.VideoPlane, height: int, width: int) -> NDArray[np.uint8]:
    """A writable [height, width] view of a frame plane (rows padded to `line_size`)."""
    return np.frombuffer(plane, np.uint8).reshape(height, plane.line_size)[:, :width]


def cores_per_task() -> int:
    """The cores one episode's work may use: what the executor gave the task (pool workers share the
    machine, a Ray task has its --ray-task-cpus), else every core this process may run on."""
    try:
        return max(1, int(os.environ[CORES_PER_TASK_ENV]))
    except (KeyError, ValueError):
        return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1)


def codec_by_name(name: str) -> VideoCodec:
    try:
        return CODECS[name]
    except KeyError:
        raise VideoError(f"unknown codec {name!r}; choose one of {sorted(CODECS)}") from None


_STOP = object()


class StreamEncoder:
    """Encode frames of one camera into an mp4, one frame per call, on a worker thread.

    Frame `k` gets pts `k` in a 1/fps time base, so frame k sits at exactly k/fps seconds.
    """

    def __init__(
        self,
        path: Path,
        width: int,
        height: int,
        fps: int,
        codec: VideoCodec,
        queue_size: int = 8,
        threads: int | None = None,
    ) -> None:
        self.path = Path(path)
        check_frame_size(codec, width, height, str(self.path))  # before a native encoder can crash on it
        if not isinstance(fps, int) or fps <= 0:
            raise VideoError(f"{self.path}: fps must be a positive integer, got {fps!r}")
        self.frames_written = 0
        self._fps = fps
        options = codec.options()
        if threads is not None and codec.encoder == "libsvtav1":
            # SVT-AV1 starts threads for every core by default; encoders running side by side (three
            # cameras, pool workers) then oversubscribe the machine (≈10 % slower on 2 cores). Its
            # output does not depend on the thread count (tests/unit/test_video_determinism.py).
            params = [p for p in options.get("svtav1-params", "").split(":") if p and not p.startswith("lp=")]
            options["svtav1-params"] = ":".join([*params, f"lp={max(1, int(threads))}"])
        try:
            self._container = av.open(str(self.path), "w")
            stream = self._container.add_stream(codec.encoder, rate=fps, options=options)
        except (av.FFmpegError, ValueError) as exc:
            raise VideoError(f"{self.path}: cannot open encoder {codec.encoder}: {exc}") from exc
        if not isinstance(stream, VideoStream):
            raise VideoError(f"{self.path}: {codec.encoder} is not a video encoder")
        self._stream = stream
        self._stream.width = width
        self._stream.height = height
        self._stream.pix_fmt = codec.pix_fmt
        self._yuv420_from = (
            {"rgb24": cv2.COLOR_RGB2YUV_I420, "bgr24": cv2.COLOR_BGR2YUV_I420} if codec.pix_fmt == "yuv420p" else None
        )
        # The mp4 muxer replaces the stream's time base when it writes the header, so frames carry
        # their own fixed 1/fps base.
        self._time_base = Fraction(1, fps)
        self._stream.time_base = self._time_base
        self._size = (height, width)
        self._queue: queue.Queue[Any] = queue.Queue(maxsize=queue_size)  # (image or maker, pix_fmt, repeat), or _STOP
        self._error: BaseException | None = None
        self._producer_error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name=f"encode-{self.path.name}", daemon=True)
        self._thread.start()

    def write(self, image: NDArray[Any] | av.VideoFrame, pix_fmt: str = "rgb24") -> None:
        """Queue one HxWx3 uint8 image (`rgb24` or `bgr24`); blocks while the encoder is behind."""
        self._raise_pending()
        self._check_size(image)
        self._queue.put((image, pix_fmt, 1))
        self.frames_written += 1

    def write_deferred(
        self, make_frame: Callable[[], tuple[NDArray[Any] | av.VideoFrame, str]], repeat: int = 1
    ) -> None:
        """Queue `make_frame()` (returning image and pix_fmt) to run on the encoder thread, its result
        encoded `repeat` times. An exception it raises is re-raised unchanged by the next call."""
        self._raise_pending()
        self._queue.put((make_frame, None, repeat))
        self.frames_written += repeat

    def _check_size(self, image: NDArray[Any] | av.VideoFrame) -> None:
        size = (image.height, image.width) if isinstance(image, av.VideoFrame) else image.shape[:2]
        if size != self._size:
            raise VideoError(
                f"{self.path}: frame {self.frames_written} is {size[1]}x{size[0]}, "
                f"stream is {self._size[1]}x{self._size[0]}"
            )

    def _raise_pending(self) -> None:
        if self._producer_error is not None:
            raise self._producer_error
        if self._error is not None:
            raise VideoError(f"{self.path}: encoder failed: {self._error}") from self._error

    def _run(self) -> None:
        pts = 0
        while True:
            item = self._queue.get()
            if item is _STOP:
                break
            if self._error is not None or self._producer_error is not None:
                continue  # keep draining so the producer never blocks forever
            image, pix_fmt, repeat = item
            if pix_fmt is None:
                try:
                    image, pix_fmt = image()
                    self._check_size(image)
                except BaseException as exc:
                    self._producer_error = exc
                    continue
            try:
                frame = self._frame_of(image, pix_fmt)
                for _ in range(repeat):
                    frame.pts = pts
                    frame.time_base = self._time_base
                    pts += 1
                    for packet in self._stream.encode(frame):
                        self._container.mux(packet)
            except BaseException as exc:  # surfaced to the producer on its next call
                self._error = exc
        if self._error is None and self._producer_error is None:
            try:
                for packet in self._stream.encode():
                    self._container.mux(packet)
            except BaseException as exc:
                self._error = exc

    def _frame_of(self, image: Any, pix_fmt: str) -> av.VideoFrame:
        """The frame the encoder is given. RGB/BGR → yuv420p goes through OpenCV: 0.33 ms per 640×480
        frame against 0.75 ms in swscale, which the encoder would otherwise run (same BT.601 limited
        range; values within 2 levels of swscale's). `pix_fmt="frame"`: `image` is a ready
        `av.VideoFrame` in the stream's format (e.g. from `JpegDecoder`)."""
        if pix_fmt == "frame":
            frame: av.VideoFrame = image
            return frame
        if (
            self._yuv420_from is not None
            and pix_fmt in self._yuv420_from
            and image.shape[0] % 2 == 0
            and image.shape[1] % 2 == 0
        ):
            return av.VideoFrame.from_ndarray(cv2.cvtColor(image, self._yuv420_from[pix_fmt]), format="yuv420p")
        return av.VideoFrame.from_ndarray(image, format=pix_fmt)

    def close(self) -> int:
        """Flush and close; returns the number of frames written. Raises if encoding failed."""
        self._queue.put(_STOP)
        self._thread.join()
        self._container.close()
        if self._producer_error is not None:
            raise self._producer_error
        if self._error is not None:
            raise VideoError(f"{self.path}: encoding failed: {self._error}") from self._error
        return self.frames_written

    def abort(self) -> None:
        self._error = self._error or VideoError("aborted")
        self._queue.put(_STOP)
        self._thread.join()
        try:
            for _ in self._stream.encode():  # end of stream, so the encoder shuts down cleanly
                pass
        except (av.FFmpegError, ValueError):
            pass
        try:
            self._container.close()
        except av.FFmpegError:
            pass


def _time_base(stream: av.stream.Stream, where: object) -> Fraction:
    """A stream's time base (PyAV types it optional; a demuxed mp4 stream always has one)."""
    if stream.time_base is None:
        raise VideoError(f"{where}: the video stream has no time base")
    return Fraction(stream.time_base)


def _packet_pts(packets: list[av.Packet], where: object) -> list[int]:
    """The packets' presentation timestamps (PyAV types them optional; an mp4's packets carry one)."""
    pts = [p.pts for p in packets]
    if any(t is None for t in pts):
        raise VideoError(f"{where}: a video packet without a timestamp (pts)")
    return [t for t in pts if t is not None]


def _rgb24(frame: av.VideoFrame, size: tuple[int, int] | None = None) -> tuple[NDArray[np.uint8], str]:
    """A decoded frame as RGB (scaled to `size`, H x W, where given), for `StreamEncoder.write_deferred`
    (run on the encoder's thread)."""
    if size is None:
        return np.asarray(frame.to_ndarray(format="rgb24"), dtype=np.uint8), "rgb24"
    return np.asarray(frame.to_ndarray(format="rgb24", width=size[1], height=size[0]), dtype=np.uint8), "rgb24"


def reencode(
    source: Path,
    dest: Path,
    fps: int,
    codec: VideoCodec,
    *,
    start: int = 0,
    end: int | None = None,
    step: int = 1,
    size: tuple[int, int] | None = None,
    queue_size: int = 8,
    threads: bool = False,
) -> int:
    """Decode `source` and encode frames start, start + step, … < end (counted in decode order; all
    by default), scaled to `size` (H, W; the source's own where None), once into `dest`; returns how
    many frames were written (0: nothing is written then). A failure aborts the encoder, so no
    partial file is left; decoding errors propagate as `av.FFmpegError`.
    `threads`: FFmpeg's frame threads for decoding (worth it for large frames)."""
    encoder = None
    written = 0
    try:
        with av.open(str(source)) as container:
            stream = container.streams.video[0]
            if threads:
                stream.thread_type = "AUTO"
            for k, frame in enumerate(container.decode(stream)):
                if end is not None and k >= end:
                    break
                if k < start or (k - start) % step:
                    continue
                if encoder is None:
                    height, width = size or (frame.height, frame.width)
                    encoder = StreamEncoder(Path(dest), width, height, fps, codec, queue_size=queue_size)
                # RGB conversion runs on the encoder's thread; the queue holds at most a few frames.
                encoder.write_deferred(functools.partial(_rgb24, frame, size))
                written += 1
        if encoder is not None:
            encoder.close()
            encoder = None
    finally:
        if encoder is not None:
            encoder.abort()
    return written


@dataclass(frozen=True)
class VideoInfo:
    codec: str
    width: int
    height: int
    pix_fmt: str
    fps: float
    frame_count: int
    duration_s: float


def probe(path: str | os.PathLike[str] | IO[bytes], count_frames: bool = False) -> VideoInfo:
    """Stream facts of the first video stream of a file (path or readable binary file object);
    `count_frames` demuxes every packet to count them."""
    target = str(path) if isinstance(path, (str, os.PathLike)) else path
    try:
        with av.open(target, "r") as container:
            stream = container.streams.video[0]
            ctx = stream.codec_context
            frames = stream.frames
            if count_frames or not frames:
                frames = sum(1 for p in container.demux(stream) if p.size)
            rate = stream.average_rate or stream.base_rate or 0
            duration = (
                float(stream.duration * _time_base(stream, path)) if stream.duration else frames / float(rate or 1)
            )
            info = VideoInfo(
                codec=ctx.codec.canonical_name,
                width=ctx.width,
                height=ctx.height,
                pix_fmt=ctx.pix_fmt or "",
                fps=float(rate),
                frame_count=int(frames),
                duration_s=duration,
            )
    except (av.FFmpegError, IndexError) as exc:
        name = path if isinstance(path, (str, os.PathLike)) else getattr(path, "name", "video")
        raise VideoError(f"{name}: not a readable video: {exc}") from exc
    return info


class NotOnKeyframeError(VideoError):
    """A span of a stream that cannot be copied: its first frame is not a keyframe (re-encode it)."""


def _packets_in_span(
    packets: list[av.Packet], tb: Fraction, span: tuple[float, float], fps: int, where: object
) -> list[av.Packet]:
    """The packets whose pts lie in [from, to) s (half a frame early, as `packets_between`), in decode order."""
    lo, hi = Fraction(span[0]) - Fraction(1, 2 * fps), Fraction(span[1]) - Fraction(1, 2 * fps)
    kept = [p for p, t in zip(packets, _packet_pts(packets, where)) if lo <= t * tb < hi]
    if kept and not kept[0].is_keyframe:
        raise NotOnKeyframeError(f"{where}: the span {span[0]:.4f}-{span[1]:.4f} s does not start on a keyframe")
    return kept


class StreamCopyWriter:
    """Concatenate whole mp4 files into one, copying packets (no decode, no encode).

    Every input must have the same codec, size and pix_fmt; each is placed right after the previous
    one on a 1/fps time base, so input i starts at exactly (frames before it) / fps seconds.
    """

    def __init__(self, path: Path, fps: int) -> None:
        self.path = Path(path)
        self.fps = fps
        self.frames = 0
        self._container = av.open(str(self.path), "w", options={"movflags": "faststart"})
        self._stream: VideoStream | None = None
        self._signature: tuple[str, int, int, str | None] | None = None
        self._time_base = Fraction(1, fps)  # packets are rebased from this on mux

    def append(self, source: Path, span: tuple[float, float] | None = None) -> tuple[float, float]:
        """Copy `source` (its packets in `span`, [from, to) s, if given) to the end; returns its (from, to)
        timestamps in seconds in the output. A span not starting on a keyframe: `NotOnKeyframeError`."""
        start = self.frames
        with av.open(str(source)) as inp:
            in_stream = inp.streams.video[0]
            ctx = in_stream.codec_context
            signature = (ctx.codec.canonical_name, ctx.width, ctx.height, ctx.pix_fmt)
            if self._stream is None:
                self._stream = self._container.add_stream_from_template(in_stream, opaque=True)
                self._stream.time_base = self._time_base
                self._signature = signature
            elif signature != self._signature:
                raise VideoError(f"{source}: stream {signature} differs from {self._signature} already in {self.path}")
            out_stream = self._stream
            packets = [p for p in inp.demux(in_stream) if p.size]
            if span is not None:
                packets = _packets_in_span(packets, _time_base(in_stream, source), span, self.fps, source)
            if not packets:
                raise VideoError(f"{source}: no video packets")
            # Input pts → frame number (one frame per 1/fps tick), in integers: ticks · tb · fps, rounded.
            ticks_per_frame = _time_base(in_stream, source) * self.fps
            num, den = ticks_per_frame.numerator, ticks_per_frame.denominator
            pts = _packet_pts(packets, source)
            first_pts = min(pts)
            for p, t in zip(packets, pts):
                index = ((t - first_pts) * num * 2 + den) // (2 * den)
                dts_index = ((p.dts - first_pts) * num * 2 + den) // (2 * den) if p.dts is not None else index
                p.pts = start + index
                p.dts = start + dts_index
                p.duration = 1
                p.time_base = self._time_base
                p.stream = out_stream
                self._container.mux(p)
            self.frames += len(packets)
        return start / self.fps, self.frames / self.fps

    def size_bytes(self) -> int:
        return self.path.stat().st_size if self.path.exists() else 0

    def close(self) -> None:
        self._container.close()


def sample_frames(
    path: str | os.PathLike[str], frame_indices: Iterable[int], fps: int, width: int
) -> list[NDArray[np.uint8]]:
    """RGB frames scaled to `width` for statistics: the keyframe at or before each index.

    Taking the keyframe the seek lands on, rather than decoding forward to the exact index, makes one
    decode per sample whatever the source's GOP; which frames are sampled does not matter for stats.
    """
    out = []
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        # A few scattered frames: one decoder thread costs a third of the CPU of a threaded one.
        stream.thread_type = "NONE"
        stream.codec_context.thread_count = 1
        tb = _time_base(stream, path)
        for k in frame_indices:  # to frame k's exact pts (a float k/fps/tb one tick short seeks a keyframe early)
            container.seek(_grid_pts(int(k), fps, tb), stream=stream, backward=True, any_frame=False)
            frame = next(container.decode(stream), None)
            if frame is not None:
                h = max(1, round(frame.height * width / frame.width))
                out.append(np.asarray(frame.to_ndarray(format="rgb24", width=width, height=h), dtype=np.uint8))
    return out


def frame_grid_pts(path: str | os.PathLike[str], fps: int) -> tuple[int, bool]:
    """(frame count, whether frame k sits at k/fps from 0 within one time-base tick) — a demux, no
    decode. On the grid, LeRobot's `from_timestamp = 0` addresses frame k at k/fps, so the file can be
    placed in an export as it is."""
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        pts = np.array([p.pts for p in container.demux(stream) if p.size and p.pts is not None], dtype=np.int64)
        tb = _time_base(stream, path)
    pts.sort()
    expected = _grid_pts(np.arange(len(pts), dtype=np.int64), fps, tb)
    return len(pts), bool(np.all(np.abs(pts - expected) <= 1))


def _grid_pts(k: Any, fps: int, tb: Fraction) -> Any:
    """Frame k's pts in time base `tb`: k / fps / tb rounded, in integers (k·den / (fps·num))."""
    return (2 * k * tb.denominator + fps * tb.numerator) // (2 * fps * tb.numerator)


def media_facts(path: str | os.PathLike[str], frames: int, fps: int) -> dict[str, Any]:
    """What export needs to know of a workspace mp4, measured once when it enters the workspace:
    its demuxed frame count, whether it can be linked into a shard as it is (`frames` packets on the
    k/fps grid), its size (so a changed file is noticed), the pixel histogram of the sampled frames
    (image statistics) and its sha256 (what an export that links it records). Raises VideoError on a
    file that cannot be demuxed or decoded."""
    from transforms.stats import IMAGE_STAT_WIDTH, image_histogram, image_sample_indices

    try:
        count, on_grid = frame_grid_pts(path, fps)
        samples = sample_frames(path, image_sample_indices(frames), fps, IMAGE_STAT_WIDTH) if frames and count else []
    except (av.FFmpegError, IndexError) as exc:
        raise VideoError(f"{path}: not a readable video: {exc}") from exc
    sha256 = file_sha256(path)  # just demuxed whole: read again from the page cache
    return {
        "frame_count": count,
        "media_bytes": os.stat(path).st_size,
        "media_sha256": sha256,
        "timestamps_on_grid": bool(on_grid and count == frames),
        "image_histogram": image_histogram(samples).reshape(-1).tolist(),
        "image_histogram_frames": len(samples),
    }


def packets_between(path: Path, start: float, end: float) -> int:
    """The video packets of `path` whose timestamps lie in [start, end) seconds (half a frame of
    tolerance); VideoError where the file cannot be demuxed."""
    try:
        with av.open(str(path)) as container:
            stream = container.streams.video[0]
            time_base = float(stream.time_base or 0)
            tolerance = 0.5 / float(stream.average_rate or 30)
            count = sum(
                1
                for packet in container.demux(stream)
                if packet.size
                and packet.pts is not None
                and start - tolerance <= packet.pts * time_base < end - tolerance
            )
    except av.FFmpegError as exc:
        raise VideoError(str(exc)) from exc  # the caller names the file
    return count


def _seeker_rgb(frame: "av.VideoFrame | NDArray[np.uint8]") -> NDArray[np.uint8]:
    """A decoded frame as HxWx3 uint8 RGB, converted the way LeRobot's PyAV path converts it."""
    return frame if isinstance(frame, np.ndarray) else np.asarray(frame.to_ndarray(format="rgb24"), dtype=np.uint8)


class FrameSeeker:
    """One open video for random access: seeks to the keyframe before a requested timestamp and
    decodes forward to it, remembering where it is, so a request a few frames ahead decodes on
    instead of seeking again (`trainer.loader` keeps a few open per process)."""

    def __init__(self, path: Path, forward_frames: int = 4) -> None:
        self.path = path
        self.forward_frames = forward_frames  # this far ahead of the last decoded frame: decode on, no seek
        try:
            self.container = av.open(str(path))
        except (av.FFmpegError, OSError) as exc:
            raise VideoError(f"{path}: cannot open the video: {exc}") from exc
        self.stream = self.container.streams.video[0]
        # One or two frames per request: decoder threads cost more CPU than they save (libdav1d's own
        # pool, "auto" by default, doubled the CPU-ms per requested 640×480 frame: 4.7 vs 2.9).
        self.stream.thread_type = "NONE"
        self.stream.codec_context.thread_count = 1
        self.time_base = float(self.stream.time_base or 0)
        self._frames: Any = None  # the decode generator, positioned after `_last`
        self._last: tuple[float, Any] | None = None  # the decoder's position: (seconds, its last frame or its RGB)
        self._frame_s = 1.0 / float(self.stream.average_rate or 30)

    def close(self) -> None:
        self.container.close()

    def _seek(self, ts: float, tolerance_s: float) -> None:
        # The keyframe at or before ts − tolerance. (LeRobot seeks one tick earlier, which on a keyframe
        # lands on the previous GOP: the frame found is the same, one GOP fewer is decoded here.)
        self.container.seek(
            max(0, round((ts - tolerance_s) / self.time_base)), backward=True, any_frame=False, stream=self.stream
        )
        self._frames = self.container.decode(self.stream)
        self._last = None

    def frame_at(self, ts: float, tolerance_s: float) -> NDArray[np.uint8]:
        """The decoded frame nearest to `ts` (seconds in this file), as HxWx3 uint8 RGB: of the frames
        up to the first at or after `ts`, the nearest (the earlier on a tie, as LeRobot's argmin).
        VideoError when none lies within `tolerance_s`."""
        last = self._last
        if last is not None and abs(last[0] - ts) < tolerance_s:
            self._last = (last[0], _seeker_rgb(last[1]))
            return self._last[1]
        if last is None or not (last[0] < ts <= last[0] + self.forward_frames * self._frame_s):
            self._seek(ts, tolerance_s)
            last = None
        previous = last  # (seconds, frame): the decoder's last frame before ts
        chosen = None
        for frame in self._frames:
            if frame.pts is None:
                continue
            current = (float(frame.pts * self.time_base), frame)
            if current[0] >= ts:
                near_previous = previous is not None and abs(previous[0] - ts) <= abs(current[0] - ts)
                chosen, previous = (previous if near_previous else current), current
                break
            previous = current
        if chosen is None:
            chosen = previous  # the stream ended before ts: its last frame is the nearest
        if chosen is None or previous is None or abs(chosen[0] - ts) >= tolerance_s:
            self._last = None
            raise VideoError(f"{self.path}: no frame within {tolerance_s} s of {ts:.4f} s")
        image = _seeker_rgb(chosen[1])
        self._last = (chosen[0], image) if previous[0] == chosen[0] else previous  # converted only if asked for
        return image


class VideoDecodeError(VideoError):
    """A source video that fails to decode part-way: FFmpeg's error is the cause, and its words the message."""


def transcode(
    source: Path, dest: Path, fps: int, codec: VideoCodec, *, step: int = 1, queue_size: int = 8, threads: bool = False
) -> int:
    """`reencode`, with FFmpeg's decoding errors raised as `VideoDecodeError`, so that a caller
    outside this module handles them without importing PyAV."""
    try:
        return reencode(source, dest, fps, codec, step=step, queue_size=queue_size, threads=threads)
    except av.FFmpegError as exc:
        raise VideoDecodeError(str(exc)) from exc


def failure_reason(exc: VideoError) -> str:
    """Why a file did not read, in FFmpeg's words where it gave some (its `strerror`, which does not
    repeat the path), else the error's own message."""
    cause = exc.__cause__ if exc.__cause__ is not None else exc
    return getattr(cause, "strerror", None) or str(cause)
