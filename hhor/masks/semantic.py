"""Semantic maps of a video: 0 background, 1 hand, 2 object (the forearm is background here; the ``make_masks`` stage,
:mod:`hhor.masks.io`, writes the foreground of the forearm region as 3).

Per frame, the fitted hand mesh (cut at the wrist plane, :mod:`hhor.masks.wrist`) is rasterised into a hand
prior, the forearm frustum into a forearm region, and the foreground is taken from the background photo
(:mod:`hhor.masks.foreground`), growing weak (shadow-like) changes only near the hand prior; of the foreground
less the forearm, only the components touching the prior are kept (the object touches the hand; apart from it
are shadows). The rasteriser also tells which covered pixels see the hand's palm side (faces whose outward
normal has +z in the hand-canonical frame): there the object, held against the palm, often covers the hand,
so the prior is capped at ``palm_prior`` and the colour decides. A per-video chromaticity model
(:mod:`hhor.masks.colour`) learnt from confidently-hand pixels (foreground inside the eroded prior) against
confidently-other ones (foreground well outside the dilated prior), each side less the colours rarer there than
on the other side (the object covering the hand; the hand outside a prior that is a few pixels off), then decides
each foreground pixel by ``clip(d / prior_sigma_px, ±2) + colour_weight * llr > 0`` with ``d`` the signed
distance (px) to the prior's boundary (positive inside): the colour overrides the prior where the object covers
the hand and where the prior is off. Optionally (``grabcut_iterations`` > 0) GrabCut on the foreground's
bounding box refines that hand/object split, with the pixels of ``|score| > 2.5`` and the non-foreground fixed.
Object = foreground - hand - forearm, except that forearm-region foreground of a clear object colour
(``llr < -forearm_object_llr``) touching the rest stays object: the object held in front of the forearm.
"""

from __future__ import annotations

from typing import NamedTuple

import cv2
import numpy as np

from hhor.config import MasksConfig
from hhor.labels import HAND, OBJECT
from hhor.masks.colour import ColourModel
from hhor.masks.foreground import check_background, foreground_mask
from hhor.masks.rasterize import rasterize_mesh
from hhor.masks.wrist import forearm_region, hand_side_faces, wrist_plane

_PRIOR_CLIP = 2.0
_GRABCUT_SURE = 2.5  # |score| beyond which GrabCut keeps a pixel's label fixed
_SURE_PX = 4  # erosion / dilation (px) of the prior that bounds the colour model's training pixels
_OTHER_PX = 10
_MAX_SAMPLES = 200_000


class SemanticMaps(NamedTuple):
    """``labels`` (N, H, W) uint8 0/1/2; ``foreground`` (N, H, W) bool before the forearm cut; ``hand_prior`` and
    ``forearm`` (N, H, W) bool, the rasterised hand and forearm regions."""

    labels: np.ndarray
    foreground: np.ndarray
    hand_prior: np.ndarray
    forearm: np.ndarray


def _signed_distance(mask: np.ndarray) -> np.ndarray:
    m = mask.astype(np.uint8)
    return cv2.distanceTransform(m, cv2.DIST_L2, 3) - cv2.distanceTransform(1 - m, cv2.DIST_L2, 3)


def _near(prior: np.ndarray, fraction: float) -> np.ndarray:
    """Pixels within ``fraction`` of the prior's bounding-box diagonal of the prior (all pixels if it is empty)."""
    if not prior.any():
        return np.ones_like(prior)
    ys, xs = np.nonzero(prior)
    size = np.hypot(xs.max() - xs.min(), ys.max() - ys.min())
    return cv2.distanceTransform((~prior).astype(np.uint8), cv2.DIST_L2, 3) <= fraction * size


def _touching(mask: np.ndarray, seed: np.ndarray) -> np.ndarray:
    """The connected components (8-connected) of ``mask`` that overlap ``seed``."""
    _, lab = cv2.connectedComponents(mask.astype(np.uint8), connectivity=8)
    keep = np.unique(lab[mask & seed])
    return np.isin(lab, keep[keep > 0])


def _grabcut(frame: np.ndarray, body: np.ndarray, score: np.ndarray, iterations: int) -> np.ndarray:
    """Hand (H, W) bool within ``body`` by GrabCut on its bounding box, started from ``score > 0`` with the
    pixels beyond ``±_GRABCUT_SURE`` and everything outside ``body`` fixed."""
    if not body.any():
        return body
    gc = np.where(score > 0, cv2.GC_PR_FGD, cv2.GC_PR_BGD).astype(np.uint8)
    gc[score > _GRABCUT_SURE] = cv2.GC_FGD
    gc[(score < -_GRABCUT_SURE) | ~body] = cv2.GC_BGD
    ys, xs = np.nonzero(body)
    box = np.s_[max(ys.min() - 5, 0) : ys.max() + 6, max(xs.min() - 5, 0) : xs.max() + 6]
    sub = gc[box]  # a view: grabCut labels it in place
    if (sub == cv2.GC_FGD).any() and ((sub == cv2.GC_BGD) & body[box]).any():
        models = np.zeros((1, 65)), np.zeros((1, 65))
        cv2.grabCut(np.ascontiguousarray(frame[box]), sub, None, *models, iterations, cv2.GC_INIT_WITH_MASK)
    return body & ((gc == cv2.GC_FGD) | (gc == cv2.GC_PR_FGD))


