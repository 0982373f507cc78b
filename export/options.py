"""`export lerobot`'s options checked before anything is planned or written: a wrong one is exit 2."""

from core.video import CODECS, VideoError, check_frame_size, codec_by_name
from export.errors import ExportError
from export.features import CODEBASE_VERSION, FORMATS, V21


def reencode_codec(codec: str) -> str:
    """The codec a re-encode of a workspace camera uses: its own where we have an encoder, else AV1."""
    return codec if codec in CODECS else "av1"


def check_options(
    episodes: list[dict],
    resize: tuple[int, int] | None,
    fps: int | None,
    videos: str,
    format: str = CODEBASE_VERSION,  # noqa: A002  # --format
    concat_videos: bool = False,
) -> None:
    """`--fps` a positive integer that divides every episode's fps; `--resize` a size every encoder the
    re-encode uses can take (core.video.check_frame_size); `--videos` link or copy; `--format` v3.0 or
    v2.1, and v2.1 (a file per episode, each from 0 s) without `--concat-videos`."""
    if videos not in VIDEO_MODES:
        raise ExportError(f"--videos {videos!r}: choose one of {', '.join(VIDEO_MODES)}")
    if format not in FORMATS:
        raise ExportError(f"--format {format!r}: choose one of {', '.join(FORMATS)}")
    if format == V21 and concat_videos:
        raise ExportError(
            "--concat-videos with --format v2.1: a v2.1 dataset holds one video file per episode, each "
            "starting at 0 s; leave out --concat-videos, or export v3.0"
        )
    if fps is not None:
        if isinstance(fps, bool) or not isinstance(fps, int) or fps <= 0:
            raise ExportError(f"--fps {fps!r}: the export fps must be a positive integer")
        for ep in episodes:  # an fps that cannot be reached is a wrong option, not a bad episode
            if ep["fps"] % fps:
                raise ExportError(
                    f"{ep['episode_id']}: recorded at {ep['fps']} fps, which {fps} fps does not divide "
                    "(frames are selected, not invented)"
                )
    if resize is not None:
        height, width = resize
        codecs = {reencode_codec(c["codec"]) for ep in episodes for c in ep["cameras"]}
        for name in sorted(codecs):
            try:
                check_frame_size(codec_by_name(name), width, height, f"--resize {height}x{width}")
            except VideoError as exc:
                raise ExportError(str(exc)) from exc


VIDEO_MODES = ("link", "copy")  # --videos: hard links made read-only (default), or writable copies (reflinks)
