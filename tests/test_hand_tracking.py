from pathlib import Path

import json

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from hhor.camera import default_intrinsics, project
from hhor.config import FitConfig, KeypointsConfig, MasksConfig, load_config, stage_config
from hhor.eval.geometry import kabsch_umeyama
from hhor.eval.hand import camera_errors, hand_metrics, score_fit, surface_misfit
from hhor.hand.export import bounding_sphere, neus_cameras, scene_sphere
from hhor.hand.fit import SequenceEnergy, fit_sequence, interpolate_cameras, pnp_pose, refine_fit, run_lbfgs, with_cameras
from hhor.hand.keypoints import Keypoints, groundtruth_keypoints, require_hand
from hhor.hand.model import HandLayer, load_hand_model

ROOT = Path(__file__).resolve().parents[1]
W, H = 640, 480
K = default_intrinsics(W, H)
N = 12


@pytest.fixture(scope="module")
def model():
    return load_hand_model(None, "right")


@pytest.fixture(scope="module")
def truth(model):
    """A known hand (θ near the mean pose, small β) seen by N cameras turning about it."""
    rng = np.random.default_rng(1)
    pose = model.hands_mean + rng.normal(0, 0.15, 45)
    betas = rng.normal(0, 0.5, 10)
    with torch.no_grad():
        x = HandLayer(model).double()(torch.tensor(pose[None]), torch.tensor(betas[None])).keypoints[0].numpy()
    angles = np.stack([np.linspace(0, 2.0, N), 0.3 * np.sin(np.linspace(0, 3, N)), np.linspace(-0.5, 0.5, N)], 1)
    R = Rotation.from_rotvec(angles).as_matrix()
    T = np.stack([0.02 * np.sin(np.arange(N)), -0.02 * np.ones(N), np.full(N, 0.45)], 1) - R @ x.mean(0)
    uv = project(np.einsum("nij,kj->nki", R, x) + T[:, None], K)
    return {"pose": pose, "betas": betas, "x": x, "R": R, "T": T, "uv": uv}


def _rotation_error_deg(R1, R2):
    return np.degrees(Rotation.from_matrix(np.einsum("nji,njk->nik", R1, R2)).magnitude())


def test_config_sections_match_defaults():
    config = load_config(ROOT / "config" / "config.yaml")
    assert stage_config(config, "keypoints") == KeypointsConfig()
    assert stage_config(config, "fit") == FitConfig()


def test_groundtruth_detector_noise_and_outliers():
    uv = np.random.default_rng(0).uniform(100, 300, (400, 21, 2))
    kp = groundtruth_keypoints(uv, W, H, "right", noise_px=2.0, outlier_rate=0.1, seed=3)
    err = np.linalg.norm(kp.keypoints - uv, axis=-1)
    inlier = err < 15
    assert abs((~inlier).mean() - 0.1) < 0.02  # outliers are far (uniform in the image) with high probability
    assert abs((kp.keypoints - uv)[inlier].std() - 2.0) < 0.1
    assert kp.detected.all() and (kp.confidence == 1).all()
    assert (kp.keypoints >= 0).all() and (kp.keypoints[..., 0] <= W).all()
    again = groundtruth_keypoints(uv, W, H, "right", 2.0, 0.1, seed=3)
    np.testing.assert_array_equal(kp.keypoints, again.keypoints)


def test_keypoints_file_round_trip_and_errors(tmp_path):
    kp = groundtruth_keypoints(np.full((3, 21, 2), 50.0), W, H, "left")
    kp.save(tmp_path / "kp.npz")
    back = Keypoints.load(tmp_path / "kp.npz")
    np.testing.assert_array_equal(back.keypoints, kp.keypoints)
    assert back.side == "left" and back.width == W
    with pytest.raises(ValueError, match=r"shape \(N, 21, 2\)"):
        Keypoints(np.zeros((3, 20, 2)), np.ones((3, 21)), np.ones(3, bool), "x", "right", W, H)
    np.savez(tmp_path / "bad.npz", keypoints=np.zeros((3, 21, 2)))
    with pytest.raises(ValueError, match=r"bad\.npz lacks confidence"):
        Keypoints.load(tmp_path / "bad.npz")


