"""2D hand keypoints per frame: the MediaPipe detector, a ground-truth detector for synthetic captures, and the
``keypoints.npz`` file that rule ``detect_keypoints`` writes.

Keypoints are the 21 MediaPipe landmarks (wrist, thumb 1-4, index 1-4, middle 1-4, ring 1-4, pinky 1-4) in
pixels (pixel centres at integer + 0.5, as :func:`hhor.camera.project`).

*MediaPipe* (legacy ``mediapipe.solutions.hands``, :func:`detect_mediapipe`). On a video the frames go, in order,
through MediaPipe's tracking (video) mode, which runs the palm detector only until it finds a hand and then
feeds each frame's landmarks forward as the next frame's region: real footage, where the palm detector misses
most single frames, is tracked through. Passes, each giving candidate hands per frame:

1. the full landmark model (``model_complexity=1``) and the lite one (``0``), each tracking over the full frames;
2. where ``retry_crop``: *crop tracking*, forward and backward over the sequence, each model: a square crop
   (:data:`CROP_FACTOR` x the larger side of the hand's keypoint box) around the hand of the frame (or, where the
   frame has none, this pass's hand of the previous frame in its direction), upscaled to :data:`CROP_SIZE`, is fed
   to a tracking instance. The hand stays near the crop's centre at a constant size, so the landmark model tracks
   it from crop to crop by itself through frames where the palm detector finds nothing (where it loses the hand,
   palm detection on the same crop is tried), and each tracked frame gives a second opinion;
3. *gap streams*: for every run of frames still without a hand, fresh crop-tracking streams start at the hands
   bordering the run and go into it (both models, crop factors :data:`GAP_CROP_FACTORS`).

A crop pass's hand whose size differs from the hand it was searched around by more than :data:`MAX_SIZE_CHANGE`
is a miss. On single images (``video=False``) passes 1 and 2 are static-image mode on the image and on a crop
around pass 1's hand.

Hand side. MediaPipe labels handedness as if the image were mirrored (selfie view), so in an ordinary camera
image a right hand is labelled "Left". With ``side="auto"`` each full-frame detection votes (the mirroring undone)
and the majority decides (:func:`decide_side`; ties: right); the decision and its votes are logged to stderr.

Which hand (:func:`select_hands`): candidates of one frame are grouped into hands by agreement (mean keypoint
distance below :data:`SAME_HAND` x the hand's size). Seeds are, per frame, the group of the wanted side (mean side
probability >= 0.5) with the most support; from the seeds, a neighbouring frame without a seed takes its group
nearest to the seed's hand if within :data:`CONTINUITY` x the hand's size, whatever its label (MediaPipe's
handedness flips on a fist seen from the back while the tracked hand stays the same). A group confidently of the
other side (below :data:`MIN_SIDE_PROBABILITY`) and not continuous with the wanted hand is another hand.

Confidence of keypoint k in a frame (:func:`combine_group`, :func:`keypoints_from_candidates`):

    confidence_k = q · a_k · b_k

``q`` the hand's identity score: its passes' mean probability of being the wanted side (MediaPipe's handedness
score, mirroring undone), or :data:`CONTINUITY_SCORE` for a hand kept by continuity against its label; ``a_k`` the
agreement of the passes at keypoint k, ``mean_m exp(-d_mk² / 2σ²)`` with d the distance of pass m to the combined
keypoint (the mean of two passes, the median of three or more) and σ = :data:`AGREEMENT_SIGMA` x the diagonal of
the hand's box (:data:`SINGLE_VIEW` when only one pass found the hand); ``b_k`` 0 for a keypoint outside the image
by more than ``border_margin_px`` (a hand cut by the border keeps its visible keypoints), else 1. A frame counts
as detected when at least ``min_keypoints`` keypoints have confidence > 0. MediaPipe's legacy API gives no
per-landmark or presence score; a tracked hand's presence is above MediaPipe's tracking threshold. The fit
(:mod:`hhor.hand.fit`) weights each keypoint's reprojection residual by its confidence.

*Ground truth* (synthetic captures only): the true projections of the rendered hand's keypoints, at the frames'
``source_indices``, plus Gaussian noise and a rate of outliers (uniform random image points), confidence 1.

``keypoints.npz``: ``keypoints`` (N, 21, 2) px, NaN where no hand; ``confidence`` (N, 21) in [0, 1], 0 where no
hand; ``detected`` (N,) bool; ``detector``, ``side`` (str, "right" or "left": the side decided when ``hand.side``
is auto); ``width``, ``height`` (int).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import cv2
import numpy as np

from hhor.config import KeypointsConfig

NUM_KEYPOINTS = 21
CROP_SIZE = 320  # side of the square crop the crop passes see, px
CROP_FACTOR = 2.0  # crop side / larger side of the hand's keypoint box
MIN_CROP_PX = 96
SAME_HAND = 0.25  # candidates whose mean keypoint distance is below this x the hand's size are one hand
AGREEMENT_SIGMA = 0.05  # sigma of the per-keypoint agreement, x the hand's size
SINGLE_VIEW = 0.5  # agreement of a keypoint only one pass saw
CROP_TRACKING = 0.3  # MediaPipe's min_tracking_confidence in the crop passes
MAX_SIZE_CHANGE = 1.6  # a crop pass's hand more than this factor larger or smaller than the hand searched for is a miss
GAP_CROP_FACTORS = (2.0, 2.6)  # crop factors of the gap streams
MAX_COAST = 2  # a crop pass keeps searching around its last hand for this many frames without one
CONTINUITY = 0.5  # a hand within this x the hand's size of a neighbouring frame's hand is the same hand
CONTINUITY_SCORE = 0.5  # identity score of a hand kept by continuity although MediaPipe labels it the other side
MIN_SIDE_PROBABILITY = 0.2  # a hand whose mean probability of being the wanted side is below this is the other hand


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


def frame_ranges(indices: Sequence[int]) -> str:
    """Sorted frame indices as ranges: [0, 1, 2, 5, 7, 8] -> "0-2, 5, 7-8" ("none" when empty)."""
    idx = sorted(int(i) for i in indices)
    if not idx:
        return "none"
    parts, first, last = [], idx[0], idx[0]
    for i in idx[1:] + [None]:
        if i is not None and i == last + 1:
            last = i
            continue
        parts.append(f"{first}" if first == last else f"{first}-{last}")
        if i is not None:
            first = last = i
    return ", ".join(parts)


def require_hand(detected: np.ndarray, where: str, min_fraction: float) -> None:
    """Stop when too few frames have a hand: ValueError "hand found in k of N frames of <where>; need at least m",
    naming the frames with and without a hand (as ranges) and what to try."""
    n, k = len(detected), int(np.sum(detected))
    need = max(2, int(np.ceil(min_fraction * n)))
    if k < need:
        raise ValueError(
            f"hand found in {k} of {n} frames of {where}; need at least {need} "
            f"(keypoints.min_detected_fraction = {min_fraction}). Frames with a hand: {frame_ranges(np.flatnonzero(detected))}; "
            f"without: {frame_ranges(np.flatnonzero(~np.asarray(detected, bool)))}. Look at the frames in {where}/images and "
            "keypoints.jpg, then try: the hand fully in view and in better light (a new capture), hand.side set to "
            "right or left if auto picked the wrong hand, or a lower keypoints.min_detected_fraction"
        )


# ------------------------------------------------------------------------------------------------------ mediapipe
MODELS = {"full": 1, "lite": 0}  # MediaPipe's model_complexity of each landmark model


@dataclass
class Candidate:
    """One hand MediaPipe found in one frame: keypoints (21, 2) px, probability that it is a right hand (in the
    camera image, mirroring undone), the pass that found it."""

    uv: np.ndarray
    p_right: float
    source: str


def camera_side_probability(label: str, score: float) -> float:
    """Probability that a hand MediaPipe labels ``label`` ("Left" / "Right") with ``score`` is a *right* hand in the
    camera image: MediaPipe labels as for a mirrored (selfie) image, so "Left" means a right hand."""
    if label not in ("Left", "Right"):
        raise ValueError(f"MediaPipe handedness label must be 'Left' or 'Right', got {label!r}")
    return float(score) if label == "Left" else 1.0 - float(score)


def decide_side(labels: Sequence[str], scores: Sequence[float] | None = None) -> tuple[str, dict[str, int]]:
    """Hand side from MediaPipe handedness labels over a sequence (one label per detected hand).

    Each label votes for the camera-image side (mirroring undone: "Left" votes right, "Right" votes left); labels
    whose ``scores`` are below 0.5 are uncertain and abstain. Returns the side with more votes (ties and no votes:
    "right") and the votes ``{"right": r, "left": l}``.
    """
    scores = np.ones(len(labels)) if scores is None else np.asarray(scores, float)
    if len(scores) != len(labels):
        raise ValueError(f"{len(labels)} labels but {len(scores)} scores")
    votes = {"right": 0, "left": 0}
    for label, score in zip(labels, scores):
        p = camera_side_probability(label, score)
        if p > 0.5:
            votes["right"] += 1
        elif p < 0.5:
            votes["left"] += 1
    return ("left" if votes["left"] > votes["right"] else "right"), votes


def border_confidence(uv: np.ndarray, width: int, height: int, margin_px: float = 0.0) -> np.ndarray:
    """(..., 21) 1 for keypoints ``uv`` (..., 21, 2) px inside the image grown by ``margin_px``, else 0 (also NaN)."""
    u, v = uv[..., 0], uv[..., 1]
    with np.errstate(invalid="ignore"):
        inside = (u >= -margin_px) & (u <= width + margin_px) & (v >= -margin_px) & (v <= height + margin_px)
    return inside.astype(np.float64)


def hand_size(uv: np.ndarray) -> float:
    """Diagonal of the box of keypoints ``uv`` (21, 2), px (at least 1)."""
    return max(float(np.linalg.norm(np.nanmax(uv, axis=0) - np.nanmin(uv, axis=0))), 1.0)


def group_candidates(candidates: Sequence[Candidate]) -> list[list[Candidate]]:
    """Candidates of one frame grouped into hands: a candidate joins the first group whose first member lies within
    mean keypoint distance :data:`SAME_HAND` x that member's hand size."""
    groups: list[list[Candidate]] = []
    for c in candidates:
        for g in groups:
            if np.mean(np.linalg.norm(c.uv - g[0].uv, axis=1)) < SAME_HAND * hand_size(g[0].uv):
                g.append(c)
                break
        else:
            groups.append([c])
    return groups


