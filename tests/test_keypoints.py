"""The MediaPipe keypoint stage: hand side from handedness votes, per-keypoint confidences, border keypoints,
the no-hand error, and MediaPipe's tracking mode end to end on a real frame."""

from pathlib import Path

import cv2
import numpy as np
import pytest

from hhor.config import HandConfig
from hhor.hand.keypoints import (
    CONTINUITY_SCORE, SINGLE_VIEW, Candidate, border_confidence, camera_side_probability, combine_candidates,
    combine_group, decide_side, detect_mediapipe, frame_ranges, keypoints_from_candidates, require_hand, select_hands,
)  # fmt: skip

ROOT = Path(__file__).resolve().parents[1]
REAL_FRAME = ROOT.parent / "shared" / "real" / "frames" / "hand4.png"
W, H = 640, 480


def _hand(centre=(320.0, 240.0), size=100.0, seed=0) -> np.ndarray:
    """(21, 2) px: a fixed random hand-like point set of about ``size`` px around ``centre``."""
    rng = np.random.default_rng(seed)
    return np.asarray(centre) + rng.uniform(-size / 2, size / 2, (21, 2))


def test_mediapipe_handedness_is_mirrored():
    assert camera_side_probability("Left", 0.9) == pytest.approx(0.9)  # "Left" in MediaPipe = a right hand here
    assert camera_side_probability("Right", 0.9) == pytest.approx(0.1)
    with pytest.raises(ValueError, match="'Left' or 'Right'"):
        camera_side_probability("left", 0.9)


def test_side_decision_from_votes():
    side, votes = decide_side(["Left"] * 5 + ["Right"] * 2)
    assert side == "right" and votes == {"right": 5, "left": 2}
    side, votes = decide_side(["Right"] * 3 + ["Left"], [0.9, 0.8, 0.7, 0.95])
    assert side == "left" and votes == {"right": 1, "left": 3}
    side, votes = decide_side(["Right", "Right", "Left"], [0.5, 0.5, 0.9])  # score 0.5: no opinion, abstains
    assert side == "right" and votes == {"right": 1, "left": 0}
    assert decide_side([]) == ("right", {"right": 0, "left": 0})
    with pytest.raises(ValueError, match="2 labels but 1 scores"):
        decide_side(["Left", "Left"], [0.9])


def test_hand_side_config_resolution():
    assert HandConfig().side == "auto" and HandConfig().render_side == "right"
    assert HandConfig().resolve("left", "kp.npz") == "left"
    assert HandConfig(side="right").resolve("right", "kp.npz") == "right"
    with pytest.raises(ValueError, match="kp.npz holds a left hand but hand.side is right"):
        HandConfig(side="right").resolve("left", "kp.npz")


def test_confidence_combination():
    uv = _hand()
    # two passes that agree: confidence = side probability; one that saw the hand alone: SINGLE_VIEW x that
    same, conf = combine_group([Candidate(uv, 0.9, "full"), Candidate(uv + 0.5, 0.9, "lite")], 0.9)
    np.testing.assert_allclose(same, uv + 0.25)
    assert np.all(conf > 0.88) and np.all(conf <= 0.9)
    _, conf1 = combine_group([Candidate(uv, 0.9, "full")], 0.9)
    np.testing.assert_allclose(conf1, 0.9 * SINGLE_VIEW)
    # one keypoint where the passes disagree by 30 px (a fifth of the hand box diagonal) gets a low confidence
    other = uv.copy()
    other[8] += [30.0, 0.0]
    _, conf2 = combine_group([Candidate(uv, 1.0, "full"), Candidate(other, 1.0, "lite")], 1.0)
    assert conf2[8] < 0.2 and np.delete(conf2, 8).min() > 0.95
    # three passes, one bad at a keypoint: the median keeps the position
    pos3, _ = combine_group([Candidate(uv, 1.0, "a"), Candidate(uv, 1.0, "b"), Candidate(other, 1.0, "c")], 1.0)
    np.testing.assert_allclose(pos3, uv)
    # a hand MediaPipe is confident is the other side is not taken; a right and a left hand: the wanted one
    assert combine_candidates([Candidate(uv, 0.05, "full")], "right")[0] is None
    left, right = _hand((150, 240)), _hand((450, 240), seed=1)
    cands = [Candidate(left, 0.1, "full"), Candidate(right, 0.95, "full"), Candidate(right + 1, 0.9, "lite")]
    np.testing.assert_allclose(combine_candidates(cands, "right")[0], right + 0.5)
    np.testing.assert_allclose(combine_candidates(cands, "left")[0], left)


