"""Motion of the capture: the hand turning in front of a still camera, and the hand-object slip.

Conventions: a pose maps hand-canonical coordinates to camera coordinates, ``x_cam = R @ x + t``.
The canonical frame has the wrist at the origin, fingers along +y and the palm facing +z.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

# Base orientation: fingers point up in the image (camera -y), palm faces the camera (camera -z).
_BASE = Rotation.from_euler("x", 180, degrees=True)


def hand_trajectory(times_s: np.ndarray, duration_s: float, speed: float = 1.0, distance: float = 0.45, seed: int = 0):
    """Hand poses over time: one full turn about the forearm axis per clip at ``speed`` 1, with tilts.

    The rotation about the canonical y axis (the forearm) brings palm, sides and back of the hand, and with
    them every side of the held object, in front of the camera; two pitch oscillations per turn show the
    top and bottom. ``speed`` 0.5 / 1 / 2 scales the angular velocity (the paper's slow / normal / fast).

    Args:
        times_s: (T,) frame times in seconds.
        duration_s: clip length; the motion's phase is ``speed * t / duration_s``.
        distance: wrist distance from the camera (m).
    Returns:
        R (T, 3, 3), t (T, 3): canonical -> camera.
    """
    rng = np.random.default_rng(seed)
    phase = speed * np.asarray(times_s, float) / duration_s
    offset = rng.uniform(0, 2 * np.pi, 4)
    roll = 2 * np.pi * phase + 0.3 * np.sin(offset[0])
    pitch = np.deg2rad(25.0) * np.sin(4 * np.pi * phase + offset[1]) - np.deg2rad(10.0)
    yaw = np.deg2rad(20.0) * np.sin(2 * np.pi * phase + offset[2])
    R = (Rotation.from_euler("x", pitch) * Rotation.from_euler("z", yaw) * _BASE * Rotation.from_euler("y", roll)).as_matrix()
    sway = 0.02 * np.stack([np.sin(2 * np.pi * phase + offset[3]), 0.5 * np.sin(4 * np.pi * phase + offset[0]), 0.5 * np.cos(2 * np.pi * phase)], axis=1)
    t = np.array([0.0, 0.085, distance]) + sway
    return R, t


def slip_transforms(times_s: np.ndarray, duration_s: float, slip_mm: float, slip_deg: float, seed: int = 0) -> np.ndarray:
    """Small smooth rigid perturbations of the object in the hand (the grasp slips a little).

    Each of the 3 translation and 3 rotation components is a sum of two low-frequency sinusoids with random
    phases, less its mean over ``times_s``, scaled so its peak magnitude over the clip is ``slip_mm`` millimetres /
    ``slip_deg`` degrees. The mean makes the grasp pose (where ``gt_mesh.ply`` is) the object's mean pose over the
    clip, which is where one static reconstruction puts it: 0.5–2 cycles do not average to zero, and without the
    mean taken out the grasp was 0.3–0.5 mm and 0.47° from the mean pose (docs/results/neus.md, *The metric re-scored*).

    Returns:
        (T, 4, 4) transforms applied in the object's grasp frame (object -> object'), identity for zero slip.
    """
    rng = np.random.default_rng(seed + 7919)
    tau = np.asarray(times_s, float)[:, None] / duration_s
    freq = rng.uniform(0.5, 2.0, (2, 6))
    phase = rng.uniform(0, 2 * np.pi, (2, 6))
    wave = np.sin(2 * np.pi * freq[0] * tau + phase[0]) + 0.5 * np.sin(2 * np.pi * freq[1] * tau + phase[1])
    wave -= wave.mean(axis=0)
    wave /= np.maximum(np.abs(wave).max(axis=0, keepdims=True), 1e-9)
    T = np.tile(np.eye(4), (len(tau), 1, 1))
    T[:, :3, :3] = Rotation.from_rotvec(np.deg2rad(slip_deg) * wave[:, 3:] / np.sqrt(3)).as_matrix()
    T[:, :3, 3] = 1e-3 * slip_mm * wave[:, :3] / np.sqrt(3)
    return T
