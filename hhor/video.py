"""Video files and images on disk: reading, writing, and finding a capture's files.

A capture directory holds ``video.mp4`` or ``video.MOV`` (any case) and the empty-background photo
``bg.jpg`` or ``bg.png``, and optionally the object's ground-truth mesh ``gt_mesh.(ply|obj|glb)``. Images are handled as RGB uint8 arrays (H, W, 3).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator

import cv2
import numpy as np

VIDEO_NAMES = ("video.mp4", "video.MOV", "video.mov", "video.MP4")
BACKGROUND_NAMES = ("bg.jpg", "bg.png", "bg.jpeg", "bg.JPG", "bg.PNG")
GT_MESH_NAMES = ("gt_mesh.ply", "gt_mesh.obj", "gt_mesh.glb", "gt_mesh.gltf", "gt_mesh.off", "gt_mesh.stl")


def require_video(capture_dir: str | Path) -> Path:
    """The video of the capture directory ``capture_dir``, with a clear error when the directory or video is missing."""
    capture_dir = Path(capture_dir)
    if not capture_dir.is_dir():
        raise FileNotFoundError(f"capture directory {capture_dir} does not exist")
    video = find_video(capture_dir)
    if video is None:
        raise FileNotFoundError(f"no video in {capture_dir}: expected one of {', '.join(VIDEO_NAMES)}")
    return video


def find_video(capture_dir: str | Path) -> Path | None:
    """The video of a capture (``video.mp4|MOV``), or None when it has none."""
    return next((Path(capture_dir) / n for n in VIDEO_NAMES if (Path(capture_dir) / n).is_file()), None)


def find_background(capture_dir: str | Path) -> Path | None:
    """The empty-background photo of a capture (``bg.jpg|png``), or None when it has none."""
    return next((Path(capture_dir) / n for n in BACKGROUND_NAMES if (Path(capture_dir) / n).is_file()), None)


def find_gt_mesh(capture_dir: str | Path) -> Path | None:
    """The ground-truth mesh of a capture (``gt_mesh.*``), or None when it has none."""
    return next((Path(capture_dir) / n for n in GT_MESH_NAMES if (Path(capture_dir) / n).is_file()), None)


@dataclass(frozen=True)
class VideoInfo:
    """What a video's header says. ``width`` x ``height`` are those of the upright frames (after ``rotation``);
    ``rotation`` is the clockwise rotation (0, 90, 180, 270 degrees) of the container's display matrix (a phone
    held upright), which :func:`iter_frames` applies; ``frame_count`` is the header's count, which a damaged file
    may not reach (count what :func:`iter_frames` yields)."""

    fps: float
    frame_count: int
    width: int
    height: int
    rotation: int = 0


# Clockwise display rotation (degrees) -> cv2.rotate code.
_ROTATE = {90: cv2.ROTATE_90_CLOCKWISE, 180: cv2.ROTATE_180, 270: cv2.ROTATE_90_COUNTERCLOCKWISE}


def open_video(path: str | Path) -> tuple[cv2.VideoCapture, VideoInfo]:
    """Open a video; an unreadable file raises ValueError naming it.

    OpenCV's own auto-rotation (``CAP_PROP_ORIENTATION_AUTO``, on by default in 4.12 with FFmpeg) is switched
    off so that the rotation is applied in one known place (:func:`upright`) whatever the OpenCV build; the
    capture returned yields the frames as stored.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"video {path} does not exist")
    cap = cv2.VideoCapture(str(path))
    ok = cap.isOpened()
    if ok:
        cap.set(cv2.CAP_PROP_ORIENTATION_AUTO, 0)
        ok, _ = cap.read()
        cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
    if not ok:
        cap.release()
        raise ValueError(f"cannot read video {path}: not a video file or unsupported codec")
    rotation = int(round(cap.get(cv2.CAP_PROP_ORIENTATION_META))) % 360
    if rotation not in (0, *_ROTATE):
        cap.release()
        raise ValueError(f"video {path} asks for a display rotation of {rotation} degrees; only multiples of 90 are supported")
    width, height = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
    if rotation in (90, 270):
        width, height = height, width
    info = VideoInfo(
        fps=float(cap.get(cv2.CAP_PROP_FPS)) or 30.0,
        frame_count=int(cap.get(cv2.CAP_PROP_FRAME_COUNT)),
        width=width,
        height=height,
        rotation=rotation,
    )
    return cap, info


def upright(image: np.ndarray, rotation: int) -> np.ndarray:
    """``image`` rotated clockwise by ``rotation`` (0, 90, 180, 270) degrees, as a player shows the video."""
    return image if rotation == 0 else cv2.rotate(image, _ROTATE[rotation])


def iter_frames(path: str | Path, keep: Callable[[int], bool] = lambda index: True) -> Iterator[tuple[int, np.ndarray]]:
    """Yield ``(index, rgb (H, W, 3) uint8)`` for the decodable frames of a video whose index passes ``keep``,
    upright (the header's display rotation applied, :class:`VideoInfo`).

    Frames that are not kept are only grabbed, not retrieved or converted to RGB. ``keep`` is called once for
    every frame that decodes, in order (so it can count them).
    """
    cap, info = open_video(path)
    try:
        index = 0
        while cap.grab():
            if keep(index):
                ok, bgr = cap.retrieve()
                if not ok:
                    break
                yield index, upright(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), info.rotation)
            index += 1
    finally:
        cap.release()


class VideoWriter:
    """Write RGB uint8 frames to an MPEG-4 (``mp4v``) file atomically: the file appears only on close().

    Use as a context manager; an exception inside the block leaves no output file behind.
    """

    def __init__(self, path: str | Path, fps: float, width: int, height: int):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._tmp = self.path.with_name(f".{self.path.stem}.partial{self.path.suffix}")
        self._size = (width, height)
        self._writer = cv2.VideoWriter(str(self._tmp), cv2.VideoWriter_fourcc(*"mp4v"), fps, self._size)
        if not self._writer.isOpened():
            raise RuntimeError(f"OpenCV cannot write an mp4v video at {self._tmp}")

    def write(self, rgb: np.ndarray) -> None:
        if rgb.shape != (self._size[1], self._size[0], 3) or rgb.dtype != np.uint8:
            raise ValueError(f"frame must be uint8 {(self._size[1], self._size[0], 3)}, got {rgb.dtype} {rgb.shape}")
        self._writer.write(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))

    def close(self) -> None:
        self._writer.release()
        os.replace(self._tmp, self.path)

    def __enter__(self) -> "VideoWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self._writer.release()
            self._tmp.unlink(missing_ok=True)


def read_image(path: str | Path) -> np.ndarray:
    """Read an image file as RGB uint8 (H, W, 3); an unreadable file raises ValueError naming it."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"image {path} does not exist")
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise ValueError(f"cannot read image {path}: not an image file or corrupt")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def write_image(path: str | Path, image: np.ndarray) -> None:
    """Write an RGB (H, W, 3) or single-channel (H, W) uint8 image atomically (format from the suffix)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.partial{path.suffix}")
    data = cv2.cvtColor(image, cv2.COLOR_RGB2BGR) if image.ndim == 3 else image
    if not cv2.imwrite(str(tmp), data):
        raise RuntimeError(f"cannot write image {path}")
    os.replace(tmp, path)