def _sample(pixels: list[np.ndarray], rng: np.random.Generator) -> np.ndarray:
    allp = np.concatenate(pixels) if pixels else np.zeros((0, 3), np.uint8)
    return allp[rng.choice(len(allp), _MAX_SAMPLES, replace=False)] if len(allp) > _MAX_SAMPLES else allp


def make_semantic_maps(
    frames: np.ndarray, bg: np.ndarray, K: np.ndarray, R: np.ndarray, T: np.ndarray, hand_vertices: np.ndarray,
    hand_faces: np.ndarray, wrist_ids: np.ndarray, cfg: MasksConfig = MasksConfig(), observed: np.ndarray | None = None,
    frames_name: str = "frames", bg_name: str = "background",
) -> SemanticMaps:
    """Semantic maps of ``frames`` (N, H, W, 3) uint8 against the background photo ``bg`` (H, W, 3).

    Args:
        K: (3, 3) intrinsics; R (N, 3, 3), T (N, 3): hand-canonical -> camera per frame.
        hand_vertices: (V, 3) fitted hand mesh in the canonical frame; hand_faces (F, 3).
        wrist_ids: (k,) wrist-edge vertex indices (:func:`hhor.masks.wrist.wrist_edge_vertices`).
        observed: (N,) bool, frames whose hand pose is known (None: all); the others get no hand prior and no
            forearm cut: their foreground is split by the skin-colour model alone.
        frames_name, bg_name: how error messages name the inputs.
    """  # fmt: skip
    n, h, w = frames.shape[:3]
    if R.shape != (n, 3, 3) or T.shape != (n, 3):
        raise ValueError(f"R, T must have shapes ({n}, 3, 3), ({n}, 3) for {n} frames, got {R.shape}, {T.shape}")
    observed = np.ones(n, bool) if observed is None else np.asarray(observed, bool)
    background = check_background(frames, bg, cfg, frames_name, bg_name)
    plane = wrist_plane(hand_vertices, wrist_ids)
    faces = hand_side_faces(hand_vertices, hand_faces, plane)
    prior = np.zeros((n, h, w), bool)
    palm = np.zeros((n, h, w), bool)
    fv = hand_vertices[faces]
    palm_faces = np.cross(fv[:, 1] - fv[:, 0], fv[:, 2] - fv[:, 0])[:, 2] > 0  # outward normal towards +z
    forearm = np.zeros((n, h, w), bool)
    foreground = np.zeros((n, h, w), bool)
    body = np.zeros((n, h, w), bool)
    for i in range(n):
        if observed[i]:
            prior[i], palm[i] = rasterize_mesh(hand_vertices @ R[i].T + T[i], faces, K, h, w, palm_faces)
            forearm[i] = forearm_region(plane, R[i], T[i], K, h, w, cfg) & ~prior[i]
        foreground[i] = foreground_mask(frames[i], background, _near(prior[i], cfg.near_hand) if observed[i] else None)
        # The object touches the hand: blobs apart from it (and from the forearm) are shadows or scene changes.
        body[i] = _touching(foreground[i] & ~forearm[i], prior[i]) if observed[i] else foreground[i]

    kernel = lambda r: cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))  # noqa: E731
    hand_px, other_px = [], []
    for i in np.nonzero(observed)[0]:
        p = prior[i].astype(np.uint8)
        hand_px.append(frames[i][body[i] & (cv2.erode(p, kernel(_SURE_PX)) > 0)])
        other_px.append(frames[i][body[i] & (cv2.dilate(p, kernel(_OTHER_PX)) == 0)])
    rng = np.random.default_rng(0)
    inside, other = _sample(hand_px, rng), _sample(other_px, rng)
    # Each side's samples are contaminated by the other: object pixels covering the hand inside the prior, hand
    # pixels outside a prior that is off by a few pixels. A first model drops from each side the colours rarer
    # there than on the other side.
    first = ColourModel(inside, other, cfg.colour_bins, cfg.brightness_bins)
    inside, other = inside[first.llr(inside) > 0], other[first.llr(other) < 0]
    colour = ColourModel(inside, other, cfg.colour_bins, cfg.brightness_bins)

    labels = np.zeros((n, h, w), np.uint8)
    for i in range(n):
        llr = cv2.GaussianBlur(colour.llr(frames[i]), (0, 0), 1.0)
        score = cfg.colour_weight * llr
        if observed[i]:
            # The object in front of the forearm: foreground of a clear object colour there, touching the rest, stays.
            in_front = foreground[i] & forearm[i] & (llr < -cfg.forearm_object_llr)
            body[i] = _touching(body[i] | in_front, body[i])
            prior_score = np.clip(_signed_distance(prior[i]) / cfg.prior_sigma_px, -_PRIOR_CLIP, _PRIOR_CLIP)
            prior_score[palm[i]] = np.minimum(prior_score[palm[i]], cfg.palm_prior)
            score += prior_score
        hand = body[i] & (score > 0)
        if cfg.grabcut_iterations and observed[i]:
            hand = _grabcut(frames[i], body[i], score, cfg.grabcut_iterations)
        hand = cv2.medianBlur(hand.astype(np.uint8), 5) > 0
        labels[i][body[i]] = OBJECT
        labels[i][body[i] & hand] = HAND
    return SemanticMaps(labels, foreground, prior, forearm)
