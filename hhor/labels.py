"""The labels of the semantic maps and meshes, one set for the whole pipeline.

The synthetic captures' GT maps (``gt/semantic.npz``), ``make_masks``' label PNGs, the NeuS semantic head's classes
(``[:3]``) and the extracted meshes' vertex labels all use these values. The forearm is a label of the maps only:
the NeuS head has three classes and takes the forearm's pixels as background or leaves them out (``neus.forearm``);
the mask IoUs count it as background (:mod:`hhor.eval.masks`).
"""

BACKGROUND, HAND, OBJECT, FOREARM = 0, 1, 2, 3
