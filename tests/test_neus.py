"""NeuS stage: renderer formulas, samplers, fields, annealing, training/resume, mesh extraction, Chamfer."""

import json
import math
from dataclasses import replace

import numpy as np
import pytest
import torch
import trimesh

from hhor.config import NeusConfig
from hhor.eval.geometry import chamfer_distance
from hhor.neus.data import load_scene, load_training_views, pixel_rays, sphere_footprint, toy_scene, write_cameras
from hhor.neus.encodings import FrequencyEncoding, MultiResGrid, barf_weights
from hhor.neus.fields import MLPField, make_field, sdf_with_gradient
from hhor.neus.mesh import marching_cubes_sdf, sdf_volume
from hhor.neus.renderer import neus_alpha, volume_weights
from hhor.neus.poses import PoseRefinement, adjoint, se3_apply, se3_exp, skew
from hhor.neus.sampler import GuidedRaySampler, hierarchical_samples, near_far_sphere, silhouette_band
from hhor.neus.optim import RowSparseAdam
from hhor.neus.outputs import interpolate_frames
from hhor.neus.schedules import s_floor
from hhor.neus.stage import build_trainer
from hhor.neus.trainer import Trainer

torch.set_num_threads(2)


def test_neus_weights_match_direct_formula():
    """Planar SDF along rays with slope −1: the mid-point estimate is exact, so α must equal NeuS eq. 13."""
    torch.manual_seed(0)
    R, n, s = 3, 16, 30.0
    z = torch.sort(torch.rand(R, n + 1) * 2, -1)[0]
    offset = torch.rand(R, 1) + 0.5
    f = offset - z  # f(t) = offset − t, cos = −1
    dists, mid = z[:, 1:] - z[:, :-1], (z[:, 1:] + z[:, :-1]) / 2
    weights = volume_weights(neus_alpha(offset - mid, -torch.ones(R, n), dists, s, cos_anneal_ratio=1.0))
    phi = lambda x: 1 / (1 + math.exp(-s * x))
    for r in range(R):
        T = 1.0
        for i in range(n):
            a = max((phi(f[r, i]) - phi(f[r, i + 1])) / phi(f[r, i]), 0.0)
            assert weights[r, i].item() == pytest.approx(T * a, abs=1e-4)
            T *= 1 - a


