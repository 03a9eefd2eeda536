"""Real cameras behind the :class:`~lightscan.rig.devices.Camera` protocol.

- :class:`OpenCVCamera`: UVC / V4L2 webcams (or anything ``cv2.VideoCapture`` opens) with
  manual exposure, gain and white balance. Automatic exposure, white balance and focus
  are switched off where the backend allows: a webcam that re-adjusts itself between
  frames makes the frames of one sequence incomparable. What the
  driver refused is reported in :attr:`OpenCVCamera.refused` rather than ignored.
- :class:`VideoFileCamera`: the frames of a video file, one per grab.
- :class:`ImageFolderCamera`: a folder of captured frames replayed in natural name order
  (read with :mod:`lightscan._core.images`).
- :class:`GenICamCamera`: industrial cameras through the optional ``harvesters`` package
  and a GenTL producer (``.cti``), with hardware-trigger configuration.
- :func:`list_cameras`: the video devices this machine has.

Colour: every driver returns RGB ``(H, W, 3)`` (red first). OpenCV delivers BGR; it is
converted to RGB once, in the driver, right after the frame is read. ``grey=True``
converts to grey instead, with :func:`lightscan._core.colour.rgb_to_grey` (Rec. 601).
The live and video cameras return colour unless ``grey=True``; :class:`ImageFolderCamera`
returns grey unless ``grey=False`` (then colour files come as RGB, as
:func:`lightscan._core.images.read_image` with ``colour=True`` reads them). The dtype is
kept (uint8 for most webcams, uint16 for 16-bit images and industrial cameras).
"""

from __future__ import annotations

import glob
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from lightscan._core.colour import rgb_to_grey
from lightscan._core.errors import DeviceError, FileFormatError, InputError, MissingFileError
from lightscan._core.types import ImageSize
from lightscan._core.validation import check_positive

__all__ = [
    "CameraInfo",
    "GenICamCamera",
    "ImageFolderCamera",
    "OpenCVCamera",
    "VideoFileCamera",
    "list_cameras",
]

#: Backends selectable by name in :class:`OpenCVCamera`.
BACKENDS = {
    "any": cv2.CAP_ANY,
    "v4l2": cv2.CAP_V4L2,
    "ffmpeg": cv2.CAP_FFMPEG,
    "gstreamer": cv2.CAP_GSTREAMER,
    "dshow": cv2.CAP_DSHOW,
    "msmf": cv2.CAP_MSMF,
    "avfoundation": cv2.CAP_AVFOUNDATION,
}
#: Values of CAP_PROP_AUTO_EXPOSURE meaning "manual" on the backends that have one (V4L2: 1, DirectShow: 0.25).
_MANUAL_EXPOSURE_VALUES = (1.0, 0.25)
_AUTO_EXPOSURE_VALUES = (3.0, 0.75)
#: Relative tolerance when reading a property back to see whether the driver took it.
_READBACK_RTOL = 0.05


def _bgr_to_output(frame: np.ndarray, grey: bool) -> np.ndarray:
    if frame.ndim == 3 and frame.shape[2] == 1:
        frame = frame[:, :, 0]
    if frame.ndim == 2:
        return frame
    if frame.shape[2] == 4:
        frame = cv2.cvtColor(frame, cv2.COLOR_BGRA2BGR)
    rgb = cv2.cvtColor(frame, cv2.COLOR_BGR2RGB)  # the one BGR -> RGB conversion of the OpenCV drivers
    return rgb_to_grey(rgb) if grey else rgb


def _bit_depth(dtype: np.dtype) -> int:
    return 8 if np.dtype(dtype).itemsize == 1 else 16


