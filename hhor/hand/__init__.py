"""Hand models and hand observations.

- :mod:`hhor.hand.model`: MANO-layout model data, ``.pkl`` input/output, the torch layer :class:`HandLayer`.
- :mod:`hhor.hand.template`: the project's open hand (the default model, no MANO licence needed).
- :mod:`hhor.hand.keypoints`: 2D hand keypoints detected in video frames.
- :mod:`hhor.hand.fit`: whole-sequence hand fit -> one camera per frame (rule ``fit_hand``).
- :mod:`hhor.hand.export`: the files of rule ``fit_hand`` (cameras, NeuS ``cameras_sphere.npz``, picture).

Submodules are imported explicitly (``from hhor.hand.model import HandLayer``) so that importing one does not
pull in the heavier dependencies of the others.
"""
