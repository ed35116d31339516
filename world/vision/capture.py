"""A real stereo head: two camera streams, frames paired by their timestamps.

Two ``cv2.VideoCapture`` devices or files (:class:`VideoCaptureCamera`), one side-by-side
device split in halves (:class:`SideBySideCamera`), or the emulated head
(:class:`EmulatedCameras`, frames rendered by ``imitation emulate``). Each camera is read by its
own thread, as fast as it delivers, so that no stale frame waits in a driver buffer; while the
world records a move the frames are kept with their timestamps, and afterwards every left frame
is paired with the right frame nearest in time. The pairing error is measured and pairs whose
timestamps differ by more than a limit are dropped and counted: two free-running cameras
expose at different moments, and a moving gripper seen at two moments triangulates wrongly.
"""

from __future__ import annotations

import logging
import queue
import socket
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol, cast

import cv2
import numpy as np

from imitation_games.world.vision.pipeline import Image

logger = logging.getLogger(__name__)

#: one emulated frame's header: camera (0 left, 1 right), timestamp (monotonic s), height, width
FRAME_HEADER = struct.Struct("<BdHH")


class CameraSource(Protocol):
    """One camera: timestamped frames, one at a time."""

    def read(self) -> tuple[float, Image] | None:
        """The next frame and its timestamp (seconds, monotonic clock); None if none came."""
        ...

    def close(self) -> None:
        """Release the camera."""
        ...


class VideoCaptureCamera:
    """A ``cv2.VideoCapture`` device (a number) or file; the size and rate asked for are set
    and read back (:attr:`settings`). A device's frame is stamped when grabbed; a file's by
    its position in the file, on the monotonic clock from when it was opened."""

    def __init__(self, source: str, *, width: int, height: int, fps: float) -> None:
        self.is_device = source.isdigit()
        self._capture = cv2.VideoCapture(int(source) if self.is_device else source)
        if not self._capture.isOpened():
            raise OSError(f"cannot open camera {source!r}")
        if self.is_device:
            self._capture.set(cv2.CAP_PROP_FRAME_WIDTH, width)
            self._capture.set(cv2.CAP_PROP_FRAME_HEIGHT, height)
            self._capture.set(cv2.CAP_PROP_FPS, fps)
        self.settings = (
            int(self._capture.get(cv2.CAP_PROP_FRAME_WIDTH)),
            int(self._capture.get(cv2.CAP_PROP_FRAME_HEIGHT)),
            float(self._capture.get(cv2.CAP_PROP_FPS)),
        )
        if self.settings[:2] != (width, height):
            logger.warning(
                "camera %s gives %dx%d, not %dx%d", source, *self.settings[:2], width, height
            )
        self._opened = time.monotonic()
        self.source = source

    def read(self) -> tuple[float, Image] | None:
        """The next frame, stamped."""
        if not self._capture.grab():
            return None
        stamp = (
            time.monotonic()
            if self.is_device
            else self._opened + self._capture.get(cv2.CAP_PROP_POS_MSEC) / 1000.0
        )
        ok, frame = self._capture.retrieve()
        return (stamp, cast(Image, frame)) if ok else None

    def close(self) -> None:
        """Release the capture."""
        self._capture.release()


class SideBySideCamera:
    """One device delivering both images side by side: split in halves, left half left.

    Both halves come from one exposure, so their pairing error is zero."""

    def __init__(self, source: str, *, width: int, height: int, fps: float) -> None:
        self._camera = VideoCaptureCamera(source, width=2 * width, height=height, fps=fps)
        self._pending: tuple[float, Image] | None = None
        self._lock = threading.Lock()
        self.left = _Side(self, 0)
        self.right = _Side(self, 1)
        self._queues: tuple[queue.Queue[tuple[float, Image] | None], ...] = (
            queue.Queue(maxsize=64),
            queue.Queue(maxsize=64),
        )

    def _fill(self) -> None:
        got = self._camera.read()
        if got is None:
            for q in self._queues:
                q.put(None)
            return
        stamp, frame = got
        half = frame.shape[1] // 2
        for q, part in zip(self._queues, (frame[:, :half], frame[:, half:]), strict=True):
            if q.full():
                q.get_nowait()
            q.put((stamp, np.ascontiguousarray(part)))

    def read_side(self, index: int) -> tuple[float, Image] | None:
        """The next frame of half ``index``, stamped; None once the device ends."""
        q = self._queues[index]
        while q.empty():
            with self._lock:
                if q.empty():
                    self._fill()
        return q.get()

    def close(self) -> None:
        """Release the device."""
        self._camera.close()