class _CaptureBase:
    """Shared ``cv2.VideoCapture`` handling: open, first frame (size and dtype), grab, close."""

    _what = "camera"

    def __init__(self, cap: cv2.VideoCapture, name: str, grey: bool) -> None:
        self._cap = cap
        self.name = name
        self.grey = bool(grey)
        self._pending: np.ndarray | None = None
        first = self._read()
        if first is None:
            cap.release()
            raise DeviceError(f"{self._what} {name!r}: opened but delivered no frame")
        self._pending = first
        self._size = ImageSize(int(first.shape[1]), int(first.shape[0]))
        self._dtype = first.dtype

    def _read(self) -> np.ndarray | None:
        ok, frame = self._cap.read()
        if not ok or frame is None:
            return None
        return _bgr_to_output(frame, self.grey)

    @property
    def size(self) -> ImageSize:
        return self._size

    @property
    def bit_depth(self) -> int:
        return _bit_depth(self._dtype)

    def grab(self) -> np.ndarray:
        """The next frame, (H, W) or (H, W, 3) RGB, in the stream's dtype.

        Raises
        ------
        DeviceError
            The device stopped delivering (unplugged, end of a file) or was closed.
        """
        if self._pending is not None:
            pending, self._pending = self._pending, None
            return pending
        if self._cap is None or not self._cap.isOpened():
            raise DeviceError(f"{self._what} {self.name!r}: closed")
        frame = self._read()
        if frame is None:
            raise DeviceError(self._no_frame_message())
        return frame

    def _no_frame_message(self) -> str:
        return f"{self._what} {self.name!r}: no frame (disconnected or stopped delivering?)"

    def close(self) -> None:
        if self._cap is not None:
            self._cap.release()

    def __enter__(self) -> Any:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class OpenCVCamera(_CaptureBase):
    """A webcam (UVC / V4L2 index or device path) through ``cv2.VideoCapture``.

    Parameters
    ----------
    source : int or str
        Device index (``0``), device path (``"/dev/video2"``) or anything else
        ``cv2.VideoCapture`` opens (a video file, a GStreamer pipeline).
    size : ImageSize, optional
        Requested resolution (the driver may pick another; :attr:`size` is what it gave).
    fps : float, optional
        Requested frame rate.
    exposure : float, optional
        Manual exposure in the backend's unit (V4L2: 100 us steps, DirectShow: log2 s).
        Auto exposure is switched off first.
    gain : float, optional
    white_balance_k : float, optional
        Manual white-balance temperature (K); auto white balance is switched off.
    manual : bool
        Switch off auto exposure, auto white balance and autofocus even when no value is
        given (default True: a structured-light sequence needs fixed settings).
    grey : bool
        Return grey frames.
    backend : str
        One of ``BACKENDS`` ("any", "v4l2", ...).
    buffer_size : int
        Driver buffer length to ask for (1: the freshest frames).
    timeout_s : float
        Open and read timeout asked of the backend (s); the Sequencer also times out grabs.

    Attributes
    ----------
    settings : dict
        ``{property: {"requested": ..., "actual": ..., "accepted": bool}}`` for every
        setting tried.
    refused : tuple of str
        The settings the driver did not take.

    Raises
    ------
    DeviceError
        The device cannot be opened or gives no frame.
    InputError
        Bad arguments.
    """

    _what = "camera"

    def __init__(
        self,
        source: int | str = 0,
        *,
        size: ImageSize | None = None,
        fps: float | None = None,
        exposure: float | None = None,
        gain: float | None = None,
        white_balance_k: float | None = None,
        manual: bool = True,
        grey: bool = False,
        backend: str = "any",
        buffer_size: int = 1,
        timeout_s: float = 5.0,
    ) -> None:
        if isinstance(source, bool) or not isinstance(source, (int, str, os.PathLike)):
            raise InputError(f"source: expected a device index or a path, got {source!r}")
        if backend not in BACKENDS:
            raise InputError(f"backend: expected one of {', '.join(BACKENDS)}, got {backend!r}")
        if size is not None and not isinstance(size, ImageSize):
            raise InputError(f"size: expected an ImageSize or None, got {type(size).__name__}")
        if isinstance(buffer_size, bool) or not isinstance(buffer_size, int) or buffer_size < 1:
            raise InputError(f"buffer_size: expected an integer >= 1, got {buffer_size!r}")
        timeout_ms = int(1000 * check_positive(timeout_s, "timeout_s"))
        src: int | str = source if isinstance(source, int) else os.fspath(source)
        params = [cv2.CAP_PROP_OPEN_TIMEOUT_MSEC, timeout_ms, cv2.CAP_PROP_READ_TIMEOUT_MSEC, timeout_ms]
        try:
            cap = cv2.VideoCapture(src, BACKENDS[backend], params)
        except cv2.error as exc:
            raise DeviceError(f"camera {src!r}: OpenCV could not open it: {exc}") from None
        if not cap.isOpened():
            raise DeviceError(
                f"camera {src!r}: cannot be opened with backend {backend!r} (is it plugged in, in use by another "
                "program, or do you lack permission for the device?)"
            )
        self.settings: dict[str, dict[str, Any]] = {}
        self._cap = cap
        self._buffer_size = buffer_size
        self._set("buffer_size", cv2.CAP_PROP_BUFFERSIZE, float(buffer_size))
        if size is not None:
            self._set("width", cv2.CAP_PROP_FRAME_WIDTH, float(size.width))
            self._set("height", cv2.CAP_PROP_FRAME_HEIGHT, float(size.height))
        if fps is not None:
            self._set("fps", cv2.CAP_PROP_FPS, check_positive(fps, "fps"))
        if manual or exposure is not None:
            self._set_manual_exposure()
        if exposure is not None:
            self._set("exposure", cv2.CAP_PROP_EXPOSURE, float(exposure))
        if gain is not None:
            self._set("gain", cv2.CAP_PROP_GAIN, float(gain))
        if manual or white_balance_k is not None:
            self._set("auto_white_balance", cv2.CAP_PROP_AUTO_WB, 0.0)
        if white_balance_k is not None:
            self._set(
                "white_balance_k", cv2.CAP_PROP_WB_TEMPERATURE, check_positive(white_balance_k, "white_balance_k")
            )
        if manual:
            self._set("autofocus", cv2.CAP_PROP_AUTOFOCUS, 0.0)
        super().__init__(cap, str(src), grey)
        if size is not None and self.size != size:
            self.settings["size"] = {"requested": str(size), "actual": str(self.size), "accepted": False}

    def _set(self, name: str, prop: int, value: float) -> bool:
        try:
            ok = bool(self._cap.set(prop, value))
            actual = float(self._cap.get(prop))
        except cv2.error:
            ok, actual = False, float("nan")
        accepted = ok and np.isfinite(actual) and abs(actual - value) <= _READBACK_RTOL * max(abs(value), 1.0)
        self.settings[name] = {"requested": value, "actual": actual, "accepted": bool(accepted)}
        return bool(accepted)

    def _set_manual_exposure(self) -> None:
        for value in _MANUAL_EXPOSURE_VALUES:
            if self._set("auto_exposure", cv2.CAP_PROP_AUTO_EXPOSURE, value):
                return

    @property
    def refused(self) -> tuple[str, ...]:
        """Names of the settings the driver did not take (see :attr:`settings`)."""
        return tuple(k for k, v in self.settings.items() if not v["accepted"])

    @property
    def exposure(self) -> float:
        """The backend's exposure value (its unit); setting it switches auto exposure off.

        Raises
        ------
        DeviceError
            On setting, when the driver does not take the value.
        """
        return float(self._cap.get(cv2.CAP_PROP_EXPOSURE))

    @exposure.setter
    def exposure(self, value: float) -> None:
        self._set_manual_exposure()
        if not self._set("exposure", cv2.CAP_PROP_EXPOSURE, float(value)):
            got = self.settings["exposure"]["actual"]
            raise DeviceError(f"camera {self.name!r}: the driver refused exposure {value!r} (it reports {got!r})")

    def flush(self) -> int:
        """Drop the frames the driver buffered (grabs ``buffer_size`` frames); return how many."""
        n = 0
        if self._pending is not None:
            self._pending = None
            n += 1
        for _ in range(self._buffer_size):
            if self._cap.grab():
                n += 1
        return n


