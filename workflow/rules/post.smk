# Object mesh: cut the object out of the hand+object mesh by its per-vertex semantics, then fill the holes the
# hand leaves (faired patches, or screened Poisson).


rule split_mesh:
    input:
        "{tree}/{obj}/neus/{variant}/mesh.ply",
    output:
        mesh="{tree}/{obj}/neus/{variant}/object.ply",
        preview=report("{tree}/{obj}/neus/{variant}/object.jpg", category="Object mesh", subcategory="{obj}"),
    params:
        post=params_of("post"),
    log:
        "logs/{tree}/split_mesh/{obj}_{variant}.log",
    threads: 1
    script:
        "../scripts/split_mesh.py"


rule fill_mesh:
    input:
        "{tree}/{obj}/neus/{variant}/object.ply",
    output:
        mesh="{tree}/{obj}/neus/{variant}/object_filled.ply",
        preview=report("{tree}/{obj}/neus/{variant}/object_filled.jpg", category="Object mesh", subcategory="{obj}"),
    params:
        post=params_of("post"),
    log:
        "logs/{tree}/fill_mesh/{obj}_{variant}.log",
    threads: 1
    script:
        "../scripts/fill_mesh.py"
