"""Dense reconstruction: NeuS (SDF + colour + semantics) with pose refinement, a deformation field and
semantics-guided ray sampling. Fields / samplers / renderer / losses are separate modules; the trainer ties them, with its variants,
schedules, checkpoints and outputs in modules of their own.
"""
