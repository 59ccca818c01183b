"""Geometry metrics (Chamfer, F-score, ICP, cd_hhor) against independent computations, and evaluate_object."""

import json

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from hhor.config import EvalConfig
from hhor.eval.evaluate import GEOMETRY_KEYS, evaluate_object
from hhor.eval.geometry import (align_icp, cd_hhor, chamfer_distance, cube_rotations, distance_scores, kabsch_umeyama,
                                mesh_chamfer, sample_points, surface_distances, unit_normalisation)

FAST = EvalConfig(n_points=4000, icp_points=800, icp_iterations=30, hhor_samples=200)


def chiral_mesh(seed: int = 3) -> trimesh.Trimesh:
    """Convex hull of random points: no symmetry, not equal to its mirror image."""
    return trimesh.convex.convex_hull(np.random.default_rng(seed).normal(size=(14, 3)) * [0.05, 0.03, 0.02])


def _rotation_error_deg(a, b):
    return np.degrees(np.arccos(np.clip((np.trace(a.T @ b) - 1) / 2, -1, 1)))


def test_chamfer_and_fscore_match_brute_force():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(300, 3)), rng.normal(size=(200, 3)) + 0.1
    d = np.linalg.norm(a[:, None] - b[None], axis=-1)
    dab, dba = d.min(1), d.min(0)
    assert chamfer_distance(a, b) == pytest.approx(0.5 * (dab.mean() + dba.mean()))
    res = distance_scores(dab, dba, thresholds=(0.2, 0.5))
    assert res["cd"] == pytest.approx(chamfer_distance(a, b))
    assert res["accuracy"] == pytest.approx(dab.mean()) and res["completeness"] == pytest.approx(dba.mean())
    for i, tau in enumerate((0.2, 0.5)):
        pr, re = (dab < tau).mean(), (dba < tau).mean()
        assert res["precision"][i] == pytest.approx(pr) and res["recall"][i] == pytest.approx(re)
        assert res["fscore"][i] == pytest.approx(2 * pr * re / (pr + re))
    far = distance_scores(dab + 100.0, dba + 100.0)
    assert far["fscore"] == [0.0, 0.0]
    with pytest.raises(ValueError, match="non-empty"):
        distance_scores(dab, np.zeros(0))
    with pytest.raises(ValueError, match="non-empty"):
        chamfer_distance(a, np.zeros((0, 3)))


def test_surface_distances_match_the_box_formula():
    """Distance to an axis-aligned box's surface: ‖max(|x| − h, 0)‖ outside, min(h − |x|) inside."""
    h = np.array([0.03, 0.05, 0.02])
    box = trimesh.creation.box(extents=2 * h)
    box.apply_translation([0.4, -0.2, 0.1])  # off the origin, as meshes in the hand frame are
    x = np.random.default_rng(0).uniform(-0.08, 0.08, (2000, 3))
    q = np.abs(x) - h
    inside = (q < 0).all(1)
    expected = np.where(inside, -q.max(1), np.linalg.norm(np.maximum(q, 0), axis=1))
    assert inside.sum() > 100 and (~inside).sum() > 100
    assert surface_distances(x + [0.4, -0.2, 0.1], box) == pytest.approx(expected, abs=1e-7)
    with pytest.raises(ValueError, match="no faces"):
        surface_distances(x, trimesh.Trimesh(box.vertices, np.zeros((0, 3), int)))


def test_mesh_chamfer_is_the_surfaces_distance_not_the_samples_spacing():
    gt = trimesh.creation.icosphere(4, radius=0.05)
    assert mesh_chamfer(gt, gt, 20_000) < 1e-7
    spacing = chamfer_distance(sample_points(gt, 20_000, 0), sample_points(gt, 20_000, 1))
    assert spacing > 2e-4  # samples to samples: a floor of the spacing (0.2 mm here), though the surfaces coincide
    inner, outer = trimesh.creation.box(extents=[0.1] * 3), trimesh.creation.box(extents=[0.104] * 3)
    # from the inner cube the outer one is 2 mm away everywhere; from the outer one the inner cube is 2 mm away off its
    # rims and ‖(u, 2 mm)‖ / ‖(u, v, 2 mm)‖ within 2 mm of its edges / corners (u, v the overhang)
    g = np.linspace(-0.052, 0.052, 2001)
    u = np.maximum(np.abs(g) - 0.05, 0)
    outer_to_inner = np.sqrt(u[:, None] ** 2 + u[None] ** 2 + 0.002 ** 2).mean()
    assert mesh_chamfer(inner, outer, 50_000) == pytest.approx(0.5 * (0.002 + outer_to_inner), rel=3e-3)


