"""The virtual rig: scenes, an exact renderer with ground truth, and virtual devices.

It implements the same device protocols as :mod:`lightscan.rig`, so everything above the
devices cannot tell it from real hardware, and it is the oracle of the accuracy tests.

Examples
--------
>>> from lightscan.sim import make_virtual_rig, scaled_rig_model
>>> import numpy as np
>>> rig = make_virtual_rig("sphere", model=scaled_rig_model(0.25), rng=0)
>>> rig.projector.show(np.full((200, 320), 255, np.uint8))
>>> rig.cameras[0].grab().shape
(256, 320)
"""

from lightscan.sim.board import BoardObject, random_board_poses, render_calibration_captures
from lightscan.sim.colour import DEFAULT_CROSSTALK, CameraColour
from lightscan.sim.default_rig import (
    DEFAULT_BASELINE_MM,
    DEFAULT_CAMERA_SIZE,
    DEFAULT_PROJECTOR_SIZE,
    DEFAULT_WORKING_DISTANCE_MM,
    VirtualRig,
    default_rig_model,
    make_virtual_rig,
    scaled_rig_model,
)
from lightscan.sim.devices import VirtualCamera, VirtualProjector
from lightscan.sim.lights import DirectionalLight, PointLight, VirtualLight
from lightscan.sim.renderer import GroundTruth, Renderer, RenderSettings
from lightscan.sim.scene import (
    Box,
    Cylinder,
    Hit,
    MeshObject,
    Plane,
    Scene,
    SceneObject,
    Sphere,
    dumbbell,
    make_scene,
    step_block,
)
from lightscan.sim.textures import DEFAULT_PATCH_COLOURS, Checker, ColourPatches, Texture
from lightscan.sim.threaded import (
    ThreadedCamera,
    ThreadedProjector,
    ThreadedRig,
    free_running_stream,
    make_threaded_rig,
)

__all__ = [
    "DEFAULT_BASELINE_MM",
    "DEFAULT_CAMERA_SIZE",
    "DEFAULT_PROJECTOR_SIZE",
    "DEFAULT_WORKING_DISTANCE_MM",
    "BoardObject",
    "Box",
    "CameraColour",
    "Checker",
    "ColourPatches",
    "Cylinder",
    "DEFAULT_CROSSTALK",
    "DEFAULT_PATCH_COLOURS",
    "DirectionalLight",
    "GroundTruth",
    "Hit",
    "MeshObject",
    "Plane",
    "PointLight",
    "RenderSettings",
    "Renderer",
    "Scene",
    "SceneObject",
    "Sphere",
    "Texture",
    "ThreadedCamera",
    "ThreadedProjector",
    "ThreadedRig",
    "VirtualCamera",
    "VirtualLight",
    "VirtualProjector",
    "VirtualRig",
    "default_rig_model",
    "dumbbell",
    "free_running_stream",
    "make_scene",
    "make_threaded_rig",
    "random_board_poses",
    "render_calibration_captures",
    "make_virtual_rig",
    "scaled_rig_model",
    "step_block",
]