def side_probability(group: Sequence[Candidate], side: str) -> float:
    """Mean probability over a group's members of being a ``side`` hand."""
    if side not in ("right", "left"):
        raise ValueError(f"side must be 'right' or 'left', got {side!r}")
    return float(np.mean([c.p_right if side == "right" else 1.0 - c.p_right for c in group]))


def combine_group(group: Sequence[Candidate], q: float) -> tuple[np.ndarray, np.ndarray]:
    """Keypoints (21, 2) px and confidence (21,) of one hand seen by the passes in ``group`` with identity score
    ``q``: the members' mean (two members) or per-coordinate median (three or more, robust to one bad pass), and
    ``confidence_k = q · a_k`` with the agreement ``a_k`` of the module docstring."""
    uv = np.stack([c.uv for c in group])  # (M, 21, 2)
    mean = np.median(uv, axis=0) if len(group) > 2 else uv.mean(0)
    if len(group) == 1:
        agreement = np.full(NUM_KEYPOINTS, SINGLE_VIEW)
    else:
        d = np.linalg.norm(uv - mean, axis=-1)  # (M, 21)
        agreement = np.exp(-0.5 * (d / (AGREEMENT_SIGMA * hand_size(mean))) ** 2).mean(0)
    return mean, np.clip(q * agreement, 0.0, 1.0)


