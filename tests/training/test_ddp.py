"""2-process DDP (torchrun, gloo on CPU, 127.0.0.1 only) of the tiny preset.

Checks: the run completes, both ranks end with identical weights, and the result equals a
single-process emulation of the same global batch (each rank's batch and flow noise evaluated
in one process, gradients averaged as DDP does, then one shared optimiser step).
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import textwrap

import pytest
import torch

from quacamfm.data.synthetic import generate_dataset
from quacamfm.training import Trainer, apply_overrides, get_preset, read_checkpoint
from quacamfm.training.distributed import DistInfo

STEPS = 4

WORKER = textwrap.dedent(
    """
    import sys
    import torch
    from quacamfm.training import Trainer, apply_overrides, get_preset
    root, out, steps = sys.argv[1], sys.argv[2], int(sys.argv[3])
    cfg = apply_overrides(get_preset("tiny"), {"data.root": root, "out_dir": out,
                                               "optim.total_steps": steps})
    t = Trainer(cfg)
    assert t.dist.world_size == 2, t.dist
    t.fit()
    torch.save(t.model.state_dict(), f"{out}/rank{t.dist.rank}.pt")
    torch.distributed.destroy_process_group()
    """
)


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _tiny(root, out, cache):
    return apply_overrides(get_preset("tiny"), {"data.root": str(root), "out_dir": str(out),
                                                "optim.total_steps": STEPS,
                                                "feature_cache_dir": str(cache)})


def _emulate_two_ranks(root, tmp_path, cache) -> dict[str, torch.Tensor]:
    """Both ranks' batches in one process; DDP's gradient average; one optimiser step each."""
    cpu = torch.device("cpu")
    ts = [Trainer(_tiny(root, tmp_path / f"emu{r}", cache), dist_info=DistInfo(r, 2, r, cpu))
          for r in range(2)]
    per_epoch = len(ts[0].sampler)
    assert per_epoch == len(ts[1].sampler) >= 1
    for step in range(STEPS):
        epoch, pos = divmod(step, per_epoch)
        for t in ts:
            t.epoch = epoch
            loader, _ = t._epoch_loader(pos)
            batch = next(iter(loader))
            t.optimizer.zero_grad(set_to_none=True)
            t.forward_backward(batch)
        params = [[p for g in t.optimizer.param_groups for p in g["params"]] for t in ts]
        for p0, p1 in zip(*params):
            g = p0.grad / 2 + p1.grad / 2
            p0.grad, p1.grad = g.clone(), g.clone()
        for t in ts:
            t.optimizer_step()
    return ts[0].model.state_dict()


def test_two_process_gloo_ddp(tmp_path):
    root = tmp_path / "data"
    generate_dataset(root, preset="tiny", seed=0, progress=False)
    out = tmp_path / "ddp"
    out.mkdir()
    script = tmp_path / "worker.py"
    script.write_text(WORKER)
    env = dict(os.environ, OMP_NUM_THREADS="1", MASTER_ADDR="127.0.0.1")
    for k in ("RANK", "WORLD_SIZE", "LOCAL_RANK"):
        env.pop(k, None)
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2",
           "--nnodes", "1", "--master_addr", "127.0.0.1", "--master_port", str(_free_port()),
           str(script), str(root), str(out), str(STEPS)]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]

    w0 = torch.load(out / "rank0.pt", weights_only=True)
    w1 = torch.load(out / "rank1.pt", weights_only=True)
    assert w0.keys() == w1.keys()
    for k in w0:
        assert torch.equal(w0[k], w1[k]), k
    ckpt = read_checkpoint(out)
    assert ckpt["step"] == STEPS and ckpt["world_size"] == 2
    assert not (out / "rank1").exists()
    rows = (out / "metrics.csv").read_text().strip().splitlines()
    assert len(rows) == 1 + STEPS  # rank 0 alone writes the log

    # weights moved, and the emulated 2-rank step in one process agrees
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        emu = _emulate_two_ranks(root, tmp_path, out / "feature_cache")
    finally:
        torch.set_num_threads(threads)
    worst = max(float((emu[k] - w0[k]).abs().max()) for k in w0 if w0[k].is_floating_point())
    print(f"DDP vs emulation max |diff| = {worst:.3g}")
    assert worst < 1e-5, worst

    # and a single rank alone (its own batches only) ends elsewhere: the test can fail
    solo = Trainer(_tiny(root, tmp_path / "solo", out / "feature_cache"))
    solo.fit()
    diff = max(float((solo.model.state_dict()[k] - w0[k]).abs().max()) for k in w0
               if w0[k].is_floating_point())
    print(f"DDP vs solo rank max |diff| = {diff:.3g}")
    assert diff > 1e-4


@pytest.mark.parametrize("bad", [{"WORLD_SIZE": "2", "RANK": "5"}, {"WORLD_SIZE": "x"}])
def test_bad_torchrun_environment_refused(monkeypatch, bad):
    from quacamfm.training.distributed import init_distributed

    for k, v in bad.items():
        monkeypatch.setenv(k, v)
    with pytest.raises(ValueError, match="RANK|WORLD_SIZE"):
        init_distributed("cpu")
