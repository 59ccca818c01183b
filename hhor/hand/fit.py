"""Whole-sequence hand fit: 2D keypoints of every frame -> hand pose θ, shape β and one camera per frame.

The hand is static in its canonical frame (the hand model's frame, also the world frame of the
reconstruction); frame t sees it through ``x_cam = R_t x + T_t``. With θ, β shared by all frames
(``share_hand_params``, the paper's choice) the fit minimises

    E = E_2D + w_temporal · E_t + w_reg · E_reg
    E_2D  = Σ_t Σ_j c_tj · s² · log(1 + |π(R_t X_j(θ, β) + T_t) − u_tj|² / s²)
    E_t   = Σ_t (||R_t − R_t'||_F² + ||T_t − T_t'||²) / (t − t')   (t' the previous observed frame)
    E_reg = Σ_t ||θ_t||² + ||β_t||²                      (θ_t = θ, β_t = β when shared)

over the observed frames, with c the keypoint confidences, f the focal length and s = ``robust_scale_px``.
Deviations from the paper, and why: E_2D is in px² (as written above, Cauchy-scaled); its square is
replaced by the Cauchy loss (quadratic below s, logarithmic above), which makes the fit robust to detector
outliers; E_t uses squared differences (a smooth energy for LBFGS), divided by the frame gap so that a
smooth motion costs the same across missed or rejected frames. Frames without a detection take no part
in the optimisation: their cameras are interpolated afterwards (SLERP of R, linear T, the nearest observed
camera before the first / after the last observation, optionally turned on at the observed rotation rate:
``extrapolate_frames``) and flagged ``observed = False``.

Optimisation (torch, float64, LBFGS with strong-Wolfe line search): every observed frame is initialised by
PnP against the keypoints of the initial hand (the model's mean pose ``hands_mean``, β = 0), choosing among
IPPE on the palm points (wrist and MCPs, placed independently of θ) the solution of least robust
reprojection cost over all points;
stage 1 optimises R, T only; stage 2 everything; then each frame is re-initialised by PnP against the fitted
hand (kept where it lowers the cost: this repairs frames that fell into the palm-flip ambiguity) and stage 2
runs once more. Last, frames whose mean reprojection error exceeds ``reject_factor`` × the sequence median
(detections garbled as a whole, typically palm-facing frames where the object hides the palm) are dropped,
their cameras interpolated as for missed frames, and stage 2 runs a third time on the rest (not in the paper).
``w_temporal`` is not the paper's 1e-4 (see :class:`hhor.config.FitConfig`).

With ``refine_features`` (the default; not in the paper) the stage then bundle-adjusts the observed cameras with
feature tracks on the foreground, anchored by the fitted hand's keypoints (:func:`refine_fit`,
:mod:`hhor.hand.bundle`), and interpolates the unobserved ones again.
"""

from __future__ import annotations

import dataclasses
import itertools
import time
from dataclasses import dataclass, field

import cv2
import numpy as np
import torch
from scipy.spatial.transform import Rotation, Slerp

from hhor.camera import default_intrinsics, project, world_to_camera
from hhor.config import FitConfig, MasksConfig
from hhor.hand.bundle import refine_cameras
from hhor.hand.keypoints import Keypoints
from hhor.hand.model import NUM_BETAS, NUM_POSE, HandLayer, HandModelData, axis_angle_to_matrix

PALM = [0, 5, 9, 13, 17]  # wrist and finger MCPs: nearly rigid and nearly coplanar whatever the grasp
EXTRAPOLATE_WINDOW = 6  # frames: the observed ones this close to an end give the rotation rate continued past it


