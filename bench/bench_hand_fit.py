"""Hand tracking benchmark on rendered synthetic captures: detection rate, camera and keypoint errors, fit time.

    python bench/bench_hand_fit.py [--root data/realism] [--work results/bench_hand] [--per-frame cat david]
        [--gt-noise 0 2 4 8] [--from-truth]

For every capture ``<root>/<set>/<obj>`` (sets ``own``: the project's hand model, ``webxr``: the shared rigged
hand) with ``gt/info.json``, frames are extracted (6 fps) and MediaPipe keypoints detected into
``<work>/<set>/<obj>/`` (reused when present), then the hand is fitted (rule fit_hand's function) and scored
against the ground truth, twice: the keypoint fit alone (``refine_features: false``) and with the feature bundle
adjustment of :mod:`hhor.hand.bundle` (the default). ``--per-frame`` objects are fitted again with ``share_hand_params: false``. ``--gt-noise`` px levels: the
error budget of the fit alone — the ``own`` captures fitted again from the true keypoint projections plus that
much Gaussian noise (the ``groundtruth`` detector), on the frames where MediaPipe found the hand. ``--from-truth``:
every capture's feature bundle adjustment run again from the true cameras instead of the keypoint fit's
(:func:`run_from_truth`): how far from the truth the minimum of its energy lies, whatever the start.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from hhor.capture.groundtruth import at_frames, load_ground_truth
from hhor.config import FitConfig, KeypointsConfig, MasksConfig
from hhor.eval.geometry import kabsch_umeyama
from hhor.eval.hand import camera_centres, score_fit
from hhor.frames import extract_frames, load_frames
from hhor.hand.export import write_fit
from hhor.hand.fit import fit_intrinsics, fit_sequence, refine_fit, with_cameras
from hhor.hand.stage import fit_hand
from hhor.hand.keypoints import Keypoints, detect_keypoints, groundtruth_keypoints
from hhor.hand.model import load_hand_model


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
    metrics = fit_hand(kp_path, frames, work / tag, cfg, min_detected_fraction=0.0)
    return {**metrics, **scores(capture, work / tag / "fit.npz", frames), "detect_seconds": detect_s}


def scores(capture: Path, fit_path: Path, frames: Path) -> dict:
    """The scoring rule's figures of a fit.npz against the capture's ground truth (hhor.eval.hand.score_fit)."""
    return score_fit(fit_path, frames, capture / "gt" / "capture.npz", capture / "gt_mesh.ply")


def run_groundtruth(capture: Path, work: Path, noise_px: float) -> dict:
    """Rule fit_hand's fit and scores on the true keypoints + ``noise_px`` Gaussian noise, on the frames where
    MediaPipe found the hand (``work``'s keypoints); written to ``work/hand_gt_<noise>px/``."""
    _, _, meta = load_frames(work / "frames")
    gt = at_frames(load_ground_truth(capture), meta["source_indices"], str(capture))
    detected = Keypoints.load(work / "hand" / "keypoints.npz")
    kp = groundtruth_keypoints(gt["keypoints_2d"], detected.width, detected.height, detected.side, noise_px, seed=1)
    seen = detected.detected
    out = work / f"hand_gt_{noise_px:g}px"
    out.mkdir(parents=True, exist_ok=True)
    Keypoints(np.where(seen[:, None, None], kp.keypoints, np.nan), kp.confidence * seen[:, None], seen, "groundtruth",
              kp.side, kp.width, kp.height).save(out / "keypoints.npz")
    metrics = fit_hand(out / "keypoints.npz", work / "frames", out, FitConfig(), min_detected_fraction=0.0)
    return {**metrics, **scores(capture, out / "fit.npz", work / "frames")}


def run_from_truth(capture: Path, work: Path, cfg: FitConfig = FitConfig()) -> dict:
    """Rule fit_hand's feature bundle adjustment started from the true cameras instead of the keypoint fit's, scored
    as :func:`run` scores: where the minimum of its energy lies. The true cameras are put into the fitted hand's
    frame by the similarity that maps the fit's camera centres onto the true ones (observed frames); the keypoint
    fit (``work``'s frames and keypoints) provides the hand and which frames are observed."""
    frames, bg, meta = load_frames(work / "frames")
    kp = Keypoints.load(work / "hand" / "keypoints.npz")
    fit = fit_sequence(kp, load_hand_model(), fit_intrinsics(frames.shape[2], frames.shape[1], cfg), cfg)
    w2c_gt = at_frames(load_ground_truth(capture), meta["source_indices"], str(capture))["w2c"]
    seen = fit.observed
    A, b, s = kabsch_umeyama(camera_centres(fit.w2c[seen]), camera_centres(w2c_gt[seen]), scale=True)  # C_gt ≈ s·A·C + b
    R_gt, T_gt = w2c_gt[:, :3, :3], w2c_gt[:, :3, 3]
    start = with_cameras(fit, R_gt @ A, (np.einsum("nij,j->ni", R_gt, b) + T_gt) / s, kp)
    refined, _ = refine_fit(start, kp, frames, bg, cfg, MasksConfig())
    write_fit(work / "hand_from_truth", refined, frames)
    return {**scores(capture, work / "hand_from_truth" / "fit.npz", work / "frames"), "detection_rate": kp.detection_rate, "reprojection_error_px_median": float(np.nanmedian(refined.reprojection_error)),
            "fit_seconds": refined.seconds}  # keypoint fit + adjustment, as fit_hand's


def median_row(ms: list[dict]) -> dict:
    return {k: float(np.median([m[k] for m in ms])) for k in ms[0] if isinstance(ms[0][k], float)}


def row(name: str, m: dict) -> str:
    return (
        f"{name:<34}{m['detection_rate']:>7.0%}{m['rotation_error_deg_median']:>9.1f}{m['translation_error_mm_median']:>9.1f}"
        f"{m['observed_fraction']:>7.0%}{m['rotation_error_deg_median_observed']:>9.1f}{m['translation_error_mm_median_observed']:>10.1f}"
        f"{m['surface_misfit_px_median_observed']:>9.1f}{m['surface_misfit_px_mean_observed']:>7.1f}"
        f"{m['keypoint_error_px_median']:>9.1f}{m['reprojection_error_px_median']:>9.1f}{m['fit_seconds']:>8.1f}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--root", type=Path, default=Path("data/realism"))
    parser.add_argument("--work", type=Path, default=Path("results/bench_hand"))
    parser.add_argument("--per-frame", nargs="*", default=["cat"], help="objects (own set) also fitted per frame")
    parser.add_argument("--gt-noise", nargs="*", type=float, default=[0.0, 4.0, 8.0], help="px noise levels of the error-budget fits")
    parser.add_argument("--from-truth", action="store_true", help="also run the feature bundle adjustment from the true cameras")
    args = parser.parse_args()
    header = (f"{'capture':<34}{'detect':>7}{'rot °':>9}{'trans mm':>9}{'kept':>7}{'rot obs':>9}{'trans obs':>10}"
              f"{'misfit':>9}{'mean':>7}{'kp px':>9}{'reproj':>9}{'fit s':>8}")
    print("rot/trans: median camera error after similarity alignment, over all frames and over the kept (observed) "
          "frames, the ones NeuS trains on; misfit, mean: their surface misfit (px, hhor.eval.hand.surface_misfit: how far "
          "they disagree about the object), median and mean over the kept frames; kp: fit vs GT keypoints; reproj: fit vs detections")
    print(header)
    results, fit_only = {}, {}
    for hand_set in ("own", "webxr"):
        for capture in sorted((args.root / hand_set).glob("*/gt/info.json")):
            capture = capture.parent.parent
            work = args.work / hand_set / capture.name
            fit_only[(hand_set, capture.name)] = m = run(capture, work, FitConfig(refine_features=False), tag="hand_fit_only")
            print(row(f"{hand_set}/{capture.name} fit only", m), flush=True)
            results[(hand_set, capture.name)] = m = run(capture, work, FitConfig())
            print(row(f"{hand_set}/{capture.name} + features", m), flush=True)
        for name, table in (("fit only", fit_only), ("+ features", results)):
            ms = [m for (s, _), m in table.items() if s == hand_set]
            if ms:
                print(row(f"{hand_set}: median of {len(ms)}, {name}", median_row(ms)), flush=True)
    print("\nshared vs per-frame hand parameters")
    print(header)
    for obj in args.per_frame:
        capture = args.root / "own" / obj
        if not (capture / "gt" / "info.json").is_file():
            continue
        print(row(f"own/{obj} shared", results[("own", obj)]))
        m = run(capture, args.work / "own" / obj, FitConfig(share_hand_params=False), tag="hand_per_frame")
        print(row(f"own/{obj} per-frame", m), flush=True)

    if args.from_truth:
        print("\nthe feature bundle adjustment started from the true cameras instead of the keypoint fit (where its energy's minimum lies)")
        print(header)
        for hand_set, obj in results:
            m = run_from_truth(args.root / hand_set / obj, args.work / hand_set / obj)
            print(row(f"{hand_set}/{obj} from the truth", m), flush=True)

    print("\nerror budget: own captures fitted from the true keypoints + Gaussian noise (MediaPipe's detected frames)")
    print(header)
    own = [c for (s, c) in results if s == "own"]
    for noise in args.gt_noise:
        ms = [run_groundtruth(args.root / "own" / c, args.work / "own" / c, noise) for c in own]
        if ms:
            print(row(f"true keypoints + {noise:g} px: median", median_row(ms)), flush=True)


if __name__ == "__main__":
    main()
