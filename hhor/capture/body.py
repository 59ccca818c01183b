"""The body around the hand in a capture: skin appearance and a forearm with a sleeve."""

from __future__ import annotations

import numpy as np
import trimesh

SKIN_SRGB = np.array([0.86, 0.66, 0.55])
SLEEVE_SRGB = np.array([0.22, 0.30, 0.45])


def skin_albedo(points: np.ndarray, face_index: np.ndarray, barycentric: np.ndarray) -> np.ndarray:
    """Skin colour (N, 3) sRGB with a gentle, smooth spatial variation (blotches a few cm wide)."""
    p = np.asarray(points, float) * 60.0
    wobble = 0.035 * (np.sin(p[:, 0] + 1.3 * p[:, 1]) * np.sin(0.7 * p[:, 1] - p[:, 2]) + 0.5 * np.sin(2.3 * p[:, 2] + 0.4 * p[:, 0]))
    redness = 0.03 * np.sin(0.5 * p[:, 1] + 2.0)
    rgb = SKIN_SRGB[None] * (1.0 + wobble[:, None]) + np.array([redness, -0.5 * redness, -0.5 * redness]).T
    return np.clip(rgb, 0, 1).astype(np.float32)


def make_forearm(
    length: float = 0.32, wrist_radius: tuple[float, float] = (0.029, 0.021), elbow_radius: tuple[float, float] = (0.040, 0.033), sections: int = 48
) -> trimesh.Trimesh:
    """A closed forearm from just inside the wrist (y = +0.01) down the -y axis, elliptical in x/z.

    Args:
        wrist_radius, elbow_radius: (rx, rz) half-widths at the wrist and at the far end (m).
    Returns:
        Watertight mesh in the hand-canonical frame.
    """
    ys = np.linspace(0.01, 0.01 - length, 40)
    s = (0.01 - ys) / length
    rx = wrist_radius[0] + (elbow_radius[0] - wrist_radius[0]) * np.sqrt(s)
    rz = wrist_radius[1] + (elbow_radius[1] - wrist_radius[1]) * np.sqrt(s)
    a = np.linspace(0, 2 * np.pi, sections, endpoint=False)
    ring = np.stack([np.cos(a), np.sin(a)], 1)
    verts = np.concatenate([np.stack([rx[i] * ring[:, 0], np.full(sections, ys[i]), rz[i] * ring[:, 1]], 1) for i in range(len(ys))])
    faces = []
    for i in range(len(ys) - 1):
        for j in range(sections):
            a0, a1 = i * sections + j, i * sections + (j + 1) % sections
            b0, b1 = a0 + sections, a1 + sections
            faces += [[a0, b0, a1], [a1, b0, b1]]
    top, bottom = len(verts), len(verts) + 1
    verts = np.concatenate([verts, [[0, ys[0] + 0.004, 0], [0, ys[-1], 0]]])
    last = (len(ys) - 1) * sections
    faces += [[top, (j + 1) % sections, j] for j in range(sections)]
    faces += [[bottom, last + j, last + (j + 1) % sections] for j in range(sections)]
    mesh = trimesh.Trimesh(verts, np.array(faces), process=True)
    if mesh.volume < 0:
        mesh.invert()
    return mesh


def forearm_albedo(sleeve_start: float = -0.11):
    """Albedo function of the forearm: skin down to ``sleeve_start`` (y, m), a fabric sleeve beyond."""

    def albedo(points: np.ndarray, face_index: np.ndarray, barycentric: np.ndarray) -> np.ndarray:
        skin = skin_albedo(points, face_index, barycentric)
        weave = 0.04 * np.sin(900 * points[:, 1])[:, None] * np.sin(700 * (points[:, 0] + points[:, 2]))[:, None]
        sleeve = np.clip(SLEEVE_SRGB[None] * (1 + weave), 0, 1)
        return np.where((points[:, 1] < sleeve_start)[:, None], sleeve, skin).astype(np.float32)

    return albedo
