# neus stage rules (see workflow/rules/common.smk for SHEET, OBJECTS, capture_dir, ...).

NEUS_VARIANTS = ["vanilla", "camera", "deformation", "ours"]


wildcard_constraints:
    variant="|".join(NEUS_VARIANTS),


_REAL_CAPTURE_SETTINGS = {"cameras": ("groundtruth", "tracked"), "semantics": ("groundtruth", "masks")}


def _require_tracked_inputs(obj):
    """A real capture has no GT: stop with one error naming every neus setting that asks for it."""
    if obj in SYNTHETIC:
        return
    cfg = object_config(obj, "neus")
    bad = [(key, gt, alt) for key, (gt, alt) in _REAL_CAPTURE_SETTINGS.items() if cfg[key] == gt]
    if bad:
        wrong = ", ".join(f"neus.{key}: {gt}" for key, gt, _ in bad)
        fix = ", ".join(f"neus.{key}: {alt}" for key, _, alt in bad)
        raise ValueError(f"object {obj!r} is a real capture ({capture_dir(obj)}) without ground truth: {wrong} "
                         f"needs a synthetic capture; use {fix} (config, a profile such as "
                         f"config/profiles/tracked.yaml, or the sheet's overrides column)")


def neus_cameras(wildcards):
    """Cameras of an object (cameras.npz + cameras_sphere.npz): GT (synthetic captures) or the tracking stage's."""
    _require_tracked_inputs(wildcards.obj)
    if object_config(wildcards.obj, "neus")["cameras"] == "tracked":
        root = f"results/{wildcards.obj}/hand"
    else:
        root = f"results/{wildcards.obj}/neus/cameras_gt"
    return {"cameras": f"{root}/cameras.npz", "cameras_sphere": f"{root}/cameras_sphere.npz"}


def neus_semantics(wildcards):
    """Semantic maps of an object: the masks stage's output or the rendered GT labels (synthetic captures)."""
    _require_tracked_inputs(wildcards.obj)
    if object_config(wildcards.obj, "neus")["semantics"] == "masks":
        return f"results/{wildcards.obj}/masks/labels"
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
    threads: 1  # two one-thread vanilla trainings side by side: 5.1 min each; one two-thread alone: 4.0 min (README)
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
    threads: 1
    script:
        "../scripts/extract_mesh.py"
