"""Live mode: keep warping a video onto the boards at the projector's frame rate, re-detect on request.

:class:`LiveCorrector` shows one pre-warped frame per projector frame period on a
:class:`~lightscan.rig.devices.Projector` (the virtual projector by default, or the
:class:`~lightscan.rig.projector_window.ProjectorWindow`). Video frames come from a
source: a video file (:class:`VideoFileSource`, ``cv2.VideoCapture``) or a synthetic
test clip (:class:`SyntheticSource`). The clock is the projector's: frame ``n`` is due at
``start + n / fps``; when warping falls behind, the frames whose time has passed are
dropped (not shown late) and counted. :meth:`LiveCorrector.request_detection` asks for a
new detection, run between two frames by the ``detect`` callable given (boards moved);
the warp tables are rebuilt from its result and the boards that failed stop being lit.

:func:`warp_file` pre-warps an image or a whole video into files (what ``lightscan correct
warp`` runs); :class:`VirtualDetector` runs the detection on the virtual sensor boards.

:func:`default_virtual_boards` is the default virtual scene: two boards of different
sizes at different poses in front of the rig.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import cv2
import numpy as np

from lightscan._core.errors import InputError, MissingFileError
from lightscan._core.sensor_boards import SensorBoard
from lightscan._core.types import ImageSize
from lightscan._core.validation import check_positive
from lightscan.correct.homography import BoardHomography, homographies_from_detection
from lightscan.correct.model import DetectionResult
from lightscan.correct.warp import FrameWarper
from lightscan.geometry.rig_model import RigModel
from lightscan.rig.devices import Projector
from lightscan.sim.sensor_boards import PlacedBoard, board_pose

__all__ = [
    "DEFAULT_BOARDS",
    "LiveCorrector",
    "LiveStats",
    "SyntheticSource",
    "VideoFileSource",
    "VideoSource",
    "VirtualDetector",
    "WarpSummary",
    "default_virtual_boards",
    "warp_file",
]

#: The default virtual scene's boards: a 200 x 150 mm and a 120 x 90 mm board.
DEFAULT_BOARDS = (SensorBoard(0, 200.0, 150.0), SensorBoard(1, 120.0, 90.0))
DEFAULT_SYNTHETIC_SIZE = ImageSize(640, 360)


def default_virtual_boards(rig: RigModel) -> tuple[PlacedBoard, PlacedBoard]:
    """Two boards of different sizes in front of ``rig``'s projector, tilted 25 and 40 degrees.

    The large board sits left of the projector's centre at 520 mm, turned about its
    vertical axis; the small one right of it at 470 mm, turned about an oblique axis.

    Raises
    ------
    InputError
        ``rig`` is not a RigModel.
    """
    size = rig.projector.size
    big, small = DEFAULT_BOARDS
    pose_big = board_pose(
        rig,
        big,
        centre_px=(0.3 * (size.width - 1), 0.45 * (size.height - 1)),
        distance_mm=520.0,
        tilt_rad=math.radians(25.0),
        spin_rad=0.05,
    )
    pose_small = board_pose(
        rig,
        small,
        centre_px=(0.74 * (size.width - 1), 0.55 * (size.height - 1)),
        distance_mm=470.0,
        tilt_rad=math.radians(40.0),
        tilt_axis_rad=1.0,
        spin_rad=-0.1,
    )
    return (PlacedBoard(big, pose_big), PlacedBoard(small, pose_small))


# -- video sources --------------------------------------------------------------------------------------------------------
class VideoSource(Protocol):
    """Frames of a video, one per call, RGB uint8 of a fixed size; ``None`` at the end."""

    @property
    def size(self) -> ImageSize: ...

    def read(self) -> np.ndarray | None: ...


class SyntheticSource:
    """A synthetic RGB test clip: a colour gradient with a moving bar and a frame counter.

    Parameters
    ----------
    size : ImageSize, optional
        Frame size (default 640x360).
    n_frames : int or None
        Frames before the end; ``None`` never ends.
    """

    def __init__(self, size: ImageSize | None = None, n_frames: int | None = None) -> None:
        size = DEFAULT_SYNTHETIC_SIZE if size is None else size
        if not isinstance(size, ImageSize):
            raise InputError(f"size: expected an ImageSize, got {type(size).__name__}")
        if n_frames is not None and (isinstance(n_frames, bool) or not isinstance(n_frames, int) or n_frames < 0):
            raise InputError(f"n_frames: expected an integer >= 0 or None, got {n_frames!r}")
        self._size = size
        self.n_frames = n_frames
        self._index = 0
        h, w = size.shape
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
        self._base = np.dstack(
            [255 * xx / max(w - 1, 1), 255 * yy / max(h - 1, 1), np.full((h, w), 96.0, np.float32)]
        ).astype(np.uint8)

    @property
    def size(self) -> ImageSize:
        return self._size

    def read(self) -> np.ndarray | None:
        """The next frame, (H, W, 3) uint8 RGB, or ``None`` after ``n_frames``."""
        if self.n_frames is not None and self._index >= self.n_frames:
            return None
        h, w = self._size.shape
        frame = self._base.copy()
        bar = max(1, w // 16)
        x = (self._index * max(1, w // 120)) % max(w - bar, 1)
        frame[:, x : x + bar] = 255
        cv2.putText(frame, str(self._index), (w // 20, h // 2), cv2.FONT_HERSHEY_SIMPLEX, h / 200, (0, 0, 0), 2)
        self._index += 1
        return frame


class VideoFileSource:
    """Frames of a video file through ``cv2.VideoCapture``, as RGB.

    Raises
    ------
    MissingFileError
        No such file.
    InputError
        OpenCV cannot read it as a video.
    """

    def __init__(self, path: str | Path) -> None:
        p = Path(path)
        if not p.is_file():
            raise MissingFileError(f"video: the file {str(p)!r} does not exist")
        cap = cv2.VideoCapture(str(p))
        ok, first = cap.read() if cap.isOpened() else (False, None)
        if not ok or first is None:
            cap.release()
            raise InputError(f"video: {str(p)!r} is not a video OpenCV can read")
        self.path = p
        self._cap = cap
        self._pending: np.ndarray | None = cv2.cvtColor(first, cv2.COLOR_BGR2RGB)
        self._size = ImageSize(int(first.shape[1]), int(first.shape[0]))
        fps = float(cap.get(cv2.CAP_PROP_FPS))
        #: Frame rate the file declares (frames per second; 0 when it does not say).
        self.fps = fps if math.isfinite(fps) and fps > 0 else 0.0

    @property
    def size(self) -> ImageSize:
        return self._size

    def read(self) -> np.ndarray | None:
        """The next frame, (H, W, 3) uint8 RGB, or ``None`` at the end of the file."""
        if self._pending is not None:
            frame, self._pending = self._pending, None
            return frame
        ok, bgr = self._cap.read()
        if not ok or bgr is None:
            return None
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)

    @property
    def frame_count(self) -> int:
        """Frames the file declares (0 when it does not say)."""
        return max(0, int(self._cap.get(cv2.CAP_PROP_FRAME_COUNT)))

    def close(self) -> None:
        self._cap.release()

    def __iter__(self) -> Iterator[np.ndarray]:
        while (frame := self.read()) is not None:
            yield frame


# -- the live loop --------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class LiveStats:
    """What a live run did.

    ===================== ======= =========================================================
    attribute             unit    meaning
    ===================== ======= =========================================================
    frames_shown          --      pre-warped frames shown on the projector
    frames_dropped        --      video frames skipped because warping fell behind
    detections            --      detections run (the first one included)
    boards_warped         --      boards lit after the last detection
    duration_s            s       wall time of the run
    fps                   1/s     the projector frame rate asked for
    ===================== ======= =========================================================
    """

    frames_shown: int
    frames_dropped: int
    detections: int
    boards_warped: int
    duration_s: float
    fps: float

    def to_dict(self) -> dict[str, Any]:
        return {
            "frames_shown": self.frames_shown,
            "frames_dropped": self.frames_dropped,
            "detections": self.detections,
            "boards_warped": self.boards_warped,
            "duration_s": self.duration_s,
            "fps": self.fps,
        }


class LiveCorrector:
    """Warp a video onto the boards frame by frame; re-run detection when asked.

    Parameters
    ----------
    projector : Projector
        Where the frames go (its size is the frames' size).
    detect : callable () -> DetectionResult
        Runs one detection (it may show its own patterns on the projector).
    source : VideoSource
        The video.
    fps : float
        The projector's frame rate (frames per second).
    boards : sequence of SensorBoard, optional
        The boards' descriptions: content fills each whole board (else the rectangle of
        its sensors).
    clock, sleep : callables, optional
        Time source (s) and sleep, for tests; default ``time.monotonic`` and ``time.sleep``.

    Raises
    ------
    InputError
        Bad arguments.
    """

    def __init__(
        self,
        projector: Projector,
        detect: Callable[[], DetectionResult],
        source: VideoSource,
        *,
        fps: float = 60.0,
        boards: tuple[SensorBoard, ...] | None = None,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        if not isinstance(projector, Projector):
            raise InputError(f"projector: expected a Projector (size, show), got {type(projector).__name__}")
        if not callable(detect):
            raise InputError(f"detect: expected a callable returning a DetectionResult, got {type(detect).__name__}")
        self.projector = projector
        self.detect = detect
        self.source = source
        self.fps = check_positive(fps, "fps")
        self.boards = boards
        self._clock = clock
        self._sleep = sleep
        self._redetect = threading.Event()
        self._stop = threading.Event()
        self.homographies: tuple[BoardHomography, ...] = ()
        self._warper: FrameWarper | None = None
        self.detections = 0

    def request_detection(self) -> None:
        """Ask for a new detection before the next frame (thread-safe)."""
        self._redetect.set()

    def stop(self) -> None:
        """End :meth:`run` after the current frame (thread-safe)."""
        self._stop.set()

    def _run_detection(self) -> None:
        result = self.detect()
        if not isinstance(result, DetectionResult):
            raise InputError(f"detect: expected a DetectionResult, got {type(result).__name__}")
        if result.projector_size != self.projector.size:
            raise InputError(
                f"detect: expected a detection for the {self.projector.size} projector, got {result.projector_size}"
            )
        self.detections += 1
        self.homographies = homographies_from_detection(result, self.boards)
        self._warper = (
            FrameWarper(self.homographies, self.projector.size, self.source.size) if self.homographies else None
        )

    def run(
        self, *, max_frames: int | None = None, on_frame: Callable[[int, LiveStats], None] | None = None
    ) -> LiveStats:
        """Detect, then show pre-warped frames at ``fps`` until the video ends, :meth:`stop` or ``max_frames``.

        Frame ``n`` of the projector's clock is due at ``start + n / fps``. A video frame
        is read for every due frame; when the loop is late by one or more whole periods,
        the video frames of the missed periods are read and dropped (the video keeps its
        speed), and counted in :attr:`LiveStats.frames_dropped`. With no usable board
        the projector shows black.

        Parameters
        ----------
        max_frames : int, optional
            Stop after this many projector periods (shown + dropped).
        on_frame : callable (index, stats), optional
            Called after each frame shown (e.g. to ask for a detection).

        Returns
        -------
        LiveStats

        Raises
        ------
        InputError
            ``detect`` returned something else than a detection for this projector.
        DeviceError
            The projector failed.
        """
        if max_frames is not None and (
            isinstance(max_frames, bool) or not isinstance(max_frames, int) or max_frames < 0
        ):
            raise InputError(f"max_frames: expected an integer >= 0 or None, got {max_frames!r}")
        self._stop.clear()
        self._run_detection()
        period = 1.0 / self.fps
        black = np.zeros((*self.projector.size.shape, 3), np.uint8)
        shown = dropped = 0
        start = self._clock()
        tick = 0  # projector periods elapsed (shown + dropped)
        while not self._stop.is_set() and (max_frames is None or tick < max_frames):
            if self._redetect.is_set():
                self._redetect.clear()
                self._run_detection()
                start = self._clock() - tick * period  # the detection's own frames are not video frames
            late = int((self._clock() - start) / period) - tick
            ended = False
            for _ in range(max(0, late)):
                if max_frames is not None and tick >= max_frames - 1:
                    break
                if self.source.read() is None:
                    ended = True
                    break
                dropped += 1
                tick += 1
            if ended:
                break
            frame = self.source.read()
            if frame is None:
                break
            out = black if self._warper is None else self._warper.warp(frame)
            wait = start + tick * period - self._clock()
            if wait > 0:
                self._sleep(wait)
            self.projector.show(out)
            shown += 1
            tick += 1
            if on_frame is not None:
                on_frame(tick, self._stats(shown, dropped, start))
        return self._stats(shown, dropped, start)

    def _stats(self, shown: int, dropped: int, start: float) -> LiveStats:
        return LiveStats(
            frames_shown=shown,
            frames_dropped=dropped,
            detections=self.detections,
            boards_warped=len(self.homographies),
            duration_s=max(0.0, self._clock() - start),
            fps=self.fps,
        )


# -- the virtual detection and warping files ------------------------------------------------------------------------------
class VirtualDetector:
    """The default virtual scene's sensor boards read through the in-process transport.

    Parameters
    ----------
    model : RigModel
        The virtual rig (its projector).
    placed : sequence of PlacedBoard, optional
        The boards; default :func:`default_virtual_boards`.
    bits : int
        Gray-code frames per axis.
    refine : bool
        Add the phase-shift frames (sub-pixel coordinates).
    rng : numpy.random.Generator or int or None
        Sensor noise.

    Attributes
    ----------
    projector : VirtualProjector
        The projector the sensors read (show frames on it).
    """

    def __init__(
        self,
        model: RigModel,
        placed: tuple[PlacedBoard, ...] | None = None,
        *,
        bits: int = 8,
        refine: bool = False,
        rng: np.random.Generator | int | None = None,
    ) -> None:
        from lightscan.sim.devices import VirtualProjector
        from lightscan.sim.sensor_boards import VirtualSensorBoards

        if not isinstance(model, RigModel):
            raise InputError(f"model: expected a RigModel, got {type(model).__name__}")
        self.model = model
        self.placed = default_virtual_boards(model) if placed is None else tuple(placed)
        self.projector = VirtualProjector(model.projector.size)
        self._virtual = VirtualSensorBoards(model, self.projector, self.placed, rng=rng)
        self.bits = bits
        self.refine = refine

    @property
    def boards(self) -> tuple[SensorBoard, ...]:
        return tuple(p.board for p in self.placed)

    def detect(self, progress: Callable[[int, int], None] | None = None) -> DetectionResult:
        """One detection run of every board (see :func:`lightscan.correct.detect.detect_boards`)."""
        from lightscan.correct.detect import detect_boards
        from lightscan.correct.transport import InProcessTransport

        return detect_boards(
            self.boards,
            InProcessTransport.for_virtual_boards(self._virtual),
            self.projector,
            bits=self.bits,
            refine=self.refine,
            progress=progress,
        )

    def true_proj_px(self, board_id: int) -> np.ndarray:
        """``(K, 2)`` true projector px of the sensors of board ``board_id``."""
        return self._virtual.true_proj_px(board_id)


VIDEO_SUFFIXES = (".avi", ".mp4", ".mov", ".mkv", ".webm", ".m4v")
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp")
_FOURCC = {".avi": "MJPG", ".mp4": "mp4v", ".mov": "mp4v", ".mkv": "MJPG", ".m4v": "mp4v"}


@dataclass(frozen=True)
class WarpSummary:
    """What :func:`warp_file` wrote: ``frames`` frames, ``boards`` boards lit, to ``out``."""

    out: Path
    frames: int
    boards: int
    kind: str  # "image", "frames" (a folder of PNG files) or "video"


def warp_file(
    source: str | Path,
    detection: DetectionResult,
    out: str | Path,
    *,
    boards: tuple[SensorBoard, ...] | None = None,
    fit: str = "letterbox",
    overwrite: bool = False,
    progress: Callable[[int, int], None] | None = None,
) -> WarpSummary:
    """Pre-warp an image or a video for the boards of ``detection`` into files.

    An image (PNG, JPEG, TIFF, BMP) gives one PNG projector frame at ``out`` (``.png``).
    A video (any file OpenCV reads) gives a video file when ``out`` ends in a video suffix
    (``.avi`` Motion-JPEG, ``.mp4`` MPEG-4), else a folder ``out`` of PNG frames
    ``frame_000000.png``, ... Everything is written under a temporary name and renamed at
    the end: an error leaves no partial output.

    Raises
    ------
    InputError
        No usable board in ``detection``, an unreadable source, a bad ``out`` suffix.
    MissingFileError
        ``source`` does not exist.
    OutputExistsError
        ``out`` exists and ``overwrite`` is false.
    """
    import shutil

    from lightscan._core.errors import OutputExistsError
    from lightscan._core.files import atomic_path, atomic_write_bytes, temporary_name
    from lightscan._core.images import encode_image, read_image

    src, dst = Path(source), Path(out)
    if not src.is_file():
        raise MissingFileError(f"source: the file {str(src)!r} does not exist")
    homs = homographies_from_detection(detection, boards)
    if not homs:
        raise InputError("detection: expected at least one board with status 'ok' (every board failed)")
    size = detection.projector_size
    if src.suffix.lower() in IMAGE_SUFFIXES:
        if dst.suffix.lower() != ".png":
            raise InputError(f"out: expected a .png file for an image, got {str(dst)!r}")
        image = read_image(src, colour=True)
        if image.dtype != np.uint8:
            raise InputError(f"source: expected an 8-bit image, got {image.dtype}")
        frame = FrameWarper(homs, size, ImageSize(image.shape[1], image.shape[0]), fit=fit).warp(image)  # type: ignore[arg-type]
        atomic_write_bytes(dst, encode_image(frame, ".png"), overwrite=overwrite)
        return WarpSummary(dst, 1, len(homs), "image")
    video = VideoFileSource(src)
    total = video.frame_count
    warper = FrameWarper(homs, size, video.size, fit=fit)  # type: ignore[arg-type]
    n = 0
    try:
        if dst.suffix.lower() in VIDEO_SUFFIXES:
            fourcc = _FOURCC.get(dst.suffix.lower(), "MJPG")
            fps = video.fps if video.fps > 0 else 30.0
            with atomic_path(dst, overwrite=overwrite) as tmp:
                writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter.fourcc(*fourcc), fps, (size.width, size.height))
                if not writer.isOpened():
                    raise InputError(f"out: OpenCV cannot write a {dst.suffix} video here ({str(dst)!r})")
                try:
                    for frame in video:
                        writer.write(cv2.cvtColor(warper.warp(frame), cv2.COLOR_RGB2BGR))
                        n += 1
                        if progress is not None:
                            progress(n, max(total, n))
                finally:
                    writer.release()
            return WarpSummary(dst, n, len(homs), "video")
        if dst.suffix:
            raise InputError(f"out: expected a video file ({', '.join(VIDEO_SUFFIXES)}) or a folder, got {str(dst)!r}")
        if dst.exists() and (not dst.is_dir() or (any(dst.iterdir()) and not overwrite)):
            raise OutputExistsError(f"out: {str(dst)!r} exists; pass overwrite to replace it")
        tmp_dir = temporary_name(dst)
        tmp_dir.mkdir(parents=True)
        try:
            for frame in video:
                (tmp_dir / f"frame_{n:06d}.png").write_bytes(encode_image(warper.warp(frame), ".png"))
                n += 1
                if progress is not None:
                    progress(n, max(total, n))
            if dst.exists():
                shutil.rmtree(dst)
            tmp_dir.rename(dst)
        except BaseException:
            shutil.rmtree(tmp_dir, ignore_errors=True)
            raise
        return WarpSummary(dst, n, len(homs), "frames")
    finally:
        video.close()
