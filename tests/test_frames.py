import json

import numpy as np
import pytest

from hhor.config import FramesConfig
from hhor.frames import extract_frames, extract_video_frames, load_frames, select_frame_indices
from hhor.video import VideoWriter, write_image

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


def test_missing_background(capture, tmp_path):
    (capture / "bg.png").unlink()
    with pytest.raises(FileNotFoundError, match=r"no background photo in .*cap"):
        extract_frames(capture, tmp_path / "f")
    with pytest.raises(FileNotFoundError, match=r"no background photo in .*cap.*bg.jpg"):  # the workflow's call
        extract_video_frames(capture / "video.mp4", None, tmp_path / "f")
    assert not (tmp_path / "f").exists()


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
