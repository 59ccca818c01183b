# Video -> frames at the configured rate and resolution, for synthetic and real captures alike.


rule extract_frames:
    input:
        unpack(capture_inputs),
    output:
        report(directory("results/{obj}/frames"), patterns=["preview.jpg"], category="Frames", subcategory="{obj}"),
    params:
        capture_dir=lambda wc: capture_dir(wc.obj),
        frames=params_of("frames"),
    log:
        "logs/extract_frames/{obj}.log",
    threads: 1
    script:
        "../scripts/extract_frames.py"
