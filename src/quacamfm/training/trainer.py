"""The training loop (one process or many under ``torchrun``).

:class:`Trainer` builds everything from a :class:`~quacamfm.configs.train.TrainConfig`:

* the training split from :func:`~quacamfm.data.datasets.build_dataset` (a
  :class:`~quacamfm.data.co3d.Co3dDataset`; a synthetic dataset uses the same loader), batched
  by :class:`~quacamfm.data.sampling.VariableNBatchSampler` (N drawn per batch, sharded by
  rank) and collated by :func:`~quacamfm.data.collate.collate_poses`;
* with ``cache_features`` (frozen backbone only) the backbone's features are computed once
  (rank 0, :func:`~quacamfm.models.feature_cache.build_feature_cache` over the deterministic
  crop) and the transformer trains on :class:`~quacamfm.models.feature_cache.CachedFeatureDataset`;
* with ``model.backbone_trainable_blocks = k > 0`` (a frozen backbone whose top k blocks train,
  no cache) every step runs the backbone on the images, the frozen blocks without autograd; the
  backbone's parameters train at ``optim.backbone_lr_scale`` times the rate; with
  ``model.feature_standardize`` the statistics are those of the feature cache of the initial
  frozen backbone at ``feature_cache_dir`` (opened, or built once if missing): the features
  are standardised exactly as on that cache at step 0, and then with the same fixed statistics;
* the model from the method catalog (:func:`quacamfm.methods.build_model`), wrapped in
  ``DistributedDataParallel`` when
  ``WORLD_SIZE > 1``; AdamW (no weight decay on biases and norms), linear warm-up + cosine,
  global-norm clipping, optional EMA (``torch.optim.swa_utils.AveragedModel``);
* mixed precision (``optim.amp``): autocast bf16 on CUDA or CPU, fp16 (with a gradient scaler) on
  CUDA; ``"auto"`` takes bf16 only where the device has it natively (a CUDA device that supports
  bf16; a CPU whose ``/proc/cpuinfo`` flags list ``avx512_bf16`` or ``amx_bf16``), float32
  otherwise, and :attr:`Trainer.precision` says which and why. Autocast lowers the network's matrix
  products only: the models keep poses, paths and losses in float32
  (:func:`~quacamfm.models.pose_flow.geometry_precision`). On CPU, bf16 pays off where the CPU has
  bf16 matrix units (AMX, AVX512-BF16); attention then runs on PyTorch's "math" kernel, since the
  fused CPU attention kernel is far slower backwards in bf16 than in float32 (README, "Training
  throughput").

Reproducibility: model init from ``seed``; batches from the sampler seeded by ``seed`` (epoch
and position within the epoch are checkpointed); per-item frame draws / augmentation seeded by
``(seed, epoch, index)`` inside the dataset; flow noise from a ``torch.Generator`` seeded by
``seed`` and the rank. A run stopped and resumed from its checkpoint ends with exactly the
weights of an uninterrupted run (on the same hardware and thread count).

Stopping: :meth:`Trainer.request_stop` (the CLI calls it on SIGINT / SIGTERM) makes :meth:`fit`
finish the step in progress, write the checkpoint (atomically) and return with
``TrainResult.stopped`` set to the signal number.
"""

from __future__ import annotations

import contextlib
import math
import random
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.utils.data import DataLoader

from quacamfm.configs.train import AMP_MODES, TrainConfig, save_config
from quacamfm.data.co3d import MIRROR_SUFFIX
from quacamfm.data.collate import collate_poses
from quacamfm.data.datasets import DatasetSpec, build_dataset
from quacamfm.data.sampling import VariableNBatchSampler
from quacamfm.methods import build_model, method_of_config
from quacamfm.models.backbones import build_backbone
from quacamfm.models.checkpoint import (
    CHECKPOINT_NAME,
    check_model_config,
    load_state_strict,
    read_checkpoint,
)
from quacamfm.models.feature_cache import CachedFeatureDataset, FeatureCache, build_feature_cache
from quacamfm.models.velocity import set_feature_statistics

