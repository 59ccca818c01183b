"""Feature bundle adjustment of the hand-fit cameras (not in the paper).

The hand fit places each camera from 21 detected keypoints, and MediaPipe's view-dependent bias (about 10 px on
the synthetic captures) leaves those cameras about 10° off. The hand and the object move as one rigid body in
front of the static camera, so image features on the foreground constrain the relative cameras far more densely.
:func:`refine_cameras`:

1. detects SIFT features in each observed frame inside its foreground (:func:`hhor.masks.foreground.foreground_mask`
   against the background photo), on the foreground's bounding box upsampled ``feature_upsample`` times (the
   object is small in the frame);
2. matches each observed frame with the next ``feature_gap`` observed frames (Lowe's ratio test), keeps the matches
   consistent with an essential matrix (RANSAC, :data:`RANSAC_PX`) and chains them into tracks, nearest frames
   first (a match that would put two features of one frame into a track is skipped);
3. triangulates each track from the hand-fit cameras (least-squares intersection of its rays);
4. refines cameras and points jointly by Levenberg–Marquardt on the Schur complement (:func:`bundle_adjust`):

       E = Σ_obs s_f² log(1 + |π(R_t X_p + T_t) − u|² / s_f²) + w · Σ_t,k c_tk s_h² log(1 + |π(R_t J_k + T_t) − u_tk|² / s_h²)

   with the Cauchy scale s_f annealed through :data:`FEATURE_SCALES_PX`, ``J`` the fitted hand's canonical
   keypoints (fixed), ``u_tk``, ``c_tk`` their detections and confidences, s_h = ``robust_scale_px`` and
   w = ``feature_anchor_weight`` × :data:`ANCHOR_BOOST` (relaxed along with s_f). The hand term fixes the gauge
   (the hand's frame and size); the features fix the relative motion.

Measured on the rendered captures (``bench/bench_hand_fit.py``): see docs/results/hand.md. Features cannot tell the
cameras apart on their own: on a small, far object (a 7 cm orange at 46 cm) two views carry the bas-relief
ambiguity, so the hand term stays necessary.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from hhor.config import FitConfig, MasksConfig
from hhor.masks.foreground import BackgroundModel, foreground_mask

RANSAC_PX = 1.5  # essential-matrix inlier threshold of a match
RATIO = 0.8  # Lowe's ratio test
MIN_MATCHES = 8  # frame pairs with fewer verified matches add none
MIN_TRACKS = 30  # fewer tracks in all: the refinement is skipped
FEATURE_SCALES_PX = (8.0, 3.0, 1.5)  # Cauchy scale s_f of the feature residual, one LM run each ...
ANCHOR_BOOST = (10.0, 3.0, 1.0)  # ... with the hand term this many times feature_anchor_weight: the features settle
# near the hand's cameras before the anchor relaxes (own captures, median over 8: 6.6° against 6.5° without, but
# mean 7.4° against 8.1° and no capture worse than the fit alone; bottle 13.1° -> 7.3°; webxr captures: mean 8.0°
# against 8.4°, webxr cat 8.5° against 8.4° for the fit alone)
LM_ITERATIONS = 100  # per scale


@dataclass
class Tracks:
    """Feature tracks: observation ``i`` sees track ``track[i]`` in frame ``frame[i]`` at ``uv[i]`` (px).

    frame (n,) int, track (n,) int in [0, count), uv (n, 2) float; every track has ≥ 2 observations in distinct frames.
    """

    frame: np.ndarray
    track: np.ndarray
    uv: np.ndarray

    @property
    def count(self) -> int:
        return int(self.track.max()) + 1 if len(self.track) else 0


# ------------------------------------------------------------------------------------------------------ features
def frame_features(frame: np.ndarray, foreground: np.ndarray, upsample: float) -> tuple[np.ndarray, np.ndarray]:
    """SIFT keypoints (k, 2) px of the full frame and descriptors (k, 128) inside ``foreground`` (H, W) bool;
    the foreground's bounding box (plus 8 px) is upsampled ``upsample`` times before detection."""
    ys, xs = np.nonzero(foreground)
    if len(xs) == 0:
        return np.zeros((0, 2)), np.zeros((0, 128), np.float32)
    h, w = foreground.shape
    x0, x1 = max(xs.min() - 8, 0), min(xs.max() + 9, w)
    y0, y1 = max(ys.min() - 8, 0), min(ys.max() + 9, h)
    grey = cv2.cvtColor(frame[y0:y1, x0:x1], cv2.COLOR_RGB2GRAY)
    mask = cv2.dilate(foreground[y0:y1, x0:x1].astype(np.uint8), np.ones((5, 5), np.uint8))
    grey = cv2.resize(grey, None, fx=upsample, fy=upsample, interpolation=cv2.INTER_CUBIC)
    mask = cv2.resize(mask, (grey.shape[1], grey.shape[0]), interpolation=cv2.INTER_NEAREST)
    keypoints, descriptors = cv2.SIFT_create(contrastThreshold=0.02).detectAndCompute(grey, mask)
    if descriptors is None:
        return np.zeros((0, 2)), np.zeros((0, 128), np.float32)
    # pixel centres: x_full = (x_up + 0.5) / upsample - 0.5 + x0
    uv = (np.array([k.pt for k in keypoints], np.float64) + 0.5) / upsample - 0.5 + np.array([x0, y0])
    return uv, descriptors


