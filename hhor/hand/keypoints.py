"""2D hand keypoints per frame: the MediaPipe detector, a ground-truth detector for synthetic captures, and the
``keypoints.npz`` file that rule ``detect_keypoints`` writes.

Keypoints are the 21 MediaPipe landmarks (wrist, thumb 1-4, index 1-4, middle 1-4, ring 1-4, pinky 1-4) in
pixels (pixel centres at integer + 0.5, as :func:`hhor.camera.project`).

*MediaPipe*: MediaPipe labels handedness as if the image were mirrored (selfie view), so in an ordinary camera
image a right hand is labelled "Left". A left hand is detected, as in the original release, on the horizontally
flipped image (where it looks like a right hand) and the keypoints are flipped back. MediaPipe gives no
per-landmark confidence; every landmark of a hand gets the hand's handedness score. Where the detector misses
the hand in the full frame, it is run again on a square crop (twice the size of the hand's box in the nearest
frames with a detection, upscaled to :data:`CROP_SIZE`), which finds small or partly hidden hands.

*Ground truth* (synthetic captures only): the true projections of the rendered hand's keypoints, at the frames'
``source_indices``, plus Gaussian noise and a rate of outliers (uniform random image points), confidence 1.

``keypoints.npz``: ``keypoints`` (N, 21, 2) px, NaN where no hand; ``confidence`` (N, 21) in [0, 1], 0 where no
hand; ``detected`` (N,) bool; ``detector``, ``side`` (str); ``width``, ``height`` (int).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from hhor.config import KeypointsConfig

NUM_KEYPOINTS = 21
CROP_SIZE = 320  # side of the square crop the detector sees on a retry, px
CROP_FACTOR = 2.0  # crop side / larger side of the hand's box
MIN_CROP_PX = 96


@dataclass
class Keypoints:
    """Per-frame 2D keypoints of one sequence (layout of ``keypoints.npz``, see the module docstring)."""

    keypoints: np.ndarray  # (N, 21, 2) px, NaN where no hand
    confidence: np.ndarray  # (N, 21) in [0, 1], 0 where no hand
    detected: np.ndarray  # (N,) bool
    detector: str
    side: str
    width: int
    height: int

    def __post_init__(self) -> None:
        self.keypoints = np.asarray(self.keypoints, dtype=np.float64)
        self.confidence = np.asarray(self.confidence, dtype=np.float64)
        self.detected = np.asarray(self.detected, dtype=bool)
        check_keypoints(self.keypoints, self.confidence, self.detected, "keypoints")

    def save(self, path: str | Path) -> None:
        np.savez_compressed(
            path, keypoints=self.keypoints, confidence=self.confidence, detected=self.detected,
            detector=self.detector, side=self.side, width=self.width, height=self.height,
        )  # fmt: skip

    @classmethod
    def load(cls, path: str | Path) -> "Keypoints":
        """Read ``keypoints.npz``; a missing file, key or a wrong shape raises naming the file."""
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"{path} does not exist: run detect_keypoints first")
        with np.load(path) as data:
            missing = [k for k in ("keypoints", "confidence", "detected", "detector", "side", "width", "height") if k not in data]
            if missing:
                raise ValueError(f"{path} lacks {', '.join(missing)}")
            fields = {k: data[k] for k in data.files}
        try:
            return cls(
                fields["keypoints"], fields["confidence"], fields["detected"], str(fields["detector"]),
                str(fields["side"]), int(fields["width"]), int(fields["height"]),
            )  # fmt: skip
        except ValueError as err:
            raise ValueError(f"{path}: {err}") from None

    @property
    def detection_rate(self) -> float:
        return float(self.detected.mean()) if len(self.detected) else 0.0


def check_keypoints(keypoints: np.ndarray, confidence: np.ndarray, detected: np.ndarray, name: str) -> None:
    """ValueError unless keypoints (N, 21, 2), confidence (N, 21) and detected (N,) agree and are finite where detected."""
    if keypoints.ndim != 3 or keypoints.shape[1:] != (NUM_KEYPOINTS, 2):
        raise ValueError(f"{name} must have shape (N, {NUM_KEYPOINTS}, 2), got {keypoints.shape}")
    n = len(keypoints)
    if confidence.shape != (n, NUM_KEYPOINTS):
        raise ValueError(f"confidence must have shape ({n}, {NUM_KEYPOINTS}), got {confidence.shape}")
    if detected.shape != (n,):
        raise ValueError(f"detected must have shape ({n},), got {detected.shape}")
    if not np.isfinite(keypoints[detected]).all():
        raise ValueError(f"{name} has non-finite values in frames marked as detected")
    if (confidence < 0).any() or (confidence > 1).any():
        raise ValueError("confidence must lie in [0, 1]")


def require_hand(detected: np.ndarray, where: str, min_fraction: float) -> None:
    """Stop when too few frames have a hand: ValueError "hand found in k of N frames of <where>; need at least m"."""
    n, k = len(detected), int(np.sum(detected))
    need = max(2, int(np.ceil(min_fraction * n)))
    if k < need:
        raise ValueError(
            f"hand found in {k} of {n} frames of {where}; need at least {need} "
            f"(keypoints.min_detected_fraction = {min_fraction}): is a hand in view, and is hand.side right?"
        )


# ------------------------------------------------------------------------------------------------------ mediapipe
class MediaPipeDetector:
    """MediaPipe Hands (legacy solution API) on RGB uint8 frames, for one hand ``side``."""

    def __init__(self, side: str = "right", min_confidence: float = 0.3, static: bool = True):
        import mediapipe as mp

        if side not in ("right", "left"):
            raise ValueError(f"side must be 'right' or 'left', got {side!r}")
        self.side = side
        self._hands = mp.solutions.hands.Hands(
            static_image_mode=static, max_num_hands=2, min_detection_confidence=min_confidence, model_complexity=1
        )

    def __call__(self, rgb: np.ndarray) -> tuple[np.ndarray | None, float]:
        """One frame (H, W, 3) uint8 -> keypoints (21, 2) px of the best hand of ``side`` (or any hand), score."""
        h, w = rgb.shape[:2]
        flip = self.side == "left"
        image = rgb[:, ::-1] if flip else rgb
        result = self._hands.process(np.ascontiguousarray(image))
        if not result.multi_hand_landmarks:
            return None, 0.0
        candidates = []
        for landmarks, handedness in zip(result.multi_hand_landmarks, result.multi_handedness):
            c = handedness.classification[0]
            score = c.score if c.label == "Left" else 0.5 * (1 - c.score)  # a right hand, labelled as mirrored
            uv = np.array([[p.x * w, p.y * h] for p in landmarks.landmark])
            candidates.append((score, uv))
        score, uv = max(candidates, key=lambda item: item[0])
        if flip:
            uv[:, 0] = w - uv[:, 0]
        return uv, float(score)

    def close(self) -> None:
        self._hands.close()


def _crop_box(keypoints: np.ndarray, width: int, height: int) -> tuple[float, float, float]:
    """Square crop (centre x, centre y, side) around the keypoints (M, 21, 2) of nearby frames."""
    lo, hi = np.nanmin(keypoints.reshape(-1, 2), axis=0), np.nanmax(keypoints.reshape(-1, 2), axis=0)
    side = max(CROP_FACTOR * float(np.max(hi - lo)), MIN_CROP_PX)
    cx, cy = (lo + hi) / 2
    return float(np.clip(cx, 0, width)), float(np.clip(cy, 0, height)), side


def _detect_in_crop(detector: MediaPipeDetector, rgb: np.ndarray, box: tuple[float, float, float]):
    """Run ``detector`` on the square ``box`` of ``rgb`` scaled to CROP_SIZE; keypoints back in full-image px."""
    cx, cy, side = box
    scale = CROP_SIZE / side
    # affine map full image -> crop: p' = scale * (p - (c - side / 2))
    A = np.array([[scale, 0, -scale * (cx - side / 2)], [0, scale, -scale * (cy - side / 2)]])
    crop = cv2.warpAffine(rgb, A, (CROP_SIZE, CROP_SIZE), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    uv, score = detector(crop)
    if uv is None:
        return None, 0.0
    return uv / scale + np.array([cx - side / 2, cy - side / 2]), score


def detect_mediapipe(frames: np.ndarray, side: str = "right", min_confidence: float = 0.3, retry_crop: bool = True) -> Keypoints:
    """MediaPipe on every frame (N, H, W, 3) uint8, then a crop retry on the frames it missed."""
    n, h, w = frames.shape[:3]
    keypoints = np.full((n, NUM_KEYPOINTS, 2), np.nan)
    score = np.zeros(n)
    detector = MediaPipeDetector(side, min_confidence)
    try:
        for i, frame in enumerate(frames):
            uv, s = detector(frame)
            if uv is not None:
                keypoints[i], score[i] = uv, s
        found = np.flatnonzero(score > 0)
        if retry_crop and found.size:
            for i in np.flatnonzero(score == 0):
                before, after = found[found < i], found[found > i]
                near = [f for f in (before[-1:], after[:1]) if f.size]
                uv, s = _detect_in_crop(detector, frames[i], _crop_box(keypoints[np.concatenate(near)], w, h))
                if uv is not None:
                    keypoints[i], score[i] = uv, s
    finally:
        detector.close()
    detected = score > 0
    confidence = np.repeat(np.clip(score, 0, 1)[:, None], NUM_KEYPOINTS, axis=1)
    return Keypoints(keypoints, confidence, detected, "mediapipe", side, w, h)


# ---------------------------------------------------------------------------------------------------- groundtruth
def groundtruth_keypoints(
    uv: np.ndarray, width: int, height: int, side: str, noise_px: float = 0.0, outlier_rate: float = 0.0, seed: int = 0
) -> Keypoints:
    """True projections ``uv`` (N, 21, 2) plus N(0, noise_px²) per coordinate; a fraction ``outlier_rate`` of the
    keypoints (each independently) replaced by uniform random points of the ``width`` x ``height`` image."""
    uv = np.asarray(uv, dtype=np.float64)
    if uv.ndim != 3 or uv.shape[1:] != (NUM_KEYPOINTS, 2):
        raise ValueError(f"ground-truth keypoints must have shape (N, {NUM_KEYPOINTS}, 2), got {uv.shape}")
    if noise_px < 0 or not 0 <= outlier_rate <= 1:
        raise ValueError(f"need noise_px >= 0 and outlier_rate in [0, 1], got {noise_px}, {outlier_rate}")
    rng = np.random.default_rng(seed)
    noisy = uv + rng.normal(0.0, noise_px, uv.shape)
    outlier = rng.random(uv.shape[:2]) < outlier_rate
    noisy[outlier] = rng.uniform([0, 0], [width, height], (int(outlier.sum()), 2))
    n = len(uv)
    return Keypoints(noisy, np.ones((n, NUM_KEYPOINTS)), np.ones(n, bool), "groundtruth", side, width, height)


# ---------------------------------------------------------------------------------------------------- the stage
def overlay_picture(frames: np.ndarray, kp: Keypoints, count: int = 8) -> np.ndarray:
    """Contact sheet of ``count`` frames with their keypoints drawn; missed frames say so."""
    from hhor.viz import draw_keypoints, image_grid

    pick = np.linspace(0, len(frames) - 1, min(count, len(frames))).round().astype(int)
    images, captions = [], []
    for i in pick:
        images.append(draw_keypoints(frames[i], kp.keypoints[i]) if kp.detected[i] else frames[i])
        captions.append(f"frame {i}: " + (f"conf {kp.confidence[i].mean():.2f}" if kp.detected[i] else "missed"))
    return image_grid(images, captions)


def detect_keypoints(
    frames_dir: str | Path, out_dir: str | Path, cfg: KeypointsConfig = KeypointsConfig(), side: str = "right",
    capture_dir: str | Path | None = None,
) -> Keypoints:  # fmt: skip
    """Rule ``detect_keypoints``: write ``keypoints.npz`` and ``keypoints.jpg`` for the frames in ``frames_dir``.

    ``capture_dir`` is needed by the ``groundtruth`` detector (its ``gt/capture.npz``). Raises ValueError when
    the hand is found in fewer than ``cfg.min_detected_fraction`` of the frames.
    """
    from hhor.capture.groundtruth import at_frames, load_ground_truth
    from hhor.frames import load_frames
    from hhor.video import write_image

    frames, _, meta = load_frames(frames_dir)
    h, w = frames.shape[1:3]
    if cfg.detector == "groundtruth":
        if capture_dir is None:
            raise ValueError("keypoints.detector 'groundtruth' needs the capture directory (synthetic captures only)")
        gt = at_frames(load_ground_truth(capture_dir), meta["source_indices"], str(capture_dir))
        kp = groundtruth_keypoints(gt["keypoints_2d"] * float(meta.get("scale", 1.0)), w, h, side, cfg.noise_px, cfg.outlier_rate, cfg.seed)
    else:
        kp = detect_mediapipe(frames, side, cfg.min_confidence, cfg.retry_crop)
    require_hand(kp.detected, str(frames_dir), cfg.min_detected_fraction)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    kp.save(out_dir / "keypoints.npz")
    write_image(out_dir / "keypoints.jpg", overlay_picture(frames, kp))
    return kp