from .checkpoint import capture_rng, restore_rng, save_checkpoint
from .distributed import DistInfo, all_reduce_mean, barrier, init_distributed
from .logging import MetricLogger
from .schedule import build_scheduler

__all__ = [
    "NonFiniteLossError",
    "Trainer",
    "TrainResult",
    "amp_dtype",
    "resolve_amp",
    "cpu_has_native_bf16",
    "autocast_context",
    "build_optimizer",
    "build_train_dataset",
    "flow_generator_seed",
    "train",
]

ModelFactory = Callable[..., nn.Module]


class NonFiniteLossError(RuntimeError):
    """The loss became NaN/inf; the message names the step and the batch's sequences."""


@dataclass
class TrainResult:
    step: int
    checkpoint: Path | None
    metrics: Path
    last_loss: float
    stopped: int | None = None  # the signal number when stopped by request_stop()


def flow_generator_seed(seed: int, rank: int) -> int:
    """Seed of the flow-noise generator of ``rank`` (distinct per rank)."""
    return int(seed) * 1_000_003 + 7919 * (int(rank) + 1)


def _default_model_factory(mcfg, build_backbone: bool = True, feat_dim: int | None = None):
    return build_model(mcfg, build_backbone=build_backbone, feat_dim=feat_dim)


def build_train_dataset(cfg: TrainConfig, load_images: bool = True) -> Any:
    """The training split of ``cfg.data`` (images at ``cfg.model.image_size``), built by
    :func:`quacamfm.data.datasets.build_dataset` (which also names its synthetic categories)."""
    d = cfg.data
    if not d.root:
        raise ValueError("data.root is empty: pass --data ROOT (a CO3D-layout directory)")
    root = Path(d.root)
    if not root.is_dir():
        raise FileNotFoundError(f"dataset root not found: {root}")
    cats = None if d.categories is None else tuple(d.categories)
    ds = build_dataset(
        DatasetSpec(d.kind, root, cats),
        "train",
        tuple(d.n_range),
        image_size=cfg.model.image_size,
        load_images=load_images,
        seed=cfg.seed,
        subset=d.subset,
        crop=d.crop,
        augment=d.augment and load_images,
        min_frames=d.min_frames,
        **({"mirror": d.mirror} if d.mirror > 0 else {}),
        **({"max_sequences": d.max_sequences} if d.max_sequences is not None else {}),
    )
    if len(ds) == 0:
        st = getattr(ds, "stats", {})
        dropped = {k: v for k, v in st.items() if k.startswith("dropped_") and v}
        raise ValueError(
            f"no training sequences under {root} (categories {cats or 'all'}, subset "
            f"{d.subset!r}): {st.get('sequences_read', 0)} read"
            + (f", dropped {dropped} (data.min_frames={d.min_frames})" if dropped else
               "; the train split is empty"))
    return ds


def amp_dtype(amp: str, device: torch.device | str) -> torch.dtype | None:
    """The autocast dtype of ``OptimConfig.amp`` on ``device`` (``None`` for 'none'); 'fp16'
    off CUDA is refused (it needs a gradient scaler)."""
    device = torch.device(device)
    if amp == "auto":
        return resolve_amp(amp, device)[0]
    if amp == "none":
        return None
    if amp == "fp16" and device.type != "cuda":
        raise ValueError(f"optim.amp='fp16' needs a CUDA device (it runs with a gradient "
                         f"scaler); this run is on {device.type!r}: use 'bf16' or 'none'")
    if amp not in AMP_MODES:
        raise ValueError(f"optim.amp must be one of {AMP_MODES}, got {amp!r}")
    return torch.bfloat16 if amp == "bf16" else torch.float16