def _centre(group: Sequence[Candidate]) -> np.ndarray:
    return np.mean([c.uv.mean(0) for c in group], axis=0)


def select_hands(candidates: Sequence[Sequence[Candidate]], side: str, seed_probability: float = 0.5) -> list[tuple[list[Candidate], float] | None]:
    """Per frame, the hand of ``side`` among the candidates (the group of :func:`group_candidates`) and its identity
    score q, or None.

    Seeds: in each frame the group with the largest sum of side probabilities among those whose mean side
    probability is at least ``seed_probability`` (q = that mean). Then, frame by frame outward from the seeds (forward and
    backward until nothing changes), a frame without a hand takes the group nearest to the hand of a neighbouring
    frame if it lies within :data:`CONTINUITY` x that hand's size and its side probability is at least
    :data:`MIN_SIDE_PROBABILITY`, or at any side probability (q = :data:`CONTINUITY_SCORE`) — MediaPipe's handedness
    flips on a fist seen from its back while the tracked hand stays the same.
    """
    groups = [group_candidates(cs) for cs in candidates]
    chosen: list[tuple[list[Candidate], float] | None] = [None] * len(groups)
    for t, gs in enumerate(groups):
        scored = [(g, side_probability(g, side)) for g in gs]
        scored = [(g, p) for g, p in scored if p >= seed_probability]
        if scored:
            chosen[t] = max(scored, key=lambda gp: gp[1] * len(gp[0]))
    changed = True
    while changed:
        changed = False
        for order in (range(len(groups)), range(len(groups) - 1, -1, -1)):
            for t in order:
                if chosen[t] is not None or not groups[t]:
                    continue
                for nb in (t - 1, t + 1):
                    if not 0 <= nb < len(groups) or chosen[nb] is None:
                        continue
                    ref = chosen[nb][0]
                    size = hand_size(np.stack([c.uv for c in ref]).mean(0))
                    g = min(groups[t], key=lambda g: np.linalg.norm(_centre(g) - _centre(ref)))
                    if np.linalg.norm(_centre(g) - _centre(ref)) < CONTINUITY * size:
                        p = side_probability(g, side)
                        chosen[t] = (g, p if p >= MIN_SIDE_PROBABILITY else CONTINUITY_SCORE)
                        changed = True
                        break
    return chosen