def verified_matches(uv_a, des_a, uv_b, des_b, K: np.ndarray) -> np.ndarray:
    """(m, 2) index pairs of ratio-tested matches consistent with one essential matrix (none if < MIN_MATCHES)."""
    if len(uv_a) < MIN_MATCHES or len(uv_b) < MIN_MATCHES:
        return np.zeros((0, 2), int)
    knn = cv2.BFMatcher(cv2.NORM_L2).knnMatch(des_a, des_b, k=2)
    good = np.array([(p[0].queryIdx, p[0].trainIdx) for p in knn if len(p) == 2 and p[0].distance < RATIO * p[1].distance])
    if len(good) < MIN_MATCHES:
        return np.zeros((0, 2), int)
    _, inlier = cv2.findEssentialMat(uv_a[good[:, 0]], uv_b[good[:, 1]], K, cv2.RANSAC, 0.999, RANSAC_PX)
    if inlier is None or inlier.sum() < MIN_MATCHES:
        return np.zeros((0, 2), int)
    return good[inlier.ravel() > 0]


def chain_tracks(counts: list[int], matches: dict[tuple[int, int], np.ndarray], uvs: list[np.ndarray]) -> Tracks:
    """Union the pairwise matches into tracks. ``counts[f]`` features in frame f; ``matches[(f, g)]`` (m, 2) index
    pairs between frames f and g, merged in order of the frame gap ``g − f`` (nearest first); ``uvs[f]``
    (counts[f], 2). A match that would put two features of one frame into a track is skipped; tracks seen in one
    frame only are dropped."""
    offset = np.concatenate([[0], np.cumsum(counts)]).astype(int)
    frame = np.repeat(np.arange(len(counts)), counts)
    parent = np.arange(offset[-1])
    frames_of = {}  # root -> set of frames of its track (absent: the single feature's own frame)

    def root(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for (f, g) in sorted(matches, key=lambda fg: (fg[1] - fg[0], fg)):
        for a, b in matches[(f, g)]:
            ra, rb = root(offset[f] + a), root(offset[g] + b)
            if ra == rb:
                continue
            fa, fb = frames_of.get(ra, {int(frame[ra])}), frames_of.get(rb, {int(frame[rb])})
            if fa & fb:
                continue
            parent[ra] = rb
            frames_of[rb] = fa | fb
            frames_of.pop(ra, None)
    roots = np.array([root(a) for a in range(offset[-1])], int)
    _, track = np.unique(roots, return_inverse=True)
    keep = np.bincount(track)[track] >= 2
    uv = np.concatenate(uvs)[keep] if len(uvs) else np.zeros((0, 2))
    return Tracks(frame[keep], np.unique(track[keep], return_inverse=True)[1], uv)


def triangulate(R: np.ndarray, T: np.ndarray, K: np.ndarray, tracks: Tracks) -> np.ndarray:
    """(P, 3) points closest (least squares) to the rays of each track's observations; R (N, 3, 3), T (N, 3)."""
    centres = -np.einsum("nji,nj->ni", R, T)
    rays = np.concatenate([tracks.uv, np.ones((len(tracks.uv), 1))], 1) @ np.linalg.inv(K).T
    d = np.einsum("nji,nj->ni", R[tracks.frame], rays)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    M = np.eye(3) - d[:, :, None] * d[:, None, :]  # projector orthogonal to each ray
    A = _sum_by(tracks.track, M, tracks.count)
    b = _sum_by(tracks.track, (M @ centres[tracks.frame][:, :, None])[..., 0], tracks.count)
    return np.linalg.solve(A + 1e-12 * np.eye(3), b[..., None])[..., 0]


# ---------------------------------------------------------------------------------------------- bundle adjustment
def _skew(v: np.ndarray) -> np.ndarray:
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2], out[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    out[..., 1, 0], out[..., 2, 0], out[..., 2, 1] = v[..., 2], -v[..., 1], v[..., 0]
    return out


def project_with_jacobians(R, T, X, K) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """uv (n, 2) of p = R X + T for R (n, 3, 3), T (n, 3), X (n, 3); d uv / d(ω, δT) (n, 2, 6) for the update
    R ← exp(ω) R, T ← T + δT; d uv / dX (n, 2, 3). Depth is clamped at 0.1 mm."""
    RX = np.einsum("nij,nj->ni", R, X)
    p = RX + T
    z = np.maximum(p[:, 2], 1e-4)
    f = np.array([K[0, 0], K[1, 1]])
    uv = p[:, :2] / z[:, None] * f + K[:2, 2]
    Jp = np.zeros((len(p), 2, 3))
    Jp[:, 0, 0], Jp[:, 1, 1] = f[0] / z, f[1] / z
    Jp[:, :, 2] = -f * p[:, :2] / z[:, None] ** 2
    return uv, np.concatenate([Jp @ -_skew(RX), Jp], axis=2), Jp @ R


@dataclass
class Anchor:
    """The hand term of :func:`bundle_adjust`: canonical points ``points`` (N, k, 3) seen in frame t at ``uv``
    (N, k, 2) px with confidence ``conf`` (N, k) (0: unused), Cauchy scale ``scale_px``, weight ``weight``."""

    points: np.ndarray
    uv: np.ndarray
    conf: np.ndarray
    scale_px: float
    weight: float

    def residuals(self, R, T, K):
        """Per-point frame index (n,), camera Jacobian (n, 2, 6), residual (n, 2), IRLS weight (n,) and cost."""
        cam, k = np.nonzero(self.conf > 0)
        uv, Jc, _ = project_with_jacobians(R[cam], T[cam], self.points[cam, k], K)
        e = uv - self.uv[cam, k]
        r2 = (e**2).sum(1) / self.scale_px**2
        w = self.weight * self.conf[cam, k]
        return cam, Jc, e, w / (1 + r2), float((w * self.scale_px**2 * np.log1p(r2)).sum())


def _cost(R, T, X, tracks: Tracks, K, scale: float, anchor: Anchor | None) -> tuple[float, tuple | None]:
    """E of the module docstring, and the anchor's :meth:`Anchor.residuals` at (R, T) (None without an anchor),
    which the next Levenberg–Marquardt step reuses when this state is accepted."""
    e = project_with_jacobians(R[tracks.frame], T[tracks.frame], X[tracks.track], K)[0] - tracks.uv
    cost = float((scale**2 * np.log1p((e**2).sum(1) / scale**2)).sum())
    anchor_terms = anchor.residuals(R, T, K) if anchor is not None else None
    return cost + (anchor_terms[4] if anchor_terms is not None else 0.0), anchor_terms


def _sum_by(index: np.ndarray, values: np.ndarray, size: int) -> np.ndarray:
    """(size, ...) sums of ``values`` (n, ...) grouped by ``index`` (n,) in [0, size) (np.add.at, but fast)."""
    flat = values.reshape(len(values), -1)
    out = np.stack([np.bincount(index, weights=flat[:, k], minlength=size) for k in range(flat.shape[1])], axis=1)
    return out.reshape((size,) + values.shape[1:])


def _track_pairs(tracks: Tracks) -> tuple[np.ndarray, np.ndarray]:
    """All ordered pairs (a, b) of observations of the same track (a == b included)."""
    order = np.argsort(tracks.track, kind="stable")
    lengths = np.bincount(tracks.track)
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    pa, pb = [], []
    for L in np.unique(lengths):
        idx = order[starts[lengths == L][:, None] + np.arange(L)]  # (tracks of length L, L)
        pa.append(np.repeat(idx, L, axis=1).ravel())
        pb.append(np.tile(idx, (1, L)).ravel())
    return np.concatenate(pa), np.concatenate(pb)


def bundle_adjust(R, T, X, tracks: Tracks, K, scale_px: float, anchor: Anchor | None = None, iterations: int = LM_ITERATIONS):
    """Levenberg–Marquardt on E of the module docstring with IRLS weights for the Cauchy loss; the points are
    eliminated by the Schur complement, so each step solves a dense (6N, 6N) system. R (N, 3, 3), T (N, 3),
    X (P, 3); returns the refined (R, T, X) and the final E. Frames without observations keep their camera
    (damped to zero update) unless the anchor moves them."""
    n, P = len(R), len(X)
    cam, pt = tracks.frame, tracks.track
    pa, pb = _track_pairs(tracks)
    lam, (cost, anchor_terms) = 1e-3, _cost(R, T, X, tracks, K, scale_px, anchor)
    for _ in range(iterations):
        uv, Jc, JX = project_with_jacobians(R[cam], T[cam], X[pt], K)
        e = uv - tracks.uv
        w = 1.0 / (1.0 + (e**2).sum(1) / scale_px**2)
        JcT, JXT = Jc.transpose(0, 2, 1), JX.transpose(0, 2, 1)
        Hcc = _sum_by(cam, w[:, None, None] * (JcT @ Jc), n)
        gc = _sum_by(cam, w[:, None] * (JcT @ e[:, :, None])[..., 0], n)
        if anchor_terms is not None:
            acam, aJ, ae, aw, _ = anchor_terms
            aJT = aJ.transpose(0, 2, 1)
            Hcc += _sum_by(acam, aw[:, None, None] * (aJT @ aJ), n)
            gc += _sum_by(acam, aw[:, None] * (aJT @ ae[:, :, None])[..., 0], n)
        Hpp = _sum_by(pt, w[:, None, None] * (JXT @ JX), P)
        gp = _sum_by(pt, w[:, None] * (JXT @ e[:, :, None])[..., 0], P)
        Hcp = w[:, None, None] * (JcT @ JX)  # (obs, 6, 3)
        improved = False
        while lam < 1e10:
            Hpp_inv = np.linalg.inv(Hpp + lam * np.einsum("pii->pi", Hpp)[:, :, None] * np.eye(3) + 1e-12 * np.eye(3))
            HcpW = Hcp @ Hpp_inv[pt]  # (obs, 6, 3): H_cp H_pp⁻¹ per observation
            S = -_sum_by(cam[pa] * n + cam[pb], HcpW[pa] @ Hcp[pb].transpose(0, 2, 1), n * n).reshape(n, n, 6, 6)
            S[np.arange(n), np.arange(n)] += Hcc + (lam * np.einsum("nii->ni", Hcc) + 1e-9)[:, :, None] * np.eye(6)
            rhs = _sum_by(cam, (HcpW @ gp[pt][:, :, None])[..., 0], n) - gc
            dc = np.linalg.solve(S.transpose(0, 2, 1, 3).reshape(6 * n, 6 * n), rhs.ravel()).reshape(n, 6)
            bp = -gp - _sum_by(pt, (Hcp.transpose(0, 2, 1) @ dc[cam][:, :, None])[..., 0], P)
            R_new = Rotation.from_rotvec(dc[:, :3]).as_matrix() @ R
            T_new, X_new = T + dc[:, 3:], X + np.einsum("pij,pj->pi", Hpp_inv, bp)
            cost_new, anchor_terms_new = _cost(R_new, T_new, X_new, tracks, K, scale_px, anchor)
            if cost_new < cost:
                improved, gain = True, (cost - cost_new) / max(cost, 1e-12)
                R, T, X, cost, lam = R_new, T_new, X_new, cost_new, max(lam / 3, 1e-9)
                anchor_terms = anchor_terms_new
                break
            lam *= 4
        if not improved or gain < 1e-7:
            break
    return R, T, X, cost


# ------------------------------------------------------------------------------------------------------- the stage
def refine_cameras(
    frames: np.ndarray, bg: np.ndarray, K: np.ndarray, R: np.ndarray, T: np.ndarray, observed: np.ndarray,
    hand_points: np.ndarray, detections: np.ndarray, confidence: np.ndarray, cfg: FitConfig = FitConfig(),
    masks_cfg: MasksConfig = MasksConfig(),
) -> tuple[np.ndarray, np.ndarray, dict]:  # fmt: skip
    """Refine the cameras of the observed frames (method in the module docstring).

    frames (N, H, W, 3) uint8, bg (H, W, 3) uint8, K (3, 3); R (N, 3, 3), T (N, 3) canonical → camera;
    observed (N,) bool; hand_points (N, 21, 3) the fitted hand's canonical keypoints; detections (N, 21, 2) px
    and confidence (N, 21). Returns the new (R, T) (unobserved frames unchanged) and a JSON-ready summary. With
    fewer than :data:`MIN_TRACKS` tracks the cameras are returned unchanged and ``applied`` is False.
    """
    ids = np.flatnonzero(observed)
    background = BackgroundModel(bg, masks_cfg)
    features = [frame_features(frames[i], foreground_mask(frames[i], background), cfg.feature_upsample) for i in ids]
    matches = {}
    for a in range(len(ids)):
        for b in range(a + 1, min(a + 1 + cfg.feature_gap, len(ids))):
            pairs = verified_matches(*features[a], *features[b], K)
            if len(pairs):
                matches[(a, b)] = pairs
    tracks = chain_tracks([len(f[0]) for f in features], matches, [f[0] for f in features])
    info = {"features_per_frame_median": float(np.median([len(f[0]) for f in features])) if len(ids) else 0.0,
            "matched_pairs": len(matches), "tracks": tracks.count, "observations": int(len(tracks.frame))}  # fmt: skip
    if tracks.count < MIN_TRACKS:
        return R, T, {**info, "applied": False, "reason": f"only {tracks.count} feature tracks (need {MIN_TRACKS})"}
    Ro, To = R[ids].copy(), T[ids].copy()
    X = triangulate(Ro, To, K, tracks)
    conf = np.nan_to_num(confidence[ids]) * np.isfinite(detections[ids]).all(-1)
    for scale, boost in zip(FEATURE_SCALES_PX, ANCHOR_BOOST):
        anchor = Anchor(hand_points[ids], np.nan_to_num(detections[ids]), conf, cfg.robust_scale_px, cfg.feature_anchor_weight * boost)
        Ro, To, X, cost = bundle_adjust(Ro, To, X, tracks, K, scale, anchor)
    residual = np.linalg.norm(project_with_jacobians(Ro[tracks.frame], To[tracks.frame], X[tracks.track], K)[0] - tracks.uv, axis=1)
    R_out, T_out = R.copy(), T.copy()
    R_out[ids], T_out[ids] = Ro, To
    turned = Rotation.from_matrix(np.einsum("nij,nkj->nik", Ro, R[ids])).magnitude()
    return R_out, T_out, {**info, "applied": True, "feature_residual_px_median": float(np.median(residual)),
                          "rotation_change_deg_median": float(np.degrees(np.median(turned))), "energy": cost}  # fmt: skip
