# Semantic maps per frame (0 background, 1 hand, 2 object, 3 forearm): background differencing, hand prior, forearm cut.
# Each result tree has its own ({tree}/<id>/masks); scored against ground truth by score_masks (evaluate.smk).


def masks_inputs(wildcards):
    """Frames, plus the hand fit (masks.source estimated) or a synthetic capture's GT maps (masks.source
    groundtruth, which only the oracle tree may ask for)."""
    inputs = {"frames": f"results/{wildcards.obj}/frames"}
    if object_config(wildcards.obj, "masks", wildcards.tree)["source"] == "estimated":
        inputs["fit"] = f"results/{wildcards.obj}/hand/fit.npz"
    else:
        require_synthetic(wildcards.obj, "masks.source: groundtruth")
        inputs["semantic"] = f"{capture_dir(wildcards.obj)}/gt/semantic.npz"
    return inputs


rule make_masks:
    input:
        unpack(masks_inputs),
    output:
        labels=directory("{tree}/{obj}/masks/labels"),
        info="{tree}/{obj}/masks/masks.json",
        overlay=report("{tree}/{obj}/masks/overlay.jpg", category="Masks", subcategory="{obj}"),
    params:
        masks=params_of("masks"),
        hand=params_of("hand"),
    log:
        "logs/{tree}/make_masks/{obj}.log",
    benchmark:
        "benchmarks/{tree}/make_masks/{obj}.tsv"
    threads: 1
    script:
        "../scripts/make_masks.py"
