import numpy as np
from scipy.spatial.transform import Rotation

from hhor.camera import default_intrinsics, project
from hhor.config import FitConfig
from hhor.eval.hand import camera_errors
from hhor.hand.bundle import Anchor, Tracks, bundle_adjust, chain_tracks, project_with_jacobians, refine_cameras, triangulate

K = default_intrinsics(640, 480)


def _scene(n_frames=10, n_points=300, seed=0):
    """Points in a 4 cm ball and 21 'hand' points beside it, seen by cameras turning 12° a frame about them."""
    rng = np.random.default_rng(seed)
    X = rng.normal(0, 0.02, (n_points, 3))
    hand = rng.normal(0, 0.03, (21, 3)) + [0.0, 0.04, 0.0]
    angles = np.stack([np.radians(12) * np.arange(n_frames), 0.3 * np.sin(np.arange(n_frames)), 0.1 * np.cos(np.arange(n_frames))], 1)
    R = Rotation.from_rotvec(angles).as_matrix()
    T = np.tile([0.0, 0.0, 0.45], (n_frames, 1))
    return X, hand, R, T


def _w2c(R, T):
    out = np.tile(np.eye(4), (len(R), 1, 1))
    out[:, :3, :3], out[:, :3, 3] = R, T
    return out


def test_projection_jacobians_match_finite_differences():
    rng = np.random.default_rng(1)
    R = Rotation.from_rotvec(rng.normal(0, 0.5, (4, 3))).as_matrix()
    T = rng.normal(0, 0.02, (4, 3)) + [0, 0, 0.5]
    X = rng.normal(0, 0.05, (4, 3))
    uv, Jc, JX = project_with_jacobians(R, T, X, K)
    assert np.allclose(uv, project(np.einsum("nij,nj->ni", R, X) + T, K))
    eps = 1e-6
    for k in range(6):
        d = np.zeros((4, 6))
        d[:, k] = eps
        Rp = Rotation.from_rotvec(d[:, :3]).as_matrix() @ R
        numeric = (project_with_jacobians(Rp, T + d[:, 3:], X, K)[0] - uv) / eps
        assert np.allclose(numeric, Jc[:, :, k], rtol=1e-4, atol=1e-2)
    for k in range(3):
        Xp = X.copy()
        Xp[:, k] += eps
        numeric = (project_with_jacobians(R, T, Xp, K)[0] - uv) / eps
        assert np.allclose(numeric, JX[:, :, k], rtol=1e-4, atol=1e-2)


def test_triangulate_recovers_noise_free_points():
    X, _, R, T = _scene(n_frames=5, n_points=20)
    frame, track = np.repeat(np.arange(5), 20), np.tile(np.arange(20), 5)
    uv = project(np.einsum("nij,nj->ni", R[frame], X[track]) + T[frame], K)
    assert np.allclose(triangulate(R, T, K, Tracks(frame, track, uv)), X, atol=1e-8)


def test_chain_tracks_unions_matches_and_drops_conflicts():
    # frame 0 features a, b; frame 1 c, d; frame 2 e, f
    matches = {(0, 1): np.array([[0, 0], [1, 1]]), (1, 2): np.array([[0, 0]])}
    uvs = [np.array([[0.0, 0], [1, 1]]), np.array([[2.0, 2], [3, 3]]), np.array([[4.0, 4], [5, 5]])]
    tracks = chain_tracks([2, 2, 2], matches, uvs)
    assert tracks.count == 2
    # a-c-e is one track of 3 observations, b-d one of 2; f (unmatched) is dropped
    lengths = sorted(np.bincount(tracks.track).tolist())
    assert lengths == [2, 3]
    assert [4.0, 4.0] in tracks.uv.tolist() and [5.0, 5.0] not in tracks.uv.tolist()
    # a match b-e would join the tracks into one seen twice in frames 0 and 1: it is skipped
    matches[(0, 2)] = np.array([[1, 0], [1, 1]])  # ... and b-f extends b-d instead
    tracks = chain_tracks([2, 2, 2], matches, uvs)
    assert tracks.count == 2 and sorted(np.bincount(tracks.track).tolist()) == [3, 3]
    assert all(len(np.unique(tracks.frame[tracks.track == k])) == 3 for k in range(2))


def test_bundle_adjust_recovers_perturbed_cameras():
    X, hand, R, T = _scene()
    n = len(R)
    rng = np.random.default_rng(2)
    frame, track = np.repeat(np.arange(n), len(X)), np.tile(np.arange(len(X)), n)
    uv = project(np.einsum("nij,nj->ni", R[frame], X[track]) + T[frame], K) + rng.normal(0, 0.3, (len(frame), 2))
    outliers = rng.random(len(frame)) < 0.05
    uv[outliers] += rng.uniform(-40, 40, (outliers.sum(), 2))  # the Cauchy loss must shrug these off
    tracks = Tracks(frame, track, uv)
    hand_uv = project(np.einsum("nij,kj->nki", R, hand) + T[:, None], K) + rng.normal(0, 4.0, (n, 21, 2))
    anchor = Anchor(np.repeat(hand[None], n, 0), hand_uv, np.ones((n, 21)), 8.0, 0.1)
    R0 = Rotation.from_rotvec(rng.normal(0, np.radians(5) / np.sqrt(3), (n, 3))).as_matrix() @ R
    T0 = T + rng.normal(0, 0.005, (n, 3))
    X0 = triangulate(R0, T0, K, tracks)
    before = np.median(camera_errors(_w2c(R0, T0), _w2c(R, T))[0])
    R1, T1, X1 = R0, T0, X0
    for scale in (8.0, 3.0, 1.5):
        R1, T1, X1, cost = bundle_adjust(R1, T1, X1, tracks, K, scale, anchor)
    rot, trans, _ = camera_errors(_w2c(R1, T1), _w2c(R, T))
    assert before > 3.0
    assert np.median(rot) < 0.3 and np.median(trans) < 2.0
    inlier = ~outliers
    residual = np.linalg.norm(project_with_jacobians(R1[frame], T1[frame], X1[track], K)[0] - uv, axis=1)
    assert np.median(residual[inlier]) < 0.5


def test_refine_cameras_without_foreground_changes_nothing():
    rng = np.random.default_rng(3)
    bg = rng.integers(0, 255, (480, 640, 3), dtype=np.uint8)
    frames = np.repeat(bg[None], 4, 0)  # the empty scene: no foreground, no features
    _, hand, R, T = _scene(n_frames=4)
    uv = project(np.einsum("nij,kj->nki", R, hand) + T[:, None], K)
    R1, T1, info = refine_cameras(frames, bg, K, R, T, np.ones(4, bool), np.repeat(hand[None], 4, 0), uv, np.ones((4, 21)), FitConfig())
    assert not info["applied"] and "feature tracks" in info["reason"]
    assert np.array_equal(R1, R) and np.array_equal(T1, T)
