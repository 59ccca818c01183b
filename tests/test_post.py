"""Mesh post-processing: split the object from the hand by labels, fill the holes (faired patches or screened Poisson)."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import trimesh

from hhor.config import EvalConfig, PostConfig, load_config, stage_config
from hhor.eval.geometry import mesh_chamfer
from hhor.post import fill_holes, fill_mesh, split_mesh, split_object
from hhor.post.fill import fair_vertices, fill_holes_with_info
from hhor.post.meshio import load_mesh

ROOT = Path(__file__).resolve().parents[1]
FAST = PostConfig(sample_points=20_000, poisson_depth=6)
POISSON = replace(FAST, fill_method="poisson")


def _sphere(centre, radius, label, subdivisions=3, rgb=(200, 100, 50)):
    s = trimesh.creation.icosphere(subdivisions, radius=radius)
    return s.vertices + centre, s.faces, np.full(len(s.vertices), label, np.uint8), np.tile([*rgb, 255], (len(s.vertices), 1))


def labelled_scene() -> trimesh.Trimesh:
    """Object sphere (label 2) + hand sphere (label 1) + a small object-labelled floater, with a few mixed faces."""
    parts = [_sphere([0, 0, 0], 0.03, 2), _sphere([0.08, 0, 0], 0.03, 1, rgb=(230, 60, 60)), _sphere([-0.06, 0, 0], 0.004, 2, 1)]
    verts, faces, labels, colors, off = [], [], [], [], 0
    for v, f, lab, c in parts:
        verts.append(v), faces.append(f + off), labels.append(lab), colors.append(c)
        off += len(v)
    labels = np.concatenate(labels)
    hand = np.flatnonzero(labels == 1)
    labels[hand[:5]] = 2  # a few mislabelled hand vertices: their faces are mixed and must not survive
    mesh = trimesh.Trimesh(np.concatenate(verts), np.concatenate(faces), vertex_colors=np.concatenate(colors).astype(np.uint8), process=False)
    mesh.vertex_attributes["label"] = labels
    return mesh


def test_config_sections_match_config_yaml():
    config = load_config(ROOT / "config" / "config.yaml")
    assert stage_config(config, "post") == PostConfig()
    assert stage_config(config, "evaluate") == EvalConfig()


def test_split_keeps_the_main_object_component():
    mesh = labelled_scene()
    obj = split_object(mesh, PostConfig())
    n = len(trimesh.creation.icosphere(3).vertices)
    assert len(obj.vertices) == n and obj.is_watertight  # exactly the object sphere: floater and hand gone
    assert np.allclose(obj.bounds, [[-0.03, -0.03, -0.03], [0.03, 0.03, 0.03]], atol=1e-6)
    assert (obj.vertex_attributes["label"] == 2).all()
    assert (obj.visual.vertex_colors[:, :3] == [200, 100, 50]).all()
    both = split_object(mesh, PostConfig(min_component_fraction=0.0))  # keeps the floater too
    assert len(both.split(only_watertight=False)) == 2


def test_split_errors():
    mesh = labelled_scene()
    hand_only = mesh.copy()
    hand_only.vertex_attributes["label"] = np.ones(len(mesh.vertices), np.uint8)
    with pytest.raises(ValueError, match="no vertex is labelled object"):
        split_object(hand_only, PostConfig())
    scattered = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], [[0, 1, 2], [1, 3, 2]], process=False)
    scattered.vertex_attributes["label"] = np.array([2, 2, 1, 2], np.uint8)  # object vertices, but no all-object face
    with pytest.raises(ValueError, match="no face has all three vertices labelled object"):
        split_object(scattered, PostConfig())
    with pytest.raises(ValueError, match="no per-vertex 'label'"):
        split_object(trimesh.creation.icosphere(1), PostConfig())


@pytest.mark.parametrize("encoding", ["binary", "ascii"])
def test_split_mesh_files(tmp_path, encoding):
    src = tmp_path / "mesh.ply"
    src.write_bytes(trimesh.exchange.ply.export_ply(labelled_scene(), encoding=encoding))
    loaded = load_mesh(src, require_label=True)
    assert np.array_equal(loaded.vertex_attributes["label"], labelled_scene().vertex_attributes["label"])
    info = split_mesh(src, tmp_path / "out" / "object.ply", tmp_path / "out" / "object.jpg", PostConfig())
    assert info["components_found"] == 2 and info["components_kept"] == 1 and info["watertight"]
    out = load_mesh(tmp_path / "out" / "object.ply", require_label=True)
    assert len(out.faces) == info["faces"] and (out.vertex_attributes["label"] == 2).all()
    assert (tmp_path / "out" / "object.jpg").stat().st_size > 1000
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["object.jpg", "object.ply"]  # no partial files


def test_bad_mesh_files_name_the_file(tmp_path):
    bad = tmp_path / "corrupt.ply"
    bad.write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 10\nproperty float x\nend_header\n\x00\x01")
    with pytest.raises(ValueError, match="corrupt.ply"):
        split_mesh(bad, tmp_path / "o.ply", tmp_path / "o.jpg", PostConfig())
    (tmp_path / "empty.ply").write_bytes(b"")
    with pytest.raises(ValueError, match="empty.ply is empty"):
        fill_mesh(tmp_path / "empty.ply", tmp_path / "o.ply", tmp_path / "o.jpg", PostConfig())
    nolabel = tmp_path / "nolabel.ply"
    trimesh.creation.icosphere(1).export(nolabel)
    with pytest.raises(ValueError, match="nolabel.ply has no per-vertex 'label'"):
        split_mesh(nolabel, tmp_path / "o.ply", tmp_path / "o.jpg", PostConfig())
    with pytest.raises(ValueError, match="missing.ply does not exist"):
        fill_mesh(tmp_path / "missing.ply", tmp_path / "o.ply", tmp_path / "o.jpg", PostConfig())
    assert not (tmp_path / "o.ply").exists()


def _holed_sphere(radius=0.04, cut=0.6):
    """Icosphere with the cap z > cut·radius removed (a hole like the one a fingertip leaves) and red vertices."""
    s = trimesh.creation.icosphere(4, radius=radius)
    m = trimesh.Trimesh(s.vertices, s.faces[s.triangles_center[:, 2] < cut * radius], process=False)
    m.remove_unreferenced_vertices()
    m.visual.vertex_colors = np.tile([220, 30, 30, 255], (len(m.vertices), 1)).astype(np.uint8)
    return m, s


def test_poisson_fill_closes_a_hole_without_ballooning():
    holed, full = _holed_sphere()
    assert not holed.is_watertight
    filled = fill_holes(holed, POISSON)
    assert filled.is_watertight
    diag = np.linalg.norm(full.bounds[1] - full.bounds[0])
    assert mesh_chamfer(filled, full, 20_000) < 0.01 * diag  # stays on the sphere, the cap is filled
    r = np.linalg.norm(filled.vertices, axis=1)
    assert r.max() < 1.05 * 0.04 and r.min() > 0.9 * 0.04  # no balloon, no collapse
    assert filled.volume == pytest.approx(4 / 3 * np.pi * 0.04 ** 3, rel=0.05)
    assert (filled.visual.vertex_colors[:, :3] == [220, 30, 30]).all()  # colours from the nearest input vertex


def test_fill_trims_the_balloon_of_an_open_surface():
    """A hemisphere: untrimmed Poisson bulges far past the data; trimming + hole closing keeps it near the data."""
    holed, _ = _holed_sphere(cut=0.0)
    filled = fill_holes(holed, POISSON)
    assert filled.is_watertight
    assert filled.vertices[:, 2].max() < 0.15 * np.linalg.norm(holed.bounds[1] - holed.bounds[0])


def test_fill_mesh_files(tmp_path):
    holed, _ = _holed_sphere()
    holed.export(tmp_path / "object.ply")
    info = fill_mesh(tmp_path / "object.ply", tmp_path / "filled.ply", tmp_path / "filled.jpg", FAST)
    assert info["watertight"] and not info["input_watertight"] and info["components_kept"] == 1
    out = load_mesh(tmp_path / "filled.ply")
    assert out.is_watertight and len(out.faces) == info["faces"]
    assert (tmp_path / "filled.jpg").stat().st_size > 1000
    with pytest.raises(ValueError, match="no faces"):
        fill_holes(trimesh.Trimesh(np.zeros((3, 3)), np.zeros((0, 3), int)), FAST)


def test_fair_vertices_solve_the_thin_plate_equations():
    """Free vertices satisfy (L² x)_i = 0 with L = D − A built here from the faces; fixed vertices stay put."""
    mesh = trimesh.creation.icosphere(2, radius=1.0)
    rng = np.random.default_rng(0)
    mesh.vertices = mesh.vertices + rng.normal(0, 0.05, mesh.vertices.shape)
    free = mesh.vertices[:, 2] > 0.5
    out = fair_vertices(mesh, free)
    n = len(mesh.vertices)
    A = np.zeros((n, n))
    for a, b in np.vstack([mesh.faces[:, [0, 1]], mesh.faces[:, [1, 2]], mesh.faces[:, [2, 0]]]):
        A[a, b] = A[b, a] = 1.0
    L = np.diag(A.sum(1)) - A
    assert np.abs((L @ L @ out)[free]).max() < 1e-9
    assert np.array_equal(out[~free], mesh.vertices[~free])
    assert np.abs(out[free] - mesh.vertices[free]).max() > 1e-3  # the noise was smoothed away


def test_fair_fill_follows_the_surface_and_keeps_the_input_away_from_the_hole():
    """The faired patch over a fingertip-sized hole in a sphere stays near the sphere (a flat cap would sag 0.4 r;
    the thin plate sags about 0.15 r), and input vertices several rings from the hole are kept exactly."""
    radius = 0.04
    holed, full = _holed_sphere(radius)
    filled, info = fill_holes_with_info(holed, FAST)
    assert info["method"] == "fair" and info["watertight"] and info["new_vertices"] > 20
    assert info["faired_vertices"] > info["new_vertices"]  # the fair_rings rings of the input too
    r = np.linalg.norm(filled.vertices, axis=1)
    assert r.max() < 1.01 * radius and r.min() > 0.8 * radius
    assert mesh_chamfer(filled, full, 20_000) < 0.01 * np.linalg.norm(full.bounds[1] - full.bounds[0])
    assert filled.volume == pytest.approx(4 / 3 * np.pi * radius ** 3, rel=0.05)
    assert (filled.visual.vertex_colors[:, :3] == [220, 30, 30]).all()  # colours from the nearest input vertex
    far = holed.vertices[holed.vertices[:, 2] < 0.3 * radius]
    assert (np.linalg.norm(filled.vertices[None] - far[:, None], axis=-1).min(1) == 0).all()
    border_fixed = fill_holes(holed, replace(FAST, fair_rings=0))  # only the patch's new vertices move
    assert np.linalg.norm(border_fixed.vertices, axis=1).min() > 0.8 * radius


def test_fill_rejects_an_unknown_method():
    holed, _ = _holed_sphere()
    with pytest.raises(ValueError, match="fill_method"):
        fill_holes(holed, replace(FAST, fill_method="meshlab"))


def test_fair_fill_closes_holes_that_touch_at_a_vertex():
    """Two holes sharing one vertex (a boundary through it twice, as a ragged hand/object cut leaves): closed."""
    sphere = trimesh.creation.icosphere(2, radius=0.05)
    v = 0
    fan = np.flatnonzero((sphere.faces == v).any(1))
    shares_edge = lambda a, b: len(set(sphere.faces[a]) & set(sphere.faces[b])) == 2  # noqa: E731
    second = next(f for f in fan[1:] if not shares_edge(fan[0], f))
    pinched = trimesh.Trimesh(sphere.vertices, np.delete(sphere.faces, [fan[0], second], axis=0), process=False)
    filled, info = fill_holes_with_info(pinched, PostConfig(fill_method="fair"))
    assert not pinched.is_watertight and filled.is_watertight and info["watertight"]
