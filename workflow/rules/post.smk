# Object mesh: cut the object out of the hand+object mesh by its per-vertex semantics, then fill the holes the
# hand leaves by screened Poisson reconstruction.


rule split_mesh:
    input:
        "results/{obj}/neus/{variant}/mesh.ply",
    output:
        mesh="results/{obj}/neus/{variant}/object.ply",
        preview=report("results/{obj}/neus/{variant}/object.jpg", category="Object mesh", subcategory="{obj}"),
    params:
        post=params_of("post"),
    log:
        "logs/split_mesh/{obj}_{variant}.log",
    threads: 1
    script:
        "../scripts/split_mesh.py"


rule fill_mesh:
    input:
        "results/{obj}/neus/{variant}/object.ply",
    output:
        mesh="results/{obj}/neus/{variant}/object_filled.ply",
        preview=report("results/{obj}/neus/{variant}/object_filled.jpg", category="Object mesh", subcategory="{obj}"),
    params:
        post=params_of("post"),
    log:
        "logs/fill_mesh/{obj}_{variant}.log",
    threads: 1
    script:
        "../scripts/fill_mesh.py"
