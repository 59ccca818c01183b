# Synthetic HOD captures: a rendered video of a hand turning an object, the background photo and full GT.


rule synthesize_capture:
    output:
        video=f"{SYNTHETIC_ROOT}/{{syn}}/video.mp4",
        bg=f"{SYNTHETIC_ROOT}/{{syn}}/bg.png",
        gt_mesh=f"{SYNTHETIC_ROOT}/{{syn}}/gt_mesh.ply",
        gt=f"{SYNTHETIC_ROOT}/{{syn}}/gt/capture.npz",
        semantic=f"{SYNTHETIC_ROOT}/{{syn}}/gt/semantic.npz",
        sheet=report(
            f"{SYNTHETIC_ROOT}/{{syn}}/gt/contact_sheet.jpg",
            category="Capture",
            subcategory="{syn}",
            caption="../report/contact_sheet.rst",
        ),
    params:
        source=lambda wc: SHEET.loc[wc.syn, "source"],
        synthesize=params_of("synthesize"),
        hand=params_of("hand"),
    log:
        "logs/synthesize_capture/{syn}.log",
    benchmark:
        "benchmarks/synthesize_capture/{syn}.tsv"
    threads: 1
    script:
        "../scripts/synthesize_capture.py"
