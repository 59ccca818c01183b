"""Frame extraction: a capture's video -> frames at a fixed rate and resolution, plus the background.

Output directory layout (the input of every later stage)::

    images/000000.png ...   RGB frames, upright (the video's display rotation applied)
    bg.png                  background photo at the same resolution, or the estimate from the video (below)
    bg_unknown.png          only for an estimated background: 255 where the estimate cannot be trusted
    bg_estimate.jpg         only for an estimated background: the estimate beside its agreement map
    frames.json             {"source_indices": [...], "times_s": [...], "width", "height", "video_fps",
                            "background": "photo" | "estimated", "camera_motion_px", ...}
    preview.jpg             a contact sheet of some frames beside the background

Checks on the way, each stated in the log (stderr) and in ``frames.json``:

- *Decoding.* Every frame the header announces must decode: any loss warns, and fewer than
  ``min_decoded_fraction`` of them (a truncated file) stops the job naming the file and both counts.
- *Background.* Without a photo of the empty scene, the background is estimated from up to
  ``ANALYSIS_FRAMES`` frames spread over the whole video (:func:`estimate_background`); pixels on which the
  estimate agrees with fewer than half of them are marked unknown (``bg_unknown.png``), which ``make_masks``
  takes for neither background nor hand/object.
- *Still camera.* The method assumes one (as the paper). The motion of the background's texture between the
  analysis frames, chained over the clip, is measured (:func:`measure_camera_motion`); beyond
  ``max_camera_motion_px`` the job stops, unless ``allow_moving_camera`` is set (then ``moving_camera`` is true in
  ``frames.json``).

The directory is written under a temporary name and renamed when complete, so an interrupted run never
leaves a directory that looks finished.
"""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path
from typing import NamedTuple

import cv2
import numpy as np
from tqdm import tqdm

from hhor.config import FramesConfig
from hhor.video import find_background, iter_frames, open_video, read_image, require_video, write_image
from hhor.viz import image_grid


def select_frame_indices(n_frames: int, video_fps: float, target_fps: float) -> np.ndarray:
    """Indices of the frames nearest to ``t = k / target_fps`` (k = 0, 1, ...), unique and in order.

    For 30 fps video sampled at 6 fps this is every 5th frame, as in the original release.
    """
    if target_fps <= 0 or video_fps <= 0:
        raise ValueError(f"frame rates must be positive (video {video_fps}, target {target_fps})")
    if target_fps >= video_fps:
        return np.arange(n_frames)
    times = np.arange(0.0, n_frames / video_fps, 1.0 / target_fps)
    return np.unique(np.clip(np.round(times * video_fps).astype(int), 0, n_frames - 1))


ANALYSIS_FRAMES = 60  # frames spread over the whole video for the background estimate and the motion check
BG_TOLERANCE = 25.0  # grey levels (max over RGB): a frame's pixel agrees with the background estimate within this
BG_MIN_AGREEMENT = 0.5  # pixels agreeing in fewer of the analysis frames are unknown
STILL_TOLERANCE = 12.0  # grey levels: the stricter agreement that makes a pixel still background for the motion check
STILL_MIN_AGREEMENT = 0.8  # ... in at least this fraction of the analysis frames
MOTION_CELLS = 4  # the motion check's vote: a 4 x 4 grid of cells, each the median of its features
MOTION_MIN_CELLS = 3  # a frame pair is measured when this many cells hold >= 4 tracked background features
MOTION_MIN_MEASURED = 0.5  # fraction of measured pairs below which the motion is reported as not measurable
MOTION_WHOLE_IMAGE_UNKNOWN = 0.4  # unknown fraction above which an unmeasurable motion is measured on all features


def _log(message: str) -> None:
    print(f"extract_frames: {message}", file=sys.stderr, flush=True)


def _resize(image: np.ndarray, scale: float) -> np.ndarray:
    if scale == 1.0:
        return image
    h, w = image.shape[:2]
    return cv2.resize(image, (max(round(w * scale), 1), max(round(h * scale), 1)), interpolation=cv2.INTER_AREA)


def applied_scale(width: int, height: int, cfg: FramesConfig) -> float:
    """The resize factor of the extracted frames: ``cfg.scale``, lowered so the longest side is at most
    ``cfg.max_side`` (0: no bound)."""
    scale = cfg.scale
    if cfg.max_side and max(width, height) * scale > cfg.max_side:
        scale = cfg.max_side / max(width, height)
    return scale


