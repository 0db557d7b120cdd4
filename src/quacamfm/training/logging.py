"""Metric logging of a run: a CSV file (always) and TensorBoard (when it imports)."""

from __future__ import annotations

import csv
import os
import warnings
from pathlib import Path
from typing import Any

from quacamfm.extras import MissingExtraError, require
from quacamfm.utils import atomic_path

__all__ = ["MetricLogger"]


class MetricLogger:
    """Append rows ``{step, lr, loss, <parts>, samples_per_s, ...}`` to ``<run>/metrics.csv``.

    The columns are fixed by the first row written (later unknown keys are dropped, missing
    ones left empty). On resume (``resume_step`` given) rows with ``step > resume_step`` are
    removed first, so the file matches an uninterrupted run. ``enabled=False`` (ranks > 0)
    writes nothing.
    """

    def __init__(
        self,
        run_dir: str | os.PathLike,
        enabled: bool = True,
        tensorboard: bool = True,
        resume_step: int | None = None,
    ) -> None:
        self.path = Path(run_dir) / "metrics.csv"
        self.enabled = enabled
        self.columns: list[str] | None = None
        self._tb = None
        if not enabled:
            return
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if self.path.exists():
            if resume_step is None:
                self.path.unlink()
            else:
                self._truncate(resume_step)
        if tensorboard:
            try:  # optional: without it, a one-line notice saying how to get it
                require("tensorboard", "tensorboard", "TensorBoard logging (tensorboard=True)")
                from torch.utils.tensorboard import SummaryWriter
            except MissingExtraError as exc:
                warnings.warn(f"{exc}; metrics still go to {self.path}", stacklevel=2)
            except Exception:  # noqa: BLE001 - a broken install must not stop training
                pass
            else:
                self._tb = SummaryWriter(str(Path(run_dir) / "tb"))

    def _truncate(self, resume_step: int) -> None:
        with open(self.path, newline="") as f:
            rows = list(csv.DictReader(f))
            f.seek(0)
            header = next(csv.reader(f), None)
        if not header:
            self.path.unlink()
            return
        self.columns = header
        kept = [r for r in rows if r.get("step") and int(r["step"]) <= resume_step]
        with atomic_path(self.path) as tmp, open(tmp, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=header)
            w.writeheader()
            w.writerows(kept)

    def log(self, row: dict[str, Any]) -> None:
        if not self.enabled:
            return
        new = self.columns is None
        if new:
            self.columns = list(row.keys())
        with open(self.path, "a", newline="") as f:
            w = csv.DictWriter(f, fieldnames=self.columns, extrasaction="ignore")
            if new:
                w.writeheader()
            w.writerow(row)
        if self._tb is not None:
            step = int(row["step"])
            for k, v in row.items():
                if k != "step" and isinstance(v, (int, float)):
                    self._tb.add_scalar(k, v, step)

    def close(self) -> None:
        if self._tb is not None:
            self._tb.close()
            self._tb = None
