"""Why three real photos are hard: the pairs of the N = 3 draws of ``real_photos_sfm.py``.

For every pair of the five N = 3 draws of the apple and fox sets (the same draws as the table):
the true relative rotation, the matches and verified inliers of a matcher, COLMAP's
configuration, and the relative-rotation error of ``quacamfm.sfm.reconstruct`` without a prior
(focal length unknown, as in the table), or ``-`` where it does not pose both cameras. A pair
that does not verify can only be posed through the flow's prior, which is near chance on real
photos (issue 17).

    OMP_WAIT_POLICY=PASSIVE PYTHONPATH=src python benchmarks/real_photos_n3_pairs.py \
        --out docs/real_photos_n3_pairs.md [--matchers xfeat,sift]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from real_photos_sfm import draw_indices, load_set, subset_item  # noqa: E402

from quacamfm.matching import build_matcher  # noqa: E402
from quacamfm.sfm import reconstruct  # noqa: E402
from quacamfm.utils import atomic_write_text  # noqa: E402

PAIRS = [(0, 1), (0, 2), (1, 2)]


def angle_deg(M: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(M) - 1.0) / 2.0, -1.0, 1.0))))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--matchers", default="xfeat,sift")
    ap.add_argument("--draws", type=int, default=5)
    a = ap.parse_args(argv)
    matchers = a.matchers.split(",")
    head = "| set | draw | pair | true angle | " + " | ".join(
        f"{m}: matches / inliers / config / error" for m in matchers) + " |"
    lines = [f"# The pairs of the N = 3 draws (`{' '.join(sys.argv)}`)", "", head,
             "|---|---:|---|---:|" + "---|" * len(matchers)]
    summary = {}
    built = {mname: build_matcher(mname) for mname in matchers}  # networks load weights once
    for name in ("apple", "fox"):
        s = load_set(name, 224)
        for d in range(a.draws):
            sub = subset_item(s["item"], draw_indices(name, s["n"], 3, d))
            R = sub["R_cam_from_world"].double().numpy()
            cells = {p: [] for p in PAIRS}
            for mname in matchers:
                m = built[mname]
                feats = m.extract_all(sub["paths"])
                matches = m.match_pairs(feats, PAIRS)
                res = reconstruct(sub["paths"], features=feats, matches=matches)
                geo = {(p["i"], p["j"]): p for p in res.info["pairs"]}
                Re = res.R_cam_from_world
                for i, j in PAIRS:
                    g = geo.get((i, j))
                    err = (angle_deg((Re[j] @ Re[i].T) @ (R[j] @ R[i].T).T)
                           if res.valid[i] and res.valid[j] else None)
                    cells[(i, j)].append(
                        f"{len(matches.get((i, j), ()))} / {g['inliers'] if g else 0} / "
                        f"{g['config'] if g else '-'} / "
                        f"{'-' if err is None else f'{err:.1f}'}")
                    key = (name, mname)
                    ok = err is not None and err < 15.0
                    summary.setdefault(key, [0, 0])
                    summary[key][0] += int(ok)
                    summary[key][1] += 1
            for i, j in PAIRS:
                true = angle_deg(R[j] @ R[i].T)
                lines.append(f"| {name} | {d} | {i}-{j} | {true:.0f} | "
                             + " | ".join(cells[(i, j)]) + " |")
            print(lines[-3:], flush=True)
    lines += ["", "Pairs with a relative-rotation error under 15 degrees from geometry alone "
              "(no prior):", ""]
    for (name, mname), (ok, n) in sorted(summary.items()):
        lines.append(f"- {name}, {mname}: {ok} of {n}")
    atomic_write_text(Path(a.out), "\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