def test_upsampling_concentrates_near_sphere_surface():
    rays_o = torch.tensor([[0.0, 0.0, -2.0], [0.1, 0.2, -2.0]])
    rays_d = torch.tensor([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
    near, far = near_far_sphere(rays_o, rays_d)
    assert near[0].item() == pytest.approx(1.0) and far[0].item() == pytest.approx(3.0)
    z = hierarchical_samples(rays_o, rays_d, near, far, lambda x: x.norm(dim=-1, keepdim=True) - 0.5, 32, 32, 4, perturb=False)
    hit = 2.0 - torch.sqrt(0.25 - (rays_o[:, :2] ** 2).sum(-1))
    close = ((z - hit[:, None]).abs() < 0.02).sum(-1)  # stratified alone: ~1 of 64 (spacing 6 cm)
    assert (close >= 20).all(), close


def test_geometric_init_is_a_sphere():
    torch.manual_seed(0)
    x = torch.randn(2000, 3)
    x = x / x.norm(dim=-1, keepdim=True) * torch.rand(2000, 1) * 0.9
    for field in (MLPField(), make_field("grid", grid_resolution=32)):  # the paper's 8×256 network
        sdf = field.sdf(x)[:, 0]
        r = x.norm(dim=-1)
        assert (torch.sign(sdf) == torch.sign(r - 0.5))[(r - 0.5).abs() > 0.1].float().mean() > 0.95
        assert (sdf - (r - 0.5)).abs().mean() < 0.15


def test_finite_difference_gradient_matches_autograd():
    field = make_field("grid", grid_resolution=32)
    x = torch.rand(100, 3) * 1.2 - 0.6
    g_fd = sdf_with_gradient(field.geometry, x, "finite", 1e-3)[2]
    g_ad = sdf_with_gradient(field.geometry, x, "autograd")[2]
    assert torch.allclose(g_fd, g_ad, atol=1e-2)


def test_grid_matches_grid_sample_and_analytic_gradient_matches_autograd():
    """One-gather trilinear = ``F.grid_sample`` (border, align_corners); closed-form ∇f and its parameter gradient
    (what the eikonal term back-propagates) = autograd's (double backward through the PyTorch formulation), also
    with BARF-annealed levels."""
    torch.manual_seed(0)
    field = make_field("grid", grid_resolution=32, n_levels=4, features=2, base_resolution=8).double()
    for p in field.parameters():
        p.data.normal_(0.0, 0.3)
    grid = field.grid
    x = torch.rand(300, 3, dtype=torch.float64) * 2.4 - 1.2  # some outside the cube: border clamping
    ref = torch.cat([torch.nn.functional.grid_sample(grid.level(l), x.reshape(1, -1, 1, 1, 3), mode="bilinear", padding_mode="border",
                                                     align_corners=True).reshape(2, -1).T for l in range(4)], -1)
    for fused in (True, False):
        grid.fused_cpu = fused
        assert torch.allclose(grid(x), ref, atol=1e-12)
    for progress in (None, 0.3):
        field.set_progress(progress)
        grid.fused_cpu = True
        sdf, feat, g = field.geometry_with_gradient(x)
        grid.fused_cpu = False  # the fused kernels are differentiable once: the reference needs the torch ops
        sdf_ad, feat_ad, g_ad = sdf_with_gradient(field.geometry, x, "autograd")
        assert torch.allclose(sdf, sdf_ad) and torch.allclose(feat, feat_ad) and torch.allclose(g, g_ad, atol=1e-10)
        eik = lambda grad: ((grad.norm(dim=-1) - 1) ** 2).sum()
        params = [grid.table, field.sdf_net[0].weight]
        grid.fused_cpu = True
        sdf, feat, g = field.geometry_with_gradient(x)
        for a, b in zip(torch.autograd.grad(eik(g), params), torch.autograd.grad(eik(g_ad), params)):
            assert torch.allclose(a.to_dense(), b.to_dense(), atol=1e-9)


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_fused_cpu_grid_matches_torch_formulation(dtype):
    """The numba kernels (features, Jacobian, and the gradients of both to the table and to the points) = the
    PyTorch formulation's autograd, with annealed levels; the table's gradient comes with sorted unique rows."""
    torch.manual_seed(0)
    grid = MultiResGrid(n_levels=4, features=2, base_resolution=4, finest_resolution=12).to(dtype)
    grid.table.data.normal_()
    x0 = torch.rand(400, 3, dtype=dtype) * 2.4 - 1.2
    g_feat, g_jac = torch.randn(400, 8, dtype=dtype), torch.randn(400, 8, 3, dtype=dtype)
    tol = 1e-10 if dtype == torch.float64 else 1e-3
    for progress in (None, 0.2):  # 0.2: levels 0, 1 on, 2 partly, 3 off
        grid.progress = progress
        out = {}
        for fused in (True, False):
            grid.fused_cpu = fused
            x = x0.clone().requires_grad_(True)
            feat, jac = grid(x, jacobian=True)
            gt, gx = torch.autograd.grad((feat * g_feat).sum() + (jac * g_jac).sum(), [grid.table, x])
            out[fused] = feat, jac, gt, gx, grid(x0)
        rows = out[True][2]._indices()[0]
        assert torch.all(rows[1:] > rows[:-1])
        for a, b in zip(out[True], out[False]):
            a, b = (t.to_dense() if t.is_sparse else t for t in (a, b))
            assert torch.allclose(a, b, rtol=tol, atol=tol * float(b.detach().abs().max()))
        if progress is not None:
            assert torch.all(out[True][0][:, 6:] == 0)  # level 3 is off: zero features


@pytest.mark.parametrize("fused", [True, False])
def test_gradient_anneal_weights_only_the_points_gradient(fused):
    """``anneal = "gradient"``: features, Jacobian and the table's gradient are the unannealed grid's; the points'
    gradient is Σ_l w_l · (level l's own gradient), w the BARF weights (level 0 always 1)."""
    torch.manual_seed(0)
    grid = MultiResGrid(n_levels=4, features=2, base_resolution=4, finest_resolution=12).double()
    grid.table.data.normal_()
    grid.fused_cpu = fused
    x0 = torch.rand(300, 3, dtype=torch.float64) * 2.4 - 1.2
    g_feat, g_jac = torch.randn(300, 8, dtype=torch.float64), torch.randn(300, 8, 3, dtype=torch.float64)

    def run(progress, anneal, level=None):
        grid.progress, grid.anneal = progress, anneal
        keep = torch.ones(8, dtype=torch.float64) if level is None else (torch.arange(8) // 2 == level).double()
        x = x0.clone().requires_grad_(True)
        feat, jac = grid(x, jacobian=True)
        gt, gx = torch.autograd.grad((feat * g_feat * keep).sum() + (jac * g_jac * keep[:, None]).sum(), [grid.table, x])
        return feat, jac, gt.to_dense(), gx

    feat, jac, gt, gx = run(0.2, "gradient")
    feat_ref, jac_ref, gt_ref, _ = run(None, "features")
    assert torch.allclose(feat, feat_ref) and torch.allclose(jac, jac_ref) and torch.allclose(gt, gt_ref)
    w = barf_weights(0.2, 4).double()
    w[0] = 1.0
    gx_ref = sum(w[l] * run(None, "features", level=l)[3] for l in range(4))
    assert torch.allclose(gx, gx_ref, atol=1e-10)
    assert not torch.allclose(gx, run(None, "features")[3])  # levels 1 (w 0.65), 2, 3 (w 0) count whole


def test_gradient_anneal_of_the_frequency_encoding():
    torch.manual_seed(0)
    enc = FrequencyEncoding(3, 4)
    x0, g = torch.rand(50, 3) - 0.5, torch.randn(50, 27)

    def run(progress, anneal, band=None):
        enc.progress, enc.anneal = progress, anneal
        keep = torch.ones(27)
        if band is not None:  # the band's sin and cos columns only (identity part: band None)
            keep = torch.zeros(27)
            keep[3 + 6 * band:9 + 6 * band] = 1.0
        x = x0.clone().requires_grad_(True)
        out = enc(x)
        return out, torch.autograd.grad((out * g * keep).sum(), x)[0]

    out, gx = run(0.25, "gradient")
    assert torch.allclose(out, run(None, "features")[0])
    w = barf_weights(0.25, 4)
    identity = run(None, "features")[1] - sum(run(None, "features", band=k)[1] for k in range(4))
    assert torch.allclose(gx, identity + sum(w[k] * run(None, "features", band=k)[1] for k in range(4)), atol=1e-5)


def test_fused_cpu_grid_reads_nan_points_as_nan_inside_the_table():
    """A diverged training's NaN points give NaN features (and gradients), not reads or writes outside the table."""
    grid = MultiResGrid(n_levels=2, features=2, base_resolution=4, finest_resolution=8)
    x = torch.tensor([[float("nan"), 0.0, 0.0], [0.1, float("inf"), -float("inf")], [0.2, 0.3, 0.4]], requires_grad=True)
    feat, jac = grid(x, jacobian=True)
    assert torch.isnan(feat[0]).all() and torch.isfinite(feat[1:]).all()
    gt, gx = torch.autograd.grad(feat.sum() + jac.sum(), [grid.table, x])
    assert gt._indices().max() < grid.table.shape[0] and torch.isfinite(gx[2]).all()


@pytest.mark.parametrize("fused", [True, False])
def test_row_sparse_adam_is_adam_on_touched_rows(fused, monkeypatch):
    monkeypatch.setattr(RowSparseAdam, "fused_cpu", fused)  # the numba kernel and the torch ops
    torch.manual_seed(0)
    ref, dense, sparse = (torch.nn.Parameter(torch.ones(20, 3)) for _ in range(3))
    opts = [torch.optim.Adam([ref], lr=0.1, betas=(0.9, 0.99), eps=1e-15), RowSparseAdam([dense], lr=0.1),
            RowSparseAdam([{"params": [sparse], "row_sparse": True}], lr=0.1)]
    rows = torch.arange(10).repeat(2)  # rows 10.. are never read
    for _ in range(4):
        w = torch.randn(20, 3)
        for p, opt, sp in zip((ref, dense, sparse), opts, (False, False, True)):
            opt.zero_grad()
            (torch.nn.functional.embedding(rows, p, sparse=sp) * w).sum().backward()
            opt.step()
    assert torch.allclose(dense, ref, atol=1e-6) and torch.allclose(sparse[:10], ref[:10], atol=1e-6)
    assert torch.all(sparse[10:] == 1.0)  # untouched rows do not move


def test_row_sparse_adam_decay_is_adamw():
    torch.manual_seed(0)
    ref, ours = (torch.nn.Parameter(torch.ones(5, 6)) for _ in range(2))
    opts = [torch.optim.AdamW([ref], lr=0.01, betas=(0.9, 0.99), eps=1e-15, weight_decay=20.0),
            RowSparseAdam([{"params": [ours], "decay": 20.0}], lr=0.01)]
    for _ in range(5):
        w = torch.randn(5, 6)
        for p, opt in zip((ref, ours), opts):
            opt.zero_grad()
            (p * w).sum().backward()
            opt.step()
    assert torch.allclose(ours, ref, atol=1e-6)
    assert ours.abs().max() < 0.5  # the decay (1 − 0.2 per step) dominates the five Adam steps of 0.01
    old = opts[1].state_dict()
    del old["param_groups"][0]["decay"]  # a checkpoint written before the option existed still loads and steps
    opts[1].load_state_dict(old)
    opts[1].step()
    assert opts[1].param_groups[0]["decay"] == 0.0


def test_barf_weights():
    L = 6
    assert torch.all(barf_weights(0.0, L) == 0)
    assert torch.allclose(barf_weights(0.5, L), torch.ones(L))
    p = 0.2  # alpha = 2.4: bands 0, 1 on, band 2 at (1 − cos(0.4π))/2, others off
    expected = [1.0, 1.0, (1 - math.cos(0.4 * math.pi)) / 2, 0.0, 0.0, 0.0]
    assert torch.allclose(barf_weights(p, L), torch.tensor(expected), atol=1e-6)


def test_guided_sampler_fractions_and_resume():
    labels = np.zeros((2, 40, 50), np.uint8)
    labels[:, 10:20, 10:30] = 1
    labels[:, 25:35, 5:45] = 2
    s = GuidedRaySampler(labels, total_steps=100)
    assert np.allclose(s.fractions(), [0.35, 0.35, 0.30])
    flat = labels.reshape(-1)
    got = np.bincount(flat[s.sample(1000).numpy()], minlength=3) / 1000
    assert np.allclose(got, [0.35, 0.35, 0.30], atol=0.01)
    for _ in range(49):
        s.sample(10)
    state = s.state_dict()
    t = GuidedRaySampler(labels, total_steps=100)
    t.load_state_dict(state)
    assert np.allclose(t.fractions(), s.fractions()) and np.allclose(t.fractions(), [0.225, 0.225, 0.55])
    assert torch.equal(t.sample(64), s.sample(64))
    assert np.allclose(s.fractions(100), [0.1, 0.1, 0.8])


def test_samplers_draw_only_pixels_whose_rays_cross_the_sphere():
    scene = toy_scene(n_frames=3, size=24)
    footprint = sphere_footprint(scene.K, scene.c2w, scene.hw)
    # independent check: the angle between a pixel's ray and the direction to the centre vs the sphere's half-angle
    K, c2w = scene.K.numpy(), scene.c2w.numpy()
    v, u = np.mgrid[0:24, 0:24] + 0.5
    for i in range(3):
        d = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], -1) @ c2w[i, :3, :3].T
        d /= np.linalg.norm(d, axis=-1, keepdims=True)
        o = c2w[i, :3, 3]
        to_centre = -o / np.linalg.norm(o)
        inside = np.arccos(np.clip(d @ to_centre, -1, 1)) < np.arcsin(1.0 / np.linalg.norm(o))
        assert (footprint[i] == inside).mean() > 0.995
    assert 0.05 < footprint.mean() < 0.95
    labels = scene.labels.numpy()
    for kw in ({"start": None, "end": None}, {}):
        sampler = GuidedRaySampler(labels, total_steps=10, eligible=footprint, **kw)
        drawn = sampler.sample(4000).numpy()
        assert footprint.reshape(-1)[drawn].all()
    uniform = GuidedRaySampler(labels, total_steps=10, start=None, end=None, eligible=footprint)
    assert len(np.unique(uniform.sample(20000).numpy())) > 0.9 * footprint.sum()  # all eligible pixels are reachable


def test_silhouette_band_against_brute_force_distances():
    labels = np.zeros((2, 30, 40), np.uint8)
    labels[0, 10:15, 12:20] = 1
    labels[0, 15:18, 14:22] = 2
    band = silhouette_band(labels, 4.0)
    fg = np.argwhere(labels[0] > 0)
    yx = np.stack(np.mgrid[0:30, 0:40], -1).reshape(-1, 2)
    nearest = np.sqrt(((yx[:, None] - fg[None]) ** 2).sum(-1)).min(1).reshape(30, 40)
    expected = (labels[0] == 0) & (nearest <= 4.0)
    assert (band[0] == expected).mean() > 0.995 and band[0].sum() > 50
    assert not band[0][labels[0] > 0].any()
    assert not band[1].any()  # no foreground in frame 1: empty band


def test_guided_background_rays_come_from_the_pool_with_the_pools_weight():
    labels = np.zeros((2, 40, 50), np.uint8)
    labels[:, 10:20, 10:30] = 1
    labels[:, 25:35, 5:45] = 2
    pool = silhouette_band(labels, 3.0)
    plain = GuidedRaySampler(labels, total_steps=10)
    banded = GuidedRaySampler(labels, total_steps=10, background_pool=pool)
    in_pool = (pool & (labels == 0)).sum() / (labels == 0).sum()
    assert torch.allclose(banded.class_weights(), plain.class_weights() * torch.tensor([in_pool, 1.0, 1.0]).float())
    flat, drawn = labels.reshape(-1), banded.sample(4000).numpy()
    background = drawn[flat[drawn] == 0]
    assert len(background) > 1000 and pool.reshape(-1)[background].all()
    assert not pool.reshape(-1)[plain.sample(4000).numpy()].all()  # without the pool they land anywhere
    uniform = GuidedRaySampler(labels, total_steps=10, start=None, end=None, background_pool=pool)
    assert not pool.reshape(-1)[uniform.sample(4000).numpy()].all()  # uniform sampling ignores the pool
    with pytest.raises(ValueError, match="background pool has"):
        GuidedRaySampler(labels, total_steps=10, background_pool=pool[:1])


def test_class_weights_make_guided_means_match_uniform_sampling():
    """A per-pixel loss averaged with π/q weights over a guided batch estimates its mean over all pixels."""
    rng = np.random.default_rng(0)
    labels = rng.choice(3, size=(4, 30, 40), p=[0.8, 0.15, 0.05]).astype(np.uint8)
    loss = np.array([0.1, 1.0, 5.0])[labels] + rng.random(labels.shape)  # per-pixel "loss", class-dependent
    guided = GuidedRaySampler(labels, total_steps=1, start=(0.1, 0.1, 0.8), end=(0.1, 0.1, 0.8))
    w = guided.class_weights()
    idx = guided.sample(200_000).numpy()
    lab = labels.reshape(-1)[idx]
    weighted = (loss.reshape(-1)[idx] * w.numpy()[lab]).sum() / w.numpy()[lab].sum()
    assert abs(weighted - loss.mean()) < 0.02 * loss.mean()
    assert abs(loss.reshape(-1)[idx].mean() - loss.mean()) > 0.5 * loss.mean()  # the plain mean is far off
    uniform = GuidedRaySampler(labels, total_steps=1, start=None, end=None)
    assert torch.allclose(uniform.class_weights(), torch.ones(3))
    pool = rng.random(labels.shape) < 0.3  # with a background pool: the mean over the pool and the foreground
    pooled = GuidedRaySampler(labels, total_steps=1, start=(0.1, 0.1, 0.8), end=(0.1, 0.1, 0.8), background_pool=pool)
    w, idx = pooled.class_weights().numpy(), pooled.sample(200_000).numpy()
    lab = labels.reshape(-1)[idx]
    weighted = (loss.reshape(-1)[idx] * w[lab]).sum() / w[lab].sum()
    target = loss[(labels > 0) | pool].mean()
    assert abs(weighted - target) < 0.02 * target


TINY = replace(NeusConfig(), batch_rays=64, n_samples=8, n_importance=8, up_sample_steps=1, checkpoint_every=5, render_scale=0.5, device="cpu",
               pose_polish=0)


def _tiny_trainer(tmp_path, variant="ours", iterations=20, **settings):
    cfg = replace(TINY, iterations=iterations, **settings)
    return Trainer(toy_scene(), cfg, variant, tmp_path)


def test_grid_resolution_sets_the_finest_level(tmp_path):
    trainer = Trainer(toy_scene(), replace(TINY, grid_resolution=40), "vanilla", tmp_path)
    grid = trainer.model.field.grid
    assert grid.resolutions[0] == 16 and grid.resolutions[-1] == 40
    assert grid.table.shape[0] == sum(r**3 for r in grid.resolutions)
    trainer.step()
    trainer.save(tmp_path / "checkpoint.pt")
    with pytest.raises(ValueError, match="grid of resolution 40, the config says neus.grid_resolution 128"):
        Trainer(toy_scene(), TINY, "vanilla", tmp_path).load(tmp_path / "checkpoint.pt")


def test_rays_tangent_to_the_sphere_give_finite_pose_gradients():
    """Rays carry the pose corrections' gradient; a ray that grazes the bounding sphere must not turn it into NaN."""
    from hhor.neus.renderer import NeuSRenderer

    torch.manual_seed(0)
    model = NeuSRenderer(make_field("grid", grid_resolution=32), 1, n_samples=8, n_importance=8, up_sample_steps=1)
    rays_o = torch.tensor([[0.0, 1.0, -3.0], [0.0, 0.2, -3.0]], requires_grad=True)  # tangent, and through the middle
    rays_d = torch.tensor([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]], requires_grad=True)
    out = model(rays_o, rays_d, torch.zeros(2, dtype=torch.long))
    (out["rgb"].sum() + out["opacity"].sum() + out["depth"].sum()).backward()
    assert torch.isfinite(rays_o.grad).all() and torch.isfinite(rays_d.grad).all()
    assert rays_o.grad[1].abs().sum() > 0  # the middle ray's gradient still reaches its origin