@dataclass
class HandFit:
    """Result of :func:`fit_sequence` (N frames; layout of ``fit.npz``).

    ``pose`` (45,) / ``betas`` (10,) when shared, (N, 45) / (N, 10) per frame otherwise; ``R`` (N, 3, 3),
    ``T`` (N, 3) canonical -> camera; ``joints`` (N, 16, 3) MANO order and ``keypoints`` (N, 21, 3) MediaPipe
    order, camera frame; ``keypoints_2d`` (N, 21, 2) their projections; ``vertices`` (V, 3) the fitted hand in
    the canonical frame (per-frame fits: the hand of the mean θ, β); ``faces`` (F, 3); ``observed`` (N,) bool
    (detected and not rejected as an outlier frame);
    ``reprojection_error`` (N,) px, mean over keypoints with confidence > 0 (NaN where not observed);
    ``energy`` the value of E after each stage; ``seconds`` the fitting time; ``side`` the hand model's side
    ("right" / "left", the side detect_keypoints decided when ``hand.side`` is auto; stored in ``fit.npz``).
    """

    K: np.ndarray
    pose: np.ndarray
    betas: np.ndarray
    R: np.ndarray
    T: np.ndarray
    joints: np.ndarray
    keypoints: np.ndarray
    keypoints_2d: np.ndarray
    vertices: np.ndarray
    faces: np.ndarray
    observed: np.ndarray
    reprojection_error: np.ndarray
    energy: dict = field(default_factory=dict)
    seconds: float = 0.0
    side: str = "right"

    @property
    def w2c(self) -> np.ndarray:
        """(N, 4, 4) canonical -> camera."""
        return world_to_camera(self.R, self.T)


# ------------------------------------------------------------------------------------------------------- energy
def project_torch(points: torch.Tensor, K: torch.Tensor) -> torch.Tensor:
    """(..., 3) camera-frame points -> (..., 2) px; depth clamped at 1 mm so points behind stay finite."""
    z = points[..., 2:3].clamp(min=1e-3)
    return (points[..., :2] / z) * torch.stack([K[0, 0], K[1, 1]]) + K[:2, 2]


