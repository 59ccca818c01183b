"""Hand tracking benchmark on rendered synthetic captures: detection rate, camera and keypoint errors, fit time.

    python bench/bench_hand_fit.py [--root data/realism] [--work results/bench_hand] [--per-frame cat david]

For every capture ``<root>/<set>/<obj>`` (sets ``own``: the project's hand model, ``webxr``: the shared rigged
hand) with ``gt/info.json``, frames are extracted (6 fps) and MediaPipe keypoints detected into
``<work>/<set>/<obj>/`` (reused when present), then the hand is fitted (rule fit_hand's function) and scored
against the ground truth. ``--per-frame`` objects are fitted again with ``share_hand_params: false``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from hhor.config import FitConfig, KeypointsConfig
from hhor.frames import extract_frames
from hhor.hand.fit import fit_hand
from hhor.hand.keypoints import detect_keypoints


def run(capture: Path, work: Path, cfg: FitConfig, tag: str = "hand") -> dict:
    frames = work / "frames"
    if not (frames / "frames.json").is_file():
        extract_frames(capture, frames)
    kp_path = work / "hand" / "keypoints.npz"
    detect_s = float("nan")
    if not kp_path.is_file():
        start = time.perf_counter()
        detect_keypoints(frames, work / "hand", KeypointsConfig(min_detected_fraction=0.0), "right")
        detect_s = time.perf_counter() - start
    metrics = fit_hand(kp_path, frames, work / tag, cfg, capture_dir=capture, min_detected_fraction=0.0)
    return {**metrics, "detect_seconds": detect_s}


def row(name: str, m: dict) -> str:
    return (
        f"{name:<34}{m['detection_rate']:>7.0%}{m['rotation_error_deg_median']:>9.1f}{m['translation_error_mm_median']:>9.1f}"
        f"{m['observed_fraction']:>7.0%}{m['rotation_error_deg_median_observed']:>9.1f}{m['translation_error_mm_median_observed']:>10.1f}"
        f"{m['keypoint_error_px_median']:>9.1f}{m['reprojection_error_px_median']:>9.1f}{m['fit_seconds']:>8.1f}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--root", type=Path, default=Path("data/realism"))
    parser.add_argument("--work", type=Path, default=Path("results/bench_hand"))
    parser.add_argument("--per-frame", nargs="*", default=["cat"], help="objects (own set) also fitted per frame")
    args = parser.parse_args()
    header = (f"{'capture':<34}{'detect':>7}{'rot °':>9}{'trans mm':>9}{'kept':>7}{'rot obs':>9}{'trans obs':>10}"
              f"{'kp px':>9}{'reproj':>9}{'fit s':>8}")
    print("rot/trans: median camera error after similarity alignment, over all frames and over the kept (observed) "
          "frames, the ones NeuS trains on; kp: fit vs GT keypoints; reproj: fit vs detections")
    print(header)
    results = {}
    for hand_set in ("own", "webxr"):
        for capture in sorted((args.root / hand_set).glob("*/gt/info.json")):
            capture = capture.parent.parent
            m = run(capture, args.work / hand_set / capture.name, FitConfig())
            results[(hand_set, capture.name)] = m
            print(row(f"{hand_set}/{capture.name}", m), flush=True)
        ms = [m for (s, _), m in results.items() if s == hand_set]
        if ms:
            med = {k: float(np.median([m[k] for m in ms])) for k in ms[0] if isinstance(ms[0][k], float)}
            print(row(f"{hand_set}: median over {len(ms)}", med), flush=True)
    print("\nshared vs per-frame hand parameters")
    print(header)
    for obj in args.per_frame:
        capture = args.root / "own" / obj
        if not (capture / "gt" / "info.json").is_file():
            continue
        print(row(f"own/{obj} shared", results[("own", obj)]))
        m = run(capture, args.work / "own" / obj, FitConfig(share_hand_params=False), tag="hand_per_frame")
        print(row(f"own/{obj} per-frame", m), flush=True)


if __name__ == "__main__":
    main()