class VideoFileCamera(_CaptureBase):
    """The frames of a video file through the Camera protocol (one frame per grab).

    Parameters
    ----------
    path : path
        Any file OpenCV's FFmpeg backend reads (lossless FFV1 / HFYU / PNG-in-AVI keep
        the exact pixel values; MJPG and other lossy codecs do not).
    grey : bool
        Return grey frames.
    loop : bool
        Start again at the first frame after the last (else grabbing past the end is a DeviceError).

    Raises
    ------
    MissingFileError
        The file does not exist.
    FileFormatError
        OpenCV cannot read it as a video.
    """

    _what = "video file"

    def __init__(self, path: str | os.PathLike[str], *, grey: bool = False, loop: bool = False) -> None:
        p = Path(path)
        if not p.is_file():
            raise MissingFileError(f"path: video file {str(p)!r} does not exist")
        cap = cv2.VideoCapture(str(p), cv2.CAP_FFMPEG)
        if not cap.isOpened():
            cap = cv2.VideoCapture(str(p))
        if not cap.isOpened():
            raise FileFormatError(f"video file {str(p)!r}: OpenCV cannot read it as a video")
        self.path = p
        self.loop = bool(loop)
        self.frames_read = 0
        count = cap.get(cv2.CAP_PROP_FRAME_COUNT)
        self.n_frames: int | None = int(count) if count and count > 0 else None
        try:
            super().__init__(cap, str(p), grey)
        except DeviceError:
            raise FileFormatError(f"video file {str(p)!r}: holds no readable frame") from None

    def grab(self) -> np.ndarray:
        """The next frame of the file.

        Raises
        ------
        DeviceError
            Past the last frame (unless ``loop``).
        """
        try:
            frame = super().grab()
        except DeviceError:
            if not self.loop or self.frames_read == 0:
                raise
            self._cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
            frame = super().grab()
        self.frames_read += 1
        return frame

    def _no_frame_message(self) -> str:
        return f"video file {self.name!r}: ended after {self.frames_read} frame(s)"


