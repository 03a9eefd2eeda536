"""Devices and capture: the Camera / Projector protocols and the Sequencer that drives them."""

from lightscan.rig.devices import Camera, Projector
from lightscan.rig.sequencer import CaptureSet, Sequencer

__all__ = ["Camera", "CaptureSet", "Projector", "Sequencer"]
