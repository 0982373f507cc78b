"""`activescale view`: one episode (workspace or export) as a Rerun recording, saved, spawned or served.

`episode` reads (no rerun import); `recording` logs. Only `write_recording`, `spawn_viewer` and
`serve_recording` touch a sink. The default output sits in a `views/` folder beside the workspace or
export folder (not inside it: a view is a derived artefact, not part of the data contract).
"""

import os
import signal
import subprocess
import sys
import uuid
from pathlib import Path

from core.outputs import replace_checked
from core.workspace import Workspace, split_episode_id
from viewer.episode import (
    Episode,
    ViewError,
    list_export,
    list_workspace,
    load_exported_episode,
    load_workspace_episode,
)

__all__ = [
    "Episode",
    "ViewError",
    "check_port_free",
    "default_rrd_path",
    "list_export",
    "list_workspace",
    "load_exported_episode",
    "load_workspace_episode",
    "serve_command",
    "serve_recording",
    "serve_url",
    "spawn_viewer",
    "write_recording",
]

LOOPBACK = "127.0.0.1"
DEFAULT_SERVE_PORT = 9876


def default_rrd_path(*, workspace: Workspace | None = None, episode_id: str | None = None,
                     export: Path | None = None, shard: str | None = None, episode_index: int | None = None,
                     window: int | None = None) -> Path:  # fmt: skip
    """`<parent>/views/<source>/<id>.rrd` for a workspace episode (./views for a workspace off local disk),
    `<parent>/views/<export name>/<shard>/episode-<N>.rrd` for an exported one; `-window-<t>` appended when a
    window is shown."""
    suffix = f"-window-{window}" if window is not None else ""
    if workspace is not None and episode_id is not None:
        source, native = split_episode_id(episode_id)
        parent = workspace.root.resolve().parent if workspace.is_local else Path.cwd()  # remote: ./views
        return parent / "views" / source / f"{native}{suffix}.rrd"
    if export is None or episode_index is None:
        raise ValueError("default_rrd_path needs a workspace episode or an exported one")
    export = export.resolve()
    if shard is None:  # DIR is a shard folder itself
        return (
            export.parent.parent
            / "views"
            / export.parent.name
            / export.name
            / f"episode-{episode_index:06d}{suffix}.rrd"
        )
    return export.parent / "views" / export.name / shard / f"episode-{episode_index:06d}{suffix}.rrd"


def _stream(ep: Episode):
    import rerun as rr

    # An explicit recording id: rerun's default is one random id per process, which would merge two
    # episodes viewed from one process into a single recording.
    return rr.RecordingStream("activescale", recording_id=ep.recording_id)


def write_recording(ep: Episode, path: Path, *, window: int | None = None) -> Path:
    """Log `ep` into an .rrd at `path` (written under a temporary name, renamed when complete)."""
    from viewer.recording import build_blueprint, log_episode

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex}.tmp")
    rec = _stream(ep)
    try:
        rec.save(tmp)
        logged = log_episode(rec, ep, window)
        rec.send_blueprint(build_blueprint(ep, logged))
        rec.flush()
        rec.disconnect()  # closes the file sink: writes the footer (the chunk manifest readers seek by)
        replace_checked(tmp, path, "the recording")  # a FIFO or device put there meanwhile is not replaced
    finally:
        tmp.unlink(missing_ok=True)
    return path


def spawn_viewer(ep: Episode, *, window: int | None = None) -> None:
    """Start a native viewer (needs a display) and stream the episode into it."""
    from viewer.recording import build_blueprint, log_episode

    rec = _stream(ep)
    rec.spawn()
    logged = log_episode(rec, ep, window)
    rec.send_blueprint(build_blueprint(ep, logged))
    rec.flush()
    rec.disconnect()


def rerun_cli() -> list[str]:
    """The rerun binary itself, found as `python -m rerun_cli` finds it.

    Not `python -m rerun`: that wrapper runs the binary as its own child, so stopping the wrapper
    would leave the server running, orphaned.
    """
    import rerun_cli

    if os.environ.get("RERUN_CLI_PATH"):
        return [os.environ["RERUN_CLI_PATH"]]
    folder = Path(rerun_cli.__file__).parent
    suffix = ".exe" if sys.platform.startswith("win") else ""
    for candidate in (folder / "Rerun.app" / "Contents" / "MacOS" / "Rerun", folder / f"rerun{suffix}"):
        if candidate.exists():
            return [str(candidate)]
    return [sys.executable, "-m", "rerun_cli"]  # (stopping this would orphan the server; it is the last resort)


def serve_command(rrd: Path, port: int = DEFAULT_SERVE_PORT) -> list[str]:
    """The rerun CLI serving `rrd` over gRPC on loopback only.

    Not `RecordingStream.serve_grpc`: in rerun-sdk 0.41 that binds 0.0.0.0 with no way to change it,
    which would expose the recording to the whole network. The CLI takes `--bind`.
    """
    size = rrd.stat().st_size
    memory = max(1 << 30, 2 * size)  # the server holds the whole recording for late viewers
    return [
        *rerun_cli(),
        "--serve-grpc",
        "--bind",
        LOOPBACK,
        "--port",
        str(port),
        "--server-memory-limit",
        f"{memory >> 20}MiB",
        str(rrd),
    ]


def check_port_free(port: int) -> None:
    """Refuse (`ViewError`) a --serve port that is out of range or already taken on loopback, before
    anything is written or a URL printed: the server would only fail after we announced it."""
    import errno
    import socket

    if not 1 <= port <= 65535:
        raise ViewError(f"--port {port}: a TCP port is 1..65535")
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        # as the server binds: a port left in TIME_WAIT is free, one with a listener is not (Linux)
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            probe.bind((LOOPBACK, port))
        except OSError as exc:
            why = "is in use" if exc.errno == errno.EADDRINUSE else f"cannot be bound ({exc.strerror or exc})"
            raise ViewError(f"--port {port} on {LOOPBACK} {why}: choose another with --port N") from exc


def serve_url(port: int = DEFAULT_SERVE_PORT) -> str:
    return f"rerun+http://{LOOPBACK}:{port}/proxy"


def serve_recording(rrd: Path, port: int = DEFAULT_SERVE_PORT) -> int:
    """Serve an .rrd on loopback until interrupted (Ctrl-C); returns the server's exit status."""

    def stop(signum, frame):
        raise SystemExit(128 + signum)

    server = subprocess.Popen(serve_command(rrd, port))
    previous = signal.signal(signal.SIGTERM, stop)  # a `kill` of this process must not orphan the server
    try:
        return server.wait()
    except KeyboardInterrupt:  # Ctrl-C: the normal way to stop serving
        return 0
    finally:
        signal.signal(signal.SIGTERM, previous)
        if server.poll() is None:
            server.terminate()
            server.wait(timeout=10)
