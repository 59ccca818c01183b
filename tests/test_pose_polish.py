"""The pose polish (hhor.neus.pose_polish): per-ray Jacobians and Levenberg–Marquardt rounds."""

import math

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from hhor.neus.data import Scene, look_at_origin, pixel_rays
from hhor.neus.fields import make_field
from hhor.neus import pose_polish
from hhor.neus.pose_polish import GRADIENT_FLOOR, PosePolish, gradient_draw_weights, orbit_basis, ray_jacobians
from hhor.neus.poses import se3_apply, se3_exp
from hhor.neus.renderer import NeuSRenderer


def _ring_cameras(n: int, radius: float = 3.0) -> torch.Tensor:
    """(n, 4, 4) camera-to-world on a ring about the origin, looking at it (the y axis is up)."""
    angles = 2 * math.pi * np.arange(n) / n
    centres = np.stack([radius * np.sin(angles), 0.3 * np.cos(3 * angles), -radius * np.cos(angles)], 1)
    return torch.tensor(np.stack([look_at_origin(c) for c in centres]), dtype=torch.float32)


def _textured_ball(rays_o: torch.Tensor, rays_d: torch.Tensor) -> torch.Tensor:
    """A closed-form "scene" (R, 4): a soft ball of radius 0.5 about the origin, coloured by a smooth texture at
    the ray's entry into the sphere of radius 0.7 (so that what a camera sees changes with its position, not only
    with its rays' directions), and its opacity."""
    b = (rays_o * rays_d).sum(-1, keepdim=True)
    closest = rays_o - b * rays_d
    opacity = torch.sigmoid((0.5 - closest.norm(dim=-1, keepdim=True)) / 0.03)
    c = (rays_o * rays_o).sum(-1, keepdim=True) - 0.49
    p = rays_o + (-b - torch.sqrt((b * b - c).clamp(min=1e-2))) * rays_d
    x, y, z = p.unbind(-1)
    rgb = 0.5 + 0.4 * torch.stack([torch.sin(9 * x + 5 * y), torch.sin(8 * y - 6 * z), torch.sin(7 * z + 9 * x)], -1)
    return torch.cat([rgb, opacity], -1)


def _ball_scene(truth: torch.Tensor, given: torch.Tensor, K: torch.Tensor, size: int):
    """The ball's images and labels at the ``truth`` cameras as a Scene with the ``given`` cameras, and the render
    that :meth:`PosePolish.round` takes (the ball at the given cameras times the twists)."""
    v, u = torch.meshgrid(torch.arange(size, dtype=torch.float32), torch.arange(size, dtype=torch.float32), indexing="ij")
    images, labels = [], []
    for c2w in truth:
        out = _textured_ball(*pixel_rays(K, c2w.expand(size * size, 4, 4), u.reshape(-1), v.reshape(-1))).reshape(size, size, 4)
        images.append((out[..., :3].clamp(0, 1) * 255).round().to(torch.uint8))
        labels.append(torch.where(out[..., 3] > 0.5, 2, 0).to(torch.uint8))
    n = len(truth)
    scene = Scene(torch.stack(images), torch.stack(labels), K, given, np.eye(4), np.arange(n), np.arange(0))
    return scene, lambda frame, u, v, twists: _textured_ball(*pixel_rays(K, given[frame] @ se3_exp(twists), u, v))


def test_ray_jacobians_match_finite_differences_of_the_neus_render():
    """Each ray's rows come from the channel sums' gradients: right only if no ray's render depends on another ray's
    twist copy, which a NeuS render with its hierarchical sampling must respect."""
    torch.manual_seed(0)
    model = NeuSRenderer(make_field("grid", grid_resolution=24), 2, n_samples=16, n_importance=8, up_sample_steps=1)
    model.train()
    model.requires_grad_(False)
    K = torch.tensor([[30.0, 0, 12], [0, 30.0, 12], [0, 0, 1]])
    c2w = _ring_cameras(2)
    u, v = torch.tensor([10.0, 12.0, 13.0, 15.0]), torch.tensor([11.0, 12.0, 9.0, 14.0])
    frame = torch.tensor([1, 1, 1, 1])

    def render(frame, u, v, twists):
        rays_o, rays_d = pixel_rays(K, c2w[frame] @ se3_exp(twists), u, v)
        out = model(rays_o, rays_d, frame, perturb=False)
        return torch.cat([out["rgb"], out["opacity"]], -1)

    twist = torch.tensor([0.01, -0.02, 0.015, 0.02, 0.01, -0.03])
    pred, J = ray_jacobians(render, frame, u, v, twist)
    assert pred.shape == (4, 4) and J.shape == (4, 4, 6)
    eps = 1e-3
    for k in range(6):
        step = torch.zeros(6)
        step[k] = eps
        with torch.no_grad():
            plus, minus = render(frame, u, v, (twist + step).expand(4, 6)), render(frame, u, v, (twist - step).expand(4, 6))
        fd = (plus - minus) / (2 * eps)
        assert torch.allclose(J[..., k], fd, atol=2e-3 + 0.05 * fd.abs().max().item()), (k, J[..., k], fd)


