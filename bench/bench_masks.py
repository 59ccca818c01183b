"""Semantic maps on rendered captures with the GT hand as the hand fit, and with it perturbed per frame by
2° about the wrist and 3 mm (as a tracked hand is off): IoUs and seconds per frame.

    python bench/bench_masks.py [capture_root] [ids ...]   (default root data/realism/own, every capture in it)
"""

import json
import sys
import tempfile
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from hhor.frames import extract_frames
from hhor.masks.io import ground_truth_hand, make_masks

root = Path(sys.argv[1] if len(sys.argv) > 1 else "data/realism/own")
ids = sys.argv[2:] or sorted(p.name for p in root.iterdir() if (p / "gt" / "semantic.npz").is_file())
print(f"{'object':28s} {'hand prior':>10s} {'fg IoU':>7s} {'hand':>6s} {'object':>7s} {'s/frame':>8s}")
rows = {"GT": [], "perturbed": []}
with tempfile.TemporaryDirectory() as tmp:
    for obj in ids:
        frames = Path(tmp) / obj / "frames"
        meta = extract_frames(root / obj, frames)
        fit = ground_truth_hand(root / obj, meta["source_indices"])
        rng = np.random.default_rng(0)
        turn = Rotation.from_rotvec(rng.normal(0, np.deg2rad(2), (len(fit["R"]), 3))).as_matrix()
        off = {**fit, "R": turn @ fit["R"], "T": fit["T"] + rng.normal(0, 0.003, fit["T"].shape)}
        for prior, hand in [("GT", fit), ("perturbed", off)]:
            np.savez(Path(tmp) / obj / "fit.npz", **hand)
            info = make_masks(frames, Path(tmp) / obj / "masks", fit_path=Path(tmp) / obj / "fit.npz", capture_dir=root / obj)
            m = json.loads((Path(tmp) / obj / "masks" / "metrics.json").read_text())
            rows[prior].append([m["foreground"], m["hand"], m["object"], info["seconds_per_frame"]])
            print(f"{obj:28s} {prior:>10s} {m['foreground']:7.3f} {m['hand']:6.3f} {m['object']:7.3f} {info['seconds_per_frame']:8.2f}", flush=True)
for prior, r in rows.items():
    print(f"{'mean':28s} {prior:>10s} " + " ".join(f"{v:{w}.3f}" for v, w in zip(np.mean(r, axis=0), (7, 6, 7, 8))))
