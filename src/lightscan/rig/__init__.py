"""Devices and capture: the Camera / Projector / LightSource protocols, real drivers, synchronization, the Sequencer.

Real devices: :mod:`lightscan.rig.projector_window` (needs the ``hardware`` extra, pygame)
and :mod:`lightscan.rig.cameras`; synchronization strategies in :mod:`lightscan.rig.sync`;
latency and exposure in :mod:`lightscan.rig.latency` and :mod:`lightscan.rig.exposure`;
scanning with them is :mod:`lightscan.scan.hardware`.
"""

from lightscan.rig.devices import Camera, LightSource, Projector
from lightscan.rig.exposure import ExposureResult, HdrCapture, auto_exposure, capture_hdr, merge_hdr
from lightscan.rig.latency import LatencyReport, measure_latency
from lightscan.rig.sequencer import CaptureSet, Sequencer
from lightscan.rig.sync import (
    DirectSync,
    FreeRunningSync,
    HardwareTriggerSync,
    SoftwareTriggerSync,
    make_sync,
    order_free_running_stream,
)

__all__ = [
    "Camera",
    "LightSource",
    "CaptureSet",
    "DirectSync",
    "ExposureResult",
    "FreeRunningSync",
    "HardwareTriggerSync",
    "HdrCapture",
    "LatencyReport",
    "Projector",
    "Sequencer",
    "SoftwareTriggerSync",
    "auto_exposure",
    "capture_hdr",
    "make_sync",
    "measure_latency",
    "merge_hdr",
    "order_free_running_stream",
]
