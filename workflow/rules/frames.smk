# Video -> frames at the configured rate and resolution, for synthetic and real captures alike (shared by the trees).


rule extract_frames:
    input:
        unpack(capture_inputs),
    output:
        report(directory("results/{obj}/frames"), patterns=["preview.jpg"], category="Frames", subcategory="{obj}"),
    params:
        frames=params_of("frames"),
    log:
        "logs/results/extract_frames/{obj}.log",
    threads: 1
    script:
        "../scripts/extract_frames.py"
