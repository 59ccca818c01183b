"""The 35 procedural objects of the synthetic HOD dataset (``make_object("procedural:<name>")``).

Each recipe ``f(seed) -> ObjectAsset`` builds a signed-distance shape (smooth unions of primitives or a
lathe profile), meshes it with marching cubes and colours it with a solid texture of the 3-D point.
Frame while building: metres, z up, the front of the object facing -y (long objects lie along x).
The seed changes noise patterns and, for some objects, the colour; sizes do not depend on it.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial

import numpy as np
from scipy.spatial import cKDTree

from hhor.capture.objects import (
    ObjectAsset,
    cylinder,
    ellipsoid,
    fbm,
    glyphs,
    lathe,
    lerp,
    mesh_sdf,
    norm,
    procedural_asset,
    rgb,
    rotate,
    round_box,
    round_cone,
    smoothstep,
    sphere,
    subtract,
    torus,
    union,
    within,
)

RECIPES: dict[str, Callable[[int], ObjectAsset]] = {}
GT_OBJECTS = ("orange", "plastic_box", "rubber_duck", "robot", "cat", "airpods", "bottle", "case", "pingpong")
SCULPTURES = ("apollo", "david", "giuliano", "marseille", "moliere")


def recipe(fn: Callable[[int], ObjectAsset]) -> Callable[[int], ObjectAsset]:
    """Register ``fn(seed) -> ObjectAsset`` under its name."""
    RECIPES[fn.__name__] = fn
    return fn


def _solid(name, sdf, lo, hi, pitch, colour, specular, textured=True) -> ObjectAsset:
    """Mesh ``sdf`` in the box [lo, hi] at ``pitch`` (m) and wrap it with its colour-of-point function."""
    return procedural_asset(name, mesh_sdf(sdf, lo, hi, pitch), colour, specular, textured)


def _rho(p):
    return np.hypot(p[:, 0], p[:, 1])


def _az(p):
    return np.arctan2(p[:, 1], p[:, 0])


def _near(p, c, r):
    """(N,) bool: points within r of c."""
    return norm(p - np.asarray(c)) < r


def _mirror(p, axis=0):
    """Points folded onto the positive side of ``axis``: parts defined there appear on both sides."""
    q = p.copy()
    q[:, axis] = np.abs(p[:, axis])
    return q


def _pick(seed, *hexes):
    return rgb(hexes[seed % len(hexes)])


def _put(col, mask, colour):
    """Paint ``colour`` ((3,) or (N,3)) into (N,3) ``col`` where mask; returns col."""
    col[mask] = colour if np.ndim(colour) == 1 else colour[mask]
    return col


def _mottle(p, c0, c1, freq, seed, octaves=3):
    return lerp(rgb(c0), rgb(c1), fbm(p, freq, octaves, seed))


def _pores(p, freq, seed):
    """(N,) 0..1 weight of the pits of a skin or foam displaced outward by ``fbm(p, freq, 2, seed)``."""
    return smoothstep(0.5, 0.75, fbm(p, freq, 2, seed))


# ---------------------------------------------------------------------------------------------------
# The 9 daily objects of the paper with ground truth


@recipe
def orange(seed: int) -> ObjectAsset:
    """7.5 cm dimpled orange with a stem spot at the top."""
    top = (0, 0, 0.035)

    def sdf(p):
        return ellipsoid(p, (0, 0, 0), (0.0375, 0.0375, 0.035)) + 0.0005 * fbm(p, 330, 2, seed)  # dimples

    def colour(p):
        col = lerp(_mottle(p, "#f39a1e", "#e06a0c", 30, seed + 1), rgb("#a8490a"), _pores(p, 330, seed))
        spot = norm(p - np.asarray(top))
        star = 0.0022 + 0.0008 * np.cos(5 * _az(p))
        col = lerp(col, rgb("#8a7a3a"), 1 - smoothstep(0.003, 0.0055, spot))
        return _put(col, spot < star, rgb("#4f5a22"))

    return _solid("orange", sdf, (-0.038, -0.038, -0.036), (0.038, 0.038, 0.036), 0.00095, colour, 0.15)


@recipe
def plastic_box(seed: int) -> ObjectAsset:
    """10 x 7 x 4 cm rounded food box with an overhanging lid and a printed label on top."""
    tint = _pick(seed, "#7fb6d9", "#9ad1a3", "#e6a3b8")

    def sdf(p):
        body = round_box(p, (0, 0, -0.0045), (0.05, 0.035, 0.0155), 0.006)
        lid = round_box(p, (0, 0, 0.0155), (0.051, 0.036, 0.005), 0.004)
        return np.minimum(body, lid)

    def colour(p):
        col = lerp(tint, np.ones(3), 0.35 * fbm(p, 60, 3, seed))  # milky translucent plastic
        lid = p[:, 2] > 0.0105
        col = _put(col, lid, 0.6 * tint)
        col = _put(col, np.abs(p[:, 2] - 0.0105) < 0.0006, rgb("#30404a"))
        label = (np.abs(p[:, 0]) < 0.03) & (np.abs(p[:, 1]) < 0.02) & (p[:, 2] > 0.0195)
        col = _put(col, label, rgb("#f4f1e6"))
        col = _put(col, label & (p[:, 1] > 0.01), rgb("#d2452b"))
        text = label & (p[:, 1] < 0.008) & glyphs(p[:, 0], p[:, 1], (0.0032, 0.0045), seed)
        return _put(col, text, rgb("#222222"))

    return _solid("plastic_box", sdf, (-0.052, -0.037, -0.021), (0.052, 0.037, 0.021), 0.001, colour, 0.4)


@recipe
def rubber_duck(seed: int) -> ObjectAsset:
    """9 cm yellow rubber duck facing -x: body, upturned tail, head, beak, wings."""
    beak_c, eye_c = (-0.046, 0, 0.058), np.array([-0.0345, 0.0125, 0.07])

    def sdf(p):
        body = ellipsoid(p, (0.004, 0, 0.027), (0.045, 0.033, 0.026))
        tail = round_cone(p, (0.028, 0, 0.03), (0.05, 0, 0.047), 0.016, 0.005)
        head = sphere(p, (-0.022, 0, 0.064), 0.021)
        beak = ellipsoid(rotate(p, beak_c, "y", 12), beak_c, (0.012, 0.01, 0.0045))
        wings = np.minimum(*(ellipsoid(p, (0.01, s * 0.029, 0.032), (0.021, 0.007, 0.012)) for s in (-1, 1)))
        d = union(0.004, union(0.012, body, tail, head), beak, wings)
        return np.maximum(d, 0.004 - p[:, 2])

    def colour(p):
        col = _mottle(p, "#ffd21f", "#f5b90f", 40, seed)
        col = _put(col, ellipsoid(p, beak_c, (0.014, 0.012, 0.0065)) < 0, rgb("#ff7a00"))
        eye = norm(_mirror(p, 1) - eye_c)
        col = _put(col, eye < 0.0042, np.ones(3))
        return _put(col, eye < 0.003, rgb("#111111"))

    return _solid("rubber_duck", sdf, (-0.06, -0.036, 0.0), (0.056, 0.036, 0.087), 0.001, colour, 0.3)


@recipe
def robot(seed: int) -> ObjectAsset:
    """11 cm toy robot: boxy legs, torso, arms, head with eyes and an antenna; painted panels."""
    paint = _pick(seed, "#3d6fb6", "#c23b2b", "#3f9a55")

    def sdf(p):
        sym = _mirror(p)  # left-right symmetric parts
        parts = [
            round_box(sym, (0.012, 0, 0.016), (0.007, 0.008, 0.014), 0.002),  # legs
            round_box(sym, (0.012, -0.003, 0.0035), (0.009, 0.012, 0.0035), 0.0015),  # feet
            round_box(p, (0, 0, 0.048), (0.022, 0.014, 0.02), 0.003),  # torso
            round_cone(sym, (0.026, 0, 0.062), (0.033, -0.004, 0.037), 0.005, 0.0045),  # arms
            sphere(sym, (0.033, -0.004, 0.034), 0.0065),  # hands
            cylinder(p, (0, 0, 0.07), 0.005, 0.004),  # neck
            round_box(p, (0, 0, 0.087), (0.017, 0.014, 0.013), 0.003),  # head
            cylinder(sym, (0.007, -0.014, 0.09), 0.0035, 0.002, axis=1),  # eyes
            cylinder(sym, (0.018, 0, 0.087), 0.004, 0.003, axis=0, rounding=0.001),  # ears
            round_cone(p, (0, 0, 0.1), (0, 0, 0.109), 0.0013, 0.0012),  # antenna
            sphere(p, (0, 0, 0.111), 0.0028),
        ]
        return union(0.0015, *parts)

    def colour(p):
        x, y, z = np.abs(p[:, 0]), p[:, 1], p[:, 2]
        col = _mottle(p, "#b9bec4", "#9ea4ab", 80, seed)  # brushed metal
        col = _put(col, (z > 0.028) & (z < 0.068), paint)
        panel = (x < 0.015) & (z > 0.036) & (z < 0.062) & (y < -0.0125)
        col = _put(col, panel, rgb("#e9e4d2"))
        for i, c in enumerate(("#d62d20", "#f6c22b", "#2aa84a")):
            col = _put(col, panel & _near(p, (-0.008 + 0.008 * i, -0.014, 0.055), 0.0025), rgb(c))
        grille = panel & (z < 0.046) & (x < 0.011) & (np.sin(z * 2 * np.pi / 0.002) > 0)
        col = _put(col, grille, rgb("#555a60"))
        col = _put(col, z < 0.007, rgb("#3a3d42"))
        eye = (z > 0.086) & (z < 0.094) & (y < -0.0145)
        col = _put(col, eye, rgb("#ffd23a"))
        col = _put(col, eye & (np.hypot(x - 0.007, z - 0.09) < 0.0013), rgb("#111111"))
        col = _put(col, z > 0.108, rgb("#e0302a"))
        return _put(col, (np.abs(z - 0.081) < 0.0008) & (y < -0.0135) & (x < 0.006), rgb("#333333"))  # mouth

    return _solid("robot", sdf, (-0.041, -0.016, 0.0), (0.041, 0.016, 0.114), 0.0009, colour, 0.45)


@recipe
def cat(seed: int) -> ObjectAsset:
    """10 cm sitting ginger tabby cat figurine with white chest and paws, tail curled round."""
    tail_pts = [(0.028 * np.cos(a), 0.004 + 0.028 * np.sin(a), 0.005) for a in np.radians([95, 55, 15, -25, -55])]
    eye_c = np.array([0.0068, -0.0212, 0.077])

    def sdf(p):
        sym = _mirror(p)
        parts = [
            ellipsoid(p, (0, 0.008, 0.03), (0.024, 0.026, 0.032)),  # body
            ellipsoid(p, (0, -0.01, 0.042), (0.016, 0.014, 0.022)),  # chest
            ellipsoid(sym, (0.016, 0.01, 0.016), (0.011, 0.02, 0.015)),  # haunches
            round_cone(sym, (0.008, -0.012, 0.032), (0.008, -0.018, 0.005), 0.0055, 0.005),  # front legs
            ellipsoid(p, (0, -0.006, 0.074), (0.019, 0.017, 0.016)),  # head
            ellipsoid(p, (0, -0.019, 0.069), (0.008, 0.005, 0.005)),  # muzzle
            round_cone(sym, (0.01, -0.004, 0.084), (0.013, -0.002, 0.097), 0.006, 0.0012),  # ears
        ]
        tail = np.min([round_cone(p, a, b, 0.0042, 0.004) for a, b in zip(tail_pts[:-1], tail_pts[1:])], axis=0)
        return np.maximum(union(0.003, union(0.006, *parts), tail), 0.001 - p[:, 2])

    def colour(p):
        x, y, z = p[:, 0], p[:, 1], p[:, 2]
        stripes = np.sin(z * 2 * np.pi / 0.007 + 6 * fbm(p, 60, 2, seed) + 2 * np.abs(x) / 0.01)
        col = lerp(rgb("#dc8f3f"), rgb("#8f4a1a"), smoothstep(0.2, 0.7, stripes))
        white = ((y < -0.017) & (z > 0.012) & (z < 0.058) & (np.abs(x) < 0.011)) | ((z < 0.008) & (y < -0.012))
        white |= ellipsoid(p, (0, -0.019, 0.068), (0.0085, 0.0056, 0.0056)) < 0
        col = _put(col, white, rgb("#f3eee6"))
        eye = norm(_mirror(p) - eye_c)
        col = _put(col, eye < 0.0028, rgb("#8fbf3a"))
        col = _put(col, (eye < 0.0028) & (np.abs(np.abs(x) - eye_c[0]) < 0.0006), rgb("#111111"))
        col = _put(col, _near(p, (0, -0.0245, 0.0715), 0.0016), rgb("#e58a9a"))
        return _put(col, (z > 0.09) & (np.abs(x) > 0.008) & (y < -0.004), rgb("#e7a7a0"))

    return _solid("cat", sdf, (-0.036, -0.034, 0.0), (0.036, 0.036, 0.098), 0.0009, colour, 0.4)


@recipe
def airpods(seed: int) -> ObjectAsset:
    """6 x 2.2 x 4.6 cm glossy white earbud case: lid seam, hinge at the back, LED dot at the front."""
    seam = 0.009

    def sdf(p):
        q = p.copy()
        q[:, 1] *= 1 + 0.12 * (p[:, 2] / 0.023) ** 2  # slightly slimmer at top and bottom
        return round_box(q, (0, 0, 0), (0.0302, 0.011, 0.023), 0.0098)

    def colour(p):
        col = _mottle(p, "#f6f6f3", "#e8e8e4", 40, seed, 2)
        col = _put(col, np.abs(p[:, 2] - seam) < 0.00035, rgb("#9a9a98"))
        hinge = (p[:, 1] > 0.0085) & (np.abs(p[:, 0]) < 0.011) & (np.abs(p[:, 2] - seam) < 0.0022)
        col = _put(col, hinge, rgb("#c2c4c8"))
        col = _put(col, (p[:, 1] < -0.009) & (np.hypot(p[:, 0], p[:, 2] + 0.001) < 0.0011), rgb("#3fbf4f"))
        port = (p[:, 2] < -0.022) & (np.abs(p[:, 0]) < 0.004) & (np.abs(p[:, 1]) < 0.0012)
        return _put(col, port, rgb("#2a2a2a"))

    return _solid("airpods", sdf, (-0.031, -0.012, -0.024), (0.031, 0.012, 0.024), 0.0006, colour, 0.6)


@recipe
def bottle(seed: int) -> ObjectAsset:
    """20 cm water bottle (surface of revolution) with neck, ridged cap and a printed label band."""
    z = np.linspace(0.002, 0.198, 50)
    r = 0.034 - 0.0215 * smoothstep(0.125, 0.165, z) + 0.0015 * (np.abs(z - 0.179) < 0.0015)
    r = np.where(z > 0.181, 0.0148, r)
    profile = np.concatenate([[[0, 0], [0.031, 0]], np.stack([r, z], 1), [[0.0135, 0.2], [0, 0.2]]])
    cap = _pick(seed, "#1e4fa0", "#d22f2f", "#2b8a3e")

    def colour(p):
        z, a = p[:, 2], _az(p)
        col = _mottle(p, "#a9d3ee", "#86bde0", 25, seed)
        label = (z > 0.05) & (z < 0.112)
        col = _put(col, label, rgb("#fbfbf7"))
        col = _put(col, label & ((np.abs(z - 0.054) < 0.003) | (np.abs(z - 0.108) < 0.003)), cap)
        col = _put(col, label & (np.abs(z - 0.062) < 0.001), rgb("#f2b705"))
        text = label & (z > 0.068) & (z < 0.1) & glyphs(a * 0.034, z, (0.004, 0.0055), seed)
        col = _put(col, text, 0.7 * cap)
        col = _put(col, z > 0.181, cap)
        return _put(col, (z > 0.182) & (np.sin(a * 48) > 0.3), 0.75 * cap)

    return _solid("bottle", lathe(profile), (-0.035, -0.035, -0.001), (0.035, 0.035, 0.201), 0.0014, colour, 0.45)


@recipe
def case(seed: int) -> ObjectAsset:
    """18 cm fabric pencil/glasses case, zipper all round the middle and a pull tab at one end."""
    fabric = _pick(seed, "#2f3f6b", "#6b2f3f", "#3b3b3b")

    def sdf(p):
        body = round_box(p, (0, 0, 0), (0.09, 0.028, 0.021), 0.015)
        tab = round_box(p, (0.096, 0, 0.0), (0.01, 0.005, 0.0016), 0.0012)
        return union(0.002, body, tab)

    def colour(p):
        x, y, z = p.T
        weave = 0.5 + 0.25 * (np.sin(x * 2 * np.pi / 0.0012) + np.sin((y + z) * 2 * np.pi / 0.0012))
        col = lerp(fabric, 1.35 * fabric, weave * fbm(p, 200, 2, seed))
        zipper = np.abs(z) < 0.0022
        teeth = np.sin((x + y) * 2 * np.pi / 0.0016) > 0
        col = _put(col, zipper, rgb("#2a2a2a"))
        col = _put(col, zipper & teeth & (np.abs(z) < 0.0012), rgb("#b8b8b0"))
        col = _put(col, x > 0.088, rgb("#9a9a92"))
        return _put(col, (x > 0.03) & (x < 0.07) & (y < -0.026) & (np.abs(z - 0.011) < 0.003), rgb("#d8d8d0"))

    return _solid("case", sdf, (-0.091, -0.029, -0.022), (0.107, 0.029, 0.022), 0.0012, colour, 0.1)


@recipe
def pingpong(seed: int) -> ObjectAsset:
    """40 mm table-tennis ball, orange or white (by seed), with a printed logo at the front."""
    base, ink = (rgb("#ff7f1f"), rgb("#1c1c1c")) if seed % 2 == 0 else (rgb("#f7f7f2"), rgb("#c01818"))

    def colour(p):
        x, y, z = p.T
        col = lerp(base, 0.93 * base, fbm(p, 100, 2, seed))
        front = y < 0
        ring = front & (np.abs(np.hypot(x, z - 0.004) - 0.0045) < 0.0006)
        stars = front & (np.abs(z - 0.004) < 0.0012) & (np.abs(x) < 0.0025) & (np.sin(x * 2 * np.pi / 0.0017) > 0)
        text = front & (np.abs(x) < 0.008) & (z < -0.002) & (z > -0.0066) & glyphs(x, z, (0.0016, 0.0023), seed)
        col = _put(col, ring | stars | text, ink)
        return _put(col, np.abs(z) < 0.00015, 0.9 * base)

    return _solid("pingpong", lambda p: sphere(p, (0, 0, 0), 0.02), (-0.02,) * 3, (0.02,) * 3, 0.00065, colour, 0.3)


# ---------------------------------------------------------------------------------------------------
# The 5 white plaster sculptures (busts, 12 cm tall)

_BUSTS = {
    # head turn/tilt (deg), neck length, chest width, hair amplitude (m) and frequency (1/m),
    # and the extras that tell them apart
    "apollo": dict(turn=-12, tilt=-6, neck=0.024, chest=0.044, amp=0.0016, freq=380, extras=("topknot",)),
    "david": dict(turn=25, tilt=0, neck=0.028, chest=0.05, amp=0.0022, freq=650, extras=("brow",)),
    "giuliano": dict(turn=-20, tilt=8, neck=0.032, chest=0.047, amp=0.0012, freq=800, extras=("collar",)),
    "marseille": dict(turn=8, tilt=-14, neck=0.026, chest=0.043, amp=0.0028, freq=300, extras=("mouth", "helmet")),
    "moliere": dict(turn=5, tilt=4, neck=0.02, chest=0.052, amp=0.0024, freq=520, extras=("wig", "moustache")),
}


def _bust(name: str, seed: int) -> ObjectAsset:
    """A plaster bust: socle, chest, neck and a head (nose, brow, eyes, ears, noise hair) per name."""
    st = _BUSTS[name]
    neck_top = 0.047 + st["neck"]
    head_c = np.array([0, -0.002, neck_top + 0.016])
    brow = np.array([1.1, 1.35, 1.2]) if "brow" in st["extras"] else 1.0  # a frowning, heavy brow

    def head(q):
        """Head parts in the head frame (points already rotated), origin at head_c."""
        sym = _mirror(q)
        face = [
            ellipsoid(q, (0, 0.003, 0.004), (0.0172, 0.0205, 0.0205)),  # cranium
            ellipsoid(q, (0, -0.007, -0.01), (0.0132, 0.0135, 0.0145)),  # jaw
            sphere(q, (0, -0.0158, -0.0195), 0.0048),  # chin
            ellipsoid(q, (0, -0.0152, 0.0045), np.array([0.0128, 0.004, 0.0038]) * brow),  # brow
            round_cone(q, (0, -0.0182, 0.003), (0, -0.0232, -0.0072), 0.0018, 0.0031),  # nose
            sphere(sym, (0.0088, -0.0118, -0.0045), 0.0068),  # cheeks
            ellipsoid(sym, (0.0172, 0.003, -0.002), (0.0022, 0.005, 0.0072)),  # ears
        ]
        d = union(0.003, *face)
        d = subtract(d, sphere(sym, (0.0062, -0.0188, 0.0002), 0.0031), 0.0022)  # eye sockets
        mouth = ellipsoid(q, (0, -0.0192, -0.0122), (0.0042, 0.003, 0.0007 + 0.0022 * ("mouth" in st["extras"])))
        d = subtract(d, mouth, 0.001)
        curls = st["amp"] * (fbm(q, st["freq"], 3, seed) - 0.35)
        hair = ellipsoid(q, (0, 0.0045, 0.0065), (0.0192, 0.0222, 0.0212)) + curls
        hairline = q[:, 2] * 0.8 + q[:, 1] * 0.6 - 0.0015  # > 0 up and behind
        if "helmet" in st["extras"]:
            helmet = ellipsoid(q, (0, 0.003, 0.008), (0.0195, 0.0228, 0.0205))
            crest = ellipsoid(q, (0, 0.004, 0.025), (0.0022, 0.018, 0.0065))
            d = union(0.001, d, np.maximum(union(0.002, helmet, crest), -(q[:, 2] - 0.002)))
            hair = np.maximum(hair, -(q[:, 2] + 0.014))
            hairline = q[:, 1] - 0.006
        extra = []
        if "topknot" in st["extras"]:
            extra.append(sphere(q, (0, 0.008, 0.024), 0.0075) + curls)
        if "wig" in st["extras"]:
            extra.append(ellipsoid(sym, (0.0175, 0.006, -0.018), (0.011, 0.016, 0.03)) + 1.5 * curls)
            hairline = q[:, 2] * 0.5 + q[:, 1] * 0.85 + 0.002
        if "moustache" in st["extras"]:
            extra.append(ellipsoid(sym, (0.0035, -0.02, -0.0088), (0.0045, 0.0016, 0.0011)))
        d = union(0.0015, d, np.maximum(hair, -hairline), *extra)
        return d

    def sdf(p):
        socle = union(0.003, cylinder(p, (0, 0.003, 0.0055), 0.024, 0.0055, rounding=0.0015),
                      round_cone(p, (0, 0.003, 0.012), (0, 0.003, 0.021), 0.011, 0.009))
        w = st["chest"]
        chest = union(0.008, ellipsoid(p, (0, 0.004, 0.036), (w, 0.017, 0.021)),
                      round_cone(p, (-0.78 * w, 0.006, 0.044), (0.78 * w, 0.006, 0.044), 0.0105, 0.0105))
        chest = np.maximum(chest, 0.02 - p[:, 2])
        neck = round_cone(p, (0, 0.003, 0.042), (0, 0.0, neck_top + 0.004), 0.0118, 0.0102)
        d = union(0.005, socle, chest, neck)
        if "collar" in st["extras"]:
            d = union(0.002, d, torus(p, (0, 0.003, 0.052), 0.0135, 0.0032))

        def turned_head(p):
            return head(rotate(rotate(p, head_c, "z", -st["turn"]), head_c, "x", -st["tilt"]) - head_c)

        return union(0.004, d, within(p, head_c, 0.05 if "wig" in st["extras"] else 0.034, turned_head))

    top = head_c[2] + 0.034
    lo, hi = (-st["chest"] - 0.003, -0.032, -0.002), (st["chest"] + 0.003, 0.034, top)
    white = rgb("#e6e3dc")
    mesh = mesh_sdf(sdf, lo, hi, 0.001)
    scale = 0.12 / mesh.extents[2]  # every bust is exactly 12 cm tall
    mesh.apply_scale(scale)
    return procedural_asset(name, mesh, lambda p: np.tile(white, (len(p), 1)), 0.05, textured=False)


RECIPES.update({name: partial(_bust, name) for name in SCULPTURES})


# ---------------------------------------------------------------------------------------------------
# 21 more daily objects (no ground truth in the paper)


@recipe
def card(seed: int) -> ObjectAsset:
    """Credit card 85.6 x 54 mm, 2.1 mm thick (ISO says 0.76 mm; thicker so it meshes), printed both sides."""
    half, corner, thick = np.array([0.0428, 0.027]), 0.0032, 0.0021
    colours = [("#1d3c8f", "#6a2c91"), ("#0f6b5c", "#1d3c8f"), ("#8f1d2c", "#d9731c")][seed % 3]

    def sdf(p):
        d2 = round_box(p[:, :2], (0, 0), half, corner)  # rounded rectangle, extruded with 0.6 mm round edges
        w = np.stack([d2 + 0.0006, np.abs(p[:, 2]) - thick / 2 + 0.0006], 1)
        return norm(np.maximum(w, 0)) + np.minimum(w.max(axis=1), 0) - 0.0006

    def colour(p):
        x, y, z = p.T
        col = lerp(rgb(colours[0]), rgb(colours[1]), (x / 0.0856 + 0.5) + 0.15 * np.sin(y * 160 + x * 60))
        front, back = z > 0.0009, z < -0.0009
        chip = front & (np.abs(x + 0.026) < 0.0055) & (np.abs(y - 0.004) < 0.0045)
        col = _put(col, chip, rgb("#d4af37"))
        col = _put(col, chip & ((np.abs(y - 0.004) < 0.0004) | (np.abs(x + 0.026) < 0.0004)), rgb("#8c6d1f"))
        digits = front & (np.abs(y + 0.009) < 0.0025) & (np.abs(x + 0.002) < 0.036)
        col = _put(col, digits & glyphs(x, y + 0.0115, (0.0028, 0.005), seed), rgb("#f2f2f2"))
        name = front & (np.abs(y + 0.018) < 0.0015) & (x < 0.0) & (x > -0.036)
        col = _put(col, name & glyphs(x, y + 0.0195, (0.002, 0.003), seed + 1), rgb("#dddddd"))
        for dx, c in ((0.026, "#eb001b"), (0.034, "#f79e1b")):
            col = _put(col, front & (np.hypot(x - dx, y + 0.016) < 0.006), rgb(c))
        col = _put(col, back & (np.abs(y - 0.015) < 0.005), rgb("#151515"))
        sign = back & (np.abs(y + 0.002) < 0.003) & (x < 0.02) & (x > -0.038)
        col = _put(col, sign, rgb("#f4f1ea"))
        return _put(col, sign & glyphs(x, y, (0.0016, 0.002), seed + 2), rgb("#555555"))

    lo, hi = (-0.0428, -0.027, -thick / 2), (0.0428, 0.027, thick / 2)
    return _solid("card", sdf, lo, hi, (0.0007, 0.0007, 0.0002), colour, 0.3)


@recipe
def mug(seed: int) -> ObjectAsset:
    """9.5 cm glazed ceramic mug with a handle, white inside, polka dots outside."""
    glaze = _pick(seed, "#2f6db5", "#c23b3b", "#e0a526", "#3f8f5a")
    rim = [(0.039 + 0.002 * np.cos(a), 0.093 + 0.002 * np.sin(a)) for a in np.linspace(0, np.pi, 7)]
    profile = [(0, 0), (0.038, 0), (0.041, 0.003), *rim, (0.037, 0.007), (0.034, 0.006), (0, 0.006)]
    body = lathe(profile)

    def sdf(p):
        handle = torus(p * [1, 1, 0.8] + [0, 0, 0.01], (0.047, 0, 0.05), 0.018, 0.0052, axis=1)
        return union(0.004, body(p), np.maximum(handle, 0.039 - p[:, 0]))

    def colour(p):
        z, rho = p[:, 2], _rho(p)
        col = lerp(glaze, 0.8 * glaze, fbm(p, 50, 3, seed))
        cell = np.floor(np.stack([_az(p) / (2 * np.pi / 18), z / 0.012], 1))
        centre = np.stack([(cell[:, 0] + 0.5) * 2 * np.pi / 18, (cell[:, 1] + 0.5) * 0.012], 1)
        dots = np.hypot((_az(p) - centre[:, 0]) * 0.041, z - centre[:, 1]) < 0.0028
        col = _put(col, dots & (z > 0.015) & (z < 0.085) & (rho > 0.0395), rgb("#f7f3ea"))
        col = _put(col, (rho < 0.0385) & (z > 0.0055), rgb("#f4f1ea"))
        return _put(col, z < 0.0015, rgb("#c9b79a"))

    return _solid("mug", sdf, (-0.042, -0.042, -0.0005), (0.071, 0.042, 0.0955), 0.0013, colour, 0.5)


@recipe
def banana(seed: int) -> ObjectAsset:
    """19 cm curved, five-ridged banana with a stem and a dark blossom tip."""
    arc_r, half = 0.12, 0.75  # arc radius (m) and half angle (rad); centre of curvature above
    centre = np.array([0, 0, arc_r])
    end = centre + arc_r * np.array([np.sin(half), 0, -np.cos(half)])
    tangent = np.array([np.cos(half), 0, np.sin(half)])
    tip = centre + arc_r * np.array([-np.sin(half), 0, -np.cos(half)])

    def sdf(p):
        q = p - centre
        theta = np.clip(np.arctan2(q[:, 0], -q[:, 2]), -half, half)
        axis_pt = centre + arc_r * np.stack([np.sin(theta), 0 * theta, -np.cos(theta)], 1)
        off = p - axis_pt
        radial = np.hypot(q[:, 0], q[:, 2]) - arc_r
        ridge = 1 + 0.05 * np.cos(5 * np.arctan2(off[:, 1], radial))
        r = (0.017 * (1 - (theta / half) ** 2) ** 0.4 + 0.003) * ridge
        fruit = norm(off) - r
        stem = round_cone(p, end - 0.004 * tangent, end + 0.022 * tangent, 0.0045, 0.0035)
        return union(0.004, fruit, stem, sphere(p, tip, 0.0038))

    def colour(p):
        q = p - centre
        theta = np.arctan2(q[:, 0], -q[:, 2]) / half
        col = _mottle(p, "#f5d43b", "#e8c22a", 30, seed)
        col = lerp(col, rgb("#9fb33a"), smoothstep(0.75, 0.98, np.abs(theta)))
        specks = fbm(p * [1, 3, 3], 400, 2, seed + 3) > 0.68
        col = _put(col, specks, rgb("#6b4a1e"))
        col = _put(col, theta > 1.0, rgb("#7a6a3a"))
        return _put(col, theta < -1.0, rgb("#2b2116"))

    return _solid("banana", sdf, (-0.092, -0.022, -0.021), (0.1, 0.022, 0.05), 0.001, colour, 0.15)


@recipe
def apple(seed: int) -> ObjectAsset:
    """8 cm red apple with yellow streaks and lenticels, stem cavity, five-lobed base, stem."""

    def sdf(p):
        z = p[:, 2]
        widen = 1 + 0.07 * (z - 0.036) / 0.035  # wider shoulders
        lobes = 0.0012 * np.cos(5 * _az(p)) * smoothstep(0.03, 0.0, z)
        body = ellipsoid(p / np.stack([widen, widen, np.ones_like(z)], 1), (0, 0, 0.036), (0.039, 0.039, 0.035)) - lobes
        body = subtract(body, sphere(p, (0, 0, 0.08), 0.012), 0.01)
        body = subtract(body, sphere(p, (0, 0, -0.007), 0.009), 0.008)
        stem = round_cone(p, (0, 0, 0.062), (0.003, 0, 0.086), 0.0019, 0.0013)
        return union(0.002, body, stem)

    def colour(p):
        z = p[:, 2]
        a = _az(p)
        streak = fbm(np.stack([6 * np.cos(a), 6 * np.sin(a), 30 * z], 1), 1, 3, seed)  # vertical streaks
        col = lerp(rgb("#b3121b"), rgb("#e3b23c"), smoothstep(0.55, 0.85, streak))
        col = lerp(col, rgb("#c9c04a"), smoothstep(0.045, 0.07, z) * (_rho(p) < 0.012))
        col = _put(col, fbm(p, 900, 1, seed + 5) > 0.82, rgb("#e8d48a"))
        return _put(col, z > 0.066, rgb("#5a3d1e"))

    return _solid("apple", sdf, (-0.043, -0.043, 0.0), (0.043, 0.043, 0.087), 0.001, colour, 0.3)


@recipe
def lemon(seed: int) -> ObjectAsset:
    """8 cm lemon lying along x: ellipsoid with pointed ends and a pored skin."""

    def sdf(p):
        body = ellipsoid(p, (0, 0, 0), (0.034, 0.026, 0.025))
        tips = np.minimum(
            round_cone(p, (0.026, 0, 0), (0.04, 0, 0), 0.008, 0.0025),
            round_cone(p, (-0.026, 0, 0), (-0.038, 0, 0), 0.008, 0.003),
        )
        return union(0.008, body, tips) + 0.00025 * fbm(p, 600, 2, seed)  # pores, as _pores

    def colour(p):
        col = lerp(_mottle(p, "#f7d82b", "#eac315", 40, seed + 1), rgb("#c9a40c"), _pores(p, 600, seed))
        return lerp(col, rgb("#9aa52a"), smoothstep(0.036, 0.042, np.abs(p[:, 0])))

    return _solid("lemon", sdf, (-0.042, -0.027, -0.026), (0.043, 0.027, 0.026), 0.00075, colour, 0.2)


@recipe
def soda_can(seed: int) -> ObjectAsset:
    """12 cm drink can (66 mm wide): concave base, necked top with rim and recessed lid."""
    brand = _pick(seed, "#c8102e", "#0b4ea2", "#1f7a3a", "#111111")
    profile = [(0, 0.005), (0.02, 0.003), (0.026, 0), (0.029, 0), (0.033, 0.007), (0.033, 0.104),
               (0.0275, 0.113), (0.0275, 0.1157), (0.0255, 0.1157), (0.0255, 0.1125), (0, 0.1125)]

    def colour(p):
        z, a = p[:, 2], _az(p)
        col = lerp(brand, 0.85 * brand, fbm(p, 80, 2, seed))
        wave = np.abs(z - 0.05 - 0.012 * np.sin(2 * a)) < 0.005
        col = _put(col, wave, rgb("#f5f5f5"))
        logo = (z > 0.066) & (z < 0.09) & glyphs(a * 0.033, z - 0.066, (0.006, 0.012), seed)
        col = _put(col, logo, rgb("#fafafa"))
        metal = (z < 0.0075) | (z > 0.1035)
        return _put(col, metal, lerp(rgb("#c8ccd0"), rgb("#9aa0a6"), fbm(p * [1, 1, 8], 120, 2, seed)))

    return _solid("soda_can", lathe(profile), (-0.034, -0.034, -0.0005), (0.034, 0.034, 0.1165), 0.0012, colour, 0.6)


@recipe
def tape_roll(seed: int) -> ObjectAsset:
    """7.2 cm roll of masking tape (19 mm wide) on a cardboard core; a torus-like solid."""

    def sdf(p):
        q = np.stack([_rho(p), p[:, 2]], 1)
        return round_box(q, (0.0277, 0), (0.0083, 0.0095), 0.0008)

    def colour(p):
        rho = _rho(p)
        tape = lerp(rgb("#e0c98f"), rgb("#cdb172"), 0.5 + 0.5 * np.sin(rho * 2 * np.pi / 0.0006) * fbm(p, 100, 2, seed))
        core = lerp(rgb("#a87d4f"), rgb("#8a6238"), fbm(p * [1, 1, 5], 300, 3, seed + 1))
        return _put(tape, rho < 0.0215, core)

    return _solid("tape_roll", sdf, (-0.036, -0.036, -0.0095), (0.036, 0.036, 0.0095), 0.0007, colour, 0.15)


@recipe
def toy_car(seed: int) -> ObjectAsset:
    """10 cm toy car facing -x: body with wheel arches, cabin, four wheels; windows and lights."""
    paint = _pick(seed, "#d1231d", "#1f5fbf", "#f2b705", "#2e8b57")
    wheels = [(sx * 0.03, sy * 0.0205, 0.011) for sx in (-1, 1) for sy in (-1, 1)]

    def sdf(p):
        body = union(0.006, round_box(p, (0, 0, 0.02), (0.05, 0.021, 0.01), 0.006),
                     round_box(p, (0.006, 0, 0.035), (0.026, 0.018, 0.011), 0.007))
        for c in wheels:  # wheel wells at the sides; the axles hold the wheels to the floor pan
            body = subtract(body, cylinder(p, c, 0.0128, 0.008, axis=1), 0.001)
        tyres = np.min([cylinder(p, c, 0.011, 0.0055, axis=1, rounding=0.002) for c in wheels], axis=0)
        axles = np.min([cylinder(p, (x, 0, 0.011), 0.003, 0.02, axis=1) for x in (-0.03, 0.03)], axis=0)
        return union(0.001, body, tyres, axles)

    def colour(p):
        x, y, z = p.T
        col = lerp(paint, 0.85 * paint, fbm(p, 60, 2, seed))
        glass = (z > 0.0315) & (z < 0.0415) & (np.abs(x - 0.006) < 0.024)
        glass &= ~((np.abs(x - 0.006) < 0.0045) & (np.abs(y) > 0.015))  # door pillar
        col = _put(col, glass, rgb("#2c4a66"))
        for c in wheels:
            wheel = np.hypot(x - c[0], z - c[2]) < 0.0116
            hub = wheel & (np.hypot(x - c[0], z - c[2]) < 0.0055) & (np.abs(y) > 0.022)
            col = _put(col, wheel & (np.abs(y) > 0.0145), rgb("#1c1c1c"))
            col = _put(col, hub, rgb("#c9ccd1"))
        lights = (np.abs(np.abs(y) - 0.013) < 0.004) & (np.abs(z - 0.023) < 0.003)
        col = _put(col, lights & (x < -0.049), rgb("#fff3b0"))
        return _put(col, lights & (x > 0.049), rgb("#8a0f0f"))

    return _solid("toy_car", sdf, (-0.051, -0.0265, 0.0), (0.051, 0.0265, 0.048), 0.00095, colour, 0.45)


@recipe
def remote(seed: int) -> ObjectAsset:
    """17 cm TV remote: dark rounded slab with a keypad, a ring d-pad and a red power button."""
    keys = [(-0.055 + 0.011 * i, -0.011 + 0.011 * j) for i in range(4) for j in range(3)]
    pad = (0.022, 0.0)

    def sdf(p):
        body = round_box(p, (0, 0, 0), (0.085, 0.024, 0.0095), 0.007)
        buttons = [cylinder(p, (kx, ky, 0.0095), 0.0034, 0.0012, rounding=0.0006) for kx, ky in keys]
        buttons += [
            torus(p, (*pad, 0.0093), 0.0092, 0.0023),  # d-pad ring and its OK button
            cylinder(p, (*pad, 0.0095), 0.0045, 0.001, rounding=0.0005),
            cylinder(p, (0.07, 0.012, 0.0095), 0.0038, 0.0012, rounding=0.0006),  # power
        ]
        return union(0.0008, body, np.min(buttons, axis=0))

    def colour(p):
        x, y, z = p.T
        col = _mottle(p, "#2a2a2a", "#1d1d1d", 200, seed, 2)
        top = z > 0.0085
        for kx, ky in keys:
            key = top & (np.hypot(x - kx, y - ky) < 0.0037)
            col = _put(col, key, rgb("#8c8c8c"))
            label = glyphs(x - kx + 0.0012, y - ky + 0.0016, (0.0024, 0.0032), seed + int(kx * 1e4))
            col = _put(col, key & label, rgb("#f2f2f2"))
        ring = np.hypot(x - pad[0], y - pad[1])
        col = _put(col, top & (np.abs(ring - 0.0092) < 0.0028), rgb("#2e5fa8"))
        col = _put(col, top & (ring < 0.005), rgb("#e6e6e6"))
        col = _put(col, top & (np.hypot(x - 0.07, y - 0.012) < 0.0042), rgb("#d42a2a"))
        label = top & (x < -0.066) & (x > -0.08) & (np.abs(y) < 0.012)
        col = _put(col, label & glyphs(y, x, (0.0025, 0.0035), seed + 9), rgb("#bbbbbb"))
        return _put(col, x > 0.084, rgb("#5a1010"))

    return _solid("remote", sdf, (-0.085, -0.024, -0.0095), (0.085, 0.024, 0.012), 0.00095, colour, 0.3)


@recipe
def spray_bottle(seed: int) -> ObjectAsset:
    """21 cm trigger spray bottle: translucent body with label, white trigger head and nozzle (-x)."""
    z = np.linspace(0.003, 0.165, 36)
    r = 0.031 - 0.0175 * smoothstep(0.128, 0.155, z)
    profile = np.concatenate([[[0, 0], [0.028, 0]], np.stack([r, z], 1), [[0.016, 0.166], [0.016, 0.18], [0, 0.18]]])
    body = lathe(profile)
    liquid = _pick(seed, "#5fb7c9", "#8fd16a", "#f08fb0")

    def sdf(p):
        head = round_box(p, (-0.01, 0, 0.194), (0.03, 0.016, 0.017), 0.007)
        nozzle = cylinder(p, (-0.041, 0, 0.2), 0.006, 0.006, axis=0, rounding=0.0015)
        trigger = round_cone(p, (-0.028, 0, 0.18), (-0.034, -0.0, 0.148), 0.0055, 0.0045)
        return union(0.003, body(p), head, nozzle, trigger)

    def colour(p):
        x, z, a = p[:, 0], p[:, 2], _az(p)
        col = lerp(liquid, np.ones(3), 0.25 + 0.3 * (z > 0.11) + 0.1 * fbm(p, 40, 2, seed))
        label = (z > 0.03) & (z < 0.095) & (_rho(p) > 0.029)
        col = _put(col, label, rgb("#fbfbf5"))
        col = _put(col, label & (np.abs(z - 0.085) < 0.004), 0.6 * liquid)
        col = _put(col, label & (z < 0.075) & (z > 0.04) & glyphs(a * 0.031, z, (0.0035, 0.005), seed), rgb("#333333"))
        col = _put(col, z > 0.166, rgb("#f2f2ee"))
        return _put(col, (x < -0.046) & (z > 0.19), rgb("#222222"))

    return _solid("spray_bottle", sdf, (-0.048, -0.032, -0.0005), (0.032, 0.032, 0.212), 0.0014, colour, 0.4)


@recipe
def toothpaste(seed: int) -> ObjectAsset:
    """16 cm toothpaste tube along x: round at the cap (-x), flattened and crimped at +x."""
    band = _pick(seed, "#d62828", "#1f5fbf", "#2a9d8f")

    def sdf(p):
        x, y, z = p.T
        t = np.clip((x + 0.068) / 0.142, 0, 1)
        a, b = 0.0165 + 0.009 * t, 0.0158 * (1 - t) ** 0.6 + 0.0016
        tube = np.hypot(np.maximum(np.abs(y) - np.maximum(a - b, 0), 0), z) - b  # stadium cross-section
        tube = np.maximum(tube, np.abs(x - 0.003) - 0.071)
        cap = cylinder(p, (-0.077, 0, 0), 0.0095, 0.0095, axis=0, rounding=0.0012)
        return union(0.005, tube, cap)

    def colour(p):
        x, y, z = p.T
        col = _mottle(p, "#f7f7f4", "#e9e9e4", 50, seed, 2)
        col = _put(col, np.abs(x + 0.02 - 0.006 * np.sin(y * 150)) < 0.012, band)
        text = (z > 0) & (x > 0.0) & (x < 0.055) & (np.abs(y) < 0.012) & glyphs(x, y, (0.004, 0.005), seed)
        col = _put(col, text, 0.6 * band)
        col = _put(col, (x > 0.064) & (np.sin(x * 2 * np.pi / 0.0015) > 0), rgb("#b9b9b4"))
        return _put(col, x < -0.0675, rgb("#f2f2f2") if seed % 2 else band)

    return _solid("toothpaste", sdf, (-0.087, -0.026, -0.017), (0.075, 0.026, 0.017), 0.0009, colour, 0.35)


@recipe
def eraser(seed: int) -> ObjectAsset:
    """5 cm rubber eraser with a printed card sleeve."""

    def sdf(p):
        rubber = round_box(p, (0, 0, 0), (0.025, 0.011, 0.0062), 0.0015)
        sleeve = round_box(p, (0.006, 0, 0), (0.015, 0.0114, 0.0066), 0.0007)
        return np.minimum(rubber, sleeve)

    def colour(p):
        x, y, z = p.T
        col = _mottle(p, "#f4d9d4", "#ecc9c2", 200, seed, 2)
        sleeve = np.abs(x - 0.006) < 0.0149
        col = _put(col, sleeve, rgb("#2d6cc0"))
        col = _put(col, sleeve & (np.abs(x - 0.016) < 0.0015), rgb("#f5f5f5"))
        return _put(col, sleeve & (x < 0.012) & glyphs(x, y + z, (0.0022, 0.003), seed), rgb("#f5f5f5"))

    return _solid("eraser", sdf, (-0.025, -0.0115, -0.0067), (0.025, 0.0115, 0.0067), 0.00038, colour, 0.1)


_PIPS = {1: [(0, 0)], 2: [(-1, -1), (1, 1)], 3: [(-1, -1), (0, 0), (1, 1)], 4: [(-1, -1), (-1, 1), (1, -1), (1, 1)],
         5: [(-1, -1), (-1, 1), (0, 0), (1, -1), (1, 1)], 6: [(-1, -1), (-1, 0), (-1, 1), (1, -1), (1, 0), (1, 1)]}


@recipe
def dice(seed: int) -> ObjectAsset:
    """18 mm rounded die with sunk pips (opposite faces sum to 7; the 1 is red)."""
    half, step = 0.009, 0.0045
    faces = {1: (2, 1), 6: (2, -1), 2: (1, -1), 5: (1, 1), 3: (0, 1), 4: (0, -1)}  # value -> (axis, sign)
    centres, values = [], []
    for value, (axis, sign) in faces.items():
        u, v = [k for k in range(3) if k != axis]
        for a, b in _PIPS[value]:
            c = np.zeros(3)
            c[axis], c[u], c[v] = sign * (half + 0.0006), a * step, b * step
            centres.append(c)
            values.append(value)
    centres, values = np.array(centres), np.array(values)
    tree = cKDTree(centres)

    def sdf(p):
        dist, _ = tree.query(p)
        return subtract(round_box(p, (0, 0, 0), (half,) * 3, 0.0018), dist - 0.0016, 0.0003)

    def colour(p):
        dist, i = tree.query(p)
        col = _mottle(p, "#f8f6f0", "#ece8dc", 300, seed, 2)
        col = _put(col, dist < 0.0017, rgb("#151515"))
        return _put(col, (dist < 0.0017) & (values[i] == 1), rgb("#c81d25"))

    return _solid("dice", sdf, (-half,) * 3, (half,) * 3, 0.00027, colour, 0.4)


@recipe
def teddy(seed: int) -> ObjectAsset:
    """11 cm sitting teddy bear: furry brown, light muzzle and paw pads, red ribbon."""

    def sdf(p):
        sym = _mirror(p)
        parts = [
            ellipsoid(p, (0, 0.004, 0.035), (0.026, 0.022, 0.032)),  # body
            ellipsoid(p, (0, 0, 0.083), (0.023, 0.021, 0.021)),  # head
            ellipsoid(p, (0, -0.019, 0.077), (0.01, 0.008, 0.007)),  # muzzle
            ellipsoid(sym, (0.017, 0.002, 0.101), (0.0075, 0.0045, 0.0075)),  # ears
            round_cone(sym, (0.022, -0.002, 0.055), (0.03, -0.013, 0.03), 0.009, 0.0085),  # arms
            round_cone(sym, (0.014, -0.006, 0.013), (0.018, -0.03, 0.01), 0.0112, 0.0098),  # legs
        ]
        return np.maximum(union(0.005, *parts), 0.002 - p[:, 2]) + 0.0005 * fbm(p, 450, 2, seed)

    def colour(p):
        x, y, z = p.T
        col = _mottle(p, "#8b5a2b", "#6e4420", 300, seed)
        light = rgb("#d2b48c")
        col = _put(col, ellipsoid(p, (0, -0.019, 0.077), (0.0105, 0.0085, 0.0075)) < 0.0004, light)
        col = _put(col, (y < -0.035) & (z < 0.022), light)  # foot pads
        col = _put(col, (y < -0.001) & (z > 0.097) & (np.abs(x) > 0.012), rgb("#c49a6c"))
        col = _put(col, np.abs(z - 0.062) < 0.003, rgb("#c0262d"))  # ribbon
        col = _put(col, _near(p, (0, -0.0262, 0.08), 0.0032), rgb("#1a1a1a"))
        eye = np.hypot(np.abs(x) - 0.008, z - 0.091) < 0.0022
        return _put(col, eye & (y < -0.015), rgb("#111111"))

    return _solid("teddy", sdf, (-0.04, -0.042, 0.0), (0.04, 0.023, 0.11), 0.001, colour, 0.03)


@recipe
def tennis_ball(seed: int) -> ObjectAsset:
    """67 mm fuzzy yellow-green tennis ball with the white curved seam."""
    t = np.linspace(0, 2 * np.pi, 720, endpoint=False)
    a, b = 0.75, 0.25
    seam = np.stack([a * np.cos(t) + b * np.cos(3 * t), a * np.sin(t) - b * np.sin(3 * t),
                     2 * np.sqrt(a * b) * np.sin(2 * t)], 1)  # the classic tennis-ball curve
    seam = cKDTree(0.0335 * seam / norm(seam)[:, None])

    def sdf(p):
        return sphere(p, (0, 0, 0), 0.0335) + 0.0002 * fbm(p, 600, 1, seed)

    def colour(p):
        dist, _ = seam.query(0.0335 * p / norm(p)[:, None])
        col = _mottle(p, "#d7e82f", "#bcd21c", 800, seed, 2)
        return _put(col, dist < 0.0012, rgb("#f4f4ec"))

    return _solid("tennis_ball", sdf, (-0.034,) * 3, (0.034,) * 3, 0.0009, colour, 0.02)


@recipe
def lego_brick(seed: int) -> ObjectAsset:
    """2x4 toy brick, 31.8 x 15.8 x 9.6 mm plus studs; hollow underneath with three tubes."""
    paint = _pick(seed, "#c91a09", "#0055bf", "#f2cd37", "#237841")
    studs = [(x, y) for x in (-0.012, -0.004, 0.004, 0.012) for y in (-0.004, 0.004)]

    def sdf(p):
        shell = subtract(round_box(p, (0, 0, 0.0048), (0.0159, 0.0079, 0.0048), 0.0003),
                         round_box(p, (0, 0, 0.0033), (0.0147, 0.0067, 0.0053), 0.0002))
        tubes = [np.maximum(cylinder(p, (x, 0, 0.0043), 0.00325, 0.0043), 0.0024 - norm(p[:, :2] - [x, 0]))
                 for x in (-0.008, 0.0, 0.008)]
        tops = [cylinder(p, (x, y, 0.0104), 0.0024, 0.001, rounding=0.0002) for x, y in studs]
        return np.min([shell, *tubes, *tops], axis=0)

    def colour(p):
        col = lerp(paint, 0.85 * paint, fbm(p, 300, 2, seed))
        logo = (p[:, 2] > 0.0112) & glyphs(p[:, 0], p[:, 1], (0.0007, 0.001), seed)  # embossed stud logos
        return _put(col, logo, 0.75 * paint)

    return _solid("lego_brick", sdf, (-0.016, -0.008, 0.0), (0.016, 0.008, 0.0114), 0.00035, colour, 0.5)


@recipe
def marker(seed: int) -> ObjectAsset:
    """14 cm marker pen along x: capped end (-x) with a clip, white barrel with a label."""
    ink = _pick(seed, "#1a1a1a", "#c0262d", "#1f4fa0", "#2a8a3e")
    x = np.linspace(-0.068, 0.068, 80)
    r = np.where(x < -0.025, 0.0098, 0.0088)
    r = r * np.sqrt(np.clip(1 - ((np.abs(x) - 0.062) / 0.006).clip(0) ** 2, 0.05, 1))  # rounded ends
    body = lathe(np.concatenate([[[0, -0.0685]], np.stack([r, x], 1), [[0, 0.0685]]]))

    def sdf(p):
        clip = round_box(p, (-0.045, 0, 0.0108), (0.018, 0.0025, 0.0013), 0.0009)
        return union(0.0025, body(p[:, [1, 2, 0]]), clip)

    def colour(p):
        x, y, z = p.T
        col = _mottle(p, "#f2f2f2", "#e2e2e2", 80, seed, 2)
        col = _put(col, (x < -0.0245) | (x > 0.061), ink)
        col = _put(col, np.abs(x - 0.045) < 0.004, ink)
        text = (y < -0.004) & (x > -0.015) & (x < 0.035) & glyphs(x, z, (0.0035, 0.006), seed)
        return _put(col, text, 0.8 * ink + 0.1)

    return _solid("marker", sdf, (-0.069, -0.0099, -0.0099), (0.069, 0.0099, 0.0125), 0.0006, colour, 0.35)


@recipe
def pear(seed: int) -> ObjectAsset:
    """10 cm pear: smooth union of a bulb and a neck, speckled green-yellow with a blush, stem."""

    def sdf(p):
        fruit = union(0.03, sphere(p, (0, 0, 0.034), 0.034), sphere(p, (0.004, 0, 0.077), 0.0195))
        return union(0.003, fruit, round_cone(p, (0.004, 0, 0.092), (0.009, 0, 0.114), 0.0022, 0.0015))

    def colour(p):
        x, z = p[:, 0], p[:, 2]
        col = _mottle(p, "#b7c43c", "#d8c94a", 40, seed)
        col = lerp(col, rgb("#c0522e"), 0.45 * smoothstep(0.0, -0.03, x) * smoothstep(0.01, 0.05, z))
        col = _put(col, fbm(p, 1200, 1, seed + 4) > 0.8, rgb("#7a5a2a"))
        col = _put(col, z < 0.0025, rgb("#4a3a22"))
        return _put(col, z > 0.095, rgb("#5a3d1e"))

    return _solid("pear", sdf, (-0.035, -0.035, 0.0), (0.035, 0.035, 0.116), 0.001, colour, 0.15)


@recipe
def stapler(seed: int) -> ObjectAsset:
    """13 cm desk stapler facing -x: black base, coloured top arm, hinge block at the back."""
    arm_colour = _pick(seed, "#b3202a", "#222222", "#1f4fa0")

    def sdf(p):
        base = round_box(p, (0, 0, 0.004), (0.065, 0.018, 0.004), 0.002)
        arm = round_box(rotate(p, (0.06, 0, 0.015), "y", -3), (0.002, 0, 0.021), (0.062, 0.016, 0.0075), 0.0045)
        hinge = round_box(p, (0.055, 0, 0.012), (0.011, 0.014, 0.009), 0.003)
        return union(0.0015, base, arm, hinge)

    def colour(p):
        x, y, z = p.T
        col = _mottle(p, "#242424", "#1a1a1a", 150, seed, 2)
        col = _put(col, z > 0.0155, arm_colour)
        col = _put(col, (z > 0.0155) & (np.abs(y) > 0.0145) & (x < 0.04), 0.8 * arm_colour)
        col = _put(col, (x < -0.045) & (z > 0.0075) & (z < 0.0095) & (np.abs(y) < 0.006), rgb("#c9ccd1"))
        return _put(col, (z > 0.0095) & (z < 0.0135) & (x < 0.04), rgb("#a8acb1"))

    return _solid("stapler", sdf, (-0.066, -0.019, 0.0), (0.067, 0.019, 0.0315), 0.00095, colour, 0.4)


@recipe
def cup(seed: int) -> ObjectAsset:
    """9 cm tapered party cup (3 mm wall) with a rolled rim, recessed base and a printed pattern."""
    ink = _pick(seed, "#1f7a8c", "#d1495b", "#3d405b")

    def r_out(z):
        return 0.026 + 0.014 * z / 0.09

    wall = 0.003
    rim = [(0.039 + 0.0022 * np.cos(a), 0.0885 + 0.0022 * np.sin(a)) for a in np.linspace(-np.pi / 2, np.pi, 9)]
    profile = [(0.026, 0), *rim, (r_out(0.0077) - wall, 0.0077), (0, 0.0077), (0, 0.0057), (0.026 - wall, 0.0057),
               (0.026 - wall, 0)]
    body = lathe(profile)

    def colour(p):
        z, a = p[:, 2], _az(p)
        inside = _rho(p) < r_out(z) - wall / 2
        stripes = np.sin(a * 12 + z * 160) > 0.35
        col = lerp(rgb("#f8f8f4"), ink, stripes & (z > 0.02) & (z < 0.075))
        logo = (np.abs(z - 0.012) < 0.003) & glyphs(a * 0.028, z, (0.0035, 0.006), seed)
        col = _put(col, logo, ink)
        return _put(col, inside | (z > 0.087), rgb("#f8f8f4"))

    return _solid("cup", body, (-0.0416, -0.0416, -0.0005), (0.0416, 0.0416, 0.0906), 0.0012, colour, 0.1)


@recipe
def sponge(seed: int) -> ObjectAsset:
    """9.5 x 6.5 x 3.5 cm kitchen sponge: porous yellow foam with a green scouring layer."""

    def sdf(p):
        foam = round_box(p, (0, 0, 0.0135), (0.0475, 0.0325, 0.0135), 0.003)
        pad = round_box(p, (0, 0, 0.0305), (0.0475, 0.0325, 0.0045), 0.0015)
        return np.minimum(foam, pad) + 0.0006 * fbm(p, 600, 2, seed)

    def colour(p):
        col = lerp(rgb("#f3d13f"), rgb("#a9851a"), _pores(p, 600, seed))
        pad = lerp(rgb("#2f8a3a"), rgb("#1d5e26"), fbm(p * [3, 3, 1], 500, 2, seed + 1))
        return _put(col, p[:, 2] > 0.027, pad)

    return _solid("sponge", sdf, (-0.0476, -0.0326, 0.0), (0.0476, 0.0326, 0.0351), 0.0009, colour, 0.02)