def test_a_non_finite_loss_stops_training_with_its_iteration(tmp_path):
    trainer = _tiny_trainer(tmp_path, "camera", iterations=5)
    trainer.step()
    with torch.no_grad():
        trainer.model.field.sdf_net[0].weight.fill_(float("nan"))
    with pytest.raises(FloatingPointError, match="NeuS camera: non-finite loss at iteration 1"):
        trainer.step()


def test_training_lowers_the_loss(tmp_path):
    trainer = _tiny_trainer(tmp_path, "ours", iterations=40)
    first = np.mean([trainer.step()["loss"] for _ in range(3)])
    for _ in range(34):
        trainer.step()
    last = np.mean([trainer.step()["loss"] for _ in range(3)])
    assert last < first


def test_sample_skipping_changes_renders_little(tmp_path):
    """Skipped samples (estimated weight ≤ 1e-4) barely change the rendered colour and opacity of a trained model."""
    trainer = _tiny_trainer(tmp_path, "vanilla", iterations=30)
    for _ in range(30):
        trainer.step()
    model = trainer.model.eval()
    H, W = trainer.scene.hw
    v, u = torch.meshgrid(torch.arange(H), torch.arange(W), indexing="ij")
    fid = torch.full((H * W,), 3)
    rays_o, rays_d = pixel_rays(trainer.K, trainer.cameras(fid), u.reshape(-1).float(), v.reshape(-1).float())
    with torch.no_grad():
        model.skip_weight = 1e-4
        skipped = model(rays_o, rays_d, None, perturb=False)
        model.skip_weight = 0.0
        full = model(rays_o, rays_d, None, perturb=False)
    assert skipped["kept"] < 0.8 * full["kept"]
    assert (skipped["rgb"] - full["rgb"]).abs().max() < 0.02 and (skipped["opacity"] - full["opacity"]).abs().max() < 0.02


def test_progress_into_a_log_file_is_not_redrawn_every_iteration(tmp_path, capsys):
    """Into a log (stderr not a terminal) the bar is drawn at start, end and every 30 s, not once per iteration."""
    _tiny_trainer(tmp_path, "vanilla", iterations=12).train()
    err = capsys.readouterr().err
    assert "12/12" in err and err.count("neus vanilla") <= 4, err


def test_a_trainer_called_again_goes_on_without_reloading_its_save(tmp_path):
    trainer = _tiny_trainer(tmp_path, "camera", iterations=6)
    trainer.train(iterations=3, progress_bar=False)
    assert (tmp_path / "resume.pt").is_file()

    def no_reload(path):
        raise AssertionError(f"reloaded {path}")

    trainer.load = no_reload
    stats = trainer.train(progress_bar=False)
    assert trainer.iteration == 6 and stats["iterations"] == 6 and trainer.sampler.step == 6


