"""Scanning with real devices: open them, fix exposure, synchronize, capture, reconstruct.

:func:`scan_with_devices` is the library function behind ``lightscan scan --projector
DISPLAY --camera ID``: it opens the devices (or takes ready ones), optionally chooses the
exposure and measures the latency, captures the codec's sequence through the
:class:`~lightscan.rig.sequencer.Sequencer` with the chosen synchronization, and hands
the captures to :func:`lightscan.scan.workflow.reconstruct_stacks`, which writes the
scan folder. Several cameras (a list) share the projector: each frame is shown once and
grabbed by every camera, and camera ``i`` is camera ``i`` of the calibration. The capture's own record (sync strategy, latency, exposure, attempts,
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
from collections.abc import Callable, Sequence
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
    camera: Camera | str | int | Sequence[Camera | str | int],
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
    """Capture a codec's sequence with a projector and one or more cameras, reconstruct it, write a scan folder.

    Parameters
    ----------
    out : path
        The scan folder to create (refused before any capture if it exists and is not
        empty, unless ``overwrite``).
    projector : Projector or str or int
        A ready projector, or a specification for :func:`open_projector`.
    camera : Camera or str or int, or a sequence of them
        A ready camera, or a specification for :func:`open_camera` (opened in grey); a
        list for several cameras sharing the projector (camera ``i`` of the calibration is
        the list's ``i``-th; the scan folder gets ``cam<i>/`` for each and the fused cloud).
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
        :func:`lightscan.rig.latency.measure_latency` first when not given (with every
        camera; the longest recommended wait is used).
    auto_expose : bool
        Choose the exposure with :func:`lightscan.rig.exposure.auto_exposure` first, for
        each camera (the cameras need an exposure control).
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
        Unknown specifications, sync name or codec; no cameras, or more cameras than the
        calibration has.
    DeviceError
        A device failed, timed out, or the sequence could not be captured in order (after
        the retries; frames kept in ``partial_dir``).
    """
    from lightscan.patterns.registry import codec_from_name
    from lightscan.rig.exposure import auto_exposure
    from lightscan.rig.latency import measure_latency
    from lightscan.scan.folder import ScanFolder
    from lightscan.scan.workflow import reconstruct_stacks

    report = progress or (lambda stage, done, total: None)
    calib = calibration if isinstance(calibration, RigCalibration) else load_rig_calibration(calibration)
    model = calib.model
    the_codec = (
        codec_from_name(codec, model.projector.size, **(codec_params or {})) if isinstance(codec, str) else codec
    )
    if isinstance(sync, str):
        if sync not in SYNC_NAMES:
            raise InputError(f"sync: expected one of {', '.join(SYNC_NAMES)}, got {sync!r}")
    camera_specs = _camera_list(camera)
    if len(camera_specs) > len(model.cameras):
        raise InputError(f"camera: the calibration has {len(model.cameras)} camera(s), got {len(camera_specs)} cameras")
    folder = ScanFolder.stage(out, overwrite=overwrite)  # refuse early, before any capture; in place when complete
    opened: list[Any] = []
    record: dict[str, Any] = {"format": "lightscan-capture", "version": 1}
    try:
        report("open devices", 0, 1)
        proj = open_projector(projector) if isinstance(projector, (str, int)) else projector
        if proj is not projector:
            opened.append(proj)
        cams = []
        for spec in camera_specs:
            cam = (
                open_camera(os.fspath(spec) if isinstance(spec, os.PathLike) else spec)
                if isinstance(spec, (str, int, os.PathLike))
                else spec
            )
            if cam is not spec:
                opened.append(cam)
            cams.append(cam)
        report("open devices", 1, 1)
        if proj.size != model.projector.size:
            raise CalibrationError(
                f"projector: the calibration is for a {model.projector.size} projector, the display is {proj.size}"
            )
        if the_codec.projector_size != proj.size:
            raise InputError(f"codec: made for a {the_codec.projector_size} projector, the display is {proj.size}")
        for i, cam in enumerate(cams):
            model.check_capture_size(i, cam.size.height, cam.size.width)
        if auto_expose:
            report("exposure", 0, len(cams))
            exposures = []
            for i, cam in enumerate(cams):
                exposures.append(auto_exposure(proj, cam).to_dict())
                report("exposure", i + 1, len(cams))
            record["exposure"] = exposures[0] if len(cams) == 1 else exposures
        if isinstance(sync, str):
            params = dict(sync_params or {})
            if sync == "software" and "latency_s" not in params:
                if latency_s is None:
                    report("latency", 0, len(cams))
                    latencies = []
                    for i, cam in enumerate(cams):
                        latencies.append(measure_latency(proj, cam))
                        report("latency", i + 1, len(cams))
                    dicts = [lat.to_dict() for lat in latencies]
                    record["latency"] = dicts[0] if len(cams) == 1 else dicts
                    latency_s = max(lat.recommended_wait_s for lat in latencies)
                params["latency_s"] = latency_s
            strategy = make_sync(sync, **params)
        else:
            strategy = sync
        frames = the_codec.generate()
        labels = the_codec.frame_labels()
        capture = Sequencer(
            proj, cams, sync=strategy, retries=retries, partial_dir=partial_dir, grab_timeout_s=grab_timeout_s
        ).run(frames, labels=labels, progress=lambda done, total: report("capture", done, total))
    finally:
        for device in reversed(opened):
            close = getattr(device, "close", None)
            if callable(close):
                close()
    stacks = list(capture.stacks)  # grey or RGB as each camera delivered it: the folder keeps it, points get its colour
    for stack, cam in zip(stacks, cams, strict=True):
        the_codec.check_captures(stack, image_size=cam.size)
    record["capture"] = capture.metadata
    atomic_write_text(
        folder.path_of("capture.json"), json.dumps(record, indent=2, default=_json_default) + "\n", overwrite=True
    )
    source = str(calibration) if not isinstance(calibration, RigCalibration) else (calib.source or "in memory")
    names = " and ".join(type(c).__name__ for c in cams)
    return reconstruct_stacks(
        stacks,
        calib,
        the_codec,
        folder,
        rig_source=source,
        notes=f"captured with {type(proj).__name__} and {names}, sync {capture.metadata.get('sync')}",
        extra_outputs={"capture": "capture.json"},
        progress=progress,
    )


def _camera_list(camera: Any) -> list[Any]:
    """``camera`` as a list of cameras or specifications (a str or int is one camera)."""
    if isinstance(camera, (str, int, os.PathLike)) or not isinstance(camera, Sequence):
        return [camera]
    cams = list(camera)
    if not cams:
        raise InputError("camera: expected a camera or a list of cameras, got an empty list")
    return cams


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"not JSON serializable: {type(value).__name__}")
