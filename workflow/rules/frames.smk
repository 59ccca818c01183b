# Video -> frames at the configured rate and resolution, for synthetic and real captures alike (shared by the trees). Without a
# background photo the background is estimated from the video (bg.png, bg_unknown.png, bg_estimate.jpg); a moving camera or a
# truncated video stops the job (hhor.frames; frames.allow_moving_camera, frames.min_decoded_fraction).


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
