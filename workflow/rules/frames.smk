# Video -> frames at the configured rate and resolution, for synthetic and real captures alike.


rule extract_frames:
    input:
        unpack(capture_inputs),
    output:
        directory("results/{obj}/frames"),
    params:
        capture_dir=lambda wc: capture_dir(wc.obj),
        frames=params_of("frames"),
    log:
        "logs/extract_frames/{obj}.log",
    threads: 1
    script:
        "../scripts/extract_frames.py"