class ImageFolderCamera:
    """Replays a folder of captured frames through the Camera protocol (natural name order).

    Parameters
    ----------
    folder : path
    pattern : str
        Glob pattern of the frames (``"*.png"``; hidden files skipped).
    grey : bool
        Convert colour frames to grey (the default); ``False`` keeps them as RGB
        ``(H, W, 3)`` (grey files stay ``(H, W)``).
    loop : bool
        Start again after the last frame.

    Raises
    ------
    MissingFileError, FileFormatError
        No such folder, no matching file, or an unreadable first frame.
    """

    def __init__(
        self, folder: str | os.PathLike[str], *, pattern: str = "*.png", grey: bool = True, loop: bool = False
    ) -> None:
        from lightscan._core.images import natural_sort_key, read_image

        root = Path(folder)
        if not root.is_dir():
            raise MissingFileError(f"folder: capture folder {str(root)!r} does not exist or is not a folder")
        files = [f for f in root.glob(pattern) if f.is_file() and not f.name.startswith(".")]
        files.sort(key=lambda f: natural_sort_key(f.relative_to(root).as_posix()))
        if not files:
            raise FileFormatError(f"capture folder {str(root)!r} has no files matching {pattern!r}")
        self.folder = root
        self.files = tuple(files)
        self.grey = bool(grey)
        self.loop = bool(loop)
        self._read = read_image
        self._index = 0
        first = read_image(files[0], colour=not self.grey)
        self._first = first
        self._size = ImageSize(int(first.shape[1]), int(first.shape[0]))
        self._dtype = first.dtype

    @property
    def size(self) -> ImageSize:
        return self._size

    @property
    def bit_depth(self) -> int:
        """8 for 8-bit files, 16 for 16-bit ones (the sensor's true depth is not in the file)."""
        return _bit_depth(self._dtype)

    @property
    def n_frames(self) -> int:
        return len(self.files)

    def grab(self) -> np.ndarray:
        """The next file's image, in its own dtype.

        Raises
        ------
        DeviceError
            Past the last file (unless ``loop``), or a file that cannot be read (named).
        """
        if self._index >= len(self.files):
            if not self.loop:
                raise DeviceError(f"image folder {str(self.folder)!r}: no more frames after {len(self.files)}")
            self._index = 0
        f = self.files[self._index]
        self._index += 1
        try:
            image = self._first if self._index == 1 else self._read(f, colour=not self.grey)
        except (FileFormatError, MissingFileError) as exc:
            raise DeviceError(f"image folder: frame {f.name!r} cannot be read: {exc}") from exc
        if image.shape != self._first.shape or image.dtype != self._dtype:
            raise DeviceError(
                f"image folder: frame {f.name!r} is {image.shape} {image.dtype}, the first frame is "
                f"{self._first.shape} {self._dtype}"
            )
        return image

    def rewind(self) -> None:
        """Start again at the first frame."""
        self._index = 0


