"""`activescale infer`: an action chunk from a trained checkpoint, and action-generation throughput.
Its option flags are generated from `trainer.config.InferOptions` (`activescale.cli.options`)."""

import argparse
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # torch is imported by the command, not by the parser
    from trainer.infer import InferResult

HELP = "predict an action chunk with a trained checkpoint and report action-generation throughput"
DESCRIPTION = """\
Build the training sample of one frame of an exported episode, generate a 50-step action chunk (flow matching,
Euler steps from noise), de-normalize it with the source's statistics and put it in the source's frame (robot
frame; human chunks mapped back from the anchor camera frame to the recording's world frame). Then time
repeated generations on the device: actions/s = chunk length x chunks / seconds (the paper's throughput
metric)."""


def add_parser(subparsers: Any, common: argparse.ArgumentParser) -> None:
    from activescale.cli.options import add_flags
    from trainer.config import InferOptions

    infer = subparsers.add_parser("infer", parents=[common], help=HELP, description=DESCRIPTION)
    add_flags(infer, InferOptions)
    infer.add_argument("--out", metavar="FILE.json", help="also write the chunk, recorded chunk and timing as JSON")
    infer.set_defaults(handler=run)


def _report(r: "InferResult") -> None:
    from activescale.terminal import say

    print(f"checkpoint {r['checkpoint']} (step {r['checkpoint_step']}, preset {r['preset']})")
    print(
        f"episode {r['episode']} in {r['shard']} ({r['source']}, {r['group']}), "
        f"frame {r['frame']} of {r['episode_frames']} at {r['fps']} fps"
    )
    recorded = r["recorded_subtask"] or "none"
    say(f"predicted subtask: {r['predicted_subtask'] or 'none'} (recorded: {recorded})")
    say(f"action chunk conditioned on: {r['conditioned_on']} ({r['conditioning']})")
    print(f"action chunk {len(r['action'])} x {len(r['names'])}, de-normalized, in {r['reference_frame']}")
    for k in (0, len(r["action"]) - 1):
        values = (f"{v:+.3f}" if v is not None else "-" for v in r["action"][k])  # -: masked (no supervision)
        print(f"  a[t+{k}]: " + " ".join(f"{name}={v}" for name, v in zip(r["names"], values)))
    if r["mean_abs_error"] is not None:
        print(f"  mean |predicted - recorded| over supervised entries: {r['mean_abs_error']:.4f}")
    print(
        f"action generation: {r['actions_per_second']:.1f} actions/s on {r['device']} "
        f"({r['chunks_timed']} chunks of {len(r['action'])} in {r['seconds']:.3f} s, "
        f"{r['chunk_latency_ms']:.1f} ms per chunk, "
        f"{r['flow_steps']} flow steps, batch 1)"
    )


def run(args: argparse.Namespace) -> int:
    import json

    from activescale.cli.options import values
    from trainer.config import InferOptions
    from trainer.infer import infer

    result = infer(InferOptions(**values(args, InferOptions)))
    _report(result)
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=1))
        print(f"wrote {args.out}")
    return 0
