"""Frame extraction: a capture's video -> frames at a fixed rate and resolution, plus the background photo.

Output directory layout (the input of every later stage)::

    images/000000.png ...   RGB frames
    bg.png                  background photo at the same resolution
    frames.json             {"source_indices": [...], "times_s": [...], "width", "height", "video_fps", ...}
    preview.jpg             a contact sheet of some frames beside the background

The directory is written under a temporary name and renamed when complete, so an interrupted run never
leaves a directory that looks finished.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from hhor.config import FramesConfig
from hhor.video import CaptureFiles, find_capture_files, missing_background, iter_frames, open_video, read_image, write_image
from hhor.viz import image_grid


def select_frame_indices(n_frames: int, video_fps: float, target_fps: float) -> np.ndarray:
    """Indices of the frames nearest to ``t = k / target_fps`` (k = 0, 1, ...), unique and in order.

    For 30 fps video sampled at 6 fps this is every 5th frame, as in the original release.
    """
    if target_fps <= 0 or video_fps <= 0:
        raise ValueError(f"frame rates must be positive (video {video_fps}, target {target_fps})")
    if target_fps >= video_fps:
        return np.arange(n_frames)
    times = np.arange(0.0, n_frames / video_fps, 1.0 / target_fps)
    return np.unique(np.clip(np.round(times * video_fps).astype(int), 0, n_frames - 1))


def _resize(image: np.ndarray, scale: float) -> np.ndarray:
    if scale == 1.0:
        return image
    h, w = image.shape[:2]
    return cv2.resize(image, (round(w * scale), round(h * scale)), interpolation=cv2.INTER_AREA)


def extract_frames(capture_dir: str | Path, out_dir: str | Path, cfg: FramesConfig = FramesConfig()) -> dict:
    """:func:`extract_video_frames` of the video and background photo found in ``capture_dir``."""
    files = find_capture_files(capture_dir)
    return extract_video_frames(files.video, files.background, out_dir, cfg)


def extract_video_frames(video: str | Path, background: str | Path | None, out_dir: str | Path, cfg: FramesConfig = FramesConfig()) -> dict:
    """Extract frames of ``video`` and the ``background`` photo into ``out_dir`` (layout in the module docstring).

    Raises FileNotFoundError / ValueError naming the file when the video or background is missing (None),
    unreadable, or when the background photo's size differs from the video's.
    Returns the contents of ``frames.json``.
    """
    if background is None:
        raise FileNotFoundError(missing_background(Path(video).parent))
    files = CaptureFiles(Path(video), Path(background))
    out_dir = Path(out_dir)
    cap, info = open_video(files.video)
    cap.release()
    bg = read_image(files.background)
    if bg.shape[:2] != (info.height, info.width):
        raise ValueError(
            f"background photo {files.background} is {bg.shape[1]}x{bg.shape[0]} but video {files.video} is "
            f"{info.width}x{info.height}: the background must be taken with the same camera and resolution"
        )
    if cfg.scale <= 0 or cfg.scale > 1:
        raise ValueError(f"frames.scale must be in (0, 1], got {cfg.scale}")
    if info.frame_count <= 0:
        raise ValueError(f"video {files.video} reports no frames")
    wanted = set(select_frame_indices(info.frame_count, info.fps, cfg.fps).tolist())

    tmp = out_dir.with_name(out_dir.name + ".partial")
    shutil.rmtree(tmp, ignore_errors=True)
    (tmp / "images").mkdir(parents=True)
    kept, previews = [], []
    frames = iter_frames(files.video, keep=wanted.__contains__)
    for index, rgb in tqdm(frames, total=len(wanted), desc=f"frames {files.video.parent.name}", unit="frame"):
        image = _resize(rgb, cfg.scale)
        write_image(tmp / "images" / f"{len(kept):06d}.png", image)
        kept.append(index)
        previews.append(image)
    if not kept:
        shutil.rmtree(tmp)
        raise ValueError(f"video {files.video} yielded no decodable frames")
    bg_small = _resize(bg, cfg.scale)
    write_image(tmp / "bg.png", bg_small)
    meta = {
        "video": str(files.video),
        "background": str(files.background),
        "video_fps": info.fps,
        "fps": cfg.fps,
        "scale": cfg.scale,
        "width": int(bg_small.shape[1]),
        "height": int(bg_small.shape[0]),
        "source_indices": kept,
        "times_s": [i / info.fps for i in kept],
    }
    (tmp / "frames.json").write_text(json.dumps(meta, indent=1))
    pick = np.linspace(0, len(previews) - 1, min(7, len(previews))).round().astype(int)
    sheet = image_grid([bg_small] + [previews[i] for i in pick], ["background"] + [f"frame {kept[i]}" for i in pick])
    write_image(tmp / "preview.jpg", sheet)
    shutil.rmtree(out_dir, ignore_errors=True)
    tmp.rename(out_dir)
    return meta


def load_frames(frames_dir: str | Path) -> tuple[np.ndarray, np.ndarray, dict]:
    """Read an extracted frame directory: ``frames`` (N, H, W, 3) uint8, ``bg`` (H, W, 3) uint8, metadata."""
    frames_dir = Path(frames_dir)
    meta_path = frames_dir / "frames.json"
    if not meta_path.is_file():
        raise FileNotFoundError(f"{meta_path} does not exist: run extract_frames first")
    meta = json.loads(meta_path.read_text())
    frames = np.stack([read_image(frames_dir / "images" / f"{i:06d}.png") for i in range(len(meta["source_indices"]))])
    return frames, read_image(frames_dir / "bg.png"), meta
