"""The matcher interface: local features of one image, matches of one image pair.

Every matcher returns keypoints in **full-resolution pixels of the input image** (EXIF
orientation applied) in the project's pixel convention: the top-left image corner is (0, 0)
and the centre of pixel ``(row, col)`` is ``(col + 0.5, row + 0.5)`` -- COLMAP's convention
too, so keypoints go into a COLMAP database unchanged. Whatever size a network sees inside
``extract`` is the matcher's business.

Optional third-party packages are imported by :func:`require`, which names the extra to
install when one is missing.
"""

from __future__ import annotations

import importlib
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from quacamfm.extras import MissingExtraError

__all__ = ["Features", "Matches", "Matcher", "require", "MatcherUnavailable"]


class MatcherUnavailable(MissingExtraError, ImportError):
    """An optional package a matcher needs is not installed (the message says what to run; a
    :class:`~quacamfm.extras.MissingExtraError`, so the command line reports it in one line)."""


def require(module: str, extra: str = "matching", package: str | None = None) -> Any:
    """Import ``module`` or raise :class:`MatcherUnavailable` naming
    ``pip install "quacamfm[<extra>]"`` (and the PyPI package that provides ``module``)."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        pkg = package or module
        raise MatcherUnavailable(
            f"this matcher needs the Python package {pkg!r} (module {module!r}), which is not "
            f'installed: pip install "quacamfm[{extra}]" (or pip install {pkg}) [{exc}]'
        ) from exc


@dataclass
class Features:
    """Local features of one image.

    Attributes:
        keypoints: ``(M, 2)`` float64 (x, y), full-resolution pixels, centre convention above.
        descriptors: ``(M, D)`` array or tensor, matcher specific.
        scores: ``(M,)`` float32 detection scores (1 where the detector has none).
        image_hw: ``(H, W)`` of the full-resolution image.
        extra: matcher-specific data (e.g. what the network saw).
    """

    keypoints: np.ndarray
    descriptors: Any
    scores: np.ndarray
    image_hw: tuple[int, int]
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        k = np.asarray(self.keypoints, dtype=np.float64).reshape(-1, 2)
        self.keypoints = k
        self.scores = np.asarray(self.scores, dtype=np.float32).reshape(-1)
        if len(self.scores) != len(k) or len(self.descriptors) != len(k):
            raise ValueError(f"Features: {len(k)} keypoints but {len(self.scores)} scores and "
                             f"{len(self.descriptors)} descriptors")

    def __len__(self) -> int:
        return int(self.keypoints.shape[0])


@dataclass
class Matches:
    """Matches between image i and image j: ``keypoints_i[idx_i[k]] <-> keypoints_j[idx_j[k]]``.

    Attributes:
        idx_i, idx_j: ``(K,)`` int64 keypoint indices (each keypoint used at most once).
        scores: ``(K,)`` float32 match confidences in [0, 1] (1 where the matcher has none).
    """

    idx_i: np.ndarray
    idx_j: np.ndarray
    scores: np.ndarray

    def __post_init__(self) -> None:
        self.idx_i = np.asarray(self.idx_i, dtype=np.int64).reshape(-1)
        self.idx_j = np.asarray(self.idx_j, dtype=np.int64).reshape(-1)
        self.scores = np.asarray(self.scores, dtype=np.float32).reshape(-1)
        if not len(self.idx_i) == len(self.idx_j) == len(self.scores):
            raise ValueError(f"Matches: lengths differ ({len(self.idx_i)}, {len(self.idx_j)}, "
                             f"{len(self.scores)})")

    def __len__(self) -> int:
        return int(self.idx_i.shape[0])

    @classmethod
    def empty(cls) -> Matches:
        z = np.zeros(0, dtype=np.int64)
        return cls(z, z, np.zeros(0, dtype=np.float32))

    def as_array(self) -> np.ndarray:
        """``(K, 2)`` uint32 ``[idx_i, idx_j]`` (COLMAP's match layout)."""
        return np.stack([self.idx_i, self.idx_j], axis=1).astype(np.uint32)


class Matcher:
    """Base class: subclasses set ``name`` and implement :meth:`extract` and :meth:`match`.

    ``extract(image)`` takes a file path or an array (``(H, W[, 3])`` uint8 or ``(3, H, W)``
    float in [0, 1]); ``match(f_i, f_j)`` pairs the features of two images.
    """

    name: str = "matcher"

    def extract(self, image: Any) -> Features:
        raise NotImplementedError

    def match(self, f_i: Features, f_j: Features) -> Matches:
        raise NotImplementedError

    def extract_all(self, images: Sequence[Any]) -> list[Features]:
        """:meth:`extract` on every image, in order."""
        return [self.extract(im) for im in images]

    def match_pairs(self, features: Sequence[Features], pairs: Sequence[tuple[int, int]]
                    ) -> dict[tuple[int, int], Matches]:
        """:meth:`match` on each pair ``(i, j)``, ``i < j``; keys are the pairs."""
        out = {}
        for i, j in pairs:
            i, j = int(i), int(j)
            if not 0 <= i < j < len(features):
                raise ValueError(f"pair ({i}, {j}) is not i < j < {len(features)}")
            if len(features[i]) == 0 or len(features[j]) == 0:
                out[(i, j)] = Matches.empty()
                continue
            out[(i, j)] = self.match(features[i], features[j])
        return out

    def describe(self) -> dict[str, Any]:
        """JSON-able settings of this matcher (for result files)."""
        return {"name": self.name}