def test_unit_normalisation():
    mesh = chiral_mesh()
    c, d = unit_normalisation(mesh)
    m = trimesh.Trimesh((mesh.vertices - c) / d, mesh.faces)
    assert np.linalg.norm(m.bounds[1] - m.bounds[0]) == pytest.approx(1.0)
    assert np.allclose(m.bounds.mean(0), 0, atol=1e-12)


def test_cube_rotations_and_kabsch_never_reflect():
    rots = cube_rotations()
    assert rots.shape == (24, 3, 3) and np.allclose(rots[0], np.eye(3))
    assert np.allclose(np.linalg.det(rots), 1) and len({r.tobytes() for r in rots}) == 24
    rng = np.random.default_rng(1)
    src = rng.normal(size=(50, 3))
    r_true = Rotation.random(random_state=2).as_matrix()
    r, t, s = kabsch_umeyama(src, 2.0 * src @ r_true.T + [1, 2, 3], scale=True)
    assert np.allclose(r, r_true) and np.allclose(t, [1, 2, 3]) and s == pytest.approx(2.0)
    mirrored = src * [-1, 1, 1]  # best orthogonal fit is a reflection: Kabsch must still return det +1
    r, _, s = kabsch_umeyama(src, mirrored)
    assert np.linalg.det(r) == pytest.approx(1.0) and s == 1.0


@pytest.mark.parametrize("angle", [160.0, 60.0])
def test_icp_recovers_large_rotation_and_translation(angle):
    mesh = chiral_mesh()
    src = sample_points(mesh, 1500, seed=0)
    r_true = Rotation.from_rotvec(np.radians(angle) * np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])).as_matrix()
    t_true = np.array([0.02, -0.05, 0.1])
    dst = sample_points(trimesh.Trimesh(mesh.vertices @ r_true.T + t_true, mesh.faces), 1500, seed=1)
    res = align_icp(src, dst, starts=24, iterations=40)
    assert _rotation_error_deg(res["rotation"], r_true) < 2.0
    assert np.linalg.norm(res["translation"] - t_true) < 0.003
    assert np.linalg.det(res["rotation"]) == pytest.approx(1.0) and res["scale"] == 1.0
    if angle > 90:  # a single start from the identity does not get there: the multi-start is what recovers it
        single = align_icp(src, dst, starts=1, iterations=40)
        assert _rotation_error_deg(single["rotation"], r_true) > 10.0


def test_icp_on_a_mirror_image_stays_a_rotation():
    mesh = chiral_mesh()
    src = sample_points(mesh, 1000, seed=0)
    mirror = trimesh.Trimesh(mesh.vertices * [-1, 1, 1], mesh.faces[:, ::-1])
    res = align_icp(src, sample_points(mirror, 1000, seed=1), starts=24, iterations=30)
    assert np.linalg.det(res["rotation"]) == pytest.approx(1.0)
    assert res["chamfer"] > 2e-3  # a chiral shape cannot be rotated onto its mirror image


def _tetrahedron_with_split_face(split: int) -> trimesh.Trimesh:
    """The solid tetrahedron A=(0,0,0), B=(4,0,0), C=(0,2,0), D=(0,0,1) (no symmetry) with face ``split`` cut into three
    triangles about its centroid, a fifth vertex: the same surface and volume, one vertex more."""
    v = np.array([[0, 0, 0], [4, 0, 0], [0, 2, 0], [0, 0, 1.0]])
    faces = [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]  # outward
    a, b, c = faces.pop(split)
    faces += [[a, b, 4], [b, c, 4], [c, a, 4]]
    mesh = trimesh.Trimesh(np.vstack((v, v[[a, b, c]].mean(0))), faces, process=False)
    assert mesh.is_volume
    return mesh


