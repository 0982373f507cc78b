"""The thin bundled trainer: `activescale train` and `activescale infer` on an exported mixture.

- `trainer.config`: every option and default (model, samples, training, inference), importable
  without torch; `activescale train`/`infer` generate their flags from these dataclasses' fields.
- `trainer.data` (+ `trainer.loader`, its fast shard reader): shards read with LeRobot's
  `delta_timestamps` semantics from the manifest's window spec; human windows re-anchored,
  state/action normalized per source, masks from the data and from padding, batches balanced
  human:robot 1:1 — all with the functions of `transforms/` (window, normalize, balance), never a
  second copy of them.
- `trainer.model`: a small camera-token policy with the recipe's structure — shared image encoder,
  front-camera history with `c_first`/`c_rest` camera tokens and block-causal attention, wrist,
  language and state tokens, a camera head (9-D pose), a subtask head and a flow-matching action expert
  conditioned on the current subtask's words (π0.5's hierarchy).
- `trainer.objective`: the recipe's losses and the `mid` (co-training) and `post` (AMP) presets.
- `trainer.checkpoint`: checkpoints found, read and checked whole; what a resumed run continues with.
- `trainer.train` / `trainer.infer`: the loop (checkpoints, resume, metrics, loss curve; bf16
  autocast, gradient accumulation, torchrun data parallelism) and inference (the predicted subtask
  for a human frame, what training used for a robot frame, then the chunk) with action-generation
  throughput.

Out of scope: the FAST token objective (L_FAST^H, L_FAST^R of the recipe). There is no FAST tokenizer
and no autoregressive action-token decoder here; the co-training loss is the recipe's without its
FAST terms, L = L_subtask^H + λ_H·L_flow^H + L_flow^R + λ_C·L_cam. Likewise the pretrained π0.5 /
PaliGemma backbone is replaced by a small model trained from scratch, and the VLM's next-token
subtask loss by classification over the mixture's subtask vocabulary.
"""
