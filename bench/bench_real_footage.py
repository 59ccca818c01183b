"""Hand detection on real footage: the MediaPipe keypoint stage on the phone clips and single frames of
``../shared/real`` (see its README; no ground truth, so the figures are detection rates).

Per clip, frames are read with hhor's own frame extraction at ``frames.fps`` 10 (every frame of these 10 fps clips;
the clips have no background photo, so a grey placeholder stands in, which detection never reads), then
:func:`hhor.hand.keypoints.detect_mediapipe` runs with the default keypoints config and ``hand.side: auto``.
Prints per clip: frames, detected frames and %, mean keypoints kept (confidence > 0) per detected frame, the side
decided and seconds. Then the detection rate on the single frames in ``frames/`` (static-image mode), with an
overlay contact sheet written to ``--sheet``.

    python bench/bench_real_footage.py [--real ../shared/real] [--sheet /tmp/real_frames.jpg] [--work /tmp/real_bench]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hhor.config import FramesConfig, KeypointsConfig  # noqa: E402
from hhor.frames import extract_video_frames, load_frames  # noqa: E402
from hhor.hand.keypoints import detect_mediapipe, overlay_picture  # noqa: E402
from hhor.video import open_video, read_image, write_image  # noqa: E402


def clip_frames(video: Path, work: Path) -> np.ndarray:
    """Frames of ``video`` through :func:`hhor.frames.extract_video_frames` at 10 fps (a grey placeholder background)."""
    out = work / video.stem / "frames"
    if not (out / "frames.json").is_file():
        cap, info = open_video(video)
        cap.release()
        bg = work / video.stem / "placeholder_bg.png"
        bg.parent.mkdir(parents=True, exist_ok=True)
        write_image(bg, np.full((info.height, info.width, 3), 128, np.uint8))
        extract_video_frames(video, bg, out, FramesConfig(fps=10.0))
    return load_frames(out)[0]


def keypoint_row(name: str, kp, seconds: float) -> str:
    n, k = len(kp.detected), int(kp.detected.sum())
    kept = (kp.confidence[kp.detected] > 0).sum(1).mean() if k else 0.0
    return f"{name:<16}{n:>7}{k:>10}{k / max(n, 1):>8.0%}{kept:>10.1f}{kp.side:>7}{seconds:>9.1f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--real", type=Path, default=ROOT.parent / "shared" / "real")
    parser.add_argument("--sheet", type=Path, default=Path("/tmp/real_frames_keypoints.jpg"), help="overlay contact sheet of frames/")
    parser.add_argument("--work", type=Path, default=Path("/tmp/real_footage_bench"), help="extracted frames and overlays")
    parser.add_argument("--clips", nargs="*", default=None, help="clip names (default: all in clips/)")
    args = parser.parse_args()
    if not args.real.is_dir():
        print(f"skipped: {args.real} does not exist (the real footage lives in ../shared/real; pass --real DIR)")
        return
    cfg = KeypointsConfig()
    header = f"{'clip':<16}{'frames':>7}{'detected':>10}{'%':>8}{'kp kept':>10}{'side':>7}{'seconds':>9}"
    print(header)
    clips = sorted((args.real / "clips").glob("*.mp4"))
    for video in clips:
        if args.clips and video.stem not in args.clips:
            continue
        frames = clip_frames(video, args.work)
        start = time.perf_counter()
        kp = detect_mediapipe(frames, "auto", cfg.min_confidence, cfg.retry_crop, True, cfg.border_margin_px, cfg.min_keypoints)
        print(keypoint_row(video.stem, kp, time.perf_counter() - start), flush=True)
        write_image(args.work / video.stem / "keypoints.jpg", overlay_picture(frames, kp, 12))

    files = sorted((args.real / "frames").glob("hand*.*"), key=lambda p: int("".join(filter(str.isdigit, p.stem)) or 0))
    if files:
        from hhor.hand.keypoints import draw_keypoint_confidence
        from hhor.viz import image_grid

        images, captions, found = [], [], 0
        start = time.perf_counter()
        for f in files:
            img = read_image(f)
            kp = detect_mediapipe(img[None], "auto", cfg.min_confidence, cfg.retry_crop, False, cfg.border_margin_px, cfg.min_keypoints)
            found += int(kp.detected[0])
            images.append(draw_keypoint_confidence(img, kp.keypoints[0], kp.confidence[0]) if kp.detected[0] else img)
            captions.append(f"{f.name}: {kp.side} conf {kp.confidence[0].mean():.2f}" if kp.detected[0] else f"{f.name}: missed")
        args.sheet.parent.mkdir(parents=True, exist_ok=True)
        write_image(args.sheet, image_grid(images, captions))
        print(f"\nframes/ (static images): hand found in {found} of {len(files)} ({found / len(files):.0%}), "
              f"{time.perf_counter() - start:.1f} s; overlays: {args.sheet}")  # fmt: skip


if __name__ == "__main__":
    main()