class SequenceEnergy(torch.nn.Module):
    """E of the module docstring over M observed frames; parameters ``pose``, ``betas``, ``rotvec``, ``depth``, ``centre``.

    Args:
        layer: the hand model (float64).
        uv: (M, 21, 2) detected keypoints, px. conf: (M, 21) confidences (0 drops a keypoint).
        K: (3, 3). pose0 (45,), betas0 (10,), rotvec0 (M, 3), transl0 (M, 3): the initial values.
    """

    def __init__(self, layer, uv, conf, K, pose0, betas0, rotvec0, transl0, cfg: FitConfig, frames=None):
        super().__init__()
        m = len(uv)
        # (M,) frame numbers of the observed frames, for the gaps in E_t (default: consecutive)
        self.frames = torch.as_tensor(np.arange(m) if frames is None else np.asarray(frames), dtype=torch.float64)
        rows = 1 if cfg.share_hand_params else m
        self.layer, self.cfg, self.m = layer, cfg, m
        as_t = lambda a: torch.tensor(np.asarray(a, dtype=np.float64))  # noqa: E731
        self.uv, self.conf, self.K = as_t(uv), as_t(np.nan_to_num(conf) * np.isfinite(uv).all(-1)), as_t(K)
        self.uv = torch.nan_to_num(self.uv)
        self.pose = torch.nn.Parameter(as_t(np.broadcast_to(pose0, (rows, NUM_POSE))).clone())
        self.betas = torch.nn.Parameter(as_t(np.broadcast_to(betas0, (rows, NUM_BETAS))).clone())
        self.rotvec = torch.nn.Parameter(as_t(rotvec0).clone())
        t0 = as_t(transl0)
        self.depth = torch.nn.Parameter(torch.log(t0[:, 2:3].clamp(min=1e-3)))
        self.centre = torch.nn.Parameter(t0[:, :2] / t0[:, 2:3].clamp(min=1e-3))

    @property
    def transl(self) -> torch.Tensor:
        """(M, 3) T_t, parameterised as exp(depth) · (centre, 1) (the projection of the canonical origin and
        its log depth: all of similar influence on the image, which LBFGS converges on much faster)."""
        return torch.exp(self.depth) * torch.cat([self.centre, torch.ones_like(self.depth)], dim=1)

    def set_camera(self, i: int, rotvec, transl) -> None:
        """Set R_i, T_i (no gradient)."""
        with torch.no_grad():
            t = torch.as_tensor(np.asarray(transl, dtype=np.float64))
            self.rotvec[i] = torch.as_tensor(np.asarray(rotvec, dtype=np.float64))
            self.depth[i] = torch.log(t[2:3].clamp(min=1e-3))
            self.centre[i] = t[:2] / t[2].clamp(min=1e-3)

    def camera_parameters(self) -> list[torch.nn.Parameter]:
        return [self.rotvec, self.depth, self.centre]

    def hand(self):
        """Canonical keypoints (rows, 21, 3) and the full layer output."""
        out = self.layer(self.pose, self.betas)
        return out.keypoints, out

    def camera_points(self, keypoints: torch.Tensor) -> torch.Tensor:
        R = axis_angle_to_matrix(self.rotvec)
        return keypoints @ R.transpose(1, 2) + self.transl[:, None]

    def reprojection_cost(self, uv_hat: torch.Tensor) -> torch.Tensor:
        """(M,) confidence-weighted robust E_2D per frame."""
        s = self.cfg.robust_scale_px
        r2 = ((uv_hat - self.uv) ** 2).sum(-1) / s**2
        return (self.conf * torch.log1p(r2)).sum(-1) * s**2

    def forward(self) -> tuple[torch.Tensor, dict]:
        keypoints, _ = self.hand()
        e2d = self.reprojection_cost(project_torch(self.camera_points(keypoints), self.K)).sum()
        R = axis_angle_to_matrix(self.rotvec)
        gap = (self.frames[1:] - self.frames[:-1]).clamp(min=1)
        et = ((((R[1:] - R[:-1]) ** 2).sum((1, 2)) + ((self.transl[1:] - self.transl[:-1]) ** 2).sum(1)) / gap).sum()
        ereg = (self.pose**2).sum() + (self.betas**2).sum()
        if self.cfg.share_hand_params:
            ereg = ereg * self.m
        total = e2d + self.cfg.w_temporal * et + self.cfg.w_reg * ereg
        parts = {"E_2D": e2d, "E_t": et, "E_reg": ereg, "E": total}
        return total, {k: float(v.detach()) for k, v in parts.items()}


def run_lbfgs(params: list[torch.nn.Parameter], energy: SequenceEnergy, iterations: int) -> float:
    """Minimise ``energy`` over ``params`` (others frozen) with LBFGS + strong-Wolfe; returns the final E."""
    if iterations <= 0:
        return float(energy()[0])
    everything = list(energy.parameters())
    for p in everything:
        p.requires_grad_(any(p is q for q in params))
    opt = torch.optim.LBFGS(
        params, lr=1.0, max_iter=iterations, history_size=20, line_search_fn="strong_wolfe",
        tolerance_grad=1e-12, tolerance_change=1e-14,
    )  # fmt: skip

    def closure():
        opt.zero_grad()
        value = energy()[0]
        value.backward()
        return value

    opt.step(closure)
    for p in everything:
        p.requires_grad_(True)
    with torch.no_grad():
        return float(energy()[0])


# ---------------------------------------------------------------------------------------------------------- PnP
def _robust_cost(points: np.ndarray, uv: np.ndarray, conf: np.ndarray, K: np.ndarray, rvec, tvec, scale: float) -> float:
    proj, _ = cv2.projectPoints(points, rvec, tvec, K, None)
    depth = (cv2.Rodrigues(rvec)[0] @ points.T + tvec.reshape(3, 1))[2]
    if (depth <= 0).any():
        return np.inf
    r2 = ((proj[:, 0] - uv) ** 2).sum(-1) / scale**2
    return float((conf * np.log1p(r2)).sum())


