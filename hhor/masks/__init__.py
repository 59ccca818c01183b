"""Per-frame semantic maps (0 background, 1 hand, 2 object, 3 forearm) from the frames, the background photo and the hand fit.

Modules: :mod:`~hhor.masks.foreground` (background differencing), :mod:`~hhor.masks.rasterize` (hand-mesh
coverage), :mod:`~hhor.masks.wrist` (wrist plane, forearm region), :mod:`~hhor.masks.colour` (per-video hand
colour model), :mod:`~hhor.masks.semantic` (the maps), :mod:`~hhor.masks.io` (the ``make_masks`` stage).
"""