def _project(c2w: torch.Tensor, X: torch.Tensor, K: torch.Tensor) -> torch.Tensor:
    """Pixels (P, 2) of points X (P, 3) seen by camera-to-world c2w (4, 4)."""
    w2c = torch.linalg.inv(c2w)
    x = (X @ w2c[:3, :3].T + w2c[:3, 3]) @ K.T
    return x[:, :2] / x[:, 2:]


def test_pose_polish_aligns_turned_cameras_with_the_images_of_a_closed_form_scene():
    """Images rendered at the true cameras, the polish started from cameras turned by about 2° and shifted by 1 % of
    their distance: after its rounds the ball's points project where the true cameras put them, to a fifth of a
    pixel (from 1.5–3 px), and the rotation errors shrink. (What stays is the valley the module doc names: a
    lateral shift and a pan that move the image alike.)"""
    n, size = 4, 48
    K = torch.tensor([[60.0, 0, size / 2], [0, 60.0, size / 2], [0, 0, 1]])
    truth = _ring_cameras(n, radius=2.0)
    gen = torch.Generator().manual_seed(1)
    xi_true = torch.cat([torch.randn(n, 3, generator=gen) * math.radians(1.5), torch.randn(n, 3, generator=gen) * 0.015], -1)
    given = truth @ se3_exp(-xi_true)  # given · exp(ξ_true) = truth
    scene, render = _ball_scene(truth, given, K, size)

    X = torch.randn(300, 3, generator=gen)
    X = 0.5 * X / X.norm(dim=-1, keepdim=True)  # points on the ball

    def image_error(xi):  # (n,) largest pixel offset of the ball's near-side points from where the truth puts them
        return np.array([(_project(given[t] @ se3_exp(xi[t]), X[front], K) - _project(truth[t], X[front], K)).norm(dim=-1).max().item()
                         for t in range(n) for front in [X @ truth[t][:3, 3] > 0]])

    def rotation_error(xi):  # (n,) degrees
        return np.degrees([torch.linalg.matrix_norm(se3_exp(xi[t])[:3, :3] - se3_exp(xi_true[t])[:3, :3]).item() / math.sqrt(2)
                           for t in range(n)])

    polish = PosePolish(scene, 600, 16, seed=0)
    xi = torch.zeros(n, 6)
    assert image_error(xi).min() > 1.0 and rotation_error(xi).min() > 1.0
    costs = [polish.round(render, xi, k)["cost"] for k in range(16)]
    assert costs[-1] < 0.5 * costs[0]
    assert image_error(xi).max() < 0.2, image_error(xi)
    assert np.median(rotation_error(xi)) < 0.5, rotation_error(xi)
    # the result is the mean of the corrections after rounds 8..15: a longer polish draws the same rounds first
    longer, chain, after = PosePolish(scene, 600, 40, seed=0), torch.zeros(n, 6), []
    for k in range(16):
        longer.round(render, chain, k)
        after.append(chain.clone())
    assert torch.allclose(xi, torch.stack(after[8:]).mean(0), atol=1e-6) and not torch.allclose(xi, after[-1], atol=1e-6)
    # the damping is kept per frame, never below its floor, and survives a save; so does the running sum, unless
    # the state comes from a polish of another number of rounds
    assert polish.lam.min() >= polish.lambda_min and polish.count == 8
    same, other = PosePolish(scene, 600, 16, seed=0), PosePolish(scene, 600, 40, seed=0)
    same.load_state_dict(polish.state_dict())
    other.load_state_dict(polish.state_dict())
    assert np.array_equal(same.lam, polish.lam) and np.array_equal(other.lam, polish.lam)
    assert same.count == 8 and torch.equal(same.total, polish.total) and other.count == 0 and not other.total.any()