def test_the_pose_polish_refines_the_corrections_alone_against_the_frozen_scene(tmp_path):
    """``neus.pose_polish`` 2 after 30 iterations: two Levenberg–Marquardt rounds, one trainer iteration each, in
    which the scene does not change and the corrections do; ``train`` runs them, saves after each, and a resumed
    trainer finishes them with the damping it had. A variant without corrections has none; bad settings name
    themselves."""
    trainer = _tiny_trainer(tmp_path, "camera", iterations=30, pose_polish=2, pose_polish_rays=256, pose_lr=1e-2)
    assert trainer.total_iterations == 32
    trainer.train(iterations=31, progress_bar=False)
    assert trainer.polishing() and trainer.progress() == 1.0
    saved = torch.load(tmp_path / "resume.pt", weights_only=False)
    assert saved["iteration"] == 31 and saved["pose_polish"]["lambda"].shape == (len(trainer.scene.train_ids),)
    scene = {k: v.clone() for k, v in trainer.model.state_dict().items()}
    poses = trainer.poses.xi.detach().clone()
    resumed = _tiny_trainer(tmp_path, "camera", iterations=30, pose_polish=2, pose_polish_rays=256, pose_lr=1e-2)
    resumed.load(tmp_path / "resume.pt")
    assert np.array_equal(resumed.pose_polish.lam, trainer.pose_polish.lam)
    stats = resumed.train(progress_bar=False)
    assert stats["iterations"] == 32 and 0.0 <= stats["polish_kept"] <= 1.0 and stats["polish_cost"] > 0
    assert all(torch.equal(v, resumed.model.state_dict()[k]) for k, v in scene.items())
    assert all(p.requires_grad for p in resumed.model.parameters())  # unfrozen again for whatever comes next
    assert not torch.equal(resumed.poses.xi.detach(), poses)
    assert torch.equal(resumed.poses.xi.detach()[resumed.scene.holdout_ids], poses[resumed.scene.holdout_ids])  # trained frames only
    restored = build_trainer(tmp_path / "resume.pt", replace(TINY, iterations=30, pose_polish=2))  # as the mesh rule does
    assert torch.equal(restored.poses.xi.detach(), resumed.poses.xi.detach())
    assert _tiny_trainer(tmp_path / "v", "vanilla", iterations=10, pose_polish=2).total_iterations == 10
    with pytest.raises(ValueError, match=r"neus.pose_polish must be >= 0 \(rounds\) and neus.pose_polish_rays >= 1, got -1 and 512"):
        _tiny_trainer(tmp_path / "n", "camera", iterations=10, pose_polish=-1)


DEVICES = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])  # the CUDA path runs where a GPU is


@pytest.mark.parametrize("device", DEVICES)
def test_ours_trains_on_the_device_and_its_checkpoint_meshes_on_cpu(tmp_path, device):
    """``neus.device`` puts the model, the pose corrections and the rays on the device; all three steps of ``ours``
    train there, and so does a round of the pose polish; the checkpoint, restored on the CPU as the mesh rule does
    on a machine without a GPU, gives the same SDF and pose corrections."""
    cfg = replace(TINY, iterations=4, pose_lr=1e-2, pose_polish=1, pose_polish_rays=64, device=device)
    trainer = Trainer(toy_scene(), cfg, "ours", tmp_path)
    assert {p.device.type for p in [*trainer.model.parameters(), *trainer.poses.parameters()]} == {device}
    for _ in range(4):
        assert np.isfinite(trainer.step()["loss"])
    assert trainer.poses.xi.abs().sum() > 0
    assert trainer.polishing() and np.isfinite(trainer.polish_step()["polish_cost"])
    assert trainer.poses.xi.device.type == device and torch.isfinite(trainer.poses.xi).all()
    trainer.save(tmp_path / "checkpoint.pt")
    restored = build_trainer(tmp_path / "checkpoint.pt", TINY)
    assert restored.device.type == "cpu"
    x = torch.rand(256, 3) * 1.6 - 0.8
    with torch.no_grad():
        here = trainer.model.field.sdf(x.to(trainer.device)).cpu()
        assert torch.allclose(restored.model.field.sdf(x), here, atol=1e-5)
    assert torch.equal(restored.poses.xi.detach(), trainer.poses.xi.detach().cpu())


def test_a_killed_training_resumes_from_a_file_that_is_not_a_rule_output(tmp_path):
    """Stopped after 5 of 10 iterations, a training has saved only ``resume.pt``: none of the ``train_neus``
    outputs, which Snakemake deletes before it reruns a job. A new trainer (another process: other global RNG state)
    goes on from it and ends bit for bit where an uninterrupted training does; ``write_outputs`` writes
    ``checkpoint.pt`` last and removes ``resume.pt``."""
    straight = _tiny_trainer(tmp_path / "straight", "ours", iterations=10, gate_every=3)  # the gate of iteration 3 is resumed
    straight.train(progress_bar=False)
    trainer = _tiny_trainer(tmp_path, "ours", iterations=10, gate_every=3)
    trainer.train(iterations=5, progress_bar=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["resume.pt", "straight"]
    torch.manual_seed(123)
    resumed = _tiny_trainer(tmp_path, "ours", iterations=10, gate_every=3)
    stats = resumed.train(progress_bar=False)
    assert resumed.iteration == 10 and stats["iterations"] == 10
    assert resumed.sampler.step == 10
    assert all(torch.equal(v, resumed.model.state_dict()[k]) for k, v in straight.model.state_dict().items())
    assert torch.equal(resumed.poses.xi, straight.poses.xi)
    metrics = resumed.write_outputs(stats)
    assert (tmp_path / "holdout.jpg").is_file() and metrics["holdout_ids"] == [3]
    assert np.load(tmp_path / "cameras.npz")["w2c"].shape == (6, 4, 4)
    assert (tmp_path / "checkpoint.pt").is_file() and not (tmp_path / "resume.pt").exists()
    assert torch.load(tmp_path / "checkpoint.pt", weights_only=False)["iteration"] == 10


def test_a_saved_training_of_other_settings_or_another_scene_is_not_resumed(tmp_path, capsys):
    """An unfinished ``resume.pt`` of another learning rate, or of another scene (a label changed), is stale: it is
    deleted with a note naming the difference, and the training starts afresh. A finished ``checkpoint.pt`` of
    other settings is an error naming them. Settings that do not shape the training (the mesh's resolution, the
    pose polish that runs after it) do not count."""
    _tiny_trainer(tmp_path, "camera", iterations=10).train(iterations=4, progress_bar=False)
    fresh = _tiny_trainer(tmp_path, "camera", iterations=10, lr=2e-3)
    fresh.train(iterations=2, progress_bar=False)
    assert "neus.lr 0.001 -> 0.002" in capsys.readouterr().err
    assert torch.load(tmp_path / "resume.pt", weights_only=False)["iteration"] == 2  # trained from 0, not from 4
    scene = toy_scene()
    scene.labels[0, 0, 0] = 2 - scene.labels[0, 0, 0]
    other = Trainer(scene, replace(TINY, iterations=10, lr=2e-3), "camera", tmp_path)
    other.train(iterations=1, progress_bar=False)
    assert "the scene (frames, cameras or semantic maps)" in capsys.readouterr().err and other.iteration == 1
    finished = _tiny_trainer(tmp_path / "done", "camera", iterations=3)
    finished.write_outputs(finished.train(progress_bar=False))
    with pytest.raises(ValueError, match=r"checkpoint .*done/checkpoint.pt was trained with other settings \(neus.iterations 3 -> 4\): delete"):
        _tiny_trainer(tmp_path / "done", "camera", iterations=3 + 1).train(progress_bar=False)
    polished = _tiny_trainer(tmp_path / "done", "camera", iterations=3, mesh_resolution=32, pose_polish=1, pose_polish_rays=64)
    assert polished.train(progress_bar=False)["iterations"] == 4 and polished.polishing()  # went on from 3 into the polish


def test_mesh_of_analytic_sphere_has_right_radius():
    volume = sdf_volume(lambda x: x.norm(dim=-1, keepdim=True) - 0.6, 64)
    verts, faces = marching_cubes_sdf(volume)
    assert np.abs(np.linalg.norm(verts, axis=1) - 0.6).max() < 0.01
    import trimesh

    mesh = trimesh.Trimesh(verts, faces)
    assert mesh.volume > 0  # outward-facing


def test_mesh_is_taken_through_the_mean_code_warp():
    """The deformation field's common drift (gauge) must not move the mesh off the cameras' frame: a warp that
    translates every point by t gives f(x + t), so the mesh of the init sphere (radius 0.5) is centred at −t."""
    from hhor.neus.deformation import DeformationField
    from hhor.neus.mesh import extract_mesh
    from hhor.neus.renderer import NeuSRenderer

    torch.manual_seed(0)
    model = NeuSRenderer(make_field("grid"), 4, DeformationField(4))
    t = torch.tensor([0.2, -0.1, 0.05])
    with torch.no_grad():
        model.deformation.net[-1].weight.zero_()
        model.deformation.net[-1].bias.copy_(torch.cat([torch.zeros(3), t]))
    mesh = extract_mesh(model, np.diag([2.0, 2.0, 2.0, 1.0]), 48)
    centre = 0.5 * (mesh.bounds[0] + mesh.bounds[1])
    assert np.allclose(centre, -2.0 * t.numpy(), atol=0.03)  # metres: scale_mat scales by 2
    assert set(np.unique(mesh.vertex_attributes["label"])) <= {1, 2}


def test_vertex_labels_inside_reads_the_feature_below_the_surface():
    from hhor.neus.mesh import vertex_labels

    field = make_field("grid")
    with torch.no_grad():  # feature channel 0 = relu(x₀); semantic logits: hand 1e-3, object relu(feature₀)
        field.sdf_net[0].weight[0].zero_()
        field.sdf_net[0].weight[0, 0] = 1.0
        field.sdf_net[0].bias[0] = 0.0
        field.sdf_net[-1].weight.zero_()
        field.sdf_net[-1].weight[1, 0] = 1.0
        field.semantic_head[0].weight.zero_()
        field.semantic_head[0].bias.zero_()
        field.semantic_head[0].weight[0, 0] = 1.0
        field.semantic_head[2].weight.zero_()
        field.semantic_head[2].bias.zero_()
        field.semantic_head[2].weight[2, 0] = 1.0
        field.semantic_head[2].bias[1] = 1e-3
        x = torch.tensor([[0.05, 0.0, 0.0]])
        normal = torch.tensor([[1.0, 0.0, 0.0]])
        feature = field.geometry(x)[1]
        assert vertex_labels(field, x, normal, feature).tolist() == [2]
        assert vertex_labels(field, x, normal, feature, "inside", 0.1).tolist() == [1]  # x₀ − 0.1 < 0: hand
    with pytest.raises(ValueError):
        vertex_labels(field, x, normal, feature, "nearest")


def test_chamfer_matches_brute_force():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(50, 3)), rng.normal(size=(70, 3))
    d = np.linalg.norm(a[:, None] - b[None], axis=-1)
    assert chamfer_distance(a, b) == pytest.approx(0.5 * (d.min(1).mean() + d.min(0).mean()))
    assert chamfer_distance(a, a) == 0.0
    with pytest.raises(ValueError):
        chamfer_distance(a, np.zeros((0, 3)))


