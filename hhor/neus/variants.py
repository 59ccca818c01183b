"""The NeuS variants of the paper's ablation: what each adds to NeuS.

``vanilla`` NeuS on the given cameras; ``camera`` + per-frame pose refinement (BARF annealing); ``deformation`` +
deformation (``neus.deformation_model``); ``deformation_field`` the same with the paper's per-point SE(3) field
whatever the config says; ``ours`` + both and semantics-guided ray sampling. The semantic head is trained in every
variant (the mesh split needs it); only ``ours`` guides the ray sampling with it.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Variant:
    """What a variant adds to NeuS; ``deformation_model`` (``field`` or ``object_rigid``) overrides the config's
    ``neus.deformation_model`` (None: the config's)."""

    pose_refinement: bool
    deformation: bool
    guided_sampling: bool
    deformation_model: str | None = None


VARIANTS = {
    "vanilla": Variant(False, False, False),
    "camera": Variant(True, False, False),
    "deformation": Variant(True, True, False),
    # the deformation variant with the paper's per-point SE(3) field whatever neus.deformation_model says, so the
    # ablation can show the field beside the default gated rigid object motion
    "deformation_field": Variant(True, True, False, deformation_model="field"),
    "ours": Variant(True, True, True),
}