def test_tracked_hand_keeps_its_identity_when_the_label_flips():
    uv = _hand()
    frames = [[Candidate(uv, 0.95, "full")], [Candidate(uv + 5, 0.02, "lite")], [Candidate(_hand((100, 100)), 0.02, "lite")]]
    picks = select_hands(frames, "right")
    assert picks[0][1] == pytest.approx(0.95)
    assert picks[1] is not None and picks[1][1] == CONTINUITY_SCORE  # next to the tracked hand: the same hand
    assert picks[2] is None  # far from it and confidently the other side: another hand


def test_border_keypoints_get_zero_confidence_and_the_frame_stays():
    uv = _hand((600, 240), size=120)  # about a third of the hand beyond the right border
    outside = uv[:, 0] > W
    assert 3 <= outside.sum() <= 15
    np.testing.assert_array_equal(border_confidence(uv, W, H), (~outside).astype(float))
    np.testing.assert_array_equal(border_confidence(uv, W, H, margin_px=1000), np.ones(21))
    assert border_confidence(np.full((21, 2), np.nan), W, H).sum() == 0
    cut = _hand((700, 240), size=100)  # the whole hand outside
    kp = keypoints_from_candidates([[Candidate(uv, 0.9, "full")], [Candidate(cut, 0.9, "full")], []], "right", W, H)
    assert kp.detected.tolist() == [True, False, False]
    np.testing.assert_array_equal(kp.confidence[0] > 0, ~outside)
    assert np.isfinite(kp.keypoints[0]).all() and np.isnan(kp.keypoints[1]).all() and (kp.confidence[1:] == 0).all()
    # too few keypoints left inside: not detected
    mostly_out = _hand((690, 240), size=120)
    assert 0 < (mostly_out[:, 0] <= W).sum() < 6
    assert not keypoints_from_candidates([[Candidate(mostly_out, 0.9, "full")]], "right", W, H, min_keypoints=6).detected[0]


def test_no_hand_error_names_frames_and_remedies():
    assert frame_ranges([0, 1, 2, 5, 7, 8]) == "0-2, 5, 7-8" and frame_ranges([]) == "none"
    detected = np.zeros(40, bool)
    detected[[3, 4, 5, 20]] = True
    with pytest.raises(ValueError) as err:
        require_hand(detected, "results/x/frames", 0.5)
    msg = str(err.value)
    for part in ("hand found in 4 of 40 frames of results/x/frames", "need at least 20", "with a hand: 3-5, 20",
                 "without: 0-2, 6-19, 21-39", "keypoints.min_detected_fraction", "light", "fully in view", "hand.side"):
        assert part in msg, part


@pytest.mark.skipif(not REAL_FRAME.is_file(), reason=f"{REAL_FRAME} absent (real frames live in ../shared/real)")
def test_tracking_mode_on_a_real_hand_end_to_end():
    """A real frame (a left hand holding a laser meter, from the HHOR release) moved 6 px per frame: MediaPipe's
    tracking mode with both models and the crop passes finds the hand in every frame, calls it left, and the
    keypoints follow the motion."""
    img = cv2.cvtColor(cv2.imread(str(REAL_FRAME)), cv2.COLOR_BGR2RGB)
    img = cv2.resize(img, (360, 640), interpolation=cv2.INTER_AREA)  # a 4K portrait frame at 640 px
    shift = 6
    frames = np.stack([np.roll(img, shift * t, axis=1) for t in range(5)])
    kp = detect_mediapipe(frames, "auto")
    assert kp.side == "left" and kp.detected.all()
    assert (kp.confidence > 0.3).sum(1).min() >= 15
    motion = np.median(np.diff(kp.keypoints, axis=0)[..., 0], axis=1)
    np.testing.assert_allclose(motion, shift, atol=2.0)
    assert np.abs(np.median(np.diff(kp.keypoints, axis=0)[..., 1], axis=1)).max() < 2.0