def test_no_hand_error_names_the_count():
    detected = np.zeros(60, bool)
    detected[:3] = True
    with pytest.raises(ValueError, match=r"hand found in 3 of 60 frames of results/x/frames; need at least 30"):
        require_hand(detected, "results/x/frames", 0.5)
    require_hand(np.ones(60, bool), "results/x/frames", 0.5)


def test_pnp_init_recovers_exact_camera(truth):
    for i in (0, N // 2, N - 1):
        for palm_only in (True, False):
            r, t = pnp_pose(truth["x"], truth["uv"][i], np.ones(21), K, palm_only=palm_only)
            assert _rotation_error_deg(Rotation.from_rotvec(r).as_matrix()[None], truth["R"][i : i + 1])[0] < 0.01
            np.testing.assert_allclose(t, truth["T"][i], atol=1e-5)


def _keypoints(uv, detected=None):
    n = len(uv)
    detected = np.ones(n, bool) if detected is None else detected
    uv = np.where(detected[:, None, None], uv, np.nan)
    return Keypoints(uv, np.ones((n, 21)) * detected[:, None], detected, "groundtruth", "right", W, H)


def test_fit_recovers_exact_data(model, truth):
    fit = fit_sequence(_keypoints(truth["uv"]), model, K, FitConfig(iterations_all=150))
    assert np.nanmedian(fit.reprojection_error) < 0.3
    assert np.median(_rotation_error_deg(fit.R, truth["R"])) < 1.0
    assert fit.energy["all_2"] < fit.energy["rt"] < fit.energy["init"]  # each stage lowers E


def test_fit_is_robust_to_noise_and_outliers(model, truth):
    kp = groundtruth_keypoints(truth["uv"], W, H, "right", noise_px=1.0, outlier_rate=0.1, seed=0)
    fit = fit_sequence(kp, model, K, FitConfig(iterations_all=150))
    err = np.linalg.norm(fit.keypoints_2d - truth["uv"], axis=-1)
    assert np.median(err) < 2.0
    assert np.median(_rotation_error_deg(fit.R, truth["R"])) < 3.0


def test_garbled_frame_is_rejected(model, truth):
    uv = truth["uv"].copy()
    c = uv[5].mean(0)
    uv[5] = c + 0.6 * (uv[5] - c)[np.random.default_rng(0).permutation(21)]  # a whole frame garbled
    fit = fit_sequence(_keypoints(uv), model, K, FitConfig(iterations_all=100))
    assert not fit.observed[5] and fit.observed[np.arange(N) != 5].all() and fit.energy["rejected"] == 1
    assert _rotation_error_deg(fit.R[5:6], truth["R"][5:6])[0] < 5  # interpolated from its neighbours


def test_staged_optimisation_lowers_energy(model, truth):
    uv = truth["uv"] + np.random.default_rng(0).normal(0, 2, truth["uv"].shape)
    rot0 = Rotation.from_matrix(truth["R"]).as_rotvec() + 0.05
    energy = SequenceEnergy(HandLayer(model).double(), uv, np.ones((N, 21)), K, model.hands_mean, np.zeros(10), rot0, truth["T"] + 0.01, FitConfig())
    e0 = energy()[1]["E"]
    pose0 = energy.pose.detach().clone()
    e1 = run_lbfgs(energy.camera_parameters(), energy, 20)
    assert torch.equal(energy.pose.detach(), pose0)  # stage 1 leaves the hand alone
    e2 = run_lbfgs(list(energy.parameters()), energy, 20)
    assert e2 < e1 < e0


def test_unobserved_frames_are_interpolated(model, truth):
    R, T = truth["R"].copy(), truth["T"].copy()
    observed = np.ones(N, bool)
    observed[[0, 4, 5, N - 1]] = False
    Ri, Ti = interpolate_cameras(np.where(observed[:, None, None], R, np.eye(3)), np.where(observed[:, None], T, 0), observed)
    np.testing.assert_allclose(Ti[4], T[3] + (T[6] - T[3]) / 3, atol=1e-12)
    np.testing.assert_allclose(Ti[0], T[1]) and np.testing.assert_allclose(Ti[-1], T[-2])
    mid = Rotation.from_matrix(R[3]) * Rotation.from_rotvec((Rotation.from_matrix(R[3]).inv() * Rotation.from_matrix(R[6])).as_rotvec() / 3)
    np.testing.assert_allclose(Ri[4], mid.as_matrix(), atol=1e-9)
    # in the fit: unobserved frames still get a camera, flagged
    fit = fit_sequence(_keypoints(truth["uv"], observed), model, K, FitConfig(iterations_all=60))
    assert fit.observed.tolist() == observed.tolist() and np.isnan(fit.reprojection_error[~observed]).all()
    assert np.isfinite(fit.R).all() and _rotation_error_deg(fit.R[4:6], truth["R"][4:6]).max() < 5


def test_refinement_without_features_keeps_the_fit(model, truth):
    """refine_fit moves the hand back to the canonical frame and out again: with no feature track (frames equal
    to the background) the cameras, keypoints, projections and errors must come back unchanged."""
    observed = np.ones(N, bool)
    observed[[3, 4]] = False
    kp = _keypoints(truth["uv"] + 0.5, observed)
    fit = fit_sequence(kp, model, K, FitConfig(iterations_all=30))
    before = {k: np.copy(getattr(fit, k)) for k in ("R", "T", "keypoints", "joints", "keypoints_2d", "reprojection_error")}
    bg = np.random.default_rng(0).integers(0, 255, (H, W, 3), dtype=np.uint8)
    refined, info = refine_fit(fit, kp, np.repeat(bg[None], N, 0), bg, FitConfig(), MasksConfig())
    assert not info["applied"]
    for k, v in before.items():
        assert np.allclose(getattr(refined, k), v, atol=1e-9, equal_nan=True), k


def test_with_cameras_moves_the_hand_rigidly_and_back(model, truth):
    """The fitted hand seen by other cameras: its keypoints are the same canonical points in them (distances
    within the hand kept, projections and errors recomputed), and going back to the fit's cameras restores it."""
    kp = _keypoints(truth["uv"])
    fit = fit_sequence(kp, model, K, FitConfig(iterations_all=30))
    turn = Rotation.from_rotvec([0.0, 0.2, 0.05]).as_matrix()
    moved = with_cameras(fit, turn @ fit.R, fit.T + [0.01, 0.0, 0.02], kp)
    pairwise = lambda p: np.linalg.norm(p[:, :, None] - p[:, None], axis=-1)  # noqa: E731
    assert np.allclose(pairwise(moved.keypoints), pairwise(fit.keypoints), atol=1e-12)
    assert np.allclose(moved.keypoints_2d, project(moved.keypoints, K))
    assert np.allclose(moved.reprojection_error, np.linalg.norm(moved.keypoints_2d - truth["uv"], axis=-1).mean(1))
    assert np.nanmedian(moved.reprojection_error) > 10 * np.nanmedian(fit.reprojection_error)
    back = with_cameras(moved, fit.R, fit.T, kp)
    for k in ("keypoints", "joints", "keypoints_2d", "reprojection_error"):
        assert np.allclose(getattr(back, k), getattr(fit, k), atol=1e-9), k


def test_end_frames_extrapolated_at_constant_rate():
    n, rate = 20, np.array([0.02, 0.1, -0.03])  # rad per frame, constant: the extrapolation is exact
    R = np.stack([(Rotation.from_rotvec(rate * t) * Rotation.from_rotvec([0.3, -0.2, 1.0])).as_matrix() for t in range(n)])
    T = np.tile([0.01, -0.02, 0.4], (n, 1))
    observed = np.zeros(n, bool)
    observed[6:14] = True
    Ri, Ti = interpolate_cameras(R * observed[:, None, None], T * observed[:, None], observed, extrapolate_frames=4)
    assert _rotation_error_deg(Ri[2:18], R[2:18]).max() < 1e-6  # within 4 frames of the observed ones
    assert _rotation_error_deg(Ri[:3], np.repeat(R[2:3], 3, 0)).max() < 1e-6  # held beyond
    assert _rotation_error_deg(Ri[18:], np.repeat(R[17:18], 2, 0)).max() < 1e-6
    np.testing.assert_allclose(Ti, T)
    held, _ = interpolate_cameras(R * observed[:, None, None], T * observed[:, None], observed)  # default: hold
    assert _rotation_error_deg(held[:6], np.repeat(R[6:7], 6, 0)).max() < 1e-6
    sparse = observed & ((np.arange(n) < 7) | (np.arange(n) > 11))  # frames 6, 12, 13: < 3 observed near the start
    Rs, _ = interpolate_cameras(R * sparse[:, None, None], T * sparse[:, None], sparse, extrapolate_frames=4)
    assert _rotation_error_deg(Rs[:6], np.repeat(R[6:7], 6, 0)).max() < 1e-6


def test_cameras_sphere_is_consistent(model, truth):
    w2c = np.tile(np.eye(4), (N, 1, 1))
    w2c[:, :3, :3], w2c[:, :3, 3] = truth["R"], truth["T"]
    verts = np.asarray(model.v_template)
    centre, radius = bounding_sphere(verts, 1.5)
    assert np.isclose(radius, 1.5 * np.linalg.norm(verts - centre, axis=1).max())
    cams = neus_cameras(K, w2c, centre, radius)
    for i in (0, N - 1):
        P = cams[f"world_mat_{i}"]
        np.testing.assert_allclose(P[:3], K @ w2c[i, :3], atol=1e-12)
        # NeuS's projection of the unit sphere's centre is the projection of the hand's bbox centre
        uvw = P @ cams[f"scale_mat_{i}"] @ np.array([0, 0, 0, 1.0])
        np.testing.assert_allclose(uvw[:2] / uvw[2], project(centre @ truth["R"][i].T + truth["T"][i], K), atol=1e-9)
        surface = cams[f"scale_mat_{i}"] @ np.array([1.0, 0, 0, 1])
        assert np.isclose(np.linalg.norm(surface[:3] - centre), radius)


def test_scene_sphere_is_the_fitted_hand_as_the_cameras_place_it(model, truth):
    """For the tracked cameras themselves the sphere is the fitted hand's; for other cameras of the same frames (the
    oracle's true ones) it is built the same way: the hand as those cameras see it, whatever their world frame."""
    w2c = np.tile(np.eye(4), (N, 1, 1))
    w2c[:, :3, :3], w2c[:, :3, 3] = truth["R"], truth["T"]
    verts = np.asarray(model.v_template)
    observed = np.arange(N) != 4
    centre, radius = scene_sphere(verts, w2c, w2c, observed, 1.5)
    ref_centre, ref_radius = bounding_sphere(verts, 1.5)
    np.testing.assert_allclose(centre, ref_centre, atol=1e-12)
    assert np.isclose(radius, ref_radius)
    # cameras of a world moved by x' = A x + b: the same sphere, moved
    A, b = Rotation.from_rotvec([0.3, -1.0, 0.5]).as_matrix(), np.array([0.1, -0.2, 0.3])
    M = np.eye(4)
    M[:3, :3], M[:3, 3] = A, b
    other = w2c @ np.linalg.inv(M)
    moved_centre, moved_radius = scene_sphere(verts, w2c, other, observed, 1.5)
    placed = verts @ A.T + b
    assert np.isclose(moved_radius, bounding_sphere(placed, 1.5)[1])
    np.testing.assert_allclose(moved_centre, bounding_sphere(placed, 1.5)[0], atol=1e-9)
    with pytest.raises(ValueError, match="no observed frame"):
        scene_sphere(verts, w2c, w2c, np.zeros(N, bool))


def _true_and_moved_cameras(truth):
    """The true cameras (N, 4, 4) and the same cameras in a world moved by the similarity x' = s A x + b
    (R' = R Aᵀ, T' = s T − R Aᵀ b), with s, A, b."""
    w2c = np.tile(np.eye(4), (N, 1, 1))
    w2c[:, :3, :3], w2c[:, :3, 3] = truth["R"], truth["T"]
    s, A, b = 1.7, Rotation.from_rotvec([0.3, -1.0, 0.5]).as_matrix(), np.array([0.1, -0.2, 0.3])
    moved = w2c.copy()
    moved[:, :3, :3] = truth["R"] @ A.T
    moved[:, :3, 3] = s * truth["T"] - np.einsum("nij,j->ni", truth["R"] @ A.T, b)
    return w2c, moved, s, A, b


def test_camera_error_after_similarity(truth):
    w2c, moved, s, _, _ = _true_and_moved_cameras(truth)
    rot, trans, scale = camera_errors(moved, w2c)
    assert rot.max() < 1e-6 and trans.max() < 1e-6 and np.isclose(scale, 1 / s)
    # a known perturbation of one camera's rotation about its own centre: 2 degrees, no centre change
    bent = w2c.copy()
    dR = Rotation.from_rotvec([0, np.radians(2.0), 0]).as_matrix()
    centre = -truth["R"][3].T @ truth["T"][3]
    bent[3, :3, :3] = dR @ truth["R"][3]
    bent[3, :3, 3] = -bent[3, :3, :3] @ centre
    rot, trans, _ = camera_errors(bent, w2c)
    assert abs(rot[3] - 2.0) < 1e-6 and np.delete(rot, 3).max() < 1e-6 and trans.max() < 1e-6


def test_surface_misfit_is_zero_for_a_similarity_and_measures_a_bent_camera(truth):
    """The true cameras in a world moved by a similarity disagree about no point; one camera turned by 2° about its
    own centre moves the points in its image by what projecting them directly gives (the other cameras pin the
    alignment, which the robust loss lets that frame pull by a tenth of a pixel), while an orbit of 2° about the points' centre moves them far less."""
    w2c, moved, s, A, b = _true_and_moved_cameras(truth)
    points = truth["x"]
    assert surface_misfit(moved, w2c, K, points).max() < 1e-6
    bent = moved.copy()
    bent[3, :3, :3] = Rotation.from_rotvec([0, np.radians(2.0), 0]).as_matrix() @ moved[3, :3, :3]
    bent[3, :3, 3] = Rotation.from_rotvec([0, np.radians(2.0), 0]).as_matrix() @ moved[3, :3, 3]  # the turn about the camera centre
    direct = np.median(np.linalg.norm(project(points @ (bent[3, :3, :3] @ A * s).T + bent[3, :3, :3] @ b + bent[3, :3, 3], K)
                                      - truth["uv"][3], axis=-1))
    misfit = surface_misfit(bent, w2c, K, points)
    assert direct > 15.0 and abs(misfit[3] - direct) < 0.02 * direct and np.delete(misfit, 3).max() < 0.2
    orbit = w2c.copy()
    turn = Rotation.from_rotvec([0, np.radians(2.0), 0]).as_matrix()
    c = points.mean(0)
    orbit[3, :3, :3] = truth["R"][3] @ turn.T  # the camera turned about c: x_cam = R (turnᵀ (x − c) + c) + T
    orbit[3, :3, 3] = truth["T"][3] + truth["R"][3] @ (c - turn.T @ c)
    assert 0.05 < surface_misfit(orbit, w2c, K, points)[3] < 0.2 * direct


def test_observed_frame_errors_ignore_interpolated_cameras(truth):
    w2c = np.tile(np.eye(4), (N, 1, 1))
    w2c[:, :3, :3], w2c[:, :3, 3] = truth["R"], truth["T"]
    guessed = w2c.copy()
    observed = np.ones(N, bool)
    observed[[2, 7]] = False
    guessed[~observed, :3, :3] = Rotation.from_rotvec([0.0, 0.5, 0.0]).as_matrix() @ truth["R"][~observed]  # 29° off
    m = hand_metrics(truth["uv"], guessed, truth["uv"], w2c, np.ones((N, 21), bool), observed, K, truth["x"])
    assert m["rotation_error_deg_median_observed"] < 1e-6 and m["translation_error_mm_median_observed"] < 1e-6
    assert m["surface_misfit_px_median_observed"] < 1e-6
    assert m["rotation_error_deg_mean"] > 4.0 and m["observed_fraction"] == pytest.approx(10 / 12)
    assert hand_metrics(truth["uv"], w2c, truth["uv"], w2c, np.ones((N, 21), bool))["observed_fraction"] == 1.0
    # one observed camera turned by 2° about its centre: the median misfit hardly sees it, the mean takes its share
    turn = Rotation.from_rotvec([0.0, np.radians(2.0), 0.0]).as_matrix()
    guessed[4, :3, :3], guessed[4, :3, 3] = turn @ truth["R"][4], turn @ truth["T"][4]
    m = hand_metrics(truth["uv"], guessed, truth["uv"], w2c, np.ones((N, 21), bool), observed, K, truth["x"])
    bent = surface_misfit(guessed[observed], w2c[observed], K, truth["x"])
    assert m["surface_misfit_px_median_observed"] < 1.0 and bent.max() > 15.0
    assert m["surface_misfit_px_mean_observed"] == pytest.approx(bent.mean()) and bent.mean() > 1.5


def test_similarity_fit_against_independent_least_squares():
    rng = np.random.default_rng(0)
    src = rng.normal(size=(20, 3))
    A = Rotation.from_rotvec([0.2, 0.4, -0.1]).as_matrix()
    dst = 0.8 * src @ A.T + [1, 2, 3] + rng.normal(0, 0.01, (20, 3))
    A_hat, b, s = kabsch_umeyama(src, dst, scale=True)
    # independent: minimise the same residual numerically from the answer's neighbourhood
    from scipy.optimize import least_squares

    def residual(p):
        return (dst - (p[0] * src @ Rotation.from_rotvec(p[1:4]).as_matrix().T + p[4:])).ravel()

    ref = least_squares(residual, np.r_[1.0, 0, 0, 0, 0, 0, 0]).x
    assert np.isclose(s, ref[0], atol=1e-6)
    np.testing.assert_allclose(A_hat, Rotation.from_rotvec(ref[1:4]).as_matrix(), atol=1e-6)
    np.testing.assert_allclose(b, ref[4:], atol=1e-6)


def test_score_fit_reads_the_stage_files_and_scores_against_the_capture(truth, tmp_path):
    """The scoring rule's view of a fit: fit.npz and frames.json against gt/capture.npz at the frames' source
    indices (every 2nd video frame here); a fit in the true cameras scores 0, one frame turned by 3° about its
    camera centre scores 3° there."""
    w2c = np.tile(np.eye(4), (N, 1, 1))
    w2c[:, :3, :3], w2c[:, :3, 3] = truth["R"], truth["T"]
    video = lambda a: np.repeat(a, 2, axis=0)  # noqa: E731  (the 2N video frames; the extracted are the even ones)
    x_cam = np.einsum("nij,kj->nki", truth["R"], truth["x"]) + truth["T"][:, None]
    (tmp_path / "gt").mkdir()
    np.savez(tmp_path / "gt" / "capture.npz", K=K, w2c=video(w2c), hand_pose=truth["pose"], hand_betas=truth["betas"],
             keypoints_2d=video(truth["uv"]), keypoints_3d=video(x_cam), keypoints_visible=np.ones((2 * N, 21), bool))
    (tmp_path / "frames").mkdir()
    (tmp_path / "frames" / "frames.json").write_text(json.dumps({"source_indices": list(range(0, 2 * N, 2))}))
    R = truth["R"].copy()
    R[5] = Rotation.from_rotvec([0, np.radians(3.0), 0]).as_matrix() @ R[5]
    T = truth["T"].copy()
    T[5] = Rotation.from_rotvec([0, np.radians(3.0), 0]).as_matrix() @ T[5]
    np.savez(tmp_path / "fit.npz", R=R, T=T, K=K, keypoints_2d=truth["uv"], observed=np.ones(N, bool))
    scores = score_fit(tmp_path / "fit.npz", tmp_path / "frames", tmp_path / "gt" / "capture.npz")
    assert scores["keypoint_error_px_median"] < 1e-9 and scores["rotation_error_deg_median"] < 0.1
    assert scores["rotation_error_deg_max"] == pytest.approx(3.0, abs=0.1)
    with pytest.raises(ValueError, match="is not a capture's gt/capture.npz"):
        score_fit(tmp_path / "fit.npz", tmp_path / "frames", tmp_path / "fit.npz")
