"""Which image pairs to match.

* ``N <= exhaustive_max``: all ``N (N - 1) / 2`` pairs.
* Larger ``N``: a pair's *retrieval score* is the number of mutual nearest neighbours between
  the two images' strongest ``retrieval_keypoints`` descriptors with cosine similarity above
  ``retrieval_min_cos`` -- a cheap global similarity built from the matcher's own descriptors
  (a few milliseconds a pair, against about a second for a learned matcher on this CPU). Each
  image keeps its ``neighbours`` best-scoring partners, plus the maximum spanning tree of the
  scores so the pair graph is connected.
* With prior poses (``R_cam_from_world`` of the flow), each image also gets its
  ``prior_neighbours`` partners with the smallest angle between viewing directions (the prior
  can be wrong, so it adds pairs but never removes retrieval pairs).

Pairs are ``(i, j)`` with ``i < j``, sorted.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from .base import Features

__all__ = ["all_pairs", "retrieval_scores", "select_pairs"]


def all_pairs(n: int) -> list[tuple[int, int]]:
    """Every pair ``i < j < n``."""
    return [(i, j) for i in range(n) for j in range(i + 1, n)]


def _strongest(f: Features, k: int) -> torch.Tensor:
    d = torch.as_tensor(np.asarray(f.descriptors) if not isinstance(f.descriptors, torch.Tensor)
                        else f.descriptors).float()
    if len(d) > k:
        d = d[torch.from_numpy(np.argsort(-f.scores, kind="stable")[:k].copy())]
    return d / d.norm(dim=1, keepdim=True).clamp_min(1e-12)


def retrieval_scores(features: Sequence[Features], retrieval_keypoints: int = 1024,
                     retrieval_min_cos: float = 0.8) -> np.ndarray:
    """``(N, N)`` symmetric counts of mutual nearest neighbours (zero diagonal)."""
    descs = [_strongest(f, retrieval_keypoints) for f in features]
    n = len(descs)
    out = np.zeros((n, n))
    for i in range(n):
        for j in range(i + 1, n):
            a, b = descs[i], descs[j]
            if len(a) == 0 or len(b) == 0:
                continue
            sim = a @ b.T
            best_j = sim.argmax(1)
            best_i = sim.argmax(0)
            rows = torch.arange(len(a))
            mutual = (best_i[best_j] == rows) & (sim[rows, best_j] > retrieval_min_cos)
            out[i, j] = out[j, i] = float(mutual.sum())
    return out


def _max_spanning_tree(score: np.ndarray) -> list[tuple[int, int]]:
    n = len(score)
    inside = {0}
    edges = []
    while len(inside) < n:
        best, pair = -1.0, None
        for i in inside:
            for j in range(n):
                if j not in inside and score[i, j] > best:
                    best, pair = score[i, j], (min(i, j), max(i, j))
        edges.append(pair)
        inside.add(pair[0] if pair[1] in inside else pair[1])
    return edges


def select_pairs(
    features: Sequence[Features],
    prior_R_cam_from_world: np.ndarray | None = None,
    exhaustive_max: int = 12,
    neighbours: int = 6,
    prior_neighbours: int = 2,
    retrieval_keypoints: int = 1024,
    retrieval_min_cos: float = 0.8,
) -> list[tuple[int, int]]:
    """Pairs to match (see the module docstring).

    Args:
        features: the N images' features.
        prior_R_cam_from_world: optional ``(N, 3, 3)`` prior rotations.
        exhaustive_max: all pairs up to this many images.
        neighbours: retrieval partners per image beyond ``exhaustive_max``.
        prior_neighbours: prior partners per image (closest viewing directions).
    """
    n = len(features)
    if n <= exhaustive_max or neighbours >= n - 1:
        return all_pairs(n)
    score = retrieval_scores(features, retrieval_keypoints, retrieval_min_cos)
    chosen = set(_max_spanning_tree(score))
    for i in range(n):
        order = [j for j in np.argsort(-score[i], kind="stable") if j != i]
        chosen.update((min(i, j), max(i, j)) for j in order[:neighbours])
    if prior_R_cam_from_world is not None and prior_neighbours > 0:
        R = np.asarray(prior_R_cam_from_world, dtype=np.float64).reshape(n, 3, 3)
        axis = R[:, 2, :]  # viewing direction in world coordinates (third row of R)
        cos = axis @ axis.T
        for i in range(n):
            order = [j for j in np.argsort(-cos[i], kind="stable") if j != i]
            chosen.update((min(i, j), max(i, j)) for j in order[:prior_neighbours])
    return sorted((int(i), int(j)) for i, j in chosen)