def test_s_floor_schedule_bounds_the_sharpness(tmp_path):
    assert s_floor(0.0, 20.0, 500.0, 0.5) == pytest.approx(20.0)
    assert s_floor(0.25, 20.0, 500.0, 0.5) == pytest.approx(math.sqrt(20.0 * 500.0))  # geometric
    assert s_floor(0.5, 20.0, 500.0, 0.5) == pytest.approx(500.0) and s_floor(0.9, 20.0, 500.0, 0.5) == pytest.approx(500.0)
    assert s_floor(0.3, 20.0, 0.0, 0.5) == 0.0
    trainer = Trainer(toy_scene(), replace(TINY, iterations=10, s_end=400.0, s_until=0.5), "vanilla", tmp_path)
    for _ in range(6):
        trainer.step()
    assert float(trainer.model.inv_s().detach()) >= 400.0 - 1e-3  # the floor of the last step's progress (0.5)
    trainer.save(tmp_path / "checkpoint.pt")
    restored = Trainer(toy_scene(), replace(TINY, iterations=10, s_end=400.0, s_until=0.5), "vanilla", tmp_path)
    assert float(restored.model.inv_s().detach()) < 100.0  # a fresh trainer starts at s = 20
    restored.load(tmp_path / "checkpoint.pt")
    assert float(restored.model.inv_s().detach()) == pytest.approx(float(trainer.model.inv_s().detach()), rel=1e-5)  # renders after resume agree


def test_holdout_psnr_object_is_over_object_pixels(tmp_path):
    """``holdout_psnr_object`` is the PSNR over label-2 pixels only, ``holdout_psnr_fg`` over labels > 0."""
    scene = toy_scene()
    labels = scene.labels.clone()
    labels[:, :, :12] = torch.where(labels[:, :, :12] == 2, 1, labels[:, :, :12])  # left half of the ball: "hand"
    scene.labels = labels
    trainer = Trainer(scene, replace(TINY, iterations=5, render_scale=1.0), "vanilla", tmp_path)
    for _ in range(5):
        trainer.step()
    metrics = trainer.write_outputs({})
    json_metrics = __import__("json").loads((tmp_path / "metrics.json").read_text())
    assert json_metrics["holdout_psnr_object"] == pytest.approx(metrics["holdout_psnr_object"])
    r = trainer.render_image(3, 1.0)
    gt = scene.images[3].numpy() / 255.0
    obj, fg = labels[3].numpy() == 2, labels[3].numpy() > 0
    expect = lambda m: -10 * np.log10(((r["rgb"][m] - gt[m]) ** 2).mean())
    assert metrics["holdout_psnr_object"] == pytest.approx(expect(obj), abs=1e-3)
    assert metrics["holdout_psnr_fg"] == pytest.approx(expect(fg), abs=1e-3)
    assert abs(metrics["holdout_psnr_object"] - metrics["holdout_psnr_fg"]) > 1e-3


def test_interpolate_frames_fills_the_unknown_rows_linearly():
    values = torch.tensor([[0.0, 1.0], [9.0, 9.0], [4.0, -3.0], [9.0, 9.0], [9.0, 9.0], [10.0, 0.0], [9.0, 9.0]])
    out = interpolate_frames(values, np.array([0, 2, 5]))
    expect = [[0.0, 1.0], [2.0, -1.0], [4.0, -3.0], [6.0, -2.0], [8.0, -1.0], [10.0, 0.0], [10.0, 0.0]]  # last: held
    assert torch.allclose(out, torch.tensor(expect)) and out.dtype == values.dtype


def test_held_out_frames_get_their_neighbours_parameters(tmp_path):
    """After ``write_outputs`` a held-out frame's appearance code, deformation code and pose correction lie between
    those of the trained frames either side, and its written camera is the refined one."""
    scene = toy_scene()
    trainer = Trainer(scene, replace(TINY, iterations=4), "deformation", tmp_path)
    for _ in range(4):
        trainer.step()
    held = int(scene.holdout_ids[0])
    assert held - 1 in scene.train_ids and held + 1 in scene.train_ids
    tables = [trainer.model.appearance.weight, trainer.model.deformation.latents.weight, trainer.poses.xi]
    for table in tables:  # make the neighbours differ, so the midpoint is a real check
        with torch.no_grad():
            table[held - 1] += 0.01
    expect = [0.5 * (t[held - 1] + t[held + 1]).detach().clone() for t in tables]
    trainer.write_outputs({})
    for table, e in zip(tables, expect):
        assert torch.allclose(table[held], e, atol=1e-6)
    w2c = np.load(tmp_path / "cameras.npz")["w2c"]
    assert np.allclose(w2c[held], trainer.refined_w2c()[held]) and not np.allclose(w2c[held], np.linalg.inv(
        _metric_c2w(trainer, held)), atol=1e-7)


def _metric_c2w(trainer, frame: int) -> np.ndarray:
    """The unrefined camera-to-world of ``frame`` in metres."""
    c2w = trainer.c2w[frame].double().cpu().numpy().copy()
    S = trainer.scene.scale_mat
    c2w[:3, 3] = c2w[:3, 3] * S[0, 0] + S[:3, 3]
    return c2w