class EmulatedCameras:
    """The two cameras of the emulated head (``imitation emulate``), over a loopback socket.

    The emulator renders only while a client asks for frames (:meth:`resume` /
    :meth:`pause`): rendering costs a core's worth of time at 25 frames/s.
    """

    def __init__(self, address: str, *, timeout: float = 5.0) -> None:
        host, _, port = address.rpartition(":")
        self._socket = socket.create_connection((host or "127.0.0.1", int(port)), timeout=timeout)
        self._socket.settimeout(None)
        self._queues: tuple[queue.Queue[tuple[float, Image] | None], ...] = (
            queue.Queue(maxsize=256),
            queue.Queue(maxsize=256),
        )
        self.left = _Side(self, 0)
        self.right = _Side(self, 1)
        self._reader = threading.Thread(target=self._receive, name="emulated-cameras", daemon=True)
        self._reader.start()

    def _exact(self, size: int) -> bytes:
        chunks = []
        while size:
            chunk = self._socket.recv(size)
            if not chunk:
                raise ConnectionError("the emulated head closed the connection")
            chunks.append(chunk)
            size -= len(chunk)
        return b"".join(chunks)

    def _receive(self) -> None:
        try:
            while True:
                camera, stamp, height, width = FRAME_HEADER.unpack(self._exact(FRAME_HEADER.size))
                pixels = np.frombuffer(self._exact(height * width * 3), dtype=np.uint8)
                q = self._queues[camera & 1]
                if q.full():
                    q.get_nowait()
                q.put((stamp, pixels.reshape(height, width, 3)))
        except (OSError, ConnectionError, struct.error):
            for q in self._queues:
                q.put(None)

    def read_side(self, index: int) -> tuple[float, Image] | None:
        """The next frame of camera ``index``, stamped; None if none comes within a second
        or the connection is gone."""
        try:
            return self._queues[index].get(timeout=1.0)
        except queue.Empty:
            return None

    def resume(self) -> None:
        """Ask the emulator to render."""
        self._socket.sendall(b"S")

    def pause(self) -> None:
        """Ask the emulator to stop rendering."""
        self._socket.sendall(b"P")

    def next_board(self) -> None:
        """Ask the emulator to hold its chessboard up at a new pose (stereo calibration)."""
        self._socket.sendall(b"C")

    def hide_board(self) -> None:
        """Ask the emulator to put its chessboard away."""
        self._socket.sendall(b"H")

    def close(self) -> None:
        """Disconnect."""
        try:
            self._socket.shutdown(socket.SHUT_RDWR)
        except OSError:
            logger.debug("emulated head socket already closed")
        self._socket.close()


class _Side:
    """One camera of a pair delivered together (index 0 left, 1 right), read through the
    pair's source."""

    def __init__(self, source: SideBySideCamera | EmulatedCameras, index: int) -> None:
        self._source = source
        self._index = index

    def read(self) -> tuple[float, Image] | None:
        return self._source.read_side(self._index)

    def close(self) -> None:
        self._source.close()


@dataclass
class FramePairing:
    """Frame pairs of one recording and how well they paired.

    ``errors`` are the timestamp differences (s, right minus left) of the kept pairs;
    ``dropped`` the left frames with no right frame within the limit."""

    stamps: list[float] = field(default_factory=list)
    pairs: list[tuple[Image, Image]] = field(default_factory=list)
    errors: list[float] = field(default_factory=list)
    dropped: int = 0


