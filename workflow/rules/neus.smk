# neus stage rules, per result tree (see workflow/rules/common.smk for SHEET, TREES, capture_dir, ...).

NEUS_VARIANTS = ["vanilla", "camera", "deformation", "deformation_field", "ours"]  # trained (hhor.neus.trainer)
# Meshes of a trained variant with other settings: ours_head is ours' model with the paper's vertex labels, the
# semantic head's argmax (neus.mesh_labels: head), for the ablation beside the default (labels from the views).
MESH_VARIANTS = {"ours_head": ("ours", {"mesh_labels": "head"})}


wildcard_constraints:
    variant="|".join([*NEUS_VARIANTS, *MESH_VARIANTS]),


def trained(wildcards):
    """The run directory of the training a variant's mesh comes from."""
    variant = MESH_VARIANTS.get(wildcards.variant, (wildcards.variant,))[0]
    return f"{wildcards.tree}/{wildcards.obj}/neus/{variant}"


def mesh_neus_params(wildcards):
    """The neus section a variant's mesh is extracted with."""
    return {**object_config(wildcards.obj, "neus", wildcards.tree), **MESH_VARIANTS.get(wildcards.variant, (None, {}))[1]}


def neus_cameras(wildcards):
    """Cameras of an object (cameras.npz + cameras_sphere.npz): the tracking stage's, or GT (oracle tree only)."""
    if object_config(wildcards.obj, "neus", wildcards.tree)["cameras"] == "tracked":
        root = f"results/{wildcards.obj}/hand"
    else:
        require_synthetic(wildcards.obj, "neus.cameras: groundtruth")
        root = f"{wildcards.tree}/{wildcards.obj}/neus/cameras_gt"
    return {"cameras": f"{root}/cameras.npz", "cameras_sphere": f"{root}/cameras_sphere.npz"}


def neus_semantics(wildcards):
    """Semantic maps of an object: the masks stage's output, or a synthetic capture's GT labels (oracle tree only)."""
    if object_config(wildcards.obj, "neus", wildcards.tree)["semantics"] == "masks":
        return f"{wildcards.tree}/{wildcards.obj}/masks/labels"
    require_synthetic(wildcards.obj, "neus.semantics: groundtruth")
    return f"{capture_dir(wildcards.obj)}/gt/semantic.npz"


rule groundtruth_cameras:
    input:
        frames="results/{obj}/frames",
        gt=lambda wc: f"{capture_dir(wc.obj)}/gt/capture.npz",
        fit="results/{obj}/hand/fit.npz",
    output:
        cameras="{tree}/{obj}/neus/cameras_gt/cameras.npz",
        cameras_sphere="{tree}/{obj}/neus/cameras_gt/cameras_sphere.npz",
    params:
        fit=params_of("fit"),
    log:
        "logs/{tree}/groundtruth_cameras/{obj}.log",
    script:
        "../scripts/groundtruth_cameras.py"


rule train_neus:
    input:
        unpack(neus_cameras),
        frames="results/{obj}/frames",
        semantics=neus_semantics,
    output:
        checkpoint="{tree}/{obj}/neus/{variant}/checkpoint.pt",
        cameras="{tree}/{obj}/neus/{variant}/cameras.npz",
        metrics="{tree}/{obj}/neus/{variant}/metrics.json",
        holdout=report("{tree}/{obj}/neus/{variant}/holdout.jpg", category="NeuS", subcategory="{obj}"),
    params:
        neus=params_of("neus"),
    log:
        "logs/{tree}/train_neus/{obj}_{variant}.log",
    benchmark:
        "benchmarks/{tree}/train_neus/{obj}_{variant}.tsv"
    threads: 1  # two one-thread trainings side by side finish about 1.6x as many as one two-thread training (docs)
    resources:
        gpu=1,
    script:
        "../scripts/train_neus.py"


rule extract_mesh:
    input:
        checkpoint=lambda wc: f"{trained(wc)}/checkpoint.pt",
        cameras=lambda wc: f"{trained(wc)}/cameras.npz",
        frames="results/{obj}/frames",
        semantics=neus_semantics,
    output:
        "{tree}/{obj}/neus/{variant}/mesh.ply",
    params:
        neus=mesh_neus_params,
    log:
        "logs/{tree}/extract_mesh/{obj}_{variant}.log",
    threads: 1
    script:
        "../scripts/extract_mesh.py"
