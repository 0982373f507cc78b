"""The trainer's collectives against a process group that serves one device type (issue 29, item 5).

NCCL serves only CUDA tensors: a CPU tensor reaching an NCCL-only group fails with "No backend type
associated with device type cpu". Without a GPU the same group is simulated by gloo declared for the
CUDA device type alone (`cuda:gloo`); a world of one process is enough to reach the dispatch.
"""

import pytest
import torch
import torch.distributed as dist

from trainer.train import gather_rows, process_group_backend


@pytest.fixture
def group():
    """`group(backend)`: a one-process group with those backends, destroyed after the test."""

    def start(backend: str) -> None:
        dist.init_process_group(backend, store=dist.HashStore(), rank=0, world_size=1)

    yield start
    if dist.is_initialized():
        dist.destroy_process_group()


def test_a_cuda_run_starts_its_group_with_gloo_for_the_cpu():
    assert process_group_backend("cuda") == "cpu:gloo,cuda:nccl"
    assert process_group_backend("cpu") == "gloo"


def test_a_cpu_tensor_in_a_group_that_serves_only_cuda_is_caught(group):
    group("cuda:gloo")  # as an NCCL-only group: no backend for the CPU
    with pytest.raises(RuntimeError, match="No backend type associated with device type cpu"):
        gather_rows(torch.tensor([2, 2]), torch.device("cpu"))


def test_the_cuda_runs_group_serves_what_reaches_it_on_the_cpu(group):
    # process_group_backend("cuda") with NCCL simulated by gloo on CUDA (this torch has no NCCL)
    group(process_group_backend("cuda").replace("cuda:nccl", "cuda:gloo"))
    composition = torch.tensor([3, 1])
    gathered = gather_rows(composition, torch.device("cpu"))
    assert gathered.device.type == "cpu" and gathered.tolist() == [[3, 1]]


def test_every_collective_of_the_trainer_goes_through_the_device_aware_helpers():
    """Each tensor a collective gets is moved to the training device first: the only calls are in
    `gather_rows` and the loss terms' all_reduce on `packed`, built `.to(run.device)`."""
    import ast
    import inspect

    import trainer.train as module

    tree = ast.parse(inspect.getsource(module))
    calls = {}
    for fn in [n for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)]:
        for node in ast.walk(fn):
            if isinstance(node, ast.Call) and ast.unparse(node.func).startswith("torch.distributed.all_"):
                calls.setdefault(fn.name, []).append(ast.unparse(node))
    assert calls == {
        "gather_rows": ["torch.distributed.all_gather(gathered, local)"],
        "_across_ranks": ["torch.distributed.all_reduce(packed)"],
    }
    assert ".to(run.device)" in inspect.getsource(module._across_ranks).split("all_reduce")[0]
