"""One lever pooled over training seeds, subset by subset, on the real photo sets.

    python benchmarks/generalisation_pooled.py A,ASEED1 B,BSEED1 [--root out/gen_x20] \
        [--sets apple,fox]

Each of ``A,...`` and ``B,...`` is a group of run folders under ``--root`` (labels, one per
training seed, each with ``<set>_seed<k>/metrics.json`` as ``generalisation.py --draws`` writes
them). For every random subset seed all runs share, the group's RRA@15 (first hypothesis,
PoseDiffusion protocol) is the mean over its runs; then, per set: mean over the subsets of
group A / group B, subsets where A is higher / lower, and the exact sign-flip p of the paired
differences (``generalisation_paired.sign_flip_p``). The subsets overlap, so p is a guide.
"""
import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from generalisation_paired import _subset_rra, sign_flip_p  # noqa: E402


def pooled(runs: list[dict], seeds: list[int]) -> np.ndarray:
    """``(S,)`` the mean over ``runs`` (``_subset_rra`` of each) of each subset's RRA@15, for
    the subset ``seeds``."""
    return np.array([[r[k][0] for k in seeds] for r in runs]).mean(0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("a", help="comma-separated labels of group A")
    ap.add_argument("b", help="comma-separated labels of group B")
    ap.add_argument("--root", type=Path, default=Path("out/gen_x20"))
    ap.add_argument("--sets", default="apple,fox")
    args = ap.parse_args()
    groups = [args.a.split(","), args.b.split(",")]
    for name in args.sets.split(","):
        runs = [[_subset_rra(args.root / label, name) for label in g] for g in groups]
        seeds = sorted(set.intersection(*[set(r) for r in runs[0] + runs[1]]))
        if not seeds:
            raise SystemExit(f"no {name} subset seed is shared by {groups[0] + groups[1]} "
                             f"under {args.root}")
        a, b = (pooled(r, seeds) for r in runs)
        print(f"{name}: {'+'.join(groups[0])} / {'+'.join(groups[1])}, {len(seeds)} subsets: "
              f"{a.mean():.1f} / {b.mean():.1f}, A higher on {(a > b).sum()}, lower on "
              f"{(a < b).sum()}, sign-flip p {sign_flip_p(a - b):.2g}")


if __name__ == "__main__":
    main()