def test_cd_hhor_by_hand_on_two_tetrahedra():
    # The same tetrahedron, the prediction with its face BCD split at e1 = (B+C+D)/3, the GT with its face ABC split at
    # e2 = (A+B+C)/3, the prediction also scaled by 2.5 and moved: after the normalisation the two are the same surface,
    # so mesh_other's ICP converges to the identity and only the two extra vertices are off the other's vertices.
    gt = _tetrahedron_with_split_face(0)  # faces[0] = ABC
    pred = _tetrahedron_with_split_face(3)  # faces[3] = BCD
    pred.vertices = pred.vertices * 2.5 + [0.4, -1.0, 0.3]
    # By hand: the centre of mass of a solid tetrahedron is the mean of its corners, c = (1, 1/2, 1/4); the corners
    # minus c are A' = (-1, -1/2, -1/4), B' = (3, -1/2, -1/4), C' = (-1, 3/2, -1/4), D' = (-1, -1/2, 3/4), so v.max() = 3
    # (B'x; e1 and e2 lie inside faces and cannot exceed it). e1 - c = (1/3, 1/6, 1/12) -> e1n = (1/9, 1/18, 1/36);
    # e2 - c = (1/3, 1/6, -1/4) -> e2n = (1/9, 1/18, -1/12). The prediction's (scaled, moved) copy normalises to the
    # same points. Nearest vertices: the corners match each other (0); e1n's nearest GT vertex is e2n at
    # |1/36 + 1/12|^2 = (1/9)^2 = 1/81 (A' is at (4/9)^2 + (2/9)^2 + (1/9)^2 = 21/81, D' at 24/81, B', C' farther), and
    # e2n's nearest predicted vertex is e1n, also 1/81 (A' at 20/81). Sum 2/81, times 0.001.
    corners = np.array([[0, 0, 0], [4, 0, 0], [0, 2, 0], [0, 0, 1.0]])
    c = corners.mean(0)
    vmax = (corners - c).max()
    e1n = ((corners[1] + corners[2] + corners[3]) / 3 - c) / vmax
    e2n = ((corners[0] + corners[1] + corners[2]) / 3 - c) / vmax
    assert vmax == 3.0 and np.allclose(e1n, [1 / 9, 1 / 18, 1 / 36]) and np.allclose(e2n, [1 / 9, 1 / 18, -1 / 12])
    pn, gn = np.vstack(((corners - c) / vmax, e1n)), np.vstack(((corners - c) / vmax, e2n))
    d2 = ((pn[:, None] - gn[None]) ** 2).sum(-1)  # brute force, all pairs
    by_hand = 0.001 * (d2.min(1).sum() + d2.min(0).sum())
    assert by_hand == pytest.approx(0.001 * 2 / 81, rel=1e-12)
    res = cd_hhor(pred, gt, samples=200)
    assert res["cd_hhor"] == pytest.approx(by_hand, rel=1e-6)
    assert not res["cd_hhor_reflection"] and res["cd_hhor_scale"] == pytest.approx(1.0, abs=1e-9)
    assert res["cd_hhor_vertices_pred"] == res["cd_hhor_vertices_gt"] == 5
    assert cd_hhor(gt, pred, samples=200)["cd_hhor"] == pytest.approx(by_hand, rel=1e-6)  # symmetric here


def test_cd_hhor_of_identical_meshes_is_zero():
    mesh = chiral_mesh()
    mesh.apply_translation([0.01, 0.05, 0.3])
    assert cd_hhor(mesh, mesh.copy(), samples=300)["cd_hhor"] == pytest.approx(0.0, abs=1e-12)
    moved = trimesh.Trimesh(mesh.vertices * 1.7 + [-0.2, 0.1, 0.05], mesh.faces)  # centre of mass and v.max() undo it
    assert cd_hhor(moved, mesh, samples=300)["cd_hhor"] == pytest.approx(0.0, abs=1e-12)
    orange_like = trimesh.creation.icosphere(3, radius=0.04)
    orange_like.apply_translation([0.0, 0.0, 0.3])
    assert cd_hhor(orange_like, orange_like.copy())["cd_hhor"] == pytest.approx(0.0, abs=1e-12)


def test_cd_hhor_is_unchanged_when_both_meshes_move_together():
    gt = chiral_mesh()
    pred = trimesh.Trimesh(chiral_mesh().vertices * [1.1, 0.95, 1.0], gt.faces).subdivide()  # off the GT, more vertices
    shift = np.array([0.0, 0.30, -0.05])
    base = cd_hhor(pred, gt, samples=300)
    moved = cd_hhor(trimesh.Trimesh(pred.vertices + shift, pred.faces), trimesh.Trimesh(gt.vertices + shift, gt.faces),
                    samples=300)
    assert base["cd_hhor"] > 1e-6
    assert moved["cd_hhor"] == pytest.approx(base["cd_hhor"], rel=1e-9)
    assert moved["cd_hhor_scale"] == pytest.approx(base["cd_hhor_scale"], rel=1e-9)


def test_cd_hhor_leaves_numpy_random_state_alone():
    mesh = chiral_mesh()
    np.random.seed(123)
    expected = np.random.random(3)
    np.random.seed(123)
    cd_hhor(mesh, mesh.copy(), samples=100, seed=7)
    assert np.array_equal(np.random.random(3), expected)