class GenICamCamera:
    """An industrial GenICam camera through the optional ``harvesters`` package.

    Untested here: it needs a GenTL producer (``.cti`` file, from the camera vendor or
    e.g. the open-source Aravis producer) and a camera; the test suite only checks that it
    fails clearly without them. Install with ``pip install harvesters``.

    Parameters
    ----------
    cti : path
        The GenTL producer; default: the first ``.cti`` on ``GENICAM_GENTL64_PATH``.
    device : int or dict
        Index in the device list, or a search key such as ``{"serial_number": "123"}``.
    exposure_us : float, optional
        ``ExposureTime`` (us); ``ExposureAuto`` is switched off.
    gain_db : float, optional
        ``Gain`` (dB); ``GainAuto`` is switched off.
    trigger : {"off", "hardware", "software"}
        ``"hardware"``: ``TriggerMode=On`` on ``trigger_source`` (the projector's sync
        output wired to that line; use with :class:`~lightscan.rig.sync.HardwareTriggerSync`).
    trigger_source : str
        ``"Line0"``, ``"Line1"``, ...
    trigger_activation : str
        ``"RisingEdge"`` or ``"FallingEdge"``.
    pixel_format : str, optional
        e.g. ``"Mono8"``, ``"Mono12"`` (returned as uint16).
    timeout_s : float
        Longest wait for a frame (s).

    Raises
    ------
    DeviceError
        ``harvesters`` is not installed, no producer or device is found, or the camera
        refuses a setting (named).
    """

    def __init__(
        self,
        *,
        cti: str | os.PathLike[str] | None = None,
        device: int | dict[str, str] = 0,
        exposure_us: float | None = None,
        gain_db: float | None = None,
        trigger: str = "off",
        trigger_source: str = "Line0",
        trigger_activation: str = "RisingEdge",
        pixel_format: str | None = None,
        timeout_s: float = 2.0,
    ) -> None:
        if trigger not in ("off", "hardware", "software"):
            raise InputError(f"trigger: expected one of 'off', 'hardware', 'software', got {trigger!r}")
        try:
            from harvesters.core import Harvester  # type: ignore[import-not-found]
        except ImportError:
            raise DeviceError(
                "GenICam camera: the optional package 'harvesters' is not installed (pip install harvesters) "
                "and a GenTL producer (.cti) from your camera vendor is needed"
            ) from None
        producer = _find_cti(cti)
        self.timeout_s = check_positive(timeout_s, "timeout_s")
        self._h = Harvester()
        (getattr(self._h, "add_file", None) or self._h.add_cti_file)(str(producer))
        (getattr(self._h, "update", None) or self._h.update_device_info_list)()
        if not self._h.device_info_list:
            self._h.reset()
            raise DeviceError(f"GenICam camera: the producer {str(producer)!r} finds no device")
        create = getattr(self._h, "create", None) or self._h.create_image_acquirer
        try:
            self._ia = create(device) if isinstance(device, int) else create(search_key=device)
        except Exception as exc:
            self._h.reset()
            raise DeviceError(f"GenICam camera: cannot open device {device!r}: {exc}") from exc
        self.refused: list[str] = []
        nm = self._ia.remote_device.node_map
        self._node_map = nm
        if pixel_format is not None:
            self._node("PixelFormat", pixel_format)
        if exposure_us is not None:
            self._node("ExposureAuto", "Off", required=False)
            self._node("ExposureTime", float(exposure_us))
        if gain_db is not None:
            self._node("GainAuto", "Off", required=False)
            self._node("Gain", float(gain_db))
        self.trigger = trigger
        if trigger == "off":
            self._node("TriggerMode", "Off", required=False)
        else:
            self._node("TriggerSelector", "FrameStart", required=False)
            self._node("TriggerMode", "On")
            self._node("TriggerSource", trigger_source if trigger == "hardware" else "Software")
            if trigger == "hardware":
                self._node("TriggerActivation", trigger_activation, required=False)
        self._size = ImageSize(int(nm.Width.value), int(nm.Height.value))
        fmt = str(nm.PixelFormat.value) if hasattr(nm, "PixelFormat") else "Mono8"
        self._bits = 8 if fmt.endswith("8") else 16
        (getattr(self._ia, "start", None) or self._ia.start_acquisition)()

    def _node(self, name: str, value: Any, *, required: bool = True) -> None:
        try:
            getattr(self._node_map, name).value = value
        except Exception as exc:
            self.refused.append(name)
            if required:
                raise DeviceError(f"GenICam camera: the camera refused {name} = {value!r}: {exc}") from exc

    @property
    def size(self) -> ImageSize:
        return self._size

    @property
    def bit_depth(self) -> int:
        return self._bits

    @property
    def exposure(self) -> float:
        """``ExposureTime`` (us)."""
        return float(self._node_map.ExposureTime.value)

    @exposure.setter
    def exposure(self, value: float) -> None:
        self._node("ExposureTime", float(value))

    def grab(self) -> np.ndarray:
        """The next frame (the triggered one in trigger mode), waiting at most ``timeout_s``.

        Raises
        ------
        DeviceError
            No frame in time (missed trigger, cable) or a transfer error.
        """
        if self.trigger == "software":
            self._node_map.TriggerSoftware.execute()
        fetch = getattr(self._ia, "fetch", None) or self._ia.fetch_buffer
        try:
            with fetch(timeout=self.timeout_s) as buffer:
                component = buffer.payload.components[0]
                data = np.array(component.data, copy=True).reshape(component.height, component.width)
        except Exception as exc:
            raise DeviceError(f"GenICam camera: no frame within {self.timeout_s:g} s ({exc})") from exc
        return data.astype(np.uint8 if self._bits == 8 else np.uint16, copy=False)

    def flush(self) -> int:
        """Drop frames already delivered (e.g. from spurious triggers); return how many."""
        fetch = getattr(self._ia, "try_fetch", None)
        n = 0
        if fetch is None:
            return 0
        while True:
            buffer = fetch(timeout=0.001)
            if buffer is None:
                return n
            buffer.queue()
            n += 1

    def close(self) -> None:
        try:
            (getattr(self._ia, "stop", None) or self._ia.stop_acquisition)()
            self._ia.destroy()
        finally:
            self._h.reset()

    def __enter__(self) -> GenICamCamera:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _find_cti(cti: str | os.PathLike[str] | None) -> Path:
    if cti is not None:
        p = Path(cti)
        if not p.is_file():
            raise DeviceError(f"GenICam camera: GenTL producer {str(p)!r} does not exist")
        return p
    for folder in os.environ.get("GENICAM_GENTL64_PATH", "").split(os.pathsep):
        if folder:
            found = sorted(Path(folder).glob("*.cti"))
            if found:
                return found[0]
    raise DeviceError("GenICam camera: no GenTL producer; pass cti=PATH or set GENICAM_GENTL64_PATH")


