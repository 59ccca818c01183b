# Semantic maps per frame (0 background, 1 hand, 2 object, 3 forearm): background differencing, hand prior, forearm cut.


def masks_inputs(wildcards):
    """Frames, plus the hand fit (masks.source estimated) and the GT labels of synthetic captures."""
    inputs = {"frames": f"results/{wildcards.obj}/frames"}
    if object_config(wildcards.obj, "masks")["source"] == "estimated":
        inputs["fit"] = f"results/{wildcards.obj}/hand/fit.npz"
    if is_synthetic(SHEET.loc[wildcards.obj, "source"]):
        inputs["semantic"] = f"{capture_dir(wildcards.obj)}/gt/semantic.npz"
    return inputs


rule make_masks:
    input:
        unpack(masks_inputs),
    output:
        labels=directory("results/{obj}/masks/labels"),
        info="results/{obj}/masks/masks.json",
        overlay=report("results/{obj}/masks/overlay.jpg", category="Masks", subcategory="{obj}"),
    params:
        capture_dir=lambda wc: capture_dir(wc.obj),
        masks=params_of("masks"),
        hand=params_of("hand"),
    log:
        "logs/make_masks/{obj}.log",
    benchmark:
        "benchmarks/make_masks/{obj}.tsv"
    threads: 1
    script:
        "../scripts/make_masks.py"
