"""Realism check of synthetic captures: does MediaPipe's hand detector find the rendered hand?

Renders (or reuses) captures and runs the MediaPipe hand-landmark model on every 5th frame of each video;
prints a table of detection rate and median keypoint error (px) of the detections against the rendered truth.

    python bench/realism_check.py orange cat david --out data/realism [--hand-mesh webxr]
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import numpy as np

from hhor.capture.synthesize import synthesize_capture
from hhor.config import SynthesizeConfig
from hhor.hand.keypoints import detect_mediapipe
from hhor.video import iter_frames


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("recipes", nargs="+", help="procedural recipe names, scan:<name> (packaged scans) or mesh files")
    parser.add_argument("--out", default="data/realism")
    parser.add_argument("--hand-mesh", default="own", choices=["own", "webxr"])
    parser.add_argument("--every", type=int, default=5)
    args = parser.parse_args()
    cfg = dataclasses.replace(SynthesizeConfig(), hand_mesh=args.hand_mesh)
    rows = []
    for recipe in args.recipes:
        source = recipe if Path(recipe).suffix or recipe.startswith(("scan:", "procedural:")) else f"procedural:{recipe}"
        out = Path(args.out) / args.hand_mesh / Path(recipe.split(":")[-1]).stem.replace("model", Path(recipe).parent.name)
        render_s = float("nan")  # nan: an earlier run's capture was reused
        if not (out / "video.mp4").is_file():
            t0 = time.perf_counter()
            synthesize_capture(source, out, cfg)
            render_s = time.perf_counter() - t0
        frames = np.stack([f for _, f in iter_frames(out / "video.mp4", keep=lambda i: i % args.every == 0)])
        gt = np.load(out / "gt" / "capture.npz")
        det = detect_mediapipe(frames, "right", retry_crop=False)
        err = np.linalg.norm(det.keypoints - gt["keypoints_2d"][:: args.every], axis=2)[det.detected]
        rows.append((out.name, len(frames), det.detected.mean(), np.median(err) if err.size else np.nan, render_s))
    print(f"\nhand mesh: {args.hand_mesh}")
    print(f"{'object':<28}{'frames':>7}{'detected':>10}{'median kp err px':>18}{'render s':>10}")
    for name, n, rate, e, s in rows:
        print(f"{name:<28}{n:>7}{rate:>10.0%}{e:>18.1f}{s:>10.1f}")
    print(f"{'mean':<28}{'':>7}{np.mean([r[2] for r in rows]):>10.0%}")


if __name__ == "__main__":
    main()