@dataclass(frozen=True)
class CameraInfo:
    """A camera found on this machine.

    Attributes
    ----------
    id : str
        What to pass as ``--camera`` (a device path, an index, or ``genicam:<n>``).
    name : str
        The driver's name for it.
    kind : str
        ``"v4l2"``, ``"opencv"`` or ``"genicam"``.
    """

    id: str
    name: str
    kind: str

    def to_dict(self) -> dict[str, str]:
        return {"id": self.id, "name": self.name, "kind": self.kind}


def list_cameras(*, probe_indices: int = 0) -> list[CameraInfo]:
    """The cameras of this machine.

    On Linux the V4L2 devices (``/dev/video*``, with their names from sysfs); elsewhere,
    or in addition, OpenCV indices ``0 .. probe_indices-1`` that open (slow: each probe
    opens the device). GenICam devices are listed when ``harvesters`` and a GenTL
    producer are available.
    """
    out: list[CameraInfo] = []
    if sys.platform.startswith("linux"):
        for dev in sorted(glob.glob("/dev/video*"), key=lambda d: int("".join(c for c in d if c.isdigit()) or 0)):
            sys_name = Path("/sys/class/video4linux") / Path(dev).name / "name"
            try:
                name = sys_name.read_text().strip()
            except OSError:
                name = "V4L2 device"
            out.append(CameraInfo(dev, name, "v4l2"))
    for i in range(int(probe_indices)):
        cap = cv2.VideoCapture(i)
        try:
            if cap.isOpened():
                out.append(CameraInfo(str(i), f"OpenCV camera {i} ({cap.getBackendName()})", "opencv"))
        finally:
            cap.release()
    try:
        from harvesters.core import Harvester  # type: ignore[import-not-found]
    except ImportError:
        return out
    try:
        producer = _find_cti(None)
    except DeviceError:
        return out
    h = Harvester()
    try:
        (getattr(h, "add_file", None) or h.add_cti_file)(str(producer))
        (getattr(h, "update", None) or h.update_device_info_list)()
        for i, info in enumerate(h.device_info_list):
            out.append(CameraInfo(f"genicam:{i}", str(getattr(info, "model", info)), "genicam"))
    finally:
        h.reset()
    return out
