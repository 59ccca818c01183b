"""The pose polish (hhor.neus.pose_polish): per-ray Jacobians and Levenberg–Marquardt rounds."""

import math

import numpy as np
import torch

from hhor.neus.data import Scene, look_at_origin, pixel_rays
from hhor.neus.fields import make_field
from hhor.neus.pose_polish import GRADIENT_FLOOR, PosePolish, gradient_draw_weights, ray_jacobians
from hhor.neus.poses import se3_exp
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
    v, u = torch.meshgrid(torch.arange(size, dtype=torch.float32), torch.arange(size, dtype=torch.float32), indexing="ij")
    images, labels = [], []
    for t in range(n):
        rays_o, rays_d = pixel_rays(K, truth[t].expand(size * size, 4, 4), u.reshape(-1), v.reshape(-1))
        out = _textured_ball(rays_o, rays_d).reshape(size, size, 4)
        images.append((out[..., :3].clamp(0, 1) * 255).round().to(torch.uint8))
        labels.append(torch.where(out[..., 3] > 0.5, 2, 0).to(torch.uint8))
    scene = Scene(torch.stack(images), torch.stack(labels), K, given, np.eye(4), np.arange(n), np.arange(0))

    def render(frame, u, v, twists):
        return _textured_ball(*pixel_rays(K, given[frame] @ se3_exp(twists), u, v))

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