def cpu_has_native_bf16(cpuinfo: str | Path = "/proc/cpuinfo") -> bool:
    """Whether the CPU has bf16 matrix instructions (``avx512_bf16`` or ``amx_bf16`` among
    the flags of ``/proc/cpuinfo``; where that file does not exist, oneDNN's own check)."""
    try:
        text = Path(cpuinfo).read_text(errors="replace")
    except OSError:
        try:
            return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
        except (AttributeError, RuntimeError):  # pragma: no cover - builds without oneDNN
            return False
    flags = set()
    for line in text.splitlines():
        if line.startswith("flags"):
            flags.update(line.partition(":")[2].split())
    return bool(flags & {"avx512_bf16", "amx_bf16"})



def resolve_amp(amp: str, device: torch.device | str) -> tuple[torch.dtype | None, str]:
    """``(autocast dtype or None, one line saying which precision and why)`` of
    ``OptimConfig.amp`` on ``device``."""
    device = torch.device(device)
    if amp != "auto":
        dtype = amp_dtype(amp, device)
        return dtype, ("float32" if dtype is None else f"{amp} autocast") + f" (optim.amp={amp})"
    if device.type == "cuda":
        if torch.cuda.is_bf16_supported():
            return torch.bfloat16, "bf16 autocast (optim.amp=auto: this CUDA device has bf16)"
        return None, "float32 (optim.amp=auto: this CUDA device has no bf16)"
    if device.type == "cpu" and cpu_has_native_bf16():
        return torch.bfloat16, "bf16 autocast (optim.amp=auto: the CPU has AVX512-BF16/AMX)"
    return None, (f"float32 (optim.amp=auto: no native bf16 on this {device.type.upper()}, "
                  "where bf16 would be slower)")


def autocast_context(device: torch.device | str,
                     dtype: torch.dtype | None) -> contextlib.AbstractContextManager:
    """Autocast to ``dtype`` on ``device`` (a no-op for ``None``). On CPU, attention runs on the
    "math" kernel inside it: the fused CPU kernel's backward pass is several times slower in bf16
    than in float32 (cpu preset: 297 ms against 40 ms over 30 steps), the math kernel's is not."""
    if dtype is None:
        return contextlib.nullcontext()
    device = torch.device(device)
    stack = contextlib.ExitStack()
    stack.enter_context(torch.autocast(device_type=device.type, dtype=dtype))
    if device.type == "cpu":
        from torch.nn.attention import SDPBackend, sdpa_kernel

        stack.enter_context(sdpa_kernel(SDPBackend.MATH))
    return stack


_FUSED_DTYPES = (torch.float32, torch.float64, torch.float16, torch.bfloat16)


def build_optimizer(model: nn.Module, cfg: TrainConfig) -> torch.optim.AdamW:
    """AdamW over trainable parameters; no weight decay on 0/1-d tensors (biases, norms); the
    trainable backbone parameters (``backbone.*``: a fine-tuned backbone or its trainable top
    blocks) in groups of their own at ``lr * optim.backbone_lr_scale`` (each group records its
    ``lr_scale``); the fused implementation where every parameter allows it (CPU or CUDA,
    floating point). Without trainable backbone parameters the groups are the two of the head
    alone, as before the scale existed."""
    head: tuple[list, list] = ([], [])
    backbone: tuple[list, list] = ([], [])
    for name, p in model.named_parameters():
        if not p.requires_grad:
            continue
        part = backbone if name.startswith("backbone.") else head
        part[0 if p.ndim >= 2 else 1].append(p)
    params = [*head[0], *head[1], *backbone[0], *backbone[1]]
    if not params:
        raise ValueError("the model has no trainable parameters")
    o = cfg.optim
    groups = [{"params": head[0], "weight_decay": o.weight_decay},
              {"params": head[1], "weight_decay": 0.0}]
    if backbone[0] or backbone[1]:
        s = float(o.backbone_lr_scale)
        for g in groups:
            g["lr_scale"] = 1.0
        groups += [{"params": backbone[0], "weight_decay": o.weight_decay, "lr": o.lr * s,
                    "lr_scale": s},
                   {"params": backbone[1], "weight_decay": 0.0, "lr": o.lr * s, "lr_scale": s}]
    # the fused kernel: one pass over all tensors instead of ~10 small ops per tensor (on this
    # 2-core CPU the cpu preset's optimiser step takes 3.6 ms instead of ~12 ms)
    fused = all(p.device.type in ("cpu", "cuda") and p.dtype in _FUSED_DTYPES for p in params)
    return torch.optim.AdamW(groups, lr=o.lr, betas=tuple(o.betas), fused=fused or None)


