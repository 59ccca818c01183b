# neus stage rules (see workflow/rules/common.smk for SHEET, OBJECTS, capture_dir, ...).

NEUS_VARIANTS = ["vanilla", "camera", "deformation", "ours"]


wildcard_constraints:
    variant="|".join(NEUS_VARIANTS),


def _needs_synthetic(obj, key, value, alternative):
    if obj not in SYNTHETIC:
        raise ValueError(f"object {obj!r} is a real capture ({capture_dir(obj)}) without ground truth: neus.{key}: {value} "
                         f"needs a synthetic capture; use neus.{key}: {alternative} (config, a profile such as "
                         f"config/profiles/tracked.yaml, or the sheet's overrides column)")


def neus_cameras(wildcards):
    """Cameras of an object (cameras.npz + cameras_sphere.npz): GT (synthetic captures) or the tracking stage's."""
    if object_config(wildcards.obj, "neus")["cameras"] == "tracked":
        root = f"results/{wildcards.obj}/hand"
    else:
        _needs_synthetic(wildcards.obj, "cameras", "groundtruth", "tracked")
        root = f"results/{wildcards.obj}/neus/cameras_gt"
    return {"cameras": f"{root}/cameras.npz", "cameras_sphere": f"{root}/cameras_sphere.npz"}


def neus_semantics(wildcards):
    """Semantic maps of an object: the masks stage's output or the rendered GT labels (synthetic captures)."""
    if object_config(wildcards.obj, "neus")["semantics"] == "masks":
        return f"results/{wildcards.obj}/masks/labels"
    _needs_synthetic(wildcards.obj, "semantics", "groundtruth", "masks")
    return f"{capture_dir(wildcards.obj)}/gt/semantic.npz"


rule groundtruth_cameras:
    input:
        frames="results/{obj}/frames",
        gt=lambda wc: f"{capture_dir(wc.obj)}/gt/capture.npz",
    output:
        cameras="results/{obj}/neus/cameras_gt/cameras.npz",
        cameras_sphere="results/{obj}/neus/cameras_gt/cameras_sphere.npz",
    params:
        capture_dir=lambda wc: capture_dir(wc.obj),
    log:
        "logs/groundtruth_cameras/{obj}.log",
    script:
        "../scripts/groundtruth_cameras.py"


rule train_neus:
    input:
        unpack(neus_cameras),
        frames="results/{obj}/frames",
        semantics=neus_semantics,
    output:
        checkpoint="results/{obj}/neus/{variant}/checkpoint.pt",
        cameras="results/{obj}/neus/{variant}/cameras.npz",
        metrics="results/{obj}/neus/{variant}/metrics.json",
        holdout=report("results/{obj}/neus/{variant}/holdout.jpg", category="NeuS", subcategory="{obj}"),
    params:
        neus=params_of("neus"),
    log:
        "logs/train_neus/{obj}_{variant}.log",
    benchmark:
        "benchmarks/train_neus/{obj}_{variant}.tsv"
    threads: 2
    resources:
        gpu=1,
    script:
        "../scripts/train_neus.py"


rule extract_mesh:
    input:
        checkpoint="results/{obj}/neus/{variant}/checkpoint.pt",
        cameras="results/{obj}/neus/{variant}/cameras.npz",
        frames="results/{obj}/frames",
        semantics=neus_semantics,
    output:
        "results/{obj}/neus/{variant}/mesh.ply",
    params:
        neus=params_of("neus"),
    log:
        "logs/extract_mesh/{obj}_{variant}.log",
    threads: 2
    script:
        "../scripts/extract_mesh.py"
