"""Tests of the ray-cast renderer, the procedural background and the sensor model, against independent maths."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.ndimage import binary_dilation

from hhor.camera import default_intrinsics, pixel_rays, rigid
from hhor.capture.background import Background, make_background
from hhor.capture.render import Light, Part, Renderer, apply_sensor, linear_to_srgb, srgb_to_linear

W, H = 80, 60
K = default_intrinsics(W, H)
LIGHT = Light(position=np.array([-0.3, -0.4, 0.0]))


def grey(p, f, b):
    return np.full((len(p), 3), 0.6)


def sphere_part(radius=0.05, label=1, subdivisions=5, albedo=grey):
    return Part(trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius), albedo, label=label)


def translate(x, y, z):
    return rigid(np.eye(3), np.array([x, y, z]))


def pixel_dirs():
    uv = np.stack(np.meshgrid(np.arange(W), np.arange(H)), -1).reshape(-1, 2) + 0.5
    return pixel_rays(K, uv)


def ray_sphere(dirs, origin, centre, radius):
    """Analytic nearest hit distance of rays from ``origin`` with unit ``dirs`` (N, 3) on a sphere (inf: miss)."""
    oc = origin - centre
    b = dirs @ oc
    disc = b**2 - (oc @ oc - radius**2)
    t = -b - np.sqrt(np.maximum(disc, 0))
    return np.where((disc >= 0) & (t > 0), t, np.inf)


def test_sphere_silhouette_and_depth_match_projection():
    r, d = 0.05, 0.4
    res = Renderer([sphere_part(r)], K, W, H, LIGHT).render([translate(0, 0, d)])
    mask = res.part_index == 0
    # on the optical axis the sphere projects to a disc of radius f r / sqrt(d^2 - r^2) around the principal point
    rad = K[0, 0] * r / np.sqrt(d**2 - r**2)
    assert mask.sum() == pytest.approx(np.pi * rad**2, rel=0.03)
    rows, cols = np.nonzero(mask)
    assert cols.mean() + 0.5 == pytest.approx(K[0, 2], abs=0.3)
    assert rows.mean() + 0.5 == pytest.approx(K[1, 2], abs=0.3)
    assert res.depth[H // 2, W // 2] == pytest.approx(d - r, abs=3e-3 * r)  # the icosphere is inscribed
    assert np.all(np.isinf(res.depth[~mask])) and np.all(res.label[~mask] == 0) and np.all(res.label[mask] == 1)
    assert res.rgb.shape == (H, W, 3) and res.rgb.dtype == np.float32 and res.part_index.dtype == np.int16


def test_off_axis_sphere_matches_analytic_ray_casting():
    centre = np.array([0.06, -0.03, 0.5])
    res = Renderer([sphere_part(0.04)], K, W, H, LIGHT).render([translate(*centre)])
    t = ray_sphere(pixel_dirs(), np.zeros(3), centre, 0.04).reshape(H, W)
    expected = np.isfinite(t)
    got = res.part_index == 0
    assert (got != expected).sum() <= 0.03 * expected.sum()
    both = got & expected
    z = t * pixel_dirs()[:, 2].reshape(H, W)
    np.testing.assert_allclose(res.depth[both], z[both], atol=5e-4)


def test_nearer_part_wins_label_and_index():
    parts = [sphere_part(0.05, label=7), sphere_part(0.05, label=2)]
    c_far, c_near = np.array([0.0, 0.0, 0.6]), np.array([0.04, 0.0, 0.45])
    res = Renderer(parts, K, W, H, LIGHT).render([translate(*c_far), translate(*c_near)])
    t = np.stack([ray_sphere(pixel_dirs(), np.zeros(3), c, 0.05) for c in (c_far, c_near)])
    expected = np.where(np.isfinite(t).any(0), t.argmin(0), -1).reshape(H, W)
    assert (res.part_index != expected).mean() < 0.02
    assert set(np.unique(res.label)) == {0, 2, 7}
    np.testing.assert_array_equal(res.label[res.part_index == 0], 7)
    np.testing.assert_array_equal(res.label[res.part_index == 1], 2)


def test_pose_equals_transformed_mesh():
    mesh = trimesh.creation.box(extents=[0.08, 0.05, 0.03])
    face_colour = lambda p, f, b: np.where((f % 2 == 0)[:, None], [0.9, 0.2, 0.1], [0.1, 0.3, 0.9])  # noqa: E731
    R = trimesh.transformations.rotation_matrix(0.7, [0.3, 1.0, 0.2])[:3, :3]
    T = rigid(R, np.array([0.02, -0.01, 0.35]))
    posed = Renderer([Part(mesh, face_colour, 1)], K, W, H, LIGHT).render([T])
    moved = mesh.copy()
    moved.apply_transform(T)
    direct = Renderer([Part(moved, face_colour, 1)], K, W, H, LIGHT).render([np.eye(4)])
    assert (posed.part_index != direct.part_index).sum() <= 2
    same = (posed.part_index == 0) & (direct.part_index == 0)
    np.testing.assert_allclose(posed.depth[same], direct.depth[same], atol=1e-5)
    assert np.median(np.abs(posed.rgb - direct.rgb)) < 1e-4
    assert np.mean(np.abs(posed.rgb - direct.rgb) > 0.02) < 0.01


def plane_mesh(z, half=2.0):
    return trimesh.Trimesh(vertices=[[-half, -half, z], [half, -half, z], [half, half, z], [-half, half, z]],
                           faces=[[0, 2, 1], [0, 3, 2]])


def predicted_shadow(points, centre, radius, light):
    """Whether the segments from ``points`` (N, 3) to the light pass through the sphere -> (N,) bool."""
    seg = light - points
    length = np.linalg.norm(seg, axis=1)
    u = seg / length[:, None]
    s = np.clip(np.einsum("ij,ij->i", centre - points, u), 0, length)
    closest = points + s[:, None] * u
    return np.linalg.norm(closest - centre, axis=1) < radius


def shadow_masks(points, centre, radius, light, shape):
    inside = predicted_shadow(points, centre, radius, light).reshape(shape)
    core = predicted_shadow(points, centre, radius * 0.85, light).reshape(shape)
    outer = predicted_shadow(points, centre, radius * 1.15, light).reshape(shape)
    return inside, core, outer


def test_blocker_casts_shadow_on_a_part_only_where_predicted():
    light = Light(position=np.array([-0.2, -0.2, 0.0]))
    centre, radius = np.array([-0.1, -0.1, 0.5]), 0.04
    plane = Part(plane_mesh(1.0), grey, 5)
    blocker = sphere_part(radius, label=1)
    r = Renderer([plane, blocker], K, W, H, light)
    lit = r.render([np.eye(4), translate(0, 0, -5)])  # blocker behind the camera: no shadow
    shadowed = r.render([np.eye(4), translate(*centre)])
    points = pixel_dirs() / pixel_dirs()[:, 2:] * 1.0
    _, core, outer = shadow_masks(points, centre, radius, light.position, (H, W))
    on_plane = ~binary_dilation(shadowed.part_index == 1)  # away from the blocker's anti-aliased silhouette
    assert core.sum() > 20 and np.all(shadowed.part_index[core] == 0)
    dark = lit.rgb.mean(2) - shadowed.rgb.mean(2)
    assert np.all(dark[core] > 0.1)
    np.testing.assert_allclose(dark[on_plane & ~outer], 0, atol=1e-6)


def test_blocker_casts_shadow_on_the_background_only_where_predicted():
    light = Light(position=np.array([0.25, -0.2, 0.0]))
    points = (pixel_dirs() / pixel_dirs()[:, 2:] * 1.2).reshape(H, W, 3).astype(np.float32)
    bg = Background(rgb=np.full((H, W, 3), 0.5, np.float32), points=points,
                    normals=np.broadcast_to(np.float32([0, 0, -1]), (H, W, 3)).copy(),
                    direct=np.full((H, W), 0.6, np.float32))
    centre, radius = np.array([0.1, -0.05, 0.5]), 0.04
    res = Renderer([sphere_part(radius)], K, W, H, light, background=bg).render([translate(*centre)])
    inside, core, outer = shadow_masks(points.reshape(-1, 3), centre, radius, light.position, (H, W))
    visible_bg = ~binary_dilation(res.part_index == 0)
    assert (core & visible_bg).sum() > 20
    expected = linear_to_srgb(srgb_to_linear(0.5) * (1 - 0.6))
    np.testing.assert_allclose(res.rgb[core & visible_bg], expected, atol=1e-5)
    np.testing.assert_allclose(res.rgb[visible_bg & ~outer], 0.5, atol=1e-6)


def test_soft_light_gives_a_penumbra():
    light = Light(position=np.array([-0.2, -0.2, 0.0]), radius=0.05)
    centre, radius = np.array([-0.1, -0.1, 0.5]), 0.04
    r = Renderer([Part(plane_mesh(1.0), grey, 5), sphere_part(radius)], K, W, H, light, shadow_samples=8)
    lit = r.render([np.eye(4), translate(0, 0, -5)]).rgb.mean(2)
    soft = r.render([np.eye(4), translate(*centre)]).rgb.mean(2)
    share = (lit - soft) / (lit - soft).max()
    assert np.sum((share > 0.05) & (share < 0.95)) > 20  # partly shadowed pixels exist


def test_albedo_is_used():
    two = lambda p, f, b: np.where((p[:, 0] < 0)[:, None], [0.9, 0.1, 0.1], [0.1, 0.8, 0.1])  # noqa: E731
    res = Renderer([sphere_part(0.05, albedo=two)], K, W, H, LIGHT).render([translate(0, 0, 0.3)])
    px = res.rgb[res.part_index == 0]
    assert np.any(px[:, 0] > 2 * px[:, 1]) and np.any(px[:, 1] > 2 * px[:, 0])
    left = res.rgb[H // 2, W // 2 - 5]
    assert left[0] > left[1]  # local x < 0 is on the image left under the identity rotation


def test_albedo_shape_is_checked():
    bad = Part(trimesh.creation.icosphere(subdivisions=2, radius=0.05), lambda p, f, b: np.zeros((len(p), 4)), 1)
    with pytest.raises(ValueError, match="albedo"):
        Renderer([bad], K, W, H, LIGHT).render([translate(0, 0, 0.3)])


def test_smooth_normals_follow_the_sphere():
    coarse = sphere_part(0.05, subdivisions=2)  # facets of ~10 degrees
    r = Renderer([coarse], K, W, H, LIGHT)
    centre = np.array([0.0, 0.0, 0.3])
    dirs = pixel_dirs()
    s = r.shade_rays([translate(*centre)], np.zeros_like(dirs), dirs)
    hit = s.part_index == 0
    radial = s.points[hit] - centre
    radial /= np.linalg.norm(radial, axis=1, keepdims=True)
    angle = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", radial, s.normals[hit]), -1, 1)))
    assert np.median(angle) < 1.5 and np.percentile(angle, 95) < 4


def test_first_hit_agrees_with_trimesh():
    rng = np.random.default_rng(0)
    meshes = [trimesh.creation.icosphere(subdivisions=3, radius=0.05), trimesh.creation.box(extents=[0.1, 0.04, 0.06])]
    poses = [translate(0.02, 0, 0.4), rigid(trimesh.transformations.rotation_matrix(0.5, [0, 1, 1])[:3, :3],
                                            np.array([-0.03, 0.01, 0.3]))]
    r = Renderer([Part(m, grey, i + 1) for i, m in enumerate(meshes)], K, W, H, LIGHT)
    origins = rng.normal(0, 0.01, (400, 3))
    targets = rng.normal([0, 0, 0.35], [0.06, 0.04, 0.05], (400, 3))
    dirs = targets - origins
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    t, part = r.first_hit(poses, origins, dirs)
    best_t, best_part = np.full(400, np.inf), np.full(400, -1)
    for j, (m, T) in enumerate(zip(meshes, poses)):
        moved = m.copy()
        moved.apply_transform(T)
        loc, ray, _ = trimesh.ray.ray_triangle.RayMeshIntersector(moved).intersects_location(origins, dirs)
        dist = np.einsum("ij,ij->i", loc - origins[ray], dirs[ray])
        for k, dk in zip(ray, dist):
            if 0 < dk < best_t[k]:
                best_t[k], best_part[k] = dk, j
    assert np.isfinite(best_t).sum() > 100 and np.isinf(best_t).sum() > 20
    np.testing.assert_array_equal(part, best_part)
    hit = np.isfinite(best_t)
    np.testing.assert_allclose(t[hit], best_t[hit], atol=1e-5)


def test_background_geometry_and_determinism():
    bg = make_background(K, W, H, LIGHT, seed=3)
    assert bg.rgb.shape == (H, W, 3) and bg.points.shape == (H, W, 3) and bg.direct.shape == (H, W)
    assert 0 <= bg.rgb.min() and bg.rgb.max() <= 1 and 0 <= bg.direct.min() and bg.direct.max() <= 1
    # every point lies on its pixel's ray
    dirs = pixel_dirs().reshape(H, W, 3)
    np.testing.assert_allclose(np.cross(bg.points, dirs), 0, atol=1e-4)
    # most of the picture is the back wall (one z, facing the camera), the bottom row is the table top
    z = np.round(bg.points[..., 2], 4)
    values, counts = np.unique(z, return_counts=True)
    wall = z == values[counts.argmax()]
    assert wall.mean() > 0.4 and 1.0 <= values[counts.argmax()] <= 1.6
    np.testing.assert_allclose(bg.normals[wall], np.broadcast_to([0, 0, -1], (wall.sum(), 3)), atol=1e-6)
    bottom = bg.points[-1, W // 3: 2 * W // 3]
    assert np.ptp(bottom[:, 1]) < 1e-4 and bottom[0, 1] > 0
    np.testing.assert_allclose(bg.normals[-1, W // 3: 2 * W // 3], np.broadcast_to([0, -1, 0], (len(bottom), 3)),
                               atol=1e-6)
    again = make_background(K, W, H, LIGHT, seed=3)
    np.testing.assert_array_equal(bg.rgb, again.rgb)
    assert not np.array_equal(bg.rgb, make_background(K, W, H, LIGHT, seed=4).rgb)


def test_render_is_deterministic_with_background_and_soft_light():
    light = Light(position=np.array([-0.3, -0.4, 0.1]), radius=0.03)
    bg = make_background(K, W, H, light, seed=1)
    r = Renderer([sphere_part(0.05)], K, W, H, light, background=bg)
    a, b = r.render([translate(0.01, 0, 0.4)]), r.render([translate(0.01, 0, 0.4)])
    np.testing.assert_array_equal(a.rgb, b.rgb)
    assert set(r.last_timings) >= {"primary", "shading", "shadows", "antialias", "total"}


def test_bad_inputs_raise_value_errors():
    r = Renderer([sphere_part(), sphere_part()], K, W, H, LIGHT)
    with pytest.raises(ValueError, match="2 parts"):
        r.render([np.eye(4)])
    with pytest.raises(ValueError, match=r"\(4, 4\)"):
        r.render([np.eye(4), np.eye(3)])
    with pytest.raises(ValueError, match="rigid"):
        r.render([np.eye(4), np.diag([2.0, 1, 1, 1])])
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        r.first_hit([np.eye(4)] * 2, np.zeros((3, 3)), np.zeros((2, 3)))
    with pytest.raises(ValueError, match="non-zero"):
        r.first_hit([np.eye(4)] * 2, np.zeros((1, 3)), np.zeros((1, 3)))
    with pytest.raises(ValueError, match="K"):
        Renderer([sphere_part()], np.eye(4), W, H, LIGHT)
    with pytest.raises(ValueError, match="position"):
        Light(position=np.zeros(2))
    with pytest.raises(ValueError, match="background"):
        Renderer([sphere_part()], K, W, H, LIGHT, background=make_background(K, W + 2, H, LIGHT))


def test_apply_sensor():
    img = np.full((H, W, 3), 0.5, np.float32)
    out = apply_sensor(img, np.random.default_rng(0))
    assert out.dtype == np.uint8 and out.shape == (H, W, 3)
    centre = out[H // 4: 3 * H // 4, W // 4: 3 * W // 4].astype(float)
    assert centre.mean() == pytest.approx(0.5 * 255 * (1 - 0.2 * 0.06), abs=1.5)  # slight vignetting only
    assert 1.0 < centre.std() < 8.0  # noise present, of the requested size
    np.testing.assert_array_equal(out, apply_sensor(img, np.random.default_rng(0)))
    assert out[0, 0].mean() < out[H // 2, W // 2].mean()  # corners darker
    with pytest.raises(ValueError):
        apply_sensor(np.zeros((H, W)), np.random.default_rng(0))