def test_cd_hhor_depends_on_vertex_count_and_allows_reflections():
    gt = trimesh.creation.icosphere(3, radius=1.0)
    gt.apply_translation([3.0, 3.0, 3.0])
    pred = trimesh.creation.icosphere(3, radius=1.0)
    pred.vertices *= [1.1, 1.0, 0.95]  # an ellipsoid
    pred.apply_translation([3.0, 3.0, 3.0])
    fine = pred.subdivide().subdivide()  # exactly the same surface, 16x the faces (642 -> 10242 vertices)
    values = [cd_hhor(m, gt, samples=200)["cd_hhor"] for m in (pred, fine)]
    ours = [mesh_chamfer(m, gt, 20_000) for m in (pred, fine)]
    assert values[1] > 4 * values[0]  # summed over vertices: grows with the vertex count
    assert ours[1] == pytest.approx(ours[0], rel=0.02)  # the Chamfer of the surfaces does not
    mesh = chiral_mesh()
    mesh.apply_translation([0.2, 0.2, 0.2])
    mirror = trimesh.Trimesh(mesh.vertices * [-1, 1, 1] + [0.4, 0, 0], mesh.faces[:, ::-1])
    res = cd_hhor(mirror, mesh, samples=300)
    assert res["cd_hhor_reflection"]  # its Procrustes maps the mirror image onto the shape


def _write(mesh, path):
    mesh.export(path)
    return path


def test_evaluate_object(tmp_path):
    gt = chiral_mesh()
    gt.apply_translation([0.01, 0.05, 0.3])
    half = np.arange(len(gt.faces)) < len(gt.faces) // 2
    scene = trimesh.Scene([gt.submesh([half], append=True), gt.submesh([~half], append=True)])
    gt_glb = tmp_path / "gt_mesh.glb"
    scene.export(gt_glb)  # a two-part GLB scene: concatenated into one mesh
    neus = tmp_path / "neus_metrics.json"
    neus.write_text(json.dumps({"holdout_psnr_fg": 24.5, "holdout_psnr_object": 22.0, "iterations": 10}))

    canonical = _write(gt, tmp_path / "pred_canonical.ply")  # exactly the GT, in its frame
    res = evaluate_object(canonical, gt_glb, neus, tmp_path / "e0.json", tmp_path / "e0.jpg", FAST, canonical=True)
    assert res["cd_canonical_pct"] < 1e-4 and res["fscore_1_canonical"] == 1.0  # the same surface: 0 up to float32
    assert res["cd_pct"] < 0.2  # ICP on 800 + 4000 samples of it stops near, not at, the identity
    assert res["cd_canonical_mm"] == pytest.approx(res["cd_canonical"] * res["gt_bbox_diagonal_m"] * 1000)
    assert res["holdout_psnr_fg"] == 24.5 and res["holdout_psnr_object"] == 22.0

    r = Rotation.from_euler("xyz", [150, -20, 40], degrees=True).as_matrix()
    moved = trimesh.Trimesh(gt.vertices @ r.T + [0.05, 0, 0], gt.faces)
    out = tmp_path / "eval" / "e1.json"
    res = evaluate_object(_write(moved, tmp_path / "pred.ply"), gt_glb, neus, out, tmp_path / "eval" / "e1.jpg", FAST, canonical=True)
    on_disk = json.loads(out.read_text())
    assert on_disk == res
    assert res["cd_pct"] < 1.0 and res["fscore_2"] > 0.95  # ICP undoes the rigid motion ...
    assert res["cd_canonical_pct"] > 10.0 and res["fscore_1_canonical"] < 0.2  # ... which the canonical scores see
    assert res["icp"]["scale_enabled"] is False and res["icp"]["scale"] == 1.0
    assert res["vertices_pred"] == len(gt.vertices) and res["cd_hhor"] is not None
    assert (tmp_path / "eval" / "e1.jpg").stat().st_size > 1000
    assert sorted(p.name for p in (tmp_path / "eval").iterdir()) == ["e1.jpg", "e1.json"]

    res = evaluate_object(tmp_path / "pred.ply", None, neus, tmp_path / "e2.json", tmp_path / "e2.jpg", FAST, canonical=False)
    assert all(res[k] is None for k in GEOMETRY_KEYS) and "no ground-truth mesh" in res["note"]
    assert res["holdout_psnr_fg"] == 24.5


def test_evaluate_object_errors_name_the_file(tmp_path):
    pred = _write(chiral_mesh(), tmp_path / "pred.ply")
    (tmp_path / "bad.json").write_text("{oops")
    with pytest.raises(ValueError, match="bad.json"):
        evaluate_object(pred, None, tmp_path / "bad.json", tmp_path / "e.json", tmp_path / "e.jpg", FAST, canonical=False)
    (tmp_path / "gt.obj").write_text("this is not an obj file\n")
    (tmp_path / "ok.json").write_text("{}")
    with pytest.raises(ValueError, match="gt.obj"):
        evaluate_object(pred, tmp_path / "gt.obj", tmp_path / "ok.json", tmp_path / "e.json", tmp_path / "e.jpg", FAST, canonical=True)
    assert not (tmp_path / "e.json").exists()