def pnp_pose(points: np.ndarray, uv: np.ndarray, conf: np.ndarray, K: np.ndarray, scale: float = 8.0, palm_only: bool = False):
    """Camera of one frame from 3D model keypoints ``points`` (21, 3) and their detections ``uv`` (21, 2).

    Candidates: IPPE on the palm points (wrist and MCPs, whose model positions do not depend on θ; both
    solutions of the planar ambiguity; all five and each four of them) and, unless ``palm_only`` (for a hand whose fingers are not yet
    fitted), SQPnP and RANSAC-EPnP on all keypoints with confidence > 0, LM-refined on them. Returns the
    (rotvec (3,), tvec (3,)) of least robust reprojection cost over all usable keypoints.
    Raises ValueError when fewer than 4 keypoints are usable.
    """
    use = (conf > 0) & np.isfinite(uv).all(-1)
    if use.sum() < 4:
        raise ValueError(f"PnP needs at least 4 keypoints with confidence > 0, got {int(use.sum())}")
    P, U, C = points[use].astype(np.float64), uv[use].astype(np.float64), conf[use]
    candidates = []
    palm = [i for i in PALM if use[i]]
    subsets = [palm] + (list(itertools.combinations(palm, 4)) if len(palm) > 4 else []) if len(palm) >= 4 else []
    for subset in subsets:  # the 4-point subsets keep one outlier among the palm points from spoiling the init
        subset = list(subset)
        _, rvecs, tvecs, _ = cv2.solvePnPGeneric(points[subset], uv[subset], K, None, flags=cv2.SOLVEPNP_IPPE)
        candidates += [(r.ravel(), t.ravel()) for r, t in zip(rvecs, tvecs)]
    scored = [(_robust_cost(P, U, C, K, r, t, scale), r, t) for r, t in candidates]
    if not palm_only or not any(np.isfinite(c[0]) for c in scored):
        found = [cv2.solvePnP(P, U, K, None, flags=cv2.SOLVEPNP_SQPNP)]
        found.append(cv2.solvePnPRansac(P, U, K, None, reprojectionError=3 * scale, iterationsCount=200, flags=cv2.SOLVEPNP_EPNP)[:3])
        for ok, rvec, tvec in found:
            if ok:
                rvec, tvec = cv2.solvePnPRefineLM(P, U, K, None, rvec.copy(), tvec.copy())
                scored.append((_robust_cost(P, U, C, K, rvec, tvec, scale), rvec.ravel(), tvec.ravel()))
    best = min(scored, key=lambda c: c[0])
    if not np.isfinite(best[0]):
        raise ValueError("PnP found no solution with the hand in front of the camera")
    return best[1], best[2]


