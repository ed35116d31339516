"""The real cameras' readers on a real video file (OpenCV writes it, OpenCV reads it back): a
file's frames stamped by their position, and a side-by-side device split into two cameras
whose halves come from one exposure."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from imitation_games.world.vision.capture import SideBySideCamera, VideoCaptureCamera

WIDTH, HEIGHT, FPS, FRAMES = 64, 48, 25.0, 10
RIGHT = 200  # the right half's grey level in every frame


def _left(index: int) -> int:
    """The left half's grey level in frame ``index``: a different one each frame."""
    return 20 + 15 * index


@pytest.fixture
def side_by_side(tmp_path: Path) -> str:
    """A video of FRAMES frames, each two images side by side: the left half's grey level
    tells the frame, the right half is RIGHT."""
    path = tmp_path / "side_by_side.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), FPS, (2 * WIDTH, HEIGHT))
    assert writer.isOpened()
    for index in range(FRAMES):
        frame = np.full((HEIGHT, 2 * WIDTH, 3), RIGHT, dtype=np.uint8)
        frame[:, :WIDTH] = _left(index)
        writer.write(frame)
    writer.release()
    return str(path)


def test_a_files_frames_come_in_order_stamped_by_their_position(side_by_side: str) -> None:
    camera = VideoCaptureCamera(side_by_side, width=2 * WIDTH, height=HEIGHT, fps=FPS)
    try:
        assert camera.settings == (2 * WIDTH, HEIGHT, FPS)
        frames = [camera.read() for _ in range(FRAMES)]
        assert camera.read() is None  # the end of the file
    finally:
        camera.close()
    assert all(frame is not None for frame in frames)
    stamps = [frame[0] for frame in frames if frame is not None]
    assert np.allclose(np.diff(stamps), 1.0 / FPS, atol=1e-6)
    levels = [float(frame[1][:, :WIDTH].mean()) for frame in frames if frame is not None]
    assert np.allclose(levels, [_left(i) for i in range(FRAMES)], atol=3.0)


def test_a_side_by_side_device_gives_two_cameras_of_one_exposure(side_by_side: str) -> None:
    head = SideBySideCamera(side_by_side, width=WIDTH, height=HEIGHT, fps=FPS)
    try:
        # one side read ahead of the other: the halves wait for it, none is lost
        lefts = [head.left.read() for _ in range(FRAMES)]
        rights = [head.right.read() for _ in range(FRAMES)]
        assert head.left.read() is None and head.right.read() is None  # the device ended
    finally:
        head.left.close()
    for index, (left, right) in enumerate(zip(lefts, rights, strict=True)):
        assert left is not None and right is not None
        assert left[0] == right[0]  # one exposure: a pairing error of zero
        assert left[1].shape == right[1].shape == (HEIGHT, WIDTH, 3)
        assert left[1].flags["C_CONTIGUOUS"] and right[1].flags["C_CONTIGUOUS"]
        assert abs(float(left[1].mean()) - _left(index)) < 3.0
        assert abs(float(right[1].mean()) - RIGHT) < 3.0