def combine_candidates(candidates: Sequence[Candidate], side: str) -> tuple[np.ndarray | None, np.ndarray]:
    """The hand of ``side`` among one frame's candidates on its own (the seed rule of :func:`select_hands`) and its
    per-keypoint confidence without the border factor: keypoints (21, 2) px (None when none) and confidence (21,)."""
    pick = select_hands([candidates], side)[0]
    if pick is None:
        return None, np.zeros(NUM_KEYPOINTS)
    return combine_group(*pick)


class MediaPipeHands:
    """One MediaPipe Hands instance (legacy solution API): ``model`` "full" or "lite", tracking (``static`` False,
    frames must come in order) or static-image mode."""

    def __init__(self, model: str = "full", static: bool = False, min_confidence: float = 0.3, min_tracking: float = 0.5):
        import mediapipe as mp

        if model not in MODELS:
            raise ValueError(f"model must be one of {list(MODELS)}, got {model!r}")
        self.model = model
        self._hands = mp.solutions.hands.Hands(
            static_image_mode=static, max_num_hands=2, model_complexity=MODELS[model],
            min_detection_confidence=min_confidence, min_tracking_confidence=min_tracking,
        )  # fmt: skip

    def __call__(self, rgb: np.ndarray) -> list[tuple[np.ndarray, str, float]]:
        """One RGB uint8 image (H, W, 3) -> [(keypoints (21, 2) px, handedness label, score)] of the hands found."""
        h, w = rgb.shape[:2]
        result = self._hands.process(np.ascontiguousarray(rgb))
        if not result.multi_hand_landmarks:
            return []
        out = []
        for landmarks, handedness in zip(result.multi_hand_landmarks, result.multi_handedness):
            c = handedness.classification[0]
            out.append((np.array([[p.x * w, p.y * h] for p in landmarks.landmark]), c.label, float(c.score)))
        return out

    def close(self) -> None:
        self._hands.close()

    def __enter__(self) -> "MediaPipeHands":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def crop_box(uv: np.ndarray, factor: float | None = None) -> tuple[float, float, float]:
    """Square crop (centre x, centre y, side) px around keypoints ``uv`` (..., 21, 2): ``factor`` (None:
    :data:`CROP_FACTOR`) x the larger side of their box (at least :data:`MIN_CROP_PX`)."""
    factor = CROP_FACTOR if factor is None else factor
    pts = uv.reshape(-1, 2)
    pts = pts[np.isfinite(pts).all(1)]
    lo, hi = pts.min(0), pts.max(0)
    cx, cy = (lo + hi) / 2
    return float(cx), float(cy), max(factor * float(np.max(hi - lo)), MIN_CROP_PX)


def crop_image(rgb: np.ndarray, box: tuple[float, float, float], size: int = CROP_SIZE) -> tuple[np.ndarray, np.ndarray]:
    """The square ``box`` of ``rgb`` resampled to ``size`` x ``size`` (borders replicated) and the affine (2, 3) that
    maps full-image px to crop px: p' = s (p - (c - side / 2))."""
    cx, cy, side = box
    s = size / side
    A = np.array([[s, 0, -s * (cx - side / 2)], [0, s, -s * (cy - side / 2)]])
    return cv2.warpAffine(rgb, A, (size, size), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE), A