def pair_frames(
    left: list[tuple[float, Image]], right: list[tuple[float, Image]], *, limit: float
) -> FramePairing:
    """Pair every left frame with the nearest unused right frame in time (both in time order)."""
    result = FramePairing()
    j = 0
    for stamp, image in left:
        # Advance while the next right frame is at least as near.
        while j + 1 < len(right) and abs(right[j + 1][0] - stamp) <= abs(right[j][0] - stamp):
            j += 1
        if j < len(right) and abs(right[j][0] - stamp) <= limit:
            result.stamps.append(stamp)
            result.pairs.append((image, right[j][1]))
            result.errors.append(right[j][0] - stamp)
            j += 1
        else:
            result.dropped += 1
    return result


class StereoCapture:
    """Two camera sources read continuously; :meth:`record` keeps the frames of a time span.

    ``resume`` and ``pause`` (if given) switch an emulated head's rendering on and off;
    ``next_board`` and ``hide_board`` (if given) move its chessboard for a calibration (with a
    real head a person does, and None says so).
    """

    def __init__(
        self,
        left: CameraSource,
        right: CameraSource,
        *,
        pair_limit: float,
        resume: Callable[[], None] | None = None,
        pause: Callable[[], None] | None = None,
        next_board: Callable[[], None] | None = None,
        hide_board: Callable[[], None] | None = None,
    ) -> None:
        self.pair_limit = pair_limit
        self.next_board = next_board
        self.hide_board = hide_board
        self._sources = (left, right)
        self._resume = resume
        self._pause = pause
        self._recording = threading.Event()
        self._frames: tuple[list[tuple[float, Image]], list[tuple[float, Image]]] = ([], [])
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self.last_frame = [0.0, 0.0]
        self.pairs_kept = 0
        self.pairs_dropped = 0
        self.pair_errors: list[float] = []
        self._threads = [
            threading.Thread(target=self._read, args=(i,), name=f"camera-{i}", daemon=True)
            for i in (0, 1)
        ]
        for thread in self._threads:
            thread.start()

    def _read(self, index: int) -> None:
        source = self._sources[index]
        while not self._stop.is_set():
            got = source.read()
            if got is None:
                continue
            self.last_frame[index] = time.monotonic()
            if self._recording.is_set():
                with self._lock:
                    self._frames[index].append(got)

    def start(self) -> None:
        """Start keeping frames."""
        with self._lock:
            self._frames[0].clear()
            self._frames[1].clear()
        if self._resume is not None:
            self._resume()
        self._recording.set()

    def stop(self, *, since: float, until: float, at_least: int = 0) -> FramePairing:
        """Stop keeping frames; the pairs whose left frame lies in ``[since, until]``.

        With ``at_least``, ``until`` is extended to the ``at_least``-th left frame from
        ``since`` when fewer came in time (a scene at rest after ``until`` looks the same: an
        emulated head on a busy host renders fewer frames than a camera delivers).
        """
        # Frames stamped up to ``until`` may still be on their way.
        deadline = time.monotonic() + 2.0 + (3.0 if at_least else 0.0)
        while time.monotonic() < deadline:
            with self._lock:
                stamps = [f[0] for f in self._frames[0] if f[0] >= since]
                if len(stamps) >= at_least > 0:
                    until = max(until, stamps[at_least - 1])
                if (len(stamps) >= at_least) and all(f and f[-1][0] >= until for f in self._frames):
                    break
            time.sleep(0.005)
        self._recording.clear()
        if self._pause is not None:
            self._pause()
        with self._lock:
            left = [f for f in self._frames[0] if since <= f[0] <= until]
            right = list(self._frames[1])
        pairing = pair_frames(left, right, limit=self.pair_limit)
        self.pairs_kept += len(pairing.pairs)
        self.pairs_dropped += pairing.dropped
        self.pair_errors.extend(pairing.errors)
        return pairing

    def grab(self, *, timeout: float = 2.0) -> tuple[Image, Image] | None:
        """One pair now (for checks and calibration)."""
        began = time.monotonic()
        self.start()
        while time.monotonic() - began < timeout:
            time.sleep(0.05)
            with self._lock:
                if self._frames[0] and self._frames[1]:
                    break
        now = time.monotonic()
        pairing = self.stop(since=began, until=now)
        return pairing.pairs[-1] if pairing.pairs else None

    def close(self) -> None:
        """Stop the readers and release the cameras."""
        self._stop.set()
        for source in self._sources:
            source.close()
        for thread in self._threads:
            thread.join(timeout=2)