class BackgroundEstimate(NamedTuple):
    """``bg`` (H, W, 3) uint8; ``agreement`` (H, W) float32, the fraction of frames within ``BG_TOLERANCE`` of it;
    ``unknown`` (H, W) bool, ``agreement < BG_MIN_AGREEMENT``."""

    bg: np.ndarray
    agreement: np.ndarray
    unknown: np.ndarray

    @property
    def unknown_fraction(self) -> float:
        return float(self.unknown.mean())


def _masked_median(frames: np.ndarray, free: np.ndarray, rows: int = 32) -> tuple[np.ndarray, np.ndarray]:
    """Per pixel the median (H, W, 3) float32 over the frames where ``free`` (N, H, W), and their count (H, W)."""
    n, h, w = free.shape
    med = np.zeros((h, w, 3), np.float32)
    count = free.sum(0)
    for y in range(0, h, rows):
        x = frames[:, y : y + rows].astype(np.int16)
        x[~free[:, y : y + rows]] = np.iinfo(np.int16).max  # excluded values sort last
        x.sort(axis=0)
        k = count[y : y + rows]
        lo, hi = np.clip((k - 1) // 2, 0, n - 1), np.clip(k // 2, 0, n - 1)
        take = lambda i: np.take_along_axis(x, i[None, ..., None], 0)[0].astype(np.float32)  # noqa: E731
        med[y : y + rows] = (take(lo) + take(hi)) / 2
    return med, count


def _agree(frames: np.ndarray, bg: np.ndarray, tolerance: float) -> np.ndarray:
    return np.stack([np.abs(f.astype(np.float32) - bg).max(-1) < tolerance for f in frames])


def estimate_background(frames: np.ndarray, iterations: int = 3) -> BackgroundEstimate:
    """The empty background of a still-camera video from its frames (N, H, W, 3) uint8.

    A per-pixel temporal median, then ``iterations`` times: drop per pixel the frames that differ from the current
    estimate by ``BG_TOLERANCE`` or more (the moving hand and object) and take the median of the rest. What stays
    still for most of the video (a hand that hardly moves) is taken for background: only a photo of the empty scene
    avoids that. Pixels where the final estimate agrees with fewer than ``BG_MIN_AGREEMENT`` of the frames
    (covered or changing most of the time) are ``unknown``.
    """
    if frames.ndim != 4 or frames.shape[-1] != 3 or len(frames) == 0:
        raise ValueError(f"frames must be (N, H, W, 3) with N > 0, got {frames.shape}")
    est = np.median(frames, axis=0).astype(np.float32)
    for _ in range(iterations):
        med, count = _masked_median(frames, _agree(frames, est, BG_TOLERANCE))
        est = np.where((count > 0)[..., None], med, est)
    free = _agree(frames, est, BG_TOLERANCE)
    agreement = free.mean(0).astype(np.float32)
    return BackgroundEstimate(np.clip(np.round(est), 0, 255).astype(np.uint8), agreement, agreement < BG_MIN_AGREEMENT)


class CameraMotion(NamedTuple):
    """``total_px``: the largest displacement of the background relative to the first analysis frame over the
    clip (chained pairwise motion, px of the frames), NaN when not measurable; ``per_frame_px``: median motion
    per video frame; ``measured``: fraction of analysed frame pairs with enough still background texture."""

    total_px: float
    per_frame_px: float
    measured: float
    method: str = "still background"

    @property
    def measurable(self) -> bool:
        return bool(np.isfinite(self.total_px))


def measure_camera_motion(frames: np.ndarray, indices: np.ndarray, estimate: BackgroundEstimate) -> CameraMotion:
    """Image motion of the background between the frames (N, H, W, 3) uint8 at video ``indices`` (N,).

    Features (Shi-Tomasi corners) are taken only on still background: pixels that agree with the estimate within
    ``STILL_TOLERANCE`` in at least ``STILL_MIN_AGREEMENT`` of the frames and in the frame itself (so not on the
    moving hand). They are tracked to the next frame (pyramidal Lucas-Kanade, forward-backward checked); each cell
    of a ``MOTION_CELLS`` grid votes with its features' median displacement, and the pair's motion is the median
    vote (a moving hand wins only the cells it covers). Pairs with fewer than ``MOTION_MIN_CELLS`` voting cells are
    not measured; the pairwise motions are summed over the clip.

    A moving camera blurs the estimate, so that little is still background: when under ``MOTION_MIN_MEASURED`` of
    the pairs are measured and more than ``MOTION_WHOLE_IMAGE_UNKNOWN`` of the estimate is unknown, the motion is
    measured on features anywhere in the image (``method`` "whole image"; a hand and object covering most of the
    image count then too). Otherwise an unmeasurable motion (a textureless wall) is NaN.
    """
    n, h, w = frames.shape[:3]
    if n < 2:
        return CameraMotion(0.0, 0.0, 1.0)
    strict = _agree(frames, estimate.bg.astype(np.float32), STILL_TOLERANCE)
    still = strict.mean(0) >= STILL_MIN_AGREEMENT
    grey = [cv2.cvtColor(f, cv2.COLOR_RGB2GRAY) for f in frames]
    kernel = np.ones((5, 5), np.uint8)
    motion = _chained_motion(grey, indices, lambda i: cv2.erode((still & strict[i]).astype(np.uint8), kernel))
    if not motion.measurable and estimate.unknown_fraction > MOTION_WHOLE_IMAGE_UNKNOWN:
        motion = _chained_motion(grey, indices, lambda i: None)._replace(method="whole image")
    return motion


def _chained_motion(grey: list[np.ndarray], indices: np.ndarray, mask_of) -> CameraMotion:
    """The cell-vote pairwise motion of :func:`measure_camera_motion`, features where ``mask_of(i)`` (None: all)."""
    n, (h, w) = len(grey), grey[0].shape
    total, worst, per_frame, measured = np.zeros(2), 0.0, [], 0
    for i in range(n - 1):
        mask = mask_of(i)
        pts = cv2.goodFeaturesToTrack(grey[i], 400, 0.01, 5, mask=mask)
        if pts is None or len(pts) < 4 * MOTION_MIN_CELLS:
            continue
        nxt, ok1, _ = cv2.calcOpticalFlowPyrLK(grey[i], grey[i + 1], pts, None)
        back, ok2, _ = cv2.calcOpticalFlowPyrLK(grey[i + 1], grey[i], nxt, None)
        ok = (ok1[:, 0] == 1) & (ok2[:, 0] == 1) & (np.linalg.norm(back - pts, axis=2)[:, 0] < 0.5)
        p, d = pts[ok, 0], (nxt - pts)[ok, 0]
        cell = np.minimum(p[:, 1] * MOTION_CELLS // h, MOTION_CELLS - 1) * MOTION_CELLS + np.minimum(p[:, 0] * MOTION_CELLS // w, MOTION_CELLS - 1)
        votes = [np.median(d[cell == c], 0) for c in np.unique(cell) if (cell == c).sum() >= 4]
        if len(votes) < MOTION_MIN_CELLS:
            continue
        step = np.median(np.array(votes), 0)
        measured += 1
        total += step
        worst = max(worst, float(np.linalg.norm(total)))
        per_frame.append(float(np.linalg.norm(step)) / max(int(indices[i + 1] - indices[i]), 1))
    fraction = measured / (n - 1)
    if fraction < MOTION_MIN_MEASURED:
        return CameraMotion(float("nan"), float("nan"), fraction)
    return CameraMotion(worst, float(np.median(per_frame)), fraction)


def _agreement_picture(estimate: BackgroundEstimate) -> np.ndarray:
    """The agreement map as grey (white: every frame agrees), unknown pixels tinted red."""
    a = (estimate.agreement * 255).astype(np.uint8)
    pic = np.stack([a, a, a], -1)
    pic[estimate.unknown] = (pic[estimate.unknown] * 0.4 + np.array([255, 0, 0]) * 0.6).astype(np.uint8)
    return pic


def extract_frames(capture_dir: str | Path, out_dir: str | Path, cfg: FramesConfig = FramesConfig()) -> dict:
    """:func:`extract_video_frames` of the video and background photo (if any) found in ``capture_dir``."""
    return extract_video_frames(require_video(capture_dir), find_background(capture_dir), out_dir, cfg)


def extract_video_frames(video: str | Path, background: str | Path | None, out_dir: str | Path, cfg: FramesConfig = FramesConfig()) -> dict:
    """Extract frames of ``video`` and the ``background`` photo into ``out_dir`` (layout and checks in the module
    docstring). ``background`` None: the background is estimated from the video, with a warning.

    Raises FileNotFoundError / ValueError naming the file when the video or background is unreadable, the
    background photo's size differs from the video's, the video is truncated, or the camera moves (unless
    ``cfg.allow_moving_camera``). Returns the contents of ``frames.json``.
    """
    video, out_dir = Path(video), Path(out_dir)
    if cfg.scale <= 0 or cfg.scale > 1:
        raise ValueError(f"frames.scale must be in (0, 1], got {cfg.scale}")
    if cfg.max_side < 0:
        raise ValueError(f"frames.max_side must be >= 0 (0 = no bound), got {cfg.max_side}")
    cap, info = open_video(video)
    cap.release()
    bg_photo = None
    if background is not None:
        bg_photo = read_image(background)
        if bg_photo.shape[:2] != (info.height, info.width):
            raise ValueError(
                f"background photo {background} is {bg_photo.shape[1]}x{bg_photo.shape[0]} but video {video} is "
                f"{info.width}x{info.height}: the background must be taken with the same camera and resolution"
            )
    if info.frame_count <= 0:
        raise ValueError(f"video {video} reports no frames")
    if info.rotation:
        _log(f"{video}: the header asks for a display rotation of {info.rotation} degrees clockwise; frames made upright ({info.width}x{info.height})")
    scale = applied_scale(info.width, info.height, cfg)
    if scale != cfg.scale:
        _log(f"{video} is {info.width}x{info.height}: frames resized by {scale:.4g} to a longest side of {cfg.max_side} px "
             f"(frames.max_side; 0 = off); fit.focal_px, if set, is in the resized frames' pixels")
    if cfg.fps >= info.fps:
        _log(f"frames.fps = {cfg.fps:g} is not below the video's {info.fps:g} fps: every frame is taken")
    wanted = set(select_frame_indices(info.frame_count, info.fps, cfg.fps).tolist())
    analysis = set(np.linspace(0, info.frame_count - 1, min(ANALYSIS_FRAMES, info.frame_count)).round().astype(int).tolist())

    tmp = out_dir.with_name(out_dir.name + ".partial")
    shutil.rmtree(tmp, ignore_errors=True)
    (tmp / "images").mkdir(parents=True)
    kept, previews, sample, sample_idx = [], [], [], []
    decoded = 0

    def keep(index: int) -> bool:
        nonlocal decoded
        decoded = index + 1
        return index in wanted or index in analysis

    try:
        frames = iter_frames(video, keep=keep)
        for index, rgb in tqdm(frames, total=len(wanted | analysis), desc=f"frames {video.parent.name}", unit="frame"):
            image = _resize(rgb, scale)
            if index in wanted:
                write_image(tmp / "images" / f"{len(kept):06d}.png", image)
                kept.append(index)
                previews.append(image)
            if index in analysis:
                sample.append(image)
                sample_idx.append(index)
        _check_decoded(video, info.frame_count, decoded, cfg)
        if not kept:
            raise ValueError(f"video {video} yielded no decodable frames")
        meta = _check_background_and_motion(video, np.stack(sample), np.array(sample_idx), bg_photo, background, scale, tmp, cfg)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    bg_small = read_image(tmp / "bg.png")
    meta = {
        "video": str(video),
        "video_fps": info.fps,
        "fps": cfg.fps,
        "scale": cfg.scale,
        "max_side": cfg.max_side,
        "applied_scale": scale,
        "original_width": info.width,
        "original_height": info.height,
        "rotation_deg": info.rotation,
        "header_frames": info.frame_count,
        "decoded_frames": decoded,
        "width": int(bg_small.shape[1]),
        "height": int(bg_small.shape[0]),
        **meta,
        "source_indices": kept,
        "times_s": [i / info.fps for i in kept],
    }
    (tmp / "frames.json").write_text(json.dumps(meta, indent=1))
    pick = np.linspace(0, len(previews) - 1, min(7, len(previews))).round().astype(int)
    label = "background" if bg_photo is not None else "background (estimated)"
    sheet = image_grid([bg_small] + [previews[i] for i in pick], [label] + [f"frame {kept[i]}" for i in pick])
    write_image(tmp / "preview.jpg", sheet)
    shutil.rmtree(out_dir, ignore_errors=True)
    tmp.rename(out_dir)
    return meta


def _check_decoded(video: Path, header: int, decoded: int, cfg: FramesConfig) -> None:
    """Warn when frames the header announces do not decode; stop below ``cfg.min_decoded_fraction``."""
    if decoded >= header:
        return
    if decoded < cfg.min_decoded_fraction * header:
        raise ValueError(
            f"video {video} is damaged or truncated: its header announces {header} frames but only {decoded} decode "
            f"({decoded / header:.0%}, below frames.min_decoded_fraction = {cfg.min_decoded_fraction:.0%}); "
            "copy the file again from the camera, or re-encode what is left (e.g. ffmpeg -i in -c:v libx264 out.mp4) "
            "so that the header matches"
        )
    _log(f"WARNING: video {video}: {header - decoded} of the {header} frames its header announces do not decode; "
         f"using the {decoded} that do")


def _check_background_and_motion(video: Path, sample: np.ndarray, sample_idx: np.ndarray, bg_photo: np.ndarray | None,
                                 background: str | Path | None, scale: float, tmp: Path, cfg: FramesConfig) -> dict:
    """Write ``bg.png`` (the photo, or the estimate with ``bg_unknown.png`` and ``bg_estimate.jpg``), measure
    the camera motion, and return the frames.json entries of both."""
    estimate = estimate_background(sample)
    meta: dict = {}
    if bg_photo is not None:
        write_image(tmp / "bg.png", _resize(bg_photo, scale))
        meta |= {"background": "photo", "background_photo": str(background)}
    else:
        write_image(tmp / "bg.png", estimate.bg)
        write_image(tmp / "bg_unknown.png", estimate.unknown.astype(np.uint8) * 255)
        write_image(tmp / "bg_estimate.jpg", image_grid([estimate.bg, _agreement_picture(estimate)],
                                                        ["background estimate", "agreement (red: unknown)"]))
        meta |= {"background": "estimated", "background_unknown_fraction": estimate.unknown_fraction,
                 "background_frames": len(sample)}
        _log(f"WARNING: no photo of the empty background next to {video}: the background is estimated from "
             f"{len(sample)} frames of the video (per-pixel median of the pixels the hand and object leave free; "
             "whatever hardly moves, a still hand included, is taken for background). "
             f"{estimate.unknown_fraction:.1%} of the pixels are covered or changing in most frames: they are "
             "marked unknown (bg_unknown.png), not background. A photo of the empty scene (bg.jpg) from the same "
             "camera position gives better masks")
    motion = measure_camera_motion(sample, sample_idx, estimate)
    meta |= {
        "camera_motion_px": motion.total_px if motion.measurable else None,
        "camera_motion_px_per_frame": motion.per_frame_px if motion.measurable else None,
        "camera_motion_measured_fraction": motion.measured,
        "camera_motion_method": motion.method,
        "max_camera_motion_px": cfg.max_camera_motion_px,
        "moving_camera": bool(motion.measurable and motion.total_px > cfg.max_camera_motion_px),
    }
    if not motion.measurable:
        _log(f"WARNING: the camera motion of {video} could not be measured: only {motion.measured:.0%} of the frame "
             "pairs show enough still, textured background; the method assumes a still camera: check the frames")
    elif meta["moving_camera"]:
        what = (f"the background of {video} moves by up to {motion.total_px:.1f} px over the clip "
                f"({motion.per_frame_px:.2f} px per frame, measured on the {motion.method}), more than frames.max_camera_motion_px = "
                f"{cfg.max_camera_motion_px:g}: the camera moves, but the method assumes a still camera (as the paper)")
        if not cfg.allow_moving_camera:
            raise ValueError(f"{what}. Film with the camera on a stand, or set frames.allow_moving_camera: true to "
                             "go on anyway (frames.json then records moving_camera: true)")
        _log(f"WARNING: {what}; going on since frames.allow_moving_camera is true (recorded in frames.json)")
    else:
        _log(f"camera motion of {video}: {motion.total_px:.2f} px over the clip (limit {cfg.max_camera_motion_px:g}): still")
    return meta


def load_frames(frames_dir: str | Path) -> tuple[np.ndarray, np.ndarray, dict]:
    """Read an extracted frame directory: ``frames`` (N, H, W, 3) uint8, ``bg`` (H, W, 3) uint8, metadata. An
    estimated background's unknown pixels: :func:`load_background_unknown`."""
    frames_dir = Path(frames_dir)
    meta_path = frames_dir / "frames.json"
    if not meta_path.is_file():
        raise FileNotFoundError(f"{meta_path} does not exist: run extract_frames first")
    meta = json.loads(meta_path.read_text())
    frames = np.stack([read_image(frames_dir / "images" / f"{i:06d}.png") for i in range(len(meta["source_indices"]))])
    return frames, read_image(frames_dir / "bg.png"), meta


def load_background_unknown(frames_dir: str | Path) -> np.ndarray | None:
    """The pixels (H, W) bool where an estimated background cannot be trusted (``bg_unknown.png``), or None when
    the background is a photo (or the directory predates the estimate)."""
    path = Path(frames_dir) / "bg_unknown.png"
    if not path.is_file():
        return None
    mask = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if mask is None:
        raise ValueError(f"cannot read {path}: not an image file or corrupt")
    return mask > 127
