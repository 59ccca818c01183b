"""Semantic maps on rendered captures: IoUs and seconds per frame with three hand priors.

- ``GT``: the true hand as the hand fit;
- ``perturbed``: the true hand turned per frame by 2° about the wrist and moved by 3 mm;
- ``tracked`` (with ``--tracked DIR``): the hand fit of ``bench/bench_hand_fit.py`` in ``DIR/<id>/hand/fit.npz``
  (MediaPipe plus the feature bundle adjustment), scored over the frames it was tracked in (the ones NeuS uses).

    python bench/bench_masks.py [--root data/realism/own] [--tracked results/bench_hand/own] [ids ...]
"""

import argparse
import tempfile
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from hhor.frames import extract_frames
from hhor.eval.masks import score_masks
from hhor.masks.io import ground_truth_hand, make_masks

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("ids", nargs="*", help="capture ids (default: every capture in --root with gt/semantic.npz)")
parser.add_argument("--root", type=Path, default=Path("data/realism/own"))
parser.add_argument("--tracked", type=Path, help="bench_hand_fit work directory of the same captures")
args = parser.parse_args()
ids = args.ids or sorted(p.name for p in args.root.iterdir() if (p / "gt" / "semantic.npz").is_file())
print(f"{'object':28s} {'hand prior':>10s} {'fg IoU':>7s} {'hand':>6s} {'object':>7s} {'s/frame':>8s}")
rows = {}
with tempfile.TemporaryDirectory() as tmp:
    for obj in ids:
        work = Path(tmp) / obj
        meta = extract_frames(args.root / obj, work / "frames")
        fit = ground_truth_hand(args.root / obj, meta["source_indices"])
        rng = np.random.default_rng(0)
        turn = Rotation.from_rotvec(rng.normal(0, np.deg2rad(2), (len(fit["R"]), 3))).as_matrix()
        off = {**fit, "R": turn @ fit["R"], "T": fit["T"] + rng.normal(0, 0.003, fit["T"].shape)}
        np.savez(work / "gt_fit.npz", **fit)
        np.savez(work / "perturbed_fit.npz", **off)
        priors = {"GT": work / "gt_fit.npz", "perturbed": work / "perturbed_fit.npz"}
        if args.tracked is not None:
            priors["tracked"] = args.tracked / obj / "hand" / "fit.npz"
        for prior, fit_path in priors.items():
            info = make_masks(work / "frames", work / prior, fit_path=fit_path)
            m = score_masks(work / prior, work / "frames", args.root / obj / "gt" / "semantic.npz", fit_path)
            m = m["observed"] if prior == "tracked" else m
            rows.setdefault(prior, []).append([m["foreground"], m["hand"], m["object"], info["seconds_per_frame"]])
            print(f"{obj:28s} {prior:>10s} {m['foreground']:7.3f} {m['hand']:6.3f} {m['object']:7.3f} {info['seconds_per_frame']:8.2f}", flush=True)
for prior, r in rows.items():
    print(f"{'mean':28s} {prior:>10s} " + " ".join(f"{v:{w}.3f}" for v, w in zip(np.mean(r, axis=0), (7, 6, 7, 8))))
