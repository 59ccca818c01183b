import json
import struct
from pathlib import Path

import cv2
import numpy as np
import pytest

from hhor.config import FramesConfig
from hhor.frames import (
    estimate_background, extract_frames, extract_video_frames, load_background_unknown, load_frames, select_frame_indices,
)  # fmt: skip
from hhor.video import VideoWriter, open_video, write_image

ROOT = Path(__file__).resolve().parents[1]
CLIPS = ROOT.parent / "shared" / "real" / "clips"

W, H = 96, 64


def _frame(i: int) -> np.ndarray:
    """A frame whose mean brightness encodes its index (robust to compression)."""
    img = np.full((H, W, 3), 8 * i % 250, np.uint8)
    img[:, : W // 2, 1] = 200
    return img


@pytest.fixture
def capture(tmp_path):
    root = tmp_path / "cap"
    with VideoWriter(root / "video.mp4", 30, W, H) as video:
        for i in range(30):
            video.write(_frame(i))
    write_image(root / "bg.png", np.zeros((H, W, 3), np.uint8))
    return root


def test_select_frame_indices_every_fifth():
    assert select_frame_indices(30, 30.0, 6.0).tolist() == [0, 5, 10, 15, 20, 25]
    assert select_frame_indices(10, 30.0, 60.0).tolist() == list(range(10))
    idx = select_frame_indices(300, 29.97, 6.0)
    assert np.all(np.diff(idx) >= 4) and np.all(np.diff(idx) <= 6) and idx[0] == 0
    with pytest.raises(ValueError, match="positive"):
        select_frame_indices(10, 30.0, 0.0)


def test_extract_frames_picks_the_right_frames(capture, tmp_path):
    out = tmp_path / "frames"
    meta = extract_frames(capture, out, FramesConfig(fps=6.0))
    assert meta["source_indices"] == [0, 5, 10, 15, 20, 25]
    frames, bg, meta2 = load_frames(out)
    assert frames.shape == (6, H, W, 3) and bg.shape == (H, W, 3)
    assert meta2 == json.loads((out / "frames.json").read_text())
    brightness = frames[:, :, W // 2 :, 0].mean(axis=(1, 2))
    np.testing.assert_allclose(brightness, [8 * i for i in meta["source_indices"]], atol=6)
    assert (out / "preview.jpg").is_file()
    assert not (tmp_path / "frames.partial").exists()


def test_extract_frames_scales(capture, tmp_path):
    meta = extract_frames(capture, tmp_path / "f", FramesConfig(fps=3.0, scale=0.5))
    frames, bg, _ = load_frames(tmp_path / "f")
    assert frames.shape[1:3] == (H // 2, W // 2) == bg.shape[:2]
    assert (meta["width"], meta["height"]) == (W // 2, H // 2)




def test_background_of_another_size(capture, tmp_path):
    write_image(capture / "bg.png", np.zeros((H + 2, W, 3), np.uint8))
    with pytest.raises(ValueError, match=r"bg.png is 96x66 but video .*video.mp4 is 96x64"):
        extract_frames(capture, tmp_path / "f")
    assert not (tmp_path / "f").exists()


def test_unreadable_video(capture, tmp_path):
    (capture / "video.mp4").write_bytes(b"this is not a video" * 100)
    with pytest.raises(ValueError, match=r"cannot read video .*video.mp4"):
        extract_frames(capture, tmp_path / "f")


def test_missing_video_and_directory(tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        extract_frames(tmp_path / "nothing", tmp_path / "f")
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match=r"no video in .*empty.*video.MOV"):
        extract_frames(tmp_path / "empty", tmp_path / "f")


def test_video_writer_leaves_nothing_on_error(tmp_path):
    with pytest.raises(RuntimeError):
        with VideoWriter(tmp_path / "v.mp4", 30, W, H) as video:
            video.write(_frame(0))
            raise RuntimeError("interrupted")
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(ValueError, match="frame must be uint8"):
        with VideoWriter(tmp_path / "v.mp4", 30, W, H) as video:
            video.write(np.zeros((H, W, 3), np.float32))


def _textured(h, w, seed=0):
    """A smooth random texture (trackable corners) of values 30..225."""
    noise = np.random.default_rng(seed).uniform(0, 255, (h, w, 3)).astype(np.float32)
    tex = cv2.GaussianBlur(noise, (0, 0), 2.0)
    tex = (tex - tex.min()) / (tex.max() - tex.min())
    return (30 + 195 * tex).astype(np.uint8)


def _occluded_video(n=40, h=64, w=96):
    """Frames of a textured background with a square sweeping the top band (each pixel covered in under a third
    of the frames) and a flickering block over rows/cols 40:56 in 70 % of the frames; the background and block."""
    rng = np.random.default_rng(1)
    bg = _textured(h, w)
    frames = np.repeat(bg[None], n, 0)
    for i in range(n):
        x = round(i * (w - 12) / (n - 1))
        frames[i, 4:16, x : x + 12] = rng.integers(0, 256, 3)
        if i % 10 < 7:
            frames[i, 40:56, 40:56] = rng.integers(0, 256, (16, 16, 3))
    block = np.zeros((h, w), bool)
    block[40:56, 40:56] = True
    return frames, bg, block


def test_estimate_background_where_free_and_unknown_where_mostly_covered():
    frames, bg, block = _occluded_video()
    est = estimate_background(frames)
    assert est.unknown[block].all() and not est.unknown[~block].any()
    assert est.unknown_fraction == pytest.approx(block.mean())
    np.testing.assert_array_equal(est.bg[~block], bg[~block])  # the sweeping square is gone
    assert est.agreement[~block].min() >= 0.6 and est.agreement[block].max() <= 0.35


def test_capture_without_background_photo_gets_an_estimate(capsys, tmp_path):
    frames, bg, block = _occluded_video()
    root = tmp_path / "cap"
    with VideoWriter(root / "video.mp4", 10, frames.shape[2], frames.shape[1]) as video:
        for f in frames:
            video.write(f)
    meta = extract_frames(root, tmp_path / "f", FramesConfig(fps=10))
    err = capsys.readouterr().err
    assert "WARNING: no photo of the empty background" in err and "marked unknown (bg_unknown.png)" in err
    assert f"{block.mean():.1%} of the pixels" in err
    assert meta["background"] == "estimated" and meta["background_unknown_fraction"] == pytest.approx(block.mean(), abs=0.01)
    assert json.loads((tmp_path / "f" / "frames.json").read_text())["background"] == "estimated"
    _, est, _ = load_frames(tmp_path / "f")
    unknown = load_background_unknown(tmp_path / "f")
    assert unknown.shape == block.shape and (unknown == block).mean() > 0.99
    assert np.abs(est.astype(int) - bg)[~block].mean() < 8  # mp4v chroma subsampling of a noisy texture
    assert (tmp_path / "f" / "bg_estimate.jpg").is_file()
    # The workflow's call passes None for the missing photo.
    assert extract_video_frames(root / "video.mp4", None, tmp_path / "g", FramesConfig(fps=10))["background"] == "estimated"


def test_with_a_photo_there_is_no_unknown_mask(capture, tmp_path):
    meta = extract_frames(capture, tmp_path / "f")
    assert meta["background"] == "photo" and load_background_unknown(tmp_path / "f") is None


def _camera_video(path, shift_px_per_frame, n=30, h=96, w=128):
    """A textured scene seen by a camera panning ``shift_px_per_frame`` px to the right per frame, a moving
    hand-like square in front."""
    scene = _textured(h + 8, w + n * 4 + 8, seed=3)
    with VideoWriter(path, 10, w, h) as video:
        for i in range(n):
            x = 4 + round(i * shift_px_per_frame)
            frame = scene[4 : 4 + h, x : x + w].copy()
            frame[40:70, 10 + 3 * i : 40 + 3 * i] = (200, 150, 120)
            video.write(frame)


def test_moving_camera_is_diagnosed(tmp_path, capsys):
    _camera_video(tmp_path / "pan" / "video.mp4", 1.0)
    with pytest.raises(ValueError, match=r"pan/video.mp4 moves by up to 2\d\.\d px .*assumes a still camera.*allow_moving_camera"):
        extract_frames(tmp_path / "pan", tmp_path / "f")
    assert not (tmp_path / "f").exists() and not (tmp_path / "f.partial").exists()
    meta = extract_frames(tmp_path / "pan", tmp_path / "f", FramesConfig(allow_moving_camera=True))
    assert meta["moving_camera"] and 25 < meta["camera_motion_px"] < 32, meta["camera_motion_px"]
    assert "going on since frames.allow_moving_camera is true" in capsys.readouterr().err
    assert json.loads((tmp_path / "f" / "frames.json").read_text())["moving_camera"] is True


def test_still_camera_passes(tmp_path):
    _camera_video(tmp_path / "still" / "video.mp4", 0.0)
    meta = extract_frames(tmp_path / "still", tmp_path / "f")
    assert not meta["moving_camera"] and meta["camera_motion_px"] < 1.0


def _avi(path, n=120, h=48, w=64):
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30, (w, h))
    for i in range(n):
        writer.write(np.random.default_rng(i).integers(0, 256, (h, w, 3), np.uint8))  # incompressible: even sizes
    writer.release()


def test_truncated_video_fails_and_a_few_missing_frames_warn(tmp_path, capsys):
    _avi(tmp_path / "full.avi")
    data = (tmp_path / "full.avi").read_bytes()
    (tmp_path / "half.avi").write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match=r"half.avi is damaged or truncated: its header announces 120 frames but only \d+ decode"):
        extract_video_frames(tmp_path / "half.avi", None, tmp_path / "f")
    assert not (tmp_path / "f").exists() and not (tmp_path / "f.partial").exists()
    (tmp_path / "most.avi").write_bytes(data[: int(len(data) * 0.97)])
    meta = extract_video_frames(tmp_path / "most.avi", None, tmp_path / "f")
    assert 108 <= meta["decoded_frames"] < 120 == meta["header_frames"]
    assert "frames its header announces do not decode" in capsys.readouterr().err


def test_fps_above_the_video_takes_every_frame(capture, tmp_path, capsys):
    meta = extract_frames(capture, tmp_path / "f", FramesConfig(fps=60.0))
    assert meta["source_indices"] == list(range(30))
    assert "is not below the video's 30 fps: every frame is taken" in capsys.readouterr().err


def test_max_side_bounds_the_resolution(capture, tmp_path, capsys):
    meta = extract_frames(capture, tmp_path / "f", FramesConfig(max_side=48))
    frames, bg, _ = load_frames(tmp_path / "f")
    assert frames.shape[1:3] == (H // 2, W // 2) == bg.shape[:2] and meta["applied_scale"] == 0.5
    assert (meta["original_width"], meta["original_height"]) == (W, H)
    assert "resized by 0.5 to a longest side of 48 px" in capsys.readouterr().err
    assert extract_frames(capture, tmp_path / "g", FramesConfig(max_side=0))["width"] == W  # off
    assert extract_frames(capture, tmp_path / "g", FramesConfig(max_side=W))["applied_scale"] == 1.0


def _rotate_mp4(src, dst, degrees):
    """Copy an mp4 with its track header's display matrix set to a clockwise rotation (what phones write)."""
    data = bytearray(src.read_bytes())
    at = data.find(b"tkhd") + 4 + 40  # version-0 tkhd: the matrix after 40 bytes of fields
    c, s = {90: (0, 1), 180: (-1, 0), 270: (0, -1)}[degrees]
    data[at : at + 36] = struct.pack(">9i", c << 16, s << 16, 0, -s << 16, c << 16, 0, 0, 0, 1 << 30)
    dst.write_bytes(data)


@pytest.mark.parametrize("degrees", [90, 180, 270])
def test_rotated_phone_video_is_made_upright(capture, tmp_path, degrees):
    rot = tmp_path / "rot"
    rot.mkdir()
    _rotate_mp4(capture / "video.mp4", rot / "video.mp4", degrees)
    _, info = open_video(rot / "video.mp4")
    assert info.rotation == degrees
    meta = extract_video_frames(rot / "video.mp4", None, tmp_path / "f", FramesConfig(fps=6.0))
    frames, _, _ = load_frames(tmp_path / "f")
    assert meta["rotation_deg"] == degrees and (meta["width"], meta["height"]) == ((H, W) if degrees != 180 else (W, H))
    player = cv2.VideoCapture(str(rot / "video.mp4"))  # OpenCV's own auto-rotation, as a player shows it
    ok, first = player.read()
    assert ok and first.shape == frames[0].shape
    np.testing.assert_allclose(cv2.cvtColor(first, cv2.COLOR_BGR2RGB).astype(float), frames[0], atol=2)


def test_real_clips_moving_and_still_camera(tmp_path):
    """controller.mp4 is filmed hand-held (the camera moves), hand_fan.mp4 from a still camera."""
    if not CLIPS.is_dir():
        pytest.skip(f"the real clips are not there ({CLIPS}: the shared folder beside the repository)")
    with pytest.raises(ValueError, match=r"controller.mp4 moves by up to .* px .*assumes a still camera"):
        extract_video_frames(CLIPS / "controller.mp4", None, tmp_path / "c", FramesConfig(fps=2.0))
    meta = extract_video_frames(CLIPS / "hand_fan.mp4", None, tmp_path / "f", FramesConfig(fps=2.0))
    assert not meta["moving_camera"] and meta["background"] == "estimated"


def test_make_masks_does_not_take_unknown_background_for_background(tmp_path):
    """bg_unknown.png's pixels that the maps call background become label 3 (neither background nor hand/object)."""
    import dataclasses

    from hhor.capture.synthesize import synthesize_capture
    from hhor.config import SynthesizeConfig
    from hhor.labels import FOREARM
    from hhor.masks.io import ground_truth_hand, load_labels, make_masks

    synthesize_capture("procedural:orange", tmp_path / "cap", dataclasses.replace(SynthesizeConfig(), width=160, height=120, duration_s=0.5))
    meta = extract_frames(tmp_path / "cap", tmp_path / "frames")
    fit = tmp_path / "fit.npz"
    np.savez(fit, **ground_truth_hand(tmp_path / "cap", meta["source_indices"]))
    make_masks(tmp_path / "frames", tmp_path / "m0", fit_path=fit)
    unknown = np.zeros((120, 160), np.uint8)
    unknown[:, :40] = 255
    write_image(tmp_path / "frames" / "bg_unknown.png", unknown)
    make_masks(tmp_path / "frames", tmp_path / "m1", fit_path=fit)
    before, after = load_labels(tmp_path / "m0"), load_labels(tmp_path / "m1")
    was_bg = (before == 0) & (unknown > 0)[None]
    assert was_bg.any() and (after[was_bg] == FOREARM).all()
    np.testing.assert_array_equal(after[~was_bg], before[~was_bg])  # hand, object and known background unchanged
