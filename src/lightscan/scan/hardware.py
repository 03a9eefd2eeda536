"""Scanning with real devices: open them, fix exposure, synchronize, capture, reconstruct.

:func:`scan_with_devices` is the library function behind ``lightscan scan --projector
DISPLAY --camera ID``: it opens the devices (or takes ready ones), optionally chooses the
exposure and measures the latency, captures the codec's sequence through the
:class:`~lightscan.rig.sequencer.Sequencer` with the chosen synchronization, and hands
the captures to :func:`lightscan.scan.workflow.reconstruct_stack`, which writes the
scan folder. The capture's own record (sync strategy, latency, exposure, attempts,
timestamps) goes to ``capture.json`` in the scan folder.

Device specifications (strings, as on the command line):

======================== ================================================================
projector                ``0``, ``1``, ... a display index (:class:`ProjectorWindow`);
                         ``preview`` a window on the main screen.
camera                   ``0``, ``1``, ... an OpenCV index; ``/dev/videoN`` a V4L2 device;
                         ``genicam:N`` a GenICam camera; a folder of images
                         (:class:`ImageFolderCamera`); a video file (:class:`VideoFileCamera`).
======================== ================================================================
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from lightscan._core.errors import CalibrationError, InputError
from lightscan._core.files import atomic_write_text
from lightscan.calibrate.rig_file import RigCalibration, load_rig_calibration
from lightscan.patterns._base import Codec
from lightscan.rig.devices import Camera, Projector
from lightscan.rig.sequencer import Sequencer
from lightscan.rig.sync import SYNC_NAMES, SyncStrategy, make_sync

__all__ = ["open_camera", "open_projector", "scan_with_devices"]


def open_projector(spec: str | int, *, size: Any = None) -> Projector:
    """A projector from a specification: a display index, or ``"preview"`` (a window of ``size``).

    Raises
    ------
    InputError
        An unknown specification.
    DeviceError
        The display cannot be opened (pygame missing, no such display).
    """
    from lightscan.rig.projector_window import ProjectorWindow

    text = str(spec).strip()
    if text == "preview":
        return ProjectorWindow(0, preview=True, size=size)
    if text.isdigit():
        return ProjectorWindow(int(text))
    raise InputError(f"projector: expected a display index (0, 1, ...) or 'preview', got {spec!r}")


def open_camera(spec: str | int, *, grey: bool = True, **options: Any) -> Camera:
    """A camera from a specification (see the module docstring); ``options`` go to its constructor.

    Raises
    ------
    InputError
        An unknown specification.
    DeviceError, MissingFileError, FileFormatError
        The camera or file cannot be opened.
    """
    from lightscan.rig.cameras import GenICamCamera, ImageFolderCamera, OpenCVCamera, VideoFileCamera

    text = str(spec).strip()
    if text.isdigit():
        return OpenCVCamera(int(text), grey=grey, **options)
    if text.startswith("genicam:"):
        index = text.split(":", 1)[1]
        if not index.isdigit():
            raise InputError(f"camera: expected 'genicam:<index>', got {spec!r}")
        return GenICamCamera(device=int(index), **options)
    path = Path(text)
    if text.startswith("/dev/"):
        return OpenCVCamera(text, grey=grey, **options)
    if path.is_dir():
        return ImageFolderCamera(path, grey=grey, **options)
    if path.is_file():
        return VideoFileCamera(path, grey=grey, **options)
    raise InputError(
        f"camera: expected an index, /dev/videoN, genicam:N, an image folder or a video file, got {spec!r} "
        "(no such device or file)"
    )


def scan_with_devices(
    out: str | os.PathLike[str],
    *,
    projector: Projector | str | int,
    camera: Camera | str | int,
    codec: Codec | str,
    calibration: RigCalibration | str | os.PathLike[str],
    sync: SyncStrategy | str = "software",
    sync_params: dict[str, Any] | None = None,
    latency_s: float | None = None,
    auto_expose: bool = False,
    codec_params: dict[str, Any] | None = None,
    retries: int = 1,
    partial_dir: str | os.PathLike[str] | None = None,
    grab_timeout_s: float | None = 10.0,
    overwrite: bool = False,
    progress: Callable[[str, int, int], None] | None = None,
) -> Any:
    """Capture a codec's sequence with a projector and a camera, reconstruct it, write a scan folder.

    Parameters
    ----------
    out : path
        The scan folder to create (refused before any capture if it exists and is not
        empty, unless ``overwrite``).
    projector : Projector or str or int
        A ready projector, or a specification for :func:`open_projector`.
    camera : Camera or str or int
        A ready camera, or a specification for :func:`open_camera` (opened in grey).
    codec : Codec or str
        A codec, or a registered name built for the calibration's projector size with
        ``codec_params``.
    calibration : RigCalibration or path
        The rig calibration (``lightscan calibrate`` writes one); its projector size must be
        the projector's and its camera size the camera's.
    sync : SyncStrategy or str
        A strategy, or one of ``"direct"``, ``"software"``, ``"free_running"``,
        ``"hardware"`` built with ``sync_params``.
    latency_s : float, optional
        For ``"software"``: the wait after each frame; measured with
        :func:`lightscan.rig.latency.measure_latency` first when not given.
    auto_expose : bool
        Choose the exposure with :func:`lightscan.rig.exposure.auto_exposure` first
        (the camera needs an exposure control).
    retries, partial_dir, grab_timeout_s
        Passed to the :class:`~lightscan.rig.sequencer.Sequencer`.
    overwrite : bool
    progress : callable, optional
        ``progress(stage, done, total)``.

    Returns
    -------
    lightscan.scan.workflow.ScanSummary
        With ``outputs["capture"] = "capture.json"`` added.

    Raises
    ------
    OutputExistsError
        ``out`` is not empty and ``overwrite`` is false.
    CalibrationError
        The calibration's projector or camera size differs from the devices'.
    InputError
        Unknown specifications, sync name or codec.
    DeviceError
        A device failed, timed out, or the sequence could not be captured in order (after
        the retries; frames kept in ``partial_dir``).
    """
    from lightscan.patterns.registry import codec_from_name
    from lightscan.rig.exposure import auto_exposure
    from lightscan.rig.latency import measure_latency
    from lightscan.scan.folder import ScanFolder
    from lightscan.scan.workflow import reconstruct_stack

    report = progress or (lambda stage, done, total: None)
    calib = calibration if isinstance(calibration, RigCalibration) else load_rig_calibration(calibration)
    model = calib.model
    the_codec = (
        codec_from_name(codec, model.projector.size, **(codec_params or {})) if isinstance(codec, str) else codec
    )
    if isinstance(sync, str):
        if sync not in SYNC_NAMES:
            raise InputError(f"sync: expected one of {', '.join(SYNC_NAMES)}, got {sync!r}")
    folder = ScanFolder.stage(out, overwrite=overwrite)  # refuse early, before any capture; in place when complete
    opened: list[Any] = []
    record: dict[str, Any] = {"format": "lightscan-capture", "version": 1}
    try:
        report("open devices", 0, 1)
        proj = open_projector(projector) if isinstance(projector, (str, int)) else projector
        if proj is not projector:
            opened.append(proj)
        cam = open_camera(camera) if isinstance(camera, (str, int)) else camera
        if cam is not camera:
            opened.append(cam)
        report("open devices", 1, 1)
        if proj.size != model.projector.size:
            raise CalibrationError(
                f"projector: the calibration is for a {model.projector.size} projector, the display is {proj.size}"
            )
        if the_codec.projector_size != proj.size:
            raise InputError(f"codec: made for a {the_codec.projector_size} projector, the display is {proj.size}")
        model.check_capture_size(0, cam.size.height, cam.size.width)
        if auto_expose:
            report("exposure", 0, 1)
            record["exposure"] = auto_exposure(proj, cam).to_dict()
            report("exposure", 1, 1)
        if isinstance(sync, str):
            params = dict(sync_params or {})
            if sync == "software" and "latency_s" not in params:
                if latency_s is None:
                    report("latency", 0, 1)
                    latency = measure_latency(proj, cam)
                    record["latency"] = latency.to_dict()
                    latency_s = latency.recommended_wait_s
                    report("latency", 1, 1)
                params["latency_s"] = latency_s
            strategy = make_sync(sync, **params)
        else:
            strategy = sync
        frames = the_codec.generate()
        labels = the_codec.frame_labels()
        capture = Sequencer(
            proj, [cam], sync=strategy, retries=retries, partial_dir=partial_dir, grab_timeout_s=grab_timeout_s
        ).run(frames, labels=labels, progress=lambda done, total: report("capture", done, total))
    finally:
        for device in reversed(opened):
            close = getattr(device, "close", None)
            if callable(close):
                close()
    stack = capture.stacks[0]  # grey or RGB as the camera delivered it: the folder keeps it, points get its colour
    the_codec.check_captures(stack, image_size=cam.size)
    record["capture"] = capture.metadata
    atomic_write_text(
        folder.path_of("capture.json"), json.dumps(record, indent=2, default=_json_default) + "\n", overwrite=True
    )
    source = str(calibration) if not isinstance(calibration, RigCalibration) else (calib.source or "in memory")
    return reconstruct_stack(
        stack,
        calib,
        the_codec,
        folder,
        rig_source=source,
        notes=f"captured with {type(proj).__name__} and {type(cam).__name__}, sync {capture.metadata.get('sync')}",
        extra_outputs={"capture": "capture.json"},
        progress=progress,
    )


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"not JSON serializable: {type(value).__name__}")