def test_orbit_basis_turns_the_camera_about_the_sphere_centre():
    """B·(ω, 0) is a turn about the origin: the origin keeps its camera coordinates p; B·(0, v') is the translation v'."""
    c2w = _ring_cameras(3)[1] @ se3_exp(torch.tensor([0.1, -0.2, 0.05, 0.3, 0.1, -0.2]))
    B = orbit_basis(c2w)
    p = -c2w[:3, :3].T.double() @ c2w[:3, 3].double()  # the origin in camera coordinates
    omega = torch.tensor([0.3, -0.5, 0.2], dtype=torch.float64)
    orbit = B @ torch.cat([omega, torch.zeros(3, dtype=torch.float64)])
    assert torch.allclose(se3_apply(orbit[None], p[None])[0], p, atol=1e-9)
    assert torch.allclose(orbit[:3], omega) and orbit[3:].abs().max() > 0.1  # a turn about the camera needs a translation
    shift = torch.tensor([0.0, 0, 0, 0.1, -0.2, 0.3], dtype=torch.float64)
    assert torch.equal(B @ shift, shift)


def test_pose_polish_corrects_cameras_orbited_about_the_object(monkeypatch):
    """Cameras turned by 3° about the ball's centre (what a misfitted hand does: the object stays where it is in
    the image, only the view of its texture changes). Eight rounds bring the median rotation error under 0.4°;
    solved in the twist's own basis, where Marquardt's damping smothers the orbit (module doc), the same rounds
    leave it above 1.2°."""
    n, size = 4, 48
    K = torch.tensor([[60.0, 0, size / 2], [0, 60.0, size / 2], [0, 0, 1]])
    truth = _ring_cameras(n, radius=2.0)
    axes = np.random.default_rng(1).normal(size=(n, 3))
    turn = Rotation.from_rotvec(math.radians(3.0) * axes / np.linalg.norm(axes, axis=1, keepdims=True)).as_matrix()
    G = torch.eye(4).repeat(n, 1, 1)
    G[:, :3, :3] = torch.tensor(turn, dtype=torch.float32)
    given = G @ truth
    scene, render = _ball_scene(truth, given, K, size)

    def median_rotation_error(xi):  # degrees
        R = (given @ se3_exp(xi))[:, :3, :3].double().numpy()
        return np.median(np.degrees(Rotation.from_matrix(np.transpose(R, (0, 2, 1)) @ truth[:, :3, :3].double().numpy()).magnitude()))

    def polished() -> float:
        polish, xi = PosePolish(scene, 600, 8, seed=0), torch.zeros(n, 6)
        for k in range(8):
            polish.round(render, xi, k)
        return median_rotation_error(xi)

    assert abs(median_rotation_error(torch.zeros(n, 6)) - 3.0) < 1e-3
    assert polished() < 0.4
    monkeypatch.setattr(pose_polish, "orbit_basis", lambda c2w: torch.eye(6, dtype=torch.float64))
    assert polished() > 1.2


def test_polish_draws_pixels_in_proportion_to_the_image_gradient_plus_a_floor():
    """A vertical step from black to white between columns 14 and 15 of a 20×30 image: the Sobel gradient is half
    the step on those two columns and 0 elsewhere, so they get 0.5 + floor · mean and every other pixel the floor
    alone (mean = 2 · 0.5 / 30 per pixel). A flat image, or a pool without gradient, is drawn uniformly; a pool that
    leaves the edge out is normalised over what it holds."""
    h, w = 20, 30
    image = np.zeros((h, w, 3), np.uint8)
    image[:, 15:] = 255
    pool = np.arange(h * w)
    floor = GRADIENT_FLOOR * (2 * 0.5 / w)
    expected = np.where(np.isin(pool % w, [14, 15]), 0.5 + floor, floor)
    assert np.allclose(gradient_draw_weights(image, pool), expected / expected.sum())
    flat = np.full((h, w, 3), 90, np.uint8)
    assert np.allclose(gradient_draw_weights(flat, pool), 1.0 / pool.size)
    left = pool[pool % w < 10]
    assert np.allclose(gradient_draw_weights(image, left), 1.0 / left.size)


def test_polish_never_draws_the_unknown_pixels():
    """Pixels left out of ``eligible`` (the forearm, with ``neus.forearm: unknown``) are left out of every trained
    frame's pool, and only they: the pool without them is the pool of the sphere's footprint, less them."""
    from hhor.neus.data import sphere_footprint, toy_scene

    scene = toy_scene()
    H, W = scene.hw
    unknown = np.zeros((len(scene.train_ids), H, W), bool)
    unknown[:, 10:14, :] = True
    eligible = sphere_footprint(scene.K, scene.c2w[scene.train_ids], scene.hw) & ~unknown
    full, masked = PosePolish(scene, 64, 2, seed=0), PosePolish(scene, 64, 2, seed=0, eligible=eligible)
    for j in range(len(scene.train_ids)):
        flagged = np.flatnonzero(unknown[j].reshape(-1))
        assert np.intersect1d(full.pools[j], flagged).size > 0
        assert np.array_equal(masked.pools[j], np.setdiff1d(full.pools[j], flagged))