# -------------------------------------------------------------------------------------------------- interpolation
def interpolate_cameras(R: np.ndarray, T: np.ndarray, observed: np.ndarray, extrapolate_frames: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Fill the cameras of unobserved frames: SLERP of R and linear T between the nearest observed frames.
    Before the first / after the last observed frame: the nearest observed camera, its rotation turned on at the
    constant angular velocity between it and the farthest observed frame within :data:`EXTRAPOLATE_WINDOW` frames
    (at least 3 observed there, else held) for at most ``extrapolate_frames`` frames, then held (0: held
    throughout); T is held. R (N, 3, 3), T (N, 3), observed (N,)."""
    idx = np.flatnonzero(observed)
    if idx.size == 0:
        raise ValueError("no observed frame to interpolate cameras from")
    t = np.arange(len(R))
    tc = np.clip(t, idx[0], idx[-1])
    R_out = Slerp(idx, Rotation.from_matrix(R[idx]))(tc).as_matrix() if idx.size > 1 else np.repeat(R[idx], len(R), 0)
    T_out = np.stack([np.interp(tc, idx, T[idx, k]) for k in range(3)], axis=1)
    if extrapolate_frames > 0 and idx.size > 1:
        for end, outside in ((idx[0], t < idx[0]), (idx[-1], t > idx[-1])):
            near = idx[np.abs(idx - end) <= EXTRAPOLATE_WINDOW]
            if near.size < 3:  # too few observations near the end for a rate: hold
                continue
            far = near[np.argmax(np.abs(near - end))]  # the window's observed frame farthest from the end
            omega = (Rotation.from_matrix(R[end]) * Rotation.from_matrix(R[far]).inv()).as_rotvec() / (end - far)
            steps = np.clip(t[outside] - end, -extrapolate_frames, extrapolate_frames)
            R_out[outside] = (Rotation.from_rotvec(steps[:, None] * omega) * Rotation.from_matrix(R[end])).as_matrix()
    R_out[idx], T_out[idx] = R[idx], T[idx]
    return R_out, T_out


# ------------------------------------------------------------------------------------------------------- the fit
def fit_sequence(kp: Keypoints, model: HandModelData, K: np.ndarray, cfg: FitConfig = FitConfig()) -> HandFit:
    """Fit the hand model to the keypoints of the whole sequence (method in the module docstring)."""
    start = time.perf_counter()
    if K.shape != (3, 3):
        raise ValueError(f"K must have shape (3, 3), got {K.shape}")
    obs = np.flatnonzero(kp.detected)
    if obs.size < 2:
        raise ValueError(f"the hand fit needs at least 2 frames with a detected hand, got {obs.size} of {len(kp.detected)}")
    layer = HandLayer(model).double()
    uv, conf = kp.keypoints[obs], kp.confidence[obs]
    pose0, betas0 = model.hands_mean.copy(), np.zeros(NUM_BETAS)
    with torch.no_grad():
        x0 = layer(torch.as_tensor(pose0[None]), torch.zeros(1, NUM_BETAS, dtype=torch.float64)).keypoints[0].numpy()
    init = [pnp_pose(x0, uv[i], conf[i], K, cfg.robust_scale_px, palm_only=True) for i in range(len(obs))]
    energy = SequenceEnergy(layer, uv, conf, K, pose0, betas0, [r for r, _ in init], [t for _, t in init], cfg, obs)
    stages = {"init": energy()[1]["E"]}
    stages["rt"] = run_lbfgs(energy.camera_parameters(), energy, cfg.iterations_rt)
    stages["all"] = run_lbfgs(list(energy.parameters()), energy, cfg.iterations_all)
    _reinitialise(energy, K, cfg)
    stages["reinit"] = energy()[1]["E"]
    stages["all_2"] = run_lbfgs(list(energy.parameters()), energy, cfg.iterations_all)
    keep = outlier_frames_kept(energy, cfg.reject_factor)
    if not keep.all():
        energy, obs = _drop_frames(energy, keep), obs[keep]
        stages["rejected"] = int((~keep).sum())
        stages["all_3"] = run_lbfgs(list(energy.parameters()), energy, cfg.iterations_all)
    return _assemble(energy, kp, obs, K, model, stages, time.perf_counter() - start)


def outlier_frames_kept(energy: SequenceEnergy, factor: float) -> np.ndarray:
    """(M,) bool: frames whose confidence-weighted mean reprojection error (px) is at most ``factor`` × the
    sequence median or at most ``robust_scale_px`` (all True when ``factor`` <= 0 or fewer than 2 frames would remain). A detection garbled as a
    whole (the object hiding the palm) still fits a wrong camera well enough for the per-keypoint Cauchy loss;
    against the rigid hand shared by all frames it stands out by its frame-level error."""
    m = energy.m
    if factor <= 0:
        return np.ones(m, bool)
    with torch.no_grad():
        uv_hat = project_torch(energy.camera_points(energy.hand()[0]), energy.K)
        err = ((uv_hat - energy.uv) ** 2).sum(-1).sqrt()
        w = energy.conf
        frame_err = ((err * w).sum(-1) / w.sum(-1).clamp(min=1e-12)).numpy()
    keep = frame_err <= max(factor * np.median(frame_err), energy.cfg.robust_scale_px)
    return keep if keep.sum() >= 2 else np.ones(m, bool)


def _drop_frames(energy: SequenceEnergy, keep: np.ndarray) -> SequenceEnergy:
    """A new energy over the frames ``keep`` (M,) bool, starting from ``energy``'s current values."""
    with torch.no_grad():
        rows = keep if not energy.cfg.share_hand_params else slice(None)
        return SequenceEnergy(
            energy.layer, energy.uv.numpy()[keep], energy.conf.numpy()[keep], energy.K.numpy(),
            energy.pose.numpy()[rows], energy.betas.numpy()[rows], energy.rotvec.numpy()[keep],
            energy.transl.numpy()[keep], energy.cfg, energy.frames.numpy()[keep],
        )  # fmt: skip


def _reinitialise(energy: SequenceEnergy, K: np.ndarray, cfg: FitConfig) -> None:
    """Per frame, replace R, T by PnP against the fitted hand where that lowers the frame's E_2D."""
    with torch.no_grad():
        keypoints = energy.hand()[0].expand(energy.m, -1, -1) if cfg.share_hand_params else energy.hand()[0]
        before = energy.reprojection_cost(project_torch(energy.camera_points(keypoints), energy.K))
        uv, conf = energy.uv.numpy(), energy.conf.numpy()
        old = [p.clone() for p in energy.camera_parameters()]
        for i in range(energy.m):
            energy.set_camera(i, *pnp_pose(keypoints[i].numpy(), uv[i], conf[i], K, cfg.robust_scale_px))
        after = energy.reprojection_cost(project_torch(energy.camera_points(keypoints), energy.K))
        keep = after >= before
        for p, q in zip(energy.camera_parameters(), old):
            p[keep] = q[keep]


def _assemble(energy: SequenceEnergy, kp: Keypoints, obs: np.ndarray, K, model, stages, seconds) -> HandFit:
    n = len(kp.detected)
    with torch.no_grad():
        R_obs = axis_angle_to_matrix(energy.rotvec).numpy()
        T_obs = energy.transl.numpy().copy()
        pose, betas = energy.pose.numpy().copy(), energy.betas.numpy().copy()
        shared = energy.cfg.share_hand_params
        mean = energy.layer(torch.as_tensor(pose.mean(0, keepdims=True)), torch.as_tensor(betas.mean(0, keepdims=True)))
        if shared:
            hand_kp, hand_j = mean.keypoints.expand(n, -1, -1).numpy(), mean.joints.expand(n, -1, -1).numpy()
        else:  # unobserved frames take the mean hand
            own = energy.layer(energy.pose, energy.betas)
            hand_kp = np.repeat(mean.keypoints.numpy(), n, 0)
            hand_j = np.repeat(mean.joints.numpy(), n, 0)
            hand_kp[obs], hand_j[obs] = own.keypoints.numpy(), own.joints.numpy()
            pose_all, betas_all = np.repeat(pose.mean(0, keepdims=True), n, 0), np.repeat(betas.mean(0, keepdims=True), n, 0)
            pose_all[obs], betas_all[obs] = pose, betas
            pose, betas = pose_all, betas_all
    observed = np.zeros(n, bool)
    observed[obs] = True
    R, T = np.tile(np.eye(3), (n, 1, 1)), np.zeros((n, 3))
    R[obs], T[obs] = R_obs, T_obs
    R, T = interpolate_cameras(R, T, observed, energy.cfg.extrapolate_frames)
    return HandFit(
        K=K.copy(), pose=pose[0] if shared else pose, betas=betas[0] if shared else betas, R=R, T=T,
        vertices=mean.vertices[0].numpy(), faces=np.asarray(model.f), observed=observed, energy=stages,
        seconds=seconds, side=model.side, **posed_hand(R, T, K, hand_kp, hand_j, kp, observed),
    )  # fmt: skip


def posed_hand(R, T, K, hand_kp, hand_j, kp: Keypoints, observed) -> dict[str, np.ndarray]:
    """HandFit's ``keypoints`` (N, 21, 3), ``joints`` (N, 16, 3) in the cameras R (N, 3, 3), T (N, 3) of the
    canonical hand ``hand_kp``, ``hand_j`` (N, 21 / 16, 3); their projections ``keypoints_2d`` (N, 21, 2) with K;
    ``reprojection_error`` (N,) against the detections ``kp`` over the ``observed`` (N,) frames (NaN elsewhere)."""
    keypoints = np.einsum("nij,nkj->nki", R, hand_kp) + T[:, None]
    joints = np.einsum("nij,nkj->nki", R, hand_j) + T[:, None]
    uv_hat = project(keypoints, K)
    err = np.linalg.norm(uv_hat - np.nan_to_num(kp.keypoints), axis=-1)
    use = (kp.confidence > 0) & observed[:, None]
    reproj = np.where(use.any(1), (err * use).sum(1) / np.maximum(use.sum(1), 1), np.nan)
    return {"keypoints": keypoints, "joints": joints, "keypoints_2d": uv_hat, "reprojection_error": reproj}


def canonical(points: np.ndarray, R: np.ndarray, T: np.ndarray) -> np.ndarray:
    """Camera-frame points (N, k, 3) of cameras R (N, 3, 3), T (N, 3) back in the canonical frame."""
    return np.einsum("nji,nkj->nki", R, points - T[:, None])


def with_cameras(fit: HandFit, R: np.ndarray, T: np.ndarray, kp: Keypoints) -> HandFit:
    """The fit's hand seen by other cameras R (N, 3, 3), T (N, 3): keypoints, joints and errors recomputed."""
    hand_kp, hand_j = canonical(fit.keypoints, fit.R, fit.T), canonical(fit.joints, fit.R, fit.T)
    return dataclasses.replace(fit, R=R, T=T, **posed_hand(R, T, fit.K, hand_kp, hand_j, kp, fit.observed))


def refine_fit(fit: HandFit, kp: Keypoints, frames: np.ndarray, bg: np.ndarray, cfg: FitConfig, masks_cfg: MasksConfig) -> tuple[HandFit, dict]:
    """The fit with its observed cameras refined by :func:`hhor.hand.bundle.refine_cameras` (the unobserved ones
    interpolated again, keypoints and errors recomputed) and the refinement's summary."""
    start = time.perf_counter()
    hand_kp = canonical(fit.keypoints, fit.R, fit.T)
    R, T, info = refine_cameras(frames, bg, fit.K, fit.R, fit.T, fit.observed, hand_kp, kp.keypoints, kp.confidence, cfg, masks_cfg)
    R, T = interpolate_cameras(R, T, fit.observed, cfg.extrapolate_frames)
    seconds = time.perf_counter() - start
    refined = dataclasses.replace(with_cameras(fit, R, T, kp), seconds=fit.seconds + seconds)
    return refined, {**info, "seconds": seconds}


# ------------------------------------------------------------------------------------------------------ the stage
def fit_intrinsics(width: int, height: int, cfg: FitConfig) -> np.ndarray:
    """K (3, 3) of the fit: f = ``focal_px``, or ``focal_factor`` · min(H, W); principal point at the centre."""
    K = default_intrinsics(width, height, cfg.focal_factor)
    if cfg.focal_px is not None:
        K[0, 0] = K[1, 1] = cfg.focal_px
    return K
