# Hand tracking: 2D keypoints per frame, then a whole-sequence hand fit that gives one calibrated camera per frame.
# Shared by the result trees (results/<id>/hand); scored against ground truth by score_tracking (evaluate.smk).


rule detect_keypoints:
    input:
        frames="results/{obj}/frames",
    output:
        keypoints="results/{obj}/hand/keypoints.npz",
        overlay=report("results/{obj}/hand/keypoints.jpg", category="Hand tracking", subcategory="{obj}"),
    params:
        keypoints=params_of("keypoints"),
        hand=params_of("hand"),
    log:
        "logs/results/detect_keypoints/{obj}.log",
    threads: 1
    script:
        "../scripts/detect_keypoints.py"


rule fit_hand:
    input:
        frames="results/{obj}/frames",
        keypoints="results/{obj}/hand/keypoints.npz",
    output:
        fit="results/{obj}/hand/fit.npz",
        cameras="results/{obj}/hand/cameras.npz",
        cameras_sphere="results/{obj}/hand/cameras_sphere.npz",
        metrics="results/{obj}/hand/metrics.json",
        picture=report("results/{obj}/hand/fit.jpg", category="Hand tracking", subcategory="{obj}"),
    params:
        fit=params_of("fit"),
        keypoints=params_of("keypoints"),
        hand=params_of("hand"),
        masks=params_of("masks"),
    log:
        "logs/results/fit_hand/{obj}.log",
    benchmark:
        "benchmarks/results/fit_hand/{obj}.tsv"
    threads: 2
    script:
        "../scripts/fit_hand.py"


use rule fit_hand as fit_hand_per_frame with:
    output:
        fit="results/{obj}/hand/per_frame/fit.npz",
        cameras="results/{obj}/hand/per_frame/cameras.npz",
        cameras_sphere="results/{obj}/hand/per_frame/cameras_sphere.npz",
        metrics="results/{obj}/hand/per_frame/metrics.json",
        picture=report("results/{obj}/hand/per_frame/fit.jpg", category="Hand tracking", subcategory="{obj}"),
    params:
        fit=lambda wc: {**object_config(wc.obj, "fit"), "share_hand_params": False},
        keypoints=params_of("keypoints"),
        hand=params_of("hand"),
        masks=params_of("masks"),
    log:
        "logs/results/fit_hand_per_frame/{obj}.log",
    benchmark:
        "benchmarks/results/fit_hand_per_frame/{obj}.tsv"
