# Scoring: the only rules that read ground truth (a synthetic capture's gt/ and gt_mesh.ply, a real capture's
# gt_mesh.*): each object mesh, the hand tracking and the maps against the truth, and the paper's tables (pandas).
from hhor.video import find_gt_mesh

# Objects of the tables: the sheet's rows with a GT mesh (has_gt), restricted by dataset.only.
TABLE_OBJECTS = [o for o in OBJECTS if SHEET.loc[o, "has_gt"]]
# Synthetic captures know their true cameras and maps, so their tracking and masks can be scored.
TRACKING_OBJECTS = [o for o in TABLE_OBJECTS if o in SYNTHETIC]
TABLE_VARIANTS = {"table1": ["vanilla", "ours"], "ablation": [*NEUS_VARIANTS, *MESH_VARIANTS]}


wildcard_constraints:
    table="table1|ablation|hand_tracking|captures",


def gt_mesh_of(obj):
    """The GT mesh of an object: a synthetic capture's gt_mesh.ply, or a real capture's gt_mesh.* (None: none)."""
    if obj in SYNTHETIC:
        return f"{capture_dir(obj)}/gt_mesh.ply"
    gt_mesh = find_gt_mesh(capture_dir(obj))
    if gt_mesh is None and SHEET.loc[obj, "has_gt"]:
        raise ValueError(f"object {obj!r} has has_gt true but {capture_dir(obj)} holds no gt_mesh.(ply|obj|glb)")
    return None if gt_mesh is None else str(gt_mesh)


def evaluate_inputs(wildcards):
    """The filled object mesh, NeuS's held-out metrics and, where there is one, the GT mesh."""
    run = f"{wildcards.tree}/{wildcards.obj}/neus/{wildcards.variant}"
    inputs = {"mesh": f"{run}/object_filled.ply", "neus_metrics": f"{trained(wildcards)}/metrics.json"}
    gt_mesh = gt_mesh_of(wildcards.obj)
    if gt_mesh is not None:
        inputs["gt_mesh"] = gt_mesh
    return inputs


rule evaluate:
    input:
        unpack(evaluate_inputs),
    output:
        metrics="{tree}/{obj}/eval/{variant}.json",
        preview=report("{tree}/{obj}/eval/{variant}.jpg", category="Evaluation", subcategory="{obj}"),
    params:
        evaluate=params_of("evaluate"),
        # GT meshes of synthetic captures are in the hand-canonical frame: they are also scored without ICP.
        canonical=lambda wc: wc.obj in SYNTHETIC,
    log:
        "logs/{tree}/evaluate/{obj}_{variant}.log",
    threads: 1
    script:
        "../scripts/evaluate.py"


rule score_tracking:
    input:
        fit="results/{obj}/hand/fit.npz",
        metrics="results/{obj}/hand/metrics.json",
        frames="results/{obj}/frames",
        gt=lambda wc: f"{capture_dir(wc.obj)}/gt/capture.npz",
        gt_mesh=lambda wc: f"{capture_dir(wc.obj)}/gt_mesh.ply",
    output:
        "results/{obj}/eval/tracking.json",
    log:
        "logs/results/score_tracking/{obj}.log",
    threads: 1
    script:
        "../scripts/score_tracking.py"


use rule score_tracking as score_tracking_per_frame with:
    input:
        fit="results/{obj}/hand/per_frame/fit.npz",
        metrics="results/{obj}/hand/per_frame/metrics.json",
        frames="results/{obj}/frames",
        gt=lambda wc: f"{capture_dir(wc.obj)}/gt/capture.npz",
        gt_mesh=lambda wc: f"{capture_dir(wc.obj)}/gt_mesh.ply",
    output:
        "results/{obj}/eval/tracking_per_frame.json",
    log:
        "logs/results/score_tracking_per_frame/{obj}.log",


def score_masks_inputs(wildcards):
    inputs = {"masks": f"{wildcards.tree}/{wildcards.obj}/masks/labels", "frames": f"results/{wildcards.obj}/frames",
              "gt": f"{capture_dir(wildcards.obj)}/gt/semantic.npz"}
    if object_config(wildcards.obj, "masks", wildcards.tree)["source"] == "estimated":
        inputs["fit"] = f"results/{wildcards.obj}/hand/fit.npz"
    return inputs


rule score_masks:
    input:
        unpack(score_masks_inputs),
    output:
        "{tree}/{obj}/eval/masks.json",
    log:
        "logs/{tree}/score_masks/{obj}.log",
    threads: 1
    script:
        "../scripts/score_masks.py"


def table_inputs(wildcards):
    if wildcards.table == "hand_tracking":
        if wildcards.tree != METHOD_TREE:
            raise ValueError("the hand tracking is shared by the result trees: its table is results/hand_tracking.csv")
        return {
            "shared": expand("results/{obj}/eval/tracking.json", obj=TRACKING_OBJECTS),
            "per_frame": expand("results/{obj}/eval/tracking_per_frame.json", obj=TRACKING_OBJECTS),
        }
    if wildcards.table == "captures":  # every object, real ones too: figures that need no ground truth
        run = "{tree}/{obj}/neus/ours"
        return {"hand": expand("results/{obj}/hand/metrics.json", obj=OBJECTS),
                "frames": expand("results/{obj}/frames", obj=OBJECTS),
                "neus": expand(f"{run}/metrics.json", tree=wildcards.tree, obj=OBJECTS),
                "meshes": expand(f"{run}/object_filled.ply", tree=wildcards.tree, obj=OBJECTS)}
    return {"evaluations": expand("{tree}/{obj}/eval/{variant}.json", tree=wildcards.tree, obj=TABLE_OBJECTS,
                                  variant=TABLE_VARIANTS[wildcards.table])}


rule collect_tables:
    input:
        unpack(table_inputs),
    output:
        report("{tree}/{table}.csv", category="Tables", caption="../report/tables.rst"),
    params:
        objects=lambda wc: {"hand_tracking": TRACKING_OBJECTS, "captures": OBJECTS}.get(wc.table, TABLE_OBJECTS),
        variants=lambda wc: TABLE_VARIANTS.get(wc.table, []),
        sheet=SHEET[["name", "subset"]].to_dict("index"),
        # what NeuS was trained on, per object: written into table1 next to the scores
        sources=lambda wc: {o: {k: object_config(o, "neus", wc.tree)[k] for k in ("cameras", "semantics")} for o in TABLE_OBJECTS}
        if wc.table == "table1" else {},
    log:
        "logs/{tree}/collect_tables/{table}.log",
    threads: 1
    script:
        "../scripts/collect_tables.py"
