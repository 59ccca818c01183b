"""NeuS training schedules: pure functions of the training progress ``p`` (fraction of the joint iterations done).

The trainer (:class:`~hhor.neus.trainer.Trainer`) applies them at every step: learning rates (:func:`lr_factor`,
:func:`pose_lr_on`), the floor of NeuS's sharpness ``s`` (:func:`s_floor`), the cos-anneal ratio of the rendered
normals' cosine (:func:`cos_anneal_ratio`), the BARF coarse-to-fine progress of the encodings
(:func:`coarse_to_fine_progress`) and the object motion's gate tabulation (:func:`gate_due`); the guided ray sampler
(:class:`~hhor.neus.sampler.GuidedRaySampler`) takes its class fractions from :func:`guided_fractions`.
"""

from __future__ import annotations

import math

import numpy as np


def progress(iteration: int, iterations: int) -> float:
    """Fraction of the training done: ``p = min(iteration / max(iterations, 1), 1)`` (1 past the end, e.g. in the
    pose polish that follows the joint iterations)."""
    return min(iteration / max(iterations, 1), 1.0)


def lr_factor(p: float, warmup: float) -> float:
    """Learning-rate multiplier: linear warm-up ``p / warmup`` while ``p < warmup``, then cosine decay to 5 %,
    ``0.95·(1 + cos(π·(p − warmup)/(1 − warmup)))/2 + 0.05``."""
    return p / warmup if p < warmup else 0.5 * (1 + math.cos(math.pi * (p - warmup) / (1 - warmup))) * 0.95 + 0.05


def pose_lr_on(p: float, pose_start: float) -> bool:
    """Whether the pose corrections learn yet: ``p ≥ pose_start`` (before it their learning rate is 0; Adam's
    moments still accumulate)."""
    return not p < pose_start


def s_floor(progress: float, start: float, end: float, until: float) -> float:
    """Scheduled lower bound of NeuS's sharpness ``s``: geometric from ``start`` to ``end`` over the first ``until``
    of training, ``s_min(p) = start·(end/start)^min(p/until, 1)``; 0 (no floor) when ``end`` ≤ 0.

    A learned ``s`` alone barely moves in a short budget (it even drops while the geometry is rough), and a blurry
    density (width ~1/s) with the mask loss pushes the zero level set outwards: the surface comes out inflated.
    """
    if end <= 0:
        return 0.0
    r = min(progress / until, 1.0) if until > 0 else 1.0
    return float(start * (end / start) ** r)


def cos_anneal_ratio(p: float, cos_anneal: float) -> float:
    """NeuS's cos-anneal ratio (how far the rendered cosine has gone from the relu'd "half" cosine to the true one):
    ``min(1, p / cos_anneal)``, 1 throughout when ``cos_anneal`` ≤ 0."""
    return min(1.0, p / cos_anneal) if cos_anneal > 0 else 1.0


def coarse_to_fine_progress(p: float, pose_refinement: bool) -> float | None:
    """The progress the encodings' BARF coarse-to-fine weights see (:func:`~hhor.neus.encodings.barf_weights`,
    all bands/levels on at ``p = 1/2``): ``p`` with pose refinement, None (every band fully on) without."""
    return p if pose_refinement else None


def gate_due(iteration: int, iterations: int, gate_every: int) -> bool:
    """Whether the object motion's gate is re-tabulated at ``iteration``: every ``gate_every`` joint iterations
    (``iteration mod gate_every = 0``, ``iteration < iterations``) and at the end of them (``iteration =
    iterations``); never in the pose polish after them, whose scene is frozen."""
    return (iteration < iterations and iteration % gate_every == 0) or iteration == iterations


def guided_fractions(p: float, start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """(3,) guided-sampling class fractions (background, hand, object) before empty classes are dropped: linear
    from ``start`` to ``end``, ``(1 − p)·start + p·end``."""
    return (1 - p) * start + p * end