def _look_at_origin(eye: np.ndarray) -> np.ndarray:
    """w2c (4, 4) of an OpenCV camera (x right, y down, z forward) at ``eye`` looking at the origin, y-up world."""
    z = -eye / np.linalg.norm(eye)
    x = np.cross(z, [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    c2w = np.eye(4)
    c2w[:3, :3], c2w[:3, 3] = np.stack([x, y, z], 1), eye
    return np.linalg.inv(c2w)


def test_view_label_votes_count_visible_faces_only():
    """Two spheres seen by one camera: a big 'hand' one in front hides a small 'object' one straight behind it,
    a third one off to the side is visible. The map says object wherever the image shows a sphere's pixels right
    of centre. Votes go only to faces the rays hit first: the hidden sphere and the back halves get none."""
    from hhor.neus.mesh import view_label_votes

    front = trimesh.creation.icosphere(3, 0.3)
    hidden = trimesh.creation.icosphere(3, 0.1).apply_translation([0, 0, 1.0])
    side = trimesh.creation.icosphere(3, 0.2).apply_translation([-0.8, 0, 0])  # image right (camera x = −world x)
    mesh = trimesh.util.concatenate([front, hidden, side])
    parts = np.repeat([0, 1, 2], [len(front.vertices), len(hidden.vertices), len(side.vertices)])
    K = np.array([[200.0, 0, 80], [0, 200.0, 60], [0, 0, 1]])
    w2c = _look_at_origin(np.array([0.0, 0.0, -3.0]))[None]
    labels = np.ones((1, 120, 160), np.uint8)
    labels[0, :, 80:] = 2
    votes = view_label_votes(mesh.vertices, mesh.faces, K, w2c, labels, scale=1.0)
    assert votes[parts == 1].sum() == 0  # occluded by the front sphere
    cam_z = (mesh.vertices @ w2c[0, :3, :3].T + w2c[0, :3, 3])[:, 2]
    centre_z = np.array([3.0, 4.0, 3.0])[parts]
    back = cam_z > centre_z + 0.02
    assert votes[back].sum() == 0  # back halves face away from the camera
    assert (votes[parts == 2, 2] > 0).mean() > 0.3 and votes[parts == 2, 1].sum() == 0  # right of centre: object votes only
    x_img = (mesh.vertices @ w2c[0, :3, :3].T + w2c[0, :3, 3])[:, 0]
    front_left = (parts == 0) & (cam_z < centre_z - 0.15) & (x_img < -0.05)  # well inside the silhouette
    assert (votes[front_left, 1] > 0).all() and votes[front_left, 2].sum() == 0


def test_weighted_losses_against_direct_formulas():
    from hhor.neus import losses

    torch.manual_seed(0)
    opacity, mask = torch.rand(50, 1), (torch.rand(50, 1) > 0.5).float()
    logits, labels = torch.randn(50, 3), torch.randint(0, 3, (50,))
    w = torch.rand(50) + 0.1
    bce = -(mask * torch.log(opacity.clamp(1e-3, 1 - 1e-3)) + (1 - mask) * torch.log(1 - opacity.clamp(1e-3, 1 - 1e-3)))[:, 0]
    assert torch.allclose(losses.mask_bce(opacity, mask, w), (w * bce).sum() / w.sum(), atol=1e-6)
    assert torch.allclose(losses.mask_bce(opacity, mask), bce.mean(), atol=1e-6)
    p = torch.softmax(logits, -1)[torch.arange(50), labels]
    focal = -(1 - p) * torch.log(p)
    assert torch.allclose(losses.semantic_focal(logits, labels, ray_weight=w), (w * focal).sum() / w.sum(), atol=1e-6)
    assert torch.allclose(losses.semantic_focal(logits, labels), focal.mean(), atol=1e-6)


def test_deformation_encoding_goes_coarse_to_fine(tmp_path):
    """With ``deformation_anneal`` the warp's frequency bands follow BARF weights of the training progress."""
    trainer = Trainer(toy_scene(), replace(TINY, iterations=100, deformation_model="field"), "deformation", tmp_path)
    trainer.iteration = 10
    trainer._set_schedules()
    enc = trainer.model.deformation.encoding
    assert enc.progress == pytest.approx(0.1)
    x = torch.rand(5, 3)
    bands = enc(x)[:, 3:].reshape(5, enc.n_frequencies, 6)  # (P, L, sin xyz + cos xyz)
    w = barf_weights(0.1, enc.n_frequencies)
    assert torch.allclose(bands[:, w == 0], torch.zeros(1)) and (bands[:, 0].abs() > 0).any()
    off = Trainer(toy_scene(), replace(TINY, iterations=100, deformation_model="field", deformation_anneal=False),
                  "deformation", tmp_path / "off")
    off.iteration = 10
    off._set_schedules()
    assert off.model.deformation.encoding.progress is None


def _write_views(root, n=20, observed=None):
    """A frames directory, PNG semantic maps and cameras (optionally flagged ``observed``) of n tiny frames."""
    from hhor.video import write_image

    (root / "images").mkdir(parents=True)
    (root / "labels").mkdir()
    for i in range(n):
        write_image(root / "images" / f"{i:06d}.png", np.full((8, 10, 3), i, np.uint8))
        write_image(root / "labels" / f"{i:06d}.png", np.full((8, 10, 3), i % 3, np.uint8))
    write_image(root / "bg.png", np.zeros((8, 10, 3), np.uint8))
    (root / "frames.json").write_text(json.dumps({"source_indices": list(range(n)), "width": 10, "height": 8}))
    w2c = np.tile(np.eye(4), (n, 1, 1))
    w2c[:, 2, 3] = 0.5 + 0.01 * np.arange(n)
    write_cameras(root / "cams", np.diag([10.0, 10.0, 1.0]), w2c, np.random.default_rng(0).normal(size=(10, 3)), 1.1)
    if observed is not None:
        cams = dict(np.load(root / "cams" / "cameras.npz"))
        np.savez(root / "cams" / "cameras.npz", **cams, observed=observed)
    return w2c


def test_frames_with_interpolated_cameras_are_left_out(tmp_path):
    """Frames with an interpolated camera are neither trained on nor held out; with the regular held-out frames
    (5, 15) among them, the middle observed frame (10) is held out instead (tests/test_neus_outputs.py)."""
    observed = np.ones(20, bool)
    observed[[2, 5, 15, 16]] = False  # 5 and 15 would be held out (i % 10 == 5)
    w2c = _write_views(tmp_path, observed=observed)
    scene = load_scene(tmp_path, tmp_path / "cams", tmp_path / "labels", holdout_every=10)
    assert scene.holdout_ids.tolist() == [10] and 2 not in scene.train_ids and 16 not in scene.train_ids
    assert len(scene.train_ids) == 15 and scene.observed.tolist() == observed.tolist()
    everything = load_scene(tmp_path, tmp_path / "cams", tmp_path / "labels", holdout_every=10, use_interpolated=True)
    assert everything.holdout_ids.tolist() == [5, 15] and len(everything.train_ids) == 18
    K, views, labels = load_training_views(tmp_path, tmp_path / "cams" / "cameras.npz", tmp_path / "labels", 10)
    kept = [i for i in range(20) if observed[i] and i != 10]
    np.testing.assert_allclose(views, w2c[kept])
    assert labels[:, 0, 0].tolist() == [i % 3 for i in kept]
    _, views, _ = load_training_views(tmp_path, tmp_path / "cams" / "cameras.npz", tmp_path / "labels", 10, use_interpolated=True)
    np.testing.assert_allclose(views, w2c[[i for i in range(20) if observed[i]]])  # as trained: 5 and 15 held out


def test_cameras_without_observed_flags_use_every_frame(tmp_path):
    _write_views(tmp_path)
    scene = load_scene(tmp_path, tmp_path / "cams", tmp_path / "labels", holdout_every=10)
    assert scene.holdout_ids.tolist() == [5, 15] and len(scene.train_ids) == 18
    cams = dict(np.load(tmp_path / "cams" / "cameras.npz"))
    np.savez(tmp_path / "cams" / "cameras.npz", **cams, observed=np.zeros(20, bool))
    with pytest.raises(ValueError, match="no frame has an observed camera"):
        load_scene(tmp_path, tmp_path / "cams", tmp_path / "labels")
    np.savez(tmp_path / "cams" / "cameras.npz", **cams, observed=np.arange(20) % 10 == 5)  # only held-out frames
    with pytest.raises(ValueError, match="no frame to train on"):
        load_scene(tmp_path, tmp_path / "cams", tmp_path / "labels")


def test_gt_semantic_maps_keep_the_forearm_apart(tmp_path):
    """From a GT ``semantic.npz`` (at the frames' source indices) and from ``make_masks`` PNG maps the forearm
    (label 3) is background in ``Scene.labels`` and flagged in ``Scene.forearm``; a label above 3 is refused."""
    from hhor.video import write_image

    _write_views(tmp_path)
    gt = np.zeros((40, 8, 10), np.uint8)
    gt[:, :, :3], gt[:, :, 3:5], gt[:, :, 5:] = 3, 1, 2
    gt[::2, 0, :] = 0  # tells the frames apart: even GT frames have a background top row
    np.savez(tmp_path / "semantic.npz", labels=gt)
    meta = json.loads((tmp_path / "frames.json").read_text())
    meta["source_indices"] = [2 * i + 1 for i in range(20)]  # the odd GT frames
    (tmp_path / "frames.json").write_text(json.dumps(meta))
    scene = load_scene(tmp_path, tmp_path / "cams", tmp_path / "semantic.npz")
    expected = np.where(gt[1::2] == 3, 0, gt[1::2])
    assert np.array_equal(scene.labels.numpy(), expected) and np.array_equal(scene.forearm.numpy(), gt[1::2] == 3)
    png = load_scene(tmp_path, tmp_path / "cams", tmp_path / "labels")  # labels i % 3: no forearm
    assert not png.forearm.any() and png.labels[:, 0, 0].tolist() == [i % 3 for i in range(20)]
    write_image(tmp_path / "labels" / "000004.png", np.full((8, 10, 3), 3, np.uint8))
    png = load_scene(tmp_path, tmp_path / "cams", tmp_path / "labels")
    assert png.forearm[4].all() and not png.forearm[5].any() and not png.labels[4].any()
    write_image(tmp_path / "labels" / "000004.png", np.full((8, 10, 3), 4, np.uint8))
    with pytest.raises(ValueError, match="hold label 4"):
        load_scene(tmp_path, tmp_path / "cams", tmp_path / "labels")


def test_se3_exp_against_the_matrix_exponential():
    xi = 0.3 * torch.randn(6, 6, generator=torch.Generator().manual_seed(1))
    twist = torch.zeros(6, 4, 4)
    twist[:, :3, :3] = skew(xi[:, :3])
    twist[:, :3, 3] = xi[:, 3:]
    assert torch.allclose(se3_exp(xi), torch.linalg.matrix_exp(twist), atol=1e-5)
    points = torch.randn(6, 3, generator=torch.Generator().manual_seed(2))
    T = se3_exp(xi)
    assert torch.allclose(se3_apply(xi, points), (T[:, :3, :3] @ points[..., None])[..., 0] + T[:, :3, 3], atol=1e-5)


def test_pose_corrections_stay_zero_until_pose_start(tmp_path):
    trainer = Trainer(toy_scene(), replace(TINY, iterations=10, pose_lr=1e-2, pose_start=0.5), "camera", tmp_path)
    for _ in range(5):  # progress 0.0 .. 0.4 at these steps
        trainer.step()
    assert torch.count_nonzero(trainer.poses.xi) == 0
    trainer.step()  # progress 0.5: the corrections start
    assert torch.count_nonzero(trainer.poses.xi) > 0


@pytest.mark.parametrize("anneal", ["features", "gradient"])
def test_coarse_to_fine_setting_decides_whether_fine_levels_train_early(tmp_path, anneal):
    """``neus.coarse_to_fine``: with ``features`` the finest level is off at the start of a camera training (its
    rows do not move), with ``gradient`` it trains from the first step."""
    trainer = Trainer(toy_scene(), replace(TINY, iterations=100, coarse_to_fine=anneal), "camera", tmp_path)
    grid = trainer.model.field.grid
    finest = slice(grid.offsets[-2], grid.offsets[-1])
    before = grid.table[finest].detach().clone()
    for _ in range(3):  # the warm-up's first step has learning rate 0; progress stays under 0.05
        trainer.step()
    assert grid.anneal == anneal
    moved = bool((grid.table[finest].detach() != before).any())
    assert moved == (anneal == "gradient")


def _world_twists(c2w: torch.Tensor, xi: torch.Tensor) -> np.ndarray:
    """``η_t = log(c2w_t·exp(ξ_t)·c2w_t⁻¹)`` (N, 6) by the matrix logarithm (an independent check of the adjoint)."""
    from scipy.linalg import logm

    T = (c2w @ se3_exp(xi) @ torch.linalg.inv(c2w)).double().numpy()
    L = np.stack([logm(t).real for t in T])
    return np.concatenate([np.stack([L[:, 2, 1], L[:, 0, 2], L[:, 1, 0]], 1), L[:, :3, 3]], 1)


def test_adjoint_conjugates_twists():
    g = torch.Generator().manual_seed(3)
    T, xi = se3_exp(torch.randn(5, 6, generator=g)), 0.2 * torch.randn(5, 6, generator=g)
    assert torch.allclose(T @ se3_exp(xi) @ torch.linalg.inv(T), se3_exp((adjoint(T) @ xi[..., None])[..., 0]), atol=1e-5)


def test_pose_corrections_lose_their_common_world_motion():
    """Corrections made of one world motion G common to all cameras plus per-frame parts: the projection removes
    G (the mean world twist of the chosen frames becomes 0, to first order in ξ), keeps the per-frame parts, and
    leaves the other frames' corrections alone."""
    g = torch.Generator().manual_seed(4)
    n, ids = 12, torch.arange(10)
    c2w = se3_exp(torch.randn(n, 6, generator=g) * torch.tensor([1.0, 1, 1, 3, 3, 3]))
    G = torch.tensor([0.01, -0.02, 0.015, 0.03, 0.01, -0.02])
    own = 1e-3 * torch.randn(n, 6, generator=g)
    own[ids] -= own[ids].mean(0)  # world-frame per-frame parts, zero mean over the trained frames
    poses = PoseRefinement(n)
    with torch.no_grad():
        poses.xi.copy_(torch.linalg.solve(adjoint(c2w), (G + own)[..., None])[..., 0])
    before = poses.xi.detach().clone()
    assert np.abs(_world_twists(c2w, before)[:10].mean(0) - G.numpy()).max() < 1e-3
    poses.remove_common_motion(c2w, ids)
    after = poses.xi.detach()
    assert np.abs(_world_twists(c2w, after)[:10].mean(0)).max() < 1e-4  # G gone (second-order residue)
    assert torch.allclose((adjoint(c2w[ids]) @ after[ids, :, None])[..., 0], own[ids], atol=1e-6)
    assert torch.equal(after[10:], before[10:])


def test_object_motion_loses_its_mean_over_the_trained_frames():
    from hhor.neus.deformation import ObjectMotion

    motion = ObjectMotion(5)
    codes = torch.randn(5, 6, generator=torch.Generator().manual_seed(5))
    with torch.no_grad():
        motion.latents.weight.copy_(codes)
    ids = torch.tensor([0, 2, 3])
    motion.remove_mean_motion(ids)
    w = motion.latents.weight.detach()
    assert torch.allclose(w[ids], codes[ids] - codes[ids].mean(0), atol=1e-6)
    assert torch.equal(w[[1, 4]], codes[[1, 4]])


@pytest.mark.parametrize("fix_gauge", [True, False])
def test_training_keeps_the_gauge_fixed_when_asked(tmp_path, fix_gauge):
    """``ours`` with ``neus.fix_gauge``: after each step the trained frames' pose corrections have no common world
    motion and the object's per-frame motions no mean; without it both drift freely."""
    scene = toy_scene()
    trainer = Trainer(scene, replace(TINY, iterations=6, pose_lr=1e-2, fix_gauge=fix_gauge), "ours", tmp_path)
    for _ in range(3):
        trainer.step()
    ids = torch.from_numpy(scene.train_ids)
    eta = (adjoint(trainer.c2w[ids]) @ trainer.poses.xi.detach()[ids, :, None])[..., 0]
    codes = trainer.model.deformation.latents.weight.detach()[ids]
    scale = trainer.poses.xi.detach()[ids].abs().max()
    assert scale > 0
    if fix_gauge:
        assert eta.mean(0).abs().max() < 1e-6 and codes.mean(0).abs().max() < 1e-7
    else:
        assert eta.mean(0).abs().max() > 1e-4 and codes.mean(0).abs().max() > 1e-5


def test_object_motion_moves_gated_points_rigidly():
    """``x' = x + g·(exp(ξ_t)·x − x)``: the frame's rigid motion where g = 1, the identity where g = 0, halfway at
    0.5; the identity at init."""
    from hhor.neus.deformation import ObjectMotion

    motion = ObjectMotion(3)
    x = torch.randn(6, 3)
    ids = torch.tensor([0, 1, 2, 0, 1, 2])
    assert torch.equal(motion(x, ids, torch.ones(6)), x)
    xi = torch.tensor([[0.1, -0.2, 0.05, 0.3, 0.0, -0.1], [0.0, 0.0, 0.2, 0.0, 0.1, 0.0], [0.0] * 6])
    with torch.no_grad():
        motion.latents.weight.copy_(xi)
    T = torch.linalg.matrix_exp(torch.cat([torch.cat([skew(xi[:, :3]), xi[:, 3:, None]], 2), torch.zeros(3, 1, 4)], 1))
    rigid = (T[ids, :3, :3] @ x[..., None])[..., 0] + T[ids, :3, 3]
    gate = torch.tensor([1.0, 1.0, 1.0, 0.0, 0.5, 0.5])
    out = motion(x, ids, gate)
    assert torch.allclose(out[:3], rigid[:3], atol=1e-5)
    assert torch.equal(out[3], x[3]) and torch.allclose(out[4], 0.5 * (x[4] + rigid[4]), atol=1e-5)
    assert torch.equal(out[5], x[5])  # frame 2 has a zero twist
    with pytest.raises(ValueError, match="needs the gate"):
        motion(x, ids)


def test_renderer_gates_the_object_motion_by_the_object_probability():
    """The renderer's warp moves a point by the object's motion in proportion to the semantic head's probability
    of object rather than hand there: the head set to say "object" for x₀ > 0 and "hand" for x₀ < 0 (through
    feature channels 0, 1 = relu(±50·x₀)), a translated frame moves the object side and leaves the hand side; the
    background logit does not count (set high everywhere, it changes nothing)."""
    from hhor.neus.deformation import ObjectMotion
    from hhor.neus.renderer import NeuSRenderer

    field = make_field("grid")
    with torch.no_grad():  # features 0, 1 = relu(x₀), relu(−x₀)
        field.sdf_net[0].weight.zero_()
        field.sdf_net[0].bias.zero_()
        field.sdf_net[0].weight[0, 0], field.sdf_net[0].weight[1, 0] = 50.0, -50.0
        field.sdf_net[-1].weight.zero_()
        field.sdf_net[-1].weight[1, 0], field.sdf_net[-1].weight[2, 1] = 1.0, 1.0
        field.semantic_head[0].weight.zero_()
        field.semantic_head[0].bias.zero_()
        field.semantic_head[0].weight[0, 0], field.semantic_head[0].weight[1, 1] = 1.0, 1.0
        field.semantic_head[-1].weight.zero_()
        field.semantic_head[-1].bias.zero_()
        field.semantic_head[-1].weight[2, 0], field.semantic_head[-1].weight[1, 1] = 1.0, 1.0
    model = NeuSRenderer(field, 2, ObjectMotion(2))
    with torch.no_grad():
        model.deformation.latents.weight[1, 3:] = torch.tensor([0.0, 0.05, 0.0])
    x = torch.tensor([[0.6, 0.1, 0.0], [-0.6, 0.1, 0.0], [0.0, 0.0, 0.3]])
    p = model.object_probability(x)
    assert p[0] > 0.99 and p[1] < 0.01 and p[2] == pytest.approx(0.5)  # x₀ = 0: neither hand nor object
    moved = model.warp(x, torch.tensor([1, 1, 1])) - x
    assert torch.allclose(moved, p[:, None] * torch.tensor([0.0, 0.05, 0.0]), atol=1e-6)
    with torch.no_grad():
        field.semantic_head[-1].bias[0] = 20.0
    assert torch.allclose(model.object_probability(x), p)
    assert torch.equal(model.warp(x, torch.tensor([0, 0, 0])), x)


def test_tabulated_gate_is_the_head_at_the_lattice_and_trilinear_between():
    """With ``gate_resolution`` G the gate is read from the head's object probability tabulated at the G³ lattice
    vertices over [−1, 1]³: at a vertex it is the head's value there (a transposed table would give another
    vertex's: the field is not symmetric), at a cell centre the mean of the cell's 8 corner values, and outside the
    cube the value at the nearest border point. Resolution 1 is refused."""
    from hhor.neus.deformation import ObjectMotion
    from hhor.neus.renderer import NeuSRenderer

    torch.manual_seed(0)
    field = make_field("grid", grid_resolution=16)
    with torch.no_grad():  # a head that varies at the lattice's scale
        for parameter in field.parameters():
            parameter.normal_(0.0, 0.5)
    G = 9
    model = NeuSRenderer(field, 2, ObjectMotion(2), gate_resolution=G)
    step = 2.0 / (G - 1)
    ijk = torch.tensor([[1, 2, 5], [7, 0, 3], [4, 8, 6]])
    vertices = -1.0 + step * ijk.float()
    exact = model.object_probability(vertices)
    assert exact.std() > 0.01
    assert torch.allclose(model.gate(vertices), exact, atol=1e-6)
    corners = torch.tensor([[a, b, c] for a in (0, 1) for b in (0, 1) for c in (0, 1)], dtype=torch.float32)
    low = -1.0 + step * torch.tensor([[2.0, 5.0, 1.0], [6.0, 0.0, 7.0]])
    centres = low + 0.5 * step
    corner_means = torch.stack([model.object_probability(p + step * corners).mean() for p in low])
    assert torch.allclose(model.gate(centres), corner_means, atol=1e-6)
    outside = torch.tensor([[1.7, -0.25, -3.0]])
    assert torch.allclose(model.gate(outside), model.gate(outside.clamp(-1.0, 1.0)), atol=1e-6)
    assert model.gate_volume.shape == (1, 1, G, G, G)
    with pytest.raises(ValueError, match="gate_resolution"):
        NeuSRenderer(field, 2, ObjectMotion(2), gate_resolution=1)


def test_trainer_tabulates_the_gate_on_schedule_and_keeps_it_in_checkpoints(tmp_path):
    """``ours`` with the object motion re-tabulates the gate every ``gate_every`` iterations and once after the
    last step (for the renders and the mesh); the checkpoint carries it, so a restored trainer reads the same gate;
    ``gate_resolution: 0`` evaluates the head at every point and never tabulates. ``gate_every: 0`` is refused."""
    trainer = _tiny_trainer(tmp_path, "ours", iterations=7, gate_every=3)
    calls = []
    tabulate = trainer.model.tabulate_gate
    trainer.model.tabulate_gate = lambda: (calls.append(trainer.iteration), tabulate())
    trainer.write_outputs(trainer.train(progress_bar=False))
    assert calls == [0, 3, 6, 7]
    restored = build_trainer(tmp_path / "checkpoint.pt", replace(TINY, iterations=7, gate_every=3))
    x = torch.rand(50, 3) * 2 - 1
    assert torch.equal(restored.model.gate_volume, trainer.model.gate_volume)
    assert torch.equal(restored.model.gate(x), trainer.model.gate(x))
    exact = _tiny_trainer(tmp_path / "exact", "ours", iterations=2, gate_resolution=0)
    exact.train(progress_bar=False)
    assert exact.model.gate_volume is None
    with pytest.raises(ValueError, match="gate_every"):
        _tiny_trainer(tmp_path / "bad", "ours", gate_every=0)


def test_object_rigid_deformation_model_trains_and_fills_held_out_codes(tmp_path):
    """``deformation_model: object_rigid`` builds the gated motion, whose twists are optimised like the pose
    corrections (their own group: ``pose_lr``, ``pose_decay``); they train, the held-out frame's is interpolated
    like the field's codes, and a checkpoint of one model does not load into the other."""
    from hhor.neus.deformation import ObjectMotion

    scene = toy_scene()
    trainer = Trainer(scene, replace(TINY, iterations=6, deformation_model="object_rigid"), "deformation", tmp_path)
    assert isinstance(trainer.model.deformation, ObjectMotion)
    groups = trainer.optimizer.param_groups
    (i,) = [k for k, g in enumerate(groups) if g["name"] == "motion"]  # per-frame se(3): the poses' lr and decay
    assert len(groups[i]["params"]) == 1 and groups[i]["params"][0] is trainer.model.deformation.latents.weight
    assert groups[i]["decay"] == TINY.pose_decay and trainer.base_lrs[i] == TINY.pose_lr
    assert all(p is not trainer.model.deformation.latents.weight for g in trainer.optimizer.param_groups if g["name"] != "motion"
               for p in g["params"])
    for _ in range(6):
        assert np.isfinite(trainer.step()["loss"])
    twists = trainer.model.deformation.latents.weight
    assert twists[scene.train_ids].abs().sum() > 0
    trainer.write_outputs({})
    held = int(scene.holdout_ids[0])
    assert torch.allclose(twists[held], 0.5 * (twists[held - 1] + twists[held + 1]), atol=1e-6)
    trainer.save(tmp_path / "checkpoint.pt")
    with pytest.raises(ValueError, match="deformation model 'object_rigid', the config says neus.deformation_model 'field'"):
        field = Trainer(scene, replace(TINY, iterations=6, deformation_model="field"), "deformation", tmp_path)
        field.load(tmp_path / "checkpoint.pt")


def test_forearm_pixels_are_drawn_as_background_or_never(tmp_path):
    """``forearm: unknown`` keeps the GT maps' forearm pixels out of every ray batch (what the forearm hides is
    not known to be empty); ``background`` draws them as background. Other forearm pixels are another scene to
    resume from, even where the labels are the same."""
    from hhor.neus.checkpoint import training_fingerprint

    scene = toy_scene()
    forearm = torch.zeros(scene.labels.shape, dtype=torch.bool)
    forearm[:, :, :8] = True  # the left third of every frame
    scene = replace(scene, forearm=forearm)
    H, W = scene.hw
    for setting, drawn in (("unknown", False), ("background", True)):
        trainer = Trainer(scene, replace(TINY, iterations=50, forearm=setting), "vanilla", tmp_path / setting)
        flat = np.concatenate([trainer.sampler.sample(256) for _ in range(20)])
        local, pix = flat // (H * W), flat % (H * W)
        on_forearm = forearm[torch.from_numpy(scene.train_ids[local]), torch.from_numpy(pix // W), torch.from_numpy(pix % W)]
        assert bool(on_forearm.any()) == drawn
    moved = forearm.clone()
    moved[:, :, 8] = True
    assert training_fingerprint(TINY, scene)["scene"] != training_fingerprint(TINY, replace(scene, forearm=moved))["scene"]