def _uncrop(uv: np.ndarray, A: np.ndarray) -> np.ndarray:
    return (uv - A[:, 2]) / A[0, 0]


def _full_frame_pass(frames: np.ndarray, model: str, static: bool, min_confidence: float) -> list[list[Candidate]]:
    tag = f"{model}{'-static' if static else ''}"
    with MediaPipeHands(model, static, min_confidence) as hands:
        return [[Candidate(uv, camera_side_probability(label, score), tag) for uv, label, score in hands(f)] for f in frames]


def _nearest(found: list[tuple[np.ndarray, str, float]], centre: np.ndarray, side: float):
    """The hand of ``found`` (crop px) nearest to ``centre`` within half the crop ``side``, or None."""
    best = min(found, key=lambda item: np.linalg.norm(np.nanmean(item[0], 0) - centre), default=None)
    if best is None or np.linalg.norm(np.nanmean(best[0], 0) - centre) > side / 2:
        return None
    return best


def _plausible(uv: np.ndarray, ref: np.ndarray) -> bool:
    """A crop pass's hand ``uv`` is kept only if its size is within a factor :data:`MAX_SIZE_CHANGE` of the
    reference hand ``ref`` it was searched around (a collapsed or exploded landmark set is a miss)."""
    ratio = hand_size(uv) / hand_size(ref)
    return 1 / MAX_SIZE_CHANGE <= ratio <= MAX_SIZE_CHANGE


def _crop_track(frames: np.ndarray, order: Sequence[int], anchors: Sequence[np.ndarray | None], model: str, tag: str,
                min_confidence: float, factor: float | None = None) -> list[tuple[int, Candidate]]:  # fmt: skip
    """Crop tracking over the frames ``order`` (module docstring, pass 2): the crop of frame t is centred on
    ``anchors[t]`` ((21, 2) px) or, where None, on this stream's last hand (at most :data:`MAX_COAST` frames back).
    Where tracking loses the hand, palm detection on the same crop (static mode) is tried. Returns (t, candidate)."""
    out: list[tuple[int, Candidate]] = []
    blank = np.zeros((CROP_SIZE, CROP_SIZE, 3), np.uint8)
    centre = np.array([CROP_SIZE / 2, CROP_SIZE / 2])
    last, coast = None, 0  # this stream's last hand (full-image px), frames since
    with MediaPipeHands(model, False, min_confidence, CROP_TRACKING) as hands, MediaPipeHands(model, True, min_confidence) as still:
        for t in order:
            ref = anchors[t] if anchors[t] is not None else (last if coast <= MAX_COAST else None)
            if ref is None:
                continue
            crop, A = crop_image(frames[t], crop_box(ref, factor))
            hit = _nearest(hands(crop), centre, CROP_SIZE)
            if hit is None or not _plausible(_uncrop(hit[0], A), ref):
                hands(blank)  # drop the tracking state: the next crop starts with palm detection
                hit = _nearest(still(crop), centre, CROP_SIZE)
                if hit is not None and not _plausible(_uncrop(hit[0], A), ref):
                    hit = None
            if hit is None:
                coast += 1
                continue
            uv = _uncrop(hit[0], A)
            out.append((t, Candidate(uv, camera_side_probability(hit[1], hit[2]), tag)))
            last, coast = uv, 1
    return out


def _runs(missing: np.ndarray) -> list[tuple[int, int]]:
    """Maximal runs [a, b] (inclusive) of True in ``missing`` (N,) bool."""
    idx = np.flatnonzero(missing)
    if not idx.size:
        return []
    cuts = np.flatnonzero(np.diff(idx) > 1)
    return list(zip(idx[np.r_[0, cuts + 1]].tolist(), idx[np.r_[cuts, len(idx) - 1]].tolist()))