class _LossModule(nn.Module):
    """``forward(batch, generator) = model.compute_loss(batch, generator)`` so DDP's forward
    hooks (gradient synchronisation) run."""

    def __init__(self, model: nn.Module) -> None:
        super().__init__()
        self.model = model

    def forward(self, batch: dict, generator: torch.Generator):
        return self.model.compute_loss(batch, generator)


def _to_device(batch: dict, device: torch.device) -> dict:
    return {k: v.to(device, non_blocking=True) if isinstance(v, torch.Tensor) else v
            for k, v in batch.items()}


def _batch_size(batch: dict) -> tuple[int, int]:
    t = batch["R_cam_from_world"]
    return int(t.shape[0]), int(t.shape[0] * t.shape[1])


class Trainer:
    """Train ``cfg`` (see the module docstring).

    Args:
        cfg: the resolved configuration (written to ``<out_dir>/config.json``).
        resume: continue from ``<out_dir>/checkpoint.pt`` (model, EMA, optimiser, scheduler,
            step, data position, RNG states); the checkpoint's model config must equal
            ``cfg.model`` (``ValueError`` otherwise).
        model_factory: ``(ModelConfig, build_backbone=..., feat_dim=...) -> model`` with
            ``compute_loss(batch, generator)``; default :func:`quacamfm.methods.build_model`.
        dataset: use this pose dataset instead of building one from ``cfg.data``.
    """

    def __init__(
        self,
        cfg: TrainConfig,
        resume: bool = False,
        model_factory: ModelFactory | None = None,
        dataset: Any | None = None,
        dist_info: DistInfo | None = None,
    ) -> None:
        self.cfg = cfg
        self.dist = dist_info or init_distributed(cfg.device)
        self.device = self.dist.device
        self.out_dir = Path(cfg.out_dir)
        self.ckpt_path = self.out_dir / CHECKPOINT_NAME
        factory = model_factory or _default_model_factory

        random.seed(cfg.seed)
        np.random.seed(cfg.seed % (2**32))
        torch.manual_seed(cfg.seed)

        if model_factory is None:  # an unknown method fails before any data or cache work
            try:
                method_of_config(cfg.model)
            except ValueError as exc:
                raise ValueError(f"--method / model.method: {exc}") from None
        resume_ckpt = None
        if resume:
            resume_ckpt = read_checkpoint(self.ckpt_path, map_location="cpu")
            check_model_config(resume_ckpt, cfg, self.ckpt_path)
            if resume_ckpt.get("inference_only"):
                raise ValueError(f"{self.ckpt_path} is an exported inference-only checkpoint "
                                 "(no optimiser or RNG state): it cannot be resumed")

        # -- data (and the frozen-feature cache)
        feat_dim = None
        if dataset is None:
            base = build_train_dataset(cfg, load_images=not cfg.cache_features)
            if cfg.cache_features:
                dataset, feat_dim = self._cached(base)
            else:
                dataset = base
        self.dataset = dataset

        # -- model, optimiser, schedule
        if cfg.cache_features:
            model = factory(cfg.model, build_backbone=False, feat_dim=feat_dim)
        else:
            model = factory(cfg.model, build_backbone=True)
        if cfg.model.feature_standardize and resume_ckpt is None:
            self._set_feature_statistics(model)  # before the EMA copy; a resume loads them
        self.model = model.to(self.device)
        self.optimizer = build_optimizer(self.model, cfg)
        o = cfg.optim
        self.scheduler = build_scheduler(self.optimizer, o.warmup_steps, o.total_steps,
                                         o.min_lr_ratio)
        self.amp_dtype, self.precision = resolve_amp(o.amp, self.device)
        if self.amp_dtype is torch.bfloat16 and self.device.type == "cpu" and \
                self.dist.is_main and not cpu_has_native_bf16():
            warnings.warn("optim.amp='bf16' on a CPU without native bf16 support (AVX512-BF16 /"
                          " AMX): training will be slower than in float32; pass --set "
                          "optim.amp=auto (or none)", stacklevel=2)
        self.scaler = torch.amp.GradScaler("cuda") if self.amp_dtype == torch.float16 else None
        self.ema = None
        if o.ema_decay is not None:
            from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn

            self.ema = AveragedModel(self.model, multi_avg_fn=get_ema_multi_avg_fn(o.ema_decay),
                                     use_buffers=True)
        self.loss_module: nn.Module = _LossModule(self.model)
        if self.dist.distributed and torch.distributed.is_initialized():
            from torch.nn.parallel import DistributedDataParallel as DDP

            ids = [self.device.index] if self.device.type == "cuda" else None
            self.loss_module = DDP(self.loss_module, device_ids=ids,
                                   find_unused_parameters=cfg.ddp_find_unused)

        self.sampler = VariableNBatchSampler(
            len(self.dataset), tuple(cfg.data.n_range), cfg.data.images_per_batch,
            seed=cfg.seed, rank=self.dist.rank, world_size=self.dist.world_size,
        )
        if len(self.sampler) == 0:
            raise ValueError(
                f"the dataset under {cfg.data.root!r} has {len(self.dataset)} sequences: too few "
                f"for one batch of images_per_batch={cfg.data.images_per_batch} per process "
                f"with n_range={cfg.data.n_range} on {self.dist.world_size} process(es)"
            )
        self.flow_gen = torch.Generator(device=self.device)
        self.flow_gen.manual_seed(flow_generator_seed(cfg.seed, self.dist.rank))
        self.step = 0
        self.epoch = 0
        self.batch_in_epoch = 0
        self._stop: int | None = None
        if resume_ckpt is not None:
            self._restore(resume_ckpt)
        self.logger = MetricLogger(self.out_dir, enabled=self.dist.is_main,
                                   tensorboard=cfg.tensorboard,
                                   resume_step=self.step if resume else None)
        if self.dist.is_main:
            save_config(cfg, self.out_dir / "config.json")

    # ------------------------------------------------------------------ setup helpers
    def _set_feature_statistics(self, model: nn.Module) -> None:
        """The standardisation statistics: those of the training dataset's feature cache or,
        with trainable backbone blocks (images, no cached dataset), those of the feature cache
        of the initial frozen backbone at ``feature_cache_dir`` (opened, or built once if
        missing), so the features are standardised exactly as a frozen-backbone run on that
        cache does at step 0; the blocks then learn on features standardised with them."""
        cache = getattr(self.dataset, "cache", None)
        if cache is None and self.cfg.model.backbone_trainable_blocks:
            cache = self._frozen_cache(self.dataset)[0]
        if cache is None or not hasattr(cache, "statistics"):
            raise ValueError("model.feature_standardize needs a dataset with a feature cache "
                             "(CachedFeatureDataset)")
        mean, std = cache.statistics()
        set_feature_statistics(model, mean, std)

    def _frozen_cache(self, base: Any) -> tuple[FeatureCache, nn.Module]:
        """The feature cache of the frozen backbone of ``cfg.model`` over ``base`` (built on
        rank 0 if missing) and that backbone."""
        m = self.cfg.model
        path = Path(self.cfg.feature_cache_dir or self.out_dir / "feature_cache")
        backbone = build_backbone(m.backbone, weights=m.backbone_weights, frozen=True,
                                  **m.backbone_kwargs())
        if self.dist.is_main:
            cache = build_feature_cache(base, backbone, path, device=self.device,
                                        progress=self.cfg.progress)
        barrier()
        if not self.dist.is_main:
            cache = FeatureCache.open(path, backbone=backbone)
        self._check_mirrored(cache)
        return cache, backbone

    def _check_mirrored(self, cache: FeatureCache) -> None:
        """A cache holds mirrored crops exactly when ``data.mirror`` is on: without them a
        mirror run would fail at its first mirrored item, and with them a plain run would
        standardise its features with statistics over mirrored frames too."""
        mirrored = any(k.endswith(MIRROR_SUFFIX) for k in cache.index)
        on = self.cfg.data.mirror > 0
        if on and not mirrored:
            raise ValueError(
                f"data.mirror={self.cfg.data.mirror} but the feature cache {cache.path} has no "
                f"mirrored frames (no '...{MIRROR_SUFFIX}' keys): it was built without "
                "mirroring; give a new feature_cache_dir")
        if mirrored and not on:
            raise ValueError(
                f"the feature cache {cache.path} holds mirrored frames (built with data.mirror "
                "> 0), and its standardisation statistics cover them: give data.mirror as it "
                "was built, or a feature_cache_dir built without mirroring")

    def _cached(self, base: Any) -> tuple[Any, int]:
        cache, backbone = self._frozen_cache(base)
        return CachedFeatureDataset(base, cache), int(backbone.feat_dim)

    def _state(self) -> dict[str, Any]:
        return {
            "step": self.step,
            "data": {"epoch": self.epoch, "batch_in_epoch": self.batch_in_epoch},
            "model": self.model.state_dict(),
            "ema": self.ema.state_dict() if self.ema is not None else None,
            "optimizer": self.optimizer.state_dict(),
            "scheduler": self.scheduler.state_dict(),
            "scaler": self.scaler.state_dict() if self.scaler is not None else None,
            "rng": capture_rng(self.flow_gen),
            "world_size": self.dist.world_size,
        }

    def _restore(self, ckpt: dict) -> None:
        path = self.ckpt_path
        load_state_strict(self.model, ckpt["model"], path, "model")
        if self.ema is not None:
            if ckpt.get("ema") is None:
                raise ValueError(f"checkpoint {path} has no EMA weights but optim.ema_decay is set")
            load_state_strict(self.ema, ckpt["ema"], path, "EMA")
        try:
            self.optimizer.load_state_dict(ckpt["optimizer"])
            self.scheduler.load_state_dict(ckpt["scheduler"])
            # the config's schedule wins (e.g. a longer --steps on resume)
            o = self.cfg.optim
            fresh = build_scheduler(torch.optim.SGD([torch.zeros(1)], lr=o.lr), o.warmup_steps,
                                    o.total_steps, o.min_lr_ratio).lr_lambdas[0]
            self.scheduler.lr_lambdas = [fresh for _ in self.optimizer.param_groups]
            peaks = [o.lr * g.get("lr_scale", 1.0) for g in self.optimizer.param_groups]
            self.scheduler.base_lrs = peaks
            for g, peak in zip(self.optimizer.param_groups, peaks, strict=True):
                g["initial_lr"] = peak
                g["lr"] = peak * fresh(self.scheduler.last_epoch)
            if self.scaler is not None and ckpt.get("scaler"):
                self.scaler.load_state_dict(ckpt["scaler"])
        except (ValueError, KeyError, RuntimeError) as e:
            raise ValueError(f"checkpoint {path}: optimiser/scheduler state does not fit: {e}") \
                from e
        ws = ckpt.get("world_size", 1)
        if ws != self.dist.world_size:
            raise ValueError(f"checkpoint {path} was written by {ws} process(es); resuming on "
                             f"{self.dist.world_size} would change the data order")
        self.step = int(ckpt["step"])
        self.epoch = int(ckpt["data"]["epoch"])
        self.batch_in_epoch = int(ckpt["data"]["batch_in_epoch"])
        restore_rng(ckpt["rng"], self.flow_gen)

    @property
    def stop_signal(self) -> int | None:
        """The signal a stop was requested with (:meth:`request_stop`), else None."""
        return self._stop

    def request_stop(self, signum: int) -> None:
        """Ask :meth:`fit` to stop after the current step, writing the checkpoint."""
        self._stop = int(signum)

    def _stop_requested(self) -> bool:
        flag = torch.tensor([0.0 if self._stop is None else float(self._stop)],
                            device=self.device)
        if self.dist.distributed and torch.distributed.is_initialized():
            torch.distributed.all_reduce(flag, op=torch.distributed.ReduceOp.MAX)
        if flag.item() > 0 and self._stop is None:
            self._stop = int(flag.item())
        return flag.item() > 0

    def save(self) -> Path:
        """Write the checkpoint (rank 0 only; atomic)."""
        if self.dist.is_main:
            save_checkpoint(self.ckpt_path, self._state(), self.cfg)
        barrier()
        return self.ckpt_path

    # ------------------------------------------------------------------ loop
    def _epoch_loader(self, start: int) -> tuple[DataLoader | None, int]:
        self.sampler.set_epoch(self.epoch)
        if hasattr(self.dataset, "set_epoch"):
            self.dataset.set_epoch(self.epoch)
        batches = list(self.sampler)
        if start >= len(batches):
            return None, len(batches)
        gen = torch.Generator()
        gen.manual_seed(self.cfg.seed)  # keeps DataLoader's base-seed draw off the global RNG
        loader = DataLoader(
            self.dataset, batch_sampler=batches[start:], collate_fn=collate_poses,
            num_workers=self.cfg.data.num_workers, generator=gen,
            pin_memory=self.device.type == "cuda",
        )
        return loader, len(batches)

    def _autocast(self) -> contextlib.AbstractContextManager:
        return autocast_context(self.device, self.amp_dtype)

    def _check_finite(self, loss: torch.Tensor, batch: dict) -> None:
        bad = torch.tensor([0.0 if torch.isfinite(loss.detach()).all() else 1.0],
                           device=self.device)
        bad = all_reduce_mean(bad)
        if float(bad) > 0:
            seqs = [f"{c}/{s}" for c, s in zip(batch.get("category", []),
                                                batch.get("sequence", []))]
            where = f"rank {self.dist.rank}: " if self.dist.distributed else ""
            last = (f"the last good checkpoint {self.ckpt_path} (step "
                    f"{self._last_ckpt_step}) is untouched" if self._last_ckpt_step is not None
                    else "no checkpoint was written")
            raise NonFiniteLossError(
                f"non-finite loss ({float(loss.detach())}) at step {self.step + 1} "
                f"({where}batch of sequences {seqs}, epoch {self.epoch}, batch "
                f"{self.batch_in_epoch} of the epoch); {last}"
            )

    def forward_backward(self, batch: dict, loss_scale: float = 1.0
                         ) -> tuple[torch.Tensor, dict[str, float]]:
        """Loss of ``batch`` (checked finite on every rank) and its backward pass; gradients
        accumulate into ``.grad`` (DDP averages them over ranks)."""
        batch = _to_device(batch, self.device)
        self.model.train()
        with self._autocast():
            try:
                loss, parts = self.loss_module(batch, self.flow_gen)
            except FloatingPointError as e:
                loss, parts = torch.tensor(float("nan"), device=self.device), {"error": str(e)}
        self._check_finite(loss, batch)
        scaled = loss * loss_scale if loss_scale != 1.0 else loss
        if self.scaler is not None:
            self.scaler.scale(scaled).backward()
        else:
            scaled.backward()
        return loss.detach(), dict(parts)

    def optimizer_step(self) -> tuple[float, float]:
        """Clip, step the optimiser, the schedule and the EMA, zero the gradients; returns
        ``(grad_norm, lr used)``."""
        if self.scaler is not None:
            self.scaler.unscale_(self.optimizer)
        params = [p for g in self.optimizer.param_groups for p in g["params"]]
        clip = self.cfg.optim.grad_clip
        gnorm = torch.nn.utils.clip_grad_norm_(params, clip if clip is not None else math.inf)
        lr = float(self.optimizer.param_groups[0]["lr"])
        if self.scaler is not None:
            self.scaler.step(self.optimizer)
            self.scaler.update()
        else:
            self.optimizer.step()
        self.scheduler.step()
        if self.ema is not None:
            self.ema.update_parameters(self.model)
        self.optimizer.zero_grad(set_to_none=True)
        return float(gnorm), lr

    def train_step(self, batch: dict) -> tuple[float, dict[str, float], float, float]:
        """One optimiser step; returns ``(loss, parts, grad_norm, lr)``."""
        self.optimizer.zero_grad(set_to_none=True)
        loss, parts = self.forward_backward(batch)
        gnorm, lr = self.optimizer_step()
        return float(loss), parts, gnorm, lr

    def fit(self, stop_at: int | None = None) -> TrainResult:
        """Train up to ``optim.total_steps``; checkpoint every ``ckpt_every`` steps and at the
        end. ``stop_at`` stops after that step *without* a final checkpoint (simulates a killed
        run; used by tests)."""
        cfg = self.cfg
        total = cfg.optim.total_steps
        limit = total if stop_at is None else min(total, int(stop_at))
        self._last_ckpt_step = self.step if self.ckpt_path.is_file() else None
        bar = None
        if self.dist.is_main and cfg.progress and self.step < limit:
            from tqdm import tqdm

            bar = tqdm(total=limit, initial=self.step, desc="train", unit="step",
                       dynamic_ncols=True)
        last_loss = float("nan")
        t0, n_items, n_images = time.perf_counter(), 0, 0
        try:
            while self.step < limit:
                loader, n_batches = self._epoch_loader(self.batch_in_epoch)
                if loader is None:
                    self.epoch += 1
                    self.batch_in_epoch = 0
                    continue
                for batch in loader:
                    b, img = _batch_size(batch)
                    loss, parts, gnorm, lr = self.train_step(batch)
                    self.step += 1
                    self.batch_in_epoch += 1
                    n_items += b * self.dist.world_size
                    n_images += img * self.dist.world_size
                    last_loss = loss
                    if self.step % cfg.log_every == 0 or self.step == limit:
                        lt = torch.tensor([loss], device=self.device)
                        loss_mean = float(all_reduce_mean(lt))
                        dt = max(time.perf_counter() - t0, 1e-9)
                        row = {"step": self.step, "epoch": self.epoch,
                               "lr": lr, "loss": loss_mean,
                               **{k: v for k, v in parts.items() if isinstance(v, float)},
                               "grad_norm": gnorm, "samples_per_s": n_items / dt,
                               "images_per_s": n_images / dt}
                        self.logger.log(row)
                        t0, n_items, n_images = time.perf_counter(), 0, 0
                    if bar is not None:
                        bar.update(1)
                        bar.set_postfix(loss=f"{loss:.4f}")
                    stop = self._stop_requested()
                    if self.step % cfg.ckpt_every == 0 or self.step == total or stop:
                        self.save()
                        self._last_ckpt_step = self.step
                    if self.step >= limit or stop:
                        break
                else:
                    self.epoch += 1
                    self.batch_in_epoch = 0
                if self._stop is not None:
                    break
        finally:
            if bar is not None:
                bar.close()
            self.logger.close()
        ckpt = self.ckpt_path if self.ckpt_path.is_file() else None
        return TrainResult(step=self.step, checkpoint=ckpt, metrics=self.logger.path,
                           last_loss=last_loss, stopped=self._stop)


def train(cfg: TrainConfig, resume: bool = False, **kwargs: Any) -> TrainResult:
    """Build a :class:`Trainer` and run it to ``optim.total_steps``."""
    return Trainer(cfg, resume=resume, **kwargs).fit()
