# Scores of each object mesh against its ground truth, and the paper's tables (pandas) over the objects with GT.
from hhor.video import find_gt_mesh

# Objects of the tables: the sheet's rows with a GT mesh (has_gt), restricted by dataset.only.
TABLE_OBJECTS = [o for o in OBJECTS if SHEET.loc[o, "has_gt"]]
# Synthetic captures know their true cameras, so their tracking can be scored.
TRACKING_OBJECTS = [o for o in TABLE_OBJECTS if o in SYNTHETIC]
TABLE_VARIANTS = {"table1": ["vanilla", "ours"], "ablation": NEUS_VARIANTS}


wildcard_constraints:
    table="table1|ablation|hand_tracking",


def evaluate_inputs(wildcards):
    """The filled object mesh, NeuS's held-out metrics and, where there is one, the GT mesh."""
    run = f"results/{wildcards.obj}/neus/{wildcards.variant}"
    inputs = {"mesh": f"{run}/object_filled.ply", "neus_metrics": f"{run}/metrics.json"}
    if wildcards.obj in SYNTHETIC:
        inputs["gt_mesh"] = f"{capture_dir(wildcards.obj)}/gt_mesh.ply"
    else:
        gt_mesh = find_gt_mesh(capture_dir(wildcards.obj))
        if gt_mesh is not None:
            inputs["gt_mesh"] = str(gt_mesh)
        elif SHEET.loc[wildcards.obj, "has_gt"]:
            raise ValueError(f"object {wildcards.obj!r} has has_gt true but {capture_dir(wildcards.obj)} holds no gt_mesh.(ply|obj|glb)")
    return inputs


rule evaluate:
    input:
        unpack(evaluate_inputs),
    output:
        metrics="results/{obj}/eval/{variant}.json",
        preview=report("results/{obj}/eval/{variant}.jpg", category="Evaluation", subcategory="{obj}"),
    params:
        evaluate=params_of("evaluate"),
        # GT meshes of synthetic captures are in the hand-canonical frame: they are also scored without ICP.
        canonical=lambda wc: wc.obj in SYNTHETIC,
    log:
        "logs/evaluate/{obj}_{variant}.log",
    threads: 1
    script:
        "../scripts/evaluate.py"


def table_inputs(wildcards):
    if wildcards.table == "hand_tracking":
        return {
            "shared": expand("results/{obj}/hand/metrics.json", obj=TRACKING_OBJECTS),
            "per_frame": expand("results/{obj}/hand/per_frame/metrics.json", obj=TRACKING_OBJECTS),
        }
    return {"evaluations": expand("results/{obj}/eval/{variant}.json", obj=TABLE_OBJECTS, variant=TABLE_VARIANTS[wildcards.table])}


rule collect_tables:
    input:
        unpack(table_inputs),
    output:
        report("results/{table}.csv", category="Tables", caption="../report/tables.rst"),
    params:
        objects=lambda wc: TRACKING_OBJECTS if wc.table == "hand_tracking" else TABLE_OBJECTS,
        variants=lambda wc: TABLE_VARIANTS.get(wc.table, []),
        sheet=SHEET[["name", "subset"]].to_dict("index"),
        # what NeuS was trained on, per object: written into table1 next to the scores
        sources=lambda wc: {o: {k: object_config(o, "neus")[k] for k in ("cameras", "semantics")} for o in TABLE_OBJECTS},
    log:
        "logs/collect_tables/{table}.log",
    threads: 1
    script:
        "../scripts/collect_tables.py"