def detect_mediapipe(
    frames: np.ndarray, side: str = "auto", min_confidence: float = 0.3, retry_crop: bool = True, video: bool = True,
    border_margin_px: float = 0.0, min_keypoints: int = 6, models: Sequence[str] = ("full", "lite"),
) -> Keypoints:  # fmt: skip
    """MediaPipe keypoints of frames (N, H, W, 3) uint8: a video in order (``video``) or unrelated images.

    ``side`` "right", "left" or "auto" (decided by :func:`decide_side` over the full-frame detections, logged to
    stderr with its votes). Passes, confidences and ``detected`` as in the module docstring.
    """
    if side not in ("auto", "right", "left"):
        raise ValueError(f"side must be 'auto', 'right' or 'left', got {side!r}")
    n, h, w = frames.shape[:3]
    candidates: list[list[Candidate]] = [[] for _ in range(n)]
    for model in models:
        for t, found in enumerate(_full_frame_pass(frames, model, not video, min_confidence)):
            candidates[t] += found
    full_frame = [c for cs in candidates for c in cs]
    labels = ["Left" if c.p_right >= 0.5 else "Right" for c in full_frame]
    scores = [max(c.p_right, 1 - c.p_right) for c in full_frame]
    decided, votes = decide_side(labels, scores)
    if side == "auto":
        side = decided
        print(f"hand side: auto -> {side} (MediaPipe handedness votes over {n} frames, mirroring undone: "
              f"right {votes['right']}, left {votes['left']})", file=sys.stderr)  # fmt: skip
    else:
        print(f"hand side: {side} (set by hand.side; MediaPipe's votes: right {votes['right']}, left {votes['left']})", file=sys.stderr)

    if retry_crop:
        anchors = [combine_group(*pick)[0] if pick else None for pick in select_hands(candidates, side, MIN_SIDE_PROBABILITY)]
        if video:
            n_list = list(range(n))
            for model in models:
                for reverse in (False, True):
                    order = n_list[::-1] if reverse else n_list
                    for t, c in _crop_track(frames, order, anchors, model, f"crop-{model}-{'bwd' if reverse else 'fwd'}", min_confidence):
                        candidates[t].append(c)
            # gaps: a fresh stream from each hand bordering a run of frames still without one, into the run
            hands_now = [combine_group(*pick)[0] if pick else None for pick in select_hands(candidates, side, MIN_SIDE_PROBABILITY)]
            for a, b in _runs(np.array([h is None for h in hands_now])):
                for start, order in ((a - 1, range(a - 1, b + 1)), (b + 1, range(b + 1, a - 2, -1))):
                    if not 0 <= start < n or hands_now[start] is None:
                        continue
                    seeds = [hands_now[start] if t == start else None for t in range(n)]
                    for model in models:
                        for factor in GAP_CROP_FACTORS:
                            for t, c in _crop_track(frames, [t for t in order if 0 <= t < n], seeds, model, f"gap-{model}-{factor}", min_confidence, factor):
                                if t != start:
                                    candidates[t].append(c)
        else:
            for model in models:
                with MediaPipeHands(model, True, min_confidence) as hands:
                    for t, ref in enumerate(anchors):
                        if ref is None:
                            continue
                        crop, A = crop_image(frames[t], crop_box(ref))
                        hit = _nearest(hands(crop), np.array([CROP_SIZE / 2, CROP_SIZE / 2]), CROP_SIZE)
                        if hit is not None:
                            candidates[t].append(Candidate(_uncrop(hit[0], A), camera_side_probability(hit[1], hit[2]), f"crop-{model}-static"))

    return keypoints_from_candidates(candidates, side, w, h, border_margin_px, min_keypoints)


def keypoints_from_candidates(candidates: Sequence[Sequence[Candidate]], side: str, width: int, height: int,
                              border_margin_px: float = 0.0, min_keypoints: int = 6) -> Keypoints:  # fmt: skip
    """The hand of ``side`` per frame (:func:`select_hands`, :func:`combine_group`) with the border factor: keypoints
    outside the ``width`` x ``height`` image by more than ``border_margin_px`` get confidence 0 (a hand cut by the
    border keeps its visible keypoints); frames with fewer than ``min_keypoints`` kept keypoints are not detected."""
    n = len(candidates)
    keypoints = np.full((n, NUM_KEYPOINTS, 2), np.nan)
    confidence = np.zeros((n, NUM_KEYPOINTS))
    for t, pick in enumerate(select_hands(candidates, side)):
        if pick is None:
            continue
        uv, conf = combine_group(*pick)
        conf = conf * border_confidence(uv, width, height, border_margin_px)
        if (conf > 0).sum() >= min_keypoints:
            keypoints[t], confidence[t] = uv, conf
    detected = (confidence > 0).sum(1) >= min_keypoints
    return Keypoints(keypoints, confidence, detected, "mediapipe", side, width, height)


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
def draw_keypoint_confidence(rgb: np.ndarray, uv: np.ndarray, confidence: np.ndarray) -> np.ndarray:
    """Keypoints ``uv`` (21, 2) px drawn with their ``confidence`` (21,): the skeleton between kept keypoints, each
    kept keypoint a disc coloured from red (confidence near 0) to green (1) with radius growing with confidence;
    dropped keypoints (confidence 0) as small grey crosses where they would be."""
    from hhor.viz import HAND_EDGES

    out = np.ascontiguousarray(rgb.copy())
    scale = max(1, round(max(out.shape[:2]) / 640))
    keep = confidence > 0
    pts = np.round(np.nan_to_num(uv, nan=-1e4)).astype(int)
    for a, b in HAND_EDGES:
        if keep[a] and keep[b]:
            cv2.line(out, tuple(pts[a]), tuple(pts[b]), (255, 255, 0), scale, cv2.LINE_AA)
    for p, c, k in zip(pts, confidence, keep):
        if k:
            colour = (int(255 * (1 - c)), int(255 * c), 0)
            cv2.circle(out, tuple(p), scale * int(2 + 3 * c), colour, -1, cv2.LINE_AA)
        else:
            cv2.drawMarker(out, tuple(p), (160, 160, 160), cv2.MARKER_TILTED_CROSS, 5 * scale, scale)
    return out


