"""What several commands share: the usage error, counted arguments, --workspace, the executor flags."""

import argparse
from typing import Any

from core.errors import ActivescaleError


class UsageError(ActivescaleError):
    """A wrong argument or option: exit status 2, like argparse's own errors."""


def positive_int(text: str) -> int:
    """argparse type: an integer ≥ 1."""
    return at_least(1)(text)


def at_least(minimum: int) -> Any:
    """argparse type: a whole number ≥ `minimum` (refused with argparse's exit status 2 otherwise)."""

    def whole(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be a whole number, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be at least {minimum}, got {value}")
        return value

    return whole


def add_workspace(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--workspace",
        metavar="DIR|URI",
        help="workspace folder or fsspec URI (file://, s3://bucket/ws with s3fs installed, memory:// with --workers 1; "
        "default ./workspace or $ACTIVESCALE_WORKSPACE)",
    )


def _memory_size(text: str) -> int:
    from activescale.executors import parse_memory

    try:
        return parse_memory(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _cpus(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = 0.0
    if not value > 0:
        raise argparse.ArgumentTypeError(f"CPUs must be a positive number, got {text!r}")
    return value


RAY_ADDRESS_HELP = (
    "with --executor ray: the cluster to run on, 'auto' (the cluster this machine belongs to) or "
    "ray://HOST:10001; omitted, a local Ray instance with --workers CPUs is started and stopped again. Cluster "
    "nodes need activescale installed and must see the input and workspace paths (absolute paths on a shared "
    "filesystem, or a workspace URI)"
)


def add_executor(parser: argparse.ArgumentParser, workers_default: str | None = None) -> None:
    """--workers, --executor, the Ray flags and --no-progress (`executor_options` reads them)."""
    from activescale.executors import EXECUTORS, default_workers

    default = workers_default or f"cores = {default_workers()}"
    parser.add_argument(
        "--workers", type=positive_int, default=None, metavar="N", help=f"parallel episodes (default: {default})"
    )
    parser.add_argument(
        "--executor",
        choices=EXECUTORS,
        default="local",
        help="where episodes run: local (default) is a process pool; ray makes every episode a Ray task "
        "(pip install 'activescale[ray]')",
    )
    ray = {
        "--ray-address": {"metavar": "ADDR", "help": RAY_ADDRESS_HELP},
        "--ray-task-memory": {
            "type": _memory_size,
            "metavar": "SIZE",
            "help": "with --executor ray: memory declared per episode task, e.g. 4GiB (default 2GiB)",
        },
        "--ray-task-cpus": {
            "type": _cpus,
            "metavar": "N",
            "help": "with --executor ray: CPUs declared per episode task (default 1)",
        },
    }
    for flag, settings in ray.items():
        parser.add_argument(flag, default=None, **settings)
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def executor_options(args: argparse.Namespace) -> dict[str, Any]:
    """`executors.run` keyword arguments from the executor flags (Ray flags need `--executor ray`)."""
    from activescale.executors import RayOptions

    given = {"address": args.ray_address, "task_memory": args.ray_task_memory, "task_cpus": args.ray_task_cpus}
    flags = [f"--ray-{name.replace('_', '-')}" for name, value in given.items() if value is not None]
    if flags and args.executor != "ray":
        raise UsageError(f"{', '.join(flags)} go with --executor ray")
    if args.executor != "ray":
        return {}
    return {"ray_options": RayOptions(**{k: v for k, v in given.items() if v is not None})}
