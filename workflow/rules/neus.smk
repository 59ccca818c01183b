# neus stage rules (see workflow/rules/common.smk for SHEET, OBJECTS, capture_dir, ...).

NEUS_VARIANTS = ["vanilla", "camera", "deformation", "ours"]


wildcard_constraints:
    variant="|".join(NEUS_VARIANTS),


def neus_cameras(wildcards):
    """Camera directory of an object: GT (synthetic captures) or the tracking stage's output."""
    if object_config(wildcards.obj, "neus")["cameras"] == "tracked":
        return f"results/{wildcards.obj}/hand"
    return f"results/{wildcards.obj}/neus/cameras_gt"


def neus_semantics(wildcards):
    if object_config(wildcards.obj, "neus")["semantics"] == "masks":
        return f"results/{wildcards.obj}/masks"
    return f"{capture_dir(wildcards.obj)}/gt/semantic.npz"


rule groundtruth_cameras:
    input:
        frames="results/{obj}/frames",
        gt=lambda wc: f"{capture_dir(wc.obj)}/gt/capture.npz",
    output:
        directory("results/{obj}/neus/cameras_gt"),
    params:
        capture_dir=lambda wc: capture_dir(wc.obj),
    log:
        "logs/groundtruth_cameras/{obj}.log",
    script:
        "../scripts/groundtruth_cameras.py"


rule train_neus:
    input:
        frames="results/{obj}/frames",
        cameras=neus_cameras,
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
    output:
        "results/{obj}/neus/{variant}/mesh.ply",
    params:
        neus=params_of("neus"),
    log:
        "logs/extract_mesh/{obj}_{variant}.log",
    threads: 2
    script:
        "../scripts/extract_mesh.py"