def overlay_picture(frames: np.ndarray, kp: Keypoints, count: int = 8) -> np.ndarray:
    """Contact sheet of ``count`` frames with their keypoints drawn by confidence (:func:`draw_keypoint_confidence`);
    captions give the mean confidence of the kept keypoints and how many were kept; missed frames say so."""
    from hhor.viz import image_grid

    pick = np.linspace(0, len(frames) - 1, min(count, len(frames))).round().astype(int)
    images, captions = [], []
    for i in pick:
        c = kp.confidence[i]
        images.append(draw_keypoint_confidence(frames[i], kp.keypoints[i], c) if kp.detected[i] else frames[i])
        kept = c > 0
        captions.append(f"frame {i}: " + (f"conf {c[kept].mean():.2f}, {kept.sum()}/21 kept" if kp.detected[i] else "missed"))
    return image_grid(images, captions)


def detect_keypoints(
    frames_dir: str | Path, out_dir: str | Path, cfg: KeypointsConfig = KeypointsConfig(), side: str = "auto",
    capture_dir: str | Path | None = None,
) -> Keypoints:  # fmt: skip
    """Rule ``detect_keypoints``: write ``keypoints.npz`` and ``keypoints.jpg`` for the frames in ``frames_dir``.

    ``side`` is ``hand.side``: "auto" lets MediaPipe's handedness decide (logged to stderr); the ``groundtruth``
    detector takes a synthetic capture's rendered side (``gt/info.json``) instead. ``capture_dir`` is needed by the
    ``groundtruth`` detector (its ``gt/capture.npz``). Raises ValueError when the hand is found in fewer than
    ``cfg.min_detected_fraction`` of the frames (naming the frames and what to try).
    """
    import json

    from hhor.capture.groundtruth import at_frames, load_ground_truth
    from hhor.frames import load_frames
    from hhor.video import write_image

    frames, _, meta = load_frames(frames_dir)
    h, w = frames.shape[1:3]
    if cfg.detector == "groundtruth":
        if capture_dir is None:
            raise ValueError("keypoints.detector 'groundtruth' needs the capture directory (synthetic captures only)")
        if side == "auto":
            info = Path(capture_dir) / "gt" / "info.json"
            side = json.loads(info.read_text()).get("side", "right") if info.is_file() else "right"
        gt = at_frames(load_ground_truth(capture_dir), meta["source_indices"], str(capture_dir))
        kp = groundtruth_keypoints(gt["keypoints_2d"] * float(meta.get("scale", 1.0)), w, h, side, cfg.noise_px, cfg.outlier_rate, cfg.seed)
    else:
        kp = detect_mediapipe(frames, side, cfg.min_confidence, cfg.retry_crop, cfg.tracking, cfg.border_margin_px, cfg.min_keypoints)
        k = int(kp.detected.sum())
        print(f"hand found in {k} of {len(frames)} frames of {frames_dir}; missed: {frame_ranges(np.flatnonzero(~kp.detected))}", file=sys.stderr)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    write_image(out_dir / "keypoints.jpg", overlay_picture(frames, kp))  # written first: it shows what went wrong
    require_hand(kp.detected, str(frames_dir), cfg.min_detected_fraction)
    kp.save(out_dir / "keypoints.npz")
    return kp
