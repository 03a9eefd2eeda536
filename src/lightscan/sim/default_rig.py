"""The default virtual rig: a realistic desktop structured-light scanner.

Geometry (world frame = camera 0's frame, mm):

- camera 0 at the origin looking along +z: 1280x1024 px, 12 mm lens on 4.8 um pixels
  (f = 2500 px), principal point at the image centre, mild barrel distortion k1 = -0.05;
- projector 1280x800 (DLP-like), f = 1800 px, principal point at the image centre (a
  centred throw keeps the projected field symmetric about the camera's view; real DLPs
  often throw upward, which only shifts the field), slight distortion k1 = 0.02; its
  centre sits ``baseline_mm`` = 150 mm to the camera's right (+x) and it is toed in so
  both optical axes meet at ``(0, 0, working_distance_mm)``;
- up to three more cameras around the same projector, all toed in to the same point
  (a four-camera measuring head): camera 1 mirrors camera 0 on the other side of the
  projector (at x = 2 * baseline), cameras 2 and 3 sit ``baseline_mm`` above and below the
  projector (at ``(baseline, -baseline, 0)`` and ``(baseline, +baseline, 0)``; image rows
  grow downward, +y). Each camera pairs with the projector as a structured-light system of
  its own; together they see round occluding edges that any one of them misses.

At 500 mm the camera sees about 256 x 205 mm and the projector covers about 371 x 232 mm,
so the whole camera view is lit. Smaller rigs with the same fields of view come from
:func:`scaled_rig_model` (e.g. ``scale=0.25``: 320x256 camera, 320x200 projector).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from lightscan._core.errors import InputError
from lightscan._core.types import ImageSize
from lightscan._core.validation import as_rng, check_positive
from lightscan.geometry.camera import CameraModel
from lightscan.geometry.pose import Pose
from lightscan.geometry.rig_model import RigModel
from lightscan.sim.devices import VirtualCamera, VirtualProjector
from lightscan.sim.lights import LightSpec, VirtualLight
from lightscan.sim.renderer import GroundTruth, Renderer, RenderSettings
from lightscan.sim.scene import Scene, make_scene

__all__ = [
    "DEFAULT_BASELINE_MM",
    "DEFAULT_CAMERA_SIZE",
    "DEFAULT_PROJECTOR_SIZE",
    "DEFAULT_WORKING_DISTANCE_MM",
    "MULTI_CAMERA_COUNTS",
    "VirtualRig",
    "default_rig_model",
    "make_virtual_rig",
    "scaled_rig_model",
]

DEFAULT_WORKING_DISTANCE_MM = 500.0
DEFAULT_BASELINE_MM = 150.0
DEFAULT_CAMERA_SIZE = ImageSize(1280, 1024)
DEFAULT_PROJECTOR_SIZE = ImageSize(1280, 800)
CAMERA_FOCAL_PX = 2500.0  # 12 mm / 4.8 um
PROJECTOR_FOCAL_PX = 1800.0
CAMERA_DISTORTION = (-0.05, 0.0, 0.0, 0.0, 0.0)
PROJECTOR_DISTORTION = (0.02, 0.0, 0.0, 0.0, 0.0)
#: Camera counts the default rig offers (cameras around one projector).
MULTI_CAMERA_COUNTS = (1, 2, 3, 4)


def _centred_model(
    size: ImageSize, focal_px_at_default: float, default_width: int, distortion: tuple[float, ...]
) -> CameraModel:
    f = focal_px_at_default * size.width / default_width
    matrix = np.array([[f, 0.0, (size.width - 1) / 2], [0.0, f, (size.height - 1) / 2], [0.0, 0.0, 1.0]])
    return CameraModel(size, matrix, np.asarray(distortion))


def default_rig_model(
    *,
    camera_size: ImageSize | None = None,
    projector_size: ImageSize | None = None,
    working_distance_mm: float = DEFAULT_WORKING_DISTANCE_MM,
    baseline_mm: float = DEFAULT_BASELINE_MM,
    n_cameras: Literal[1, 2, 3, 4] = 1,
) -> RigModel:
    """The rig model of the default desktop scanner (see the module docstring).

    Parameters
    ----------
    camera_size, projector_size : ImageSize, optional
        Other resolutions with the same horizontal field of view (focal lengths scale with
        the width; square pixels, centred principal points).
    working_distance_mm : float
        Distance along camera 0's axis where the optical axes converge.
    baseline_mm : float
        Camera-to-projector distance (projector on the camera's +x side).
    n_cameras : {1, 2, 3, 4}
        Cameras around the projector (see the module docstring): 2 adds the mirror of
        camera 0 about the projector, 3 and 4 add the cameras above and below it.

    Returns
    -------
    RigModel
        World frame = camera 0's frame.

    Raises
    ------
    InputError
        For sizes that are not ImageSize, non-positive distances or a camera count outside 1..4.

    Examples
    --------
    >>> rig = default_rig_model(n_cameras=4)
    >>> len(rig.cameras), [round(float(p.inverse().translation_mm[1])) for p in rig.cams_from_world]
    (4, [0, 0, -150, 150])
    """
    cam_size = DEFAULT_CAMERA_SIZE if camera_size is None else camera_size
    proj_size = DEFAULT_PROJECTOR_SIZE if projector_size is None else projector_size
    for name, size in (("camera_size", cam_size), ("projector_size", proj_size)):
        if not isinstance(size, ImageSize):
            raise InputError(f"{name}: expected an ImageSize, got {type(size).__name__}")
    d = check_positive(working_distance_mm, "working_distance_mm")
    b = check_positive(baseline_mm, "baseline_mm")
    if isinstance(n_cameras, bool) or n_cameras not in MULTI_CAMERA_COUNTS:
        raise InputError(f"n_cameras: expected 1, 2, 3 or 4, got {n_cameras!r}")
    camera = _centred_model(cam_size, CAMERA_FOCAL_PX, DEFAULT_CAMERA_SIZE.width, CAMERA_DISTORTION)
    projector = _centred_model(proj_size, PROJECTOR_FOCAL_PX, DEFAULT_PROJECTOR_SIZE.width, PROJECTOR_DISTORTION)
    target = (0.0, 0.0, d)
    proj_from_world = Pose.look_at((b, 0.0, 0.0), target).inverse()
    centres = ((0.0, 0.0, 0.0), (2 * b, 0.0, 0.0), (b, -b, 0.0), (b, b, 0.0))
    cams_from_world = [Pose.identity()]
    for centre in centres[1:n_cameras]:
        cams_from_world.append(Pose.look_at(centre, target).inverse())
    return RigModel(projector, (camera,) * n_cameras, proj_from_world, tuple(cams_from_world))


def scaled_rig_model(scale: float, **kwargs: Any) -> RigModel:
    """:func:`default_rig_model` with both resolutions multiplied by ``scale`` (same geometry).

    ``scale=0.25`` gives a 320x256 camera and a 320x200 projector. Further keyword
    arguments go to :func:`default_rig_model`.
    """
    s = check_positive(scale, "scale")

    def scaled(size: ImageSize) -> ImageSize:
        w, h = round(size.width * s), round(size.height * s)
        if w < 2 or h < 2:
            raise InputError(f"scale: expected a value giving at least 2x2 pixels, got {scale!r} ({w}x{h})")
        return ImageSize(w, h)

    return default_rig_model(
        camera_size=scaled(DEFAULT_CAMERA_SIZE), projector_size=scaled(DEFAULT_PROJECTOR_SIZE), **kwargs
    )


@dataclass(frozen=True)
class VirtualRig:
    """A complete virtual rig: model, scene, one renderer and camera per camera model, a projector, lights."""

    model: RigModel
    scene: Scene
    renderers: tuple[Renderer, ...]
    projector: VirtualProjector
    cameras: tuple[VirtualCamera, ...]
    lights: tuple[VirtualLight, ...] = ()

    def truth(self, camera_index: int = 0) -> GroundTruth:
        """Ground truth of camera ``camera_index``."""
        if not 0 <= camera_index < len(self.renderers):
            raise InputError(f"camera_index: expected 0..{len(self.renderers) - 1}, got {camera_index!r}")
        return self.renderers[camera_index].truth


def make_virtual_rig(
    scene: Literal["plane", "sphere", "steps", "dumbbell", "mesh", "textured"] | Scene = "plane",
    *,
    model: RigModel | None = None,
    settings: RenderSettings | None = None,
    rng: np.random.Generator | int | None = None,
    mesh_path: str | Path | None = None,
    lights: Sequence[LightSpec] = (),
) -> VirtualRig:
    """Build a virtual rig around a scene.

    Parameters
    ----------
    scene : str or Scene
        A :func:`~lightscan.sim.scene.make_scene` name (built at the rig's working
        distance, 500 mm for the default rig) or a ready scene.
    model : RigModel, optional
        Defaults to :func:`default_rig_model`.
    settings : RenderSettings, optional
        Photometric model shared by all cameras (``settings.colour`` makes them RGB cameras).
    rng : numpy.random.Generator or int or None
        Noise source; each camera gets an independent stream spawned from it.
    mesh_path : path, optional
        Mesh file for the ``"mesh"`` scene.
    lights : sequence of PointLight or DirectionalLight
        Light sources; the rig gets one :class:`~lightscan.sim.lights.VirtualLight` each
        (initially on), shared by every camera.

    Returns
    -------
    VirtualRig
    """
    model = default_rig_model() if model is None else model
    if not isinstance(model, RigModel):
        raise InputError(f"model: expected a RigModel, got {type(model).__name__}")
    if isinstance(scene, str):
        scene = make_scene(scene, working_distance_mm=_working_distance(model), mesh_path=mesh_path)  # type: ignore[arg-type]
    elif not isinstance(scene, Scene):
        raise InputError(f"scene: expected a scene name or a Scene, got {type(scene).__name__}")
    gen = as_rng(rng)
    specs = tuple(lights)
    renderers = tuple(Renderer(scene, model, i, settings, specs) for i in range(len(model.cameras)))
    projector = VirtualProjector(model.projector.size)
    devices = tuple(VirtualLight(spec) for spec in specs)
    cameras = tuple(
        VirtualCamera(r, projector, child, devices)
        for r, child in zip(renderers, gen.spawn(len(renderers)), strict=True)
    )
    return VirtualRig(model, scene, renderers, projector, cameras, devices)


def _working_distance(model: RigModel) -> float:
    """Depth along camera 0's axis where the projector's axis passes closest to it (mm)."""
    world_from_proj = model.proj_from_world.inverse()
    world_from_cam = model.cams_from_world[0].inverse()
    p, dp = world_from_proj.translation_mm, world_from_proj.rotation[:, 2]
    c, dc = world_from_cam.translation_mm, world_from_cam.rotation[:, 2]
    # closest points of the two axes: solve for s, t minimizing |c + s dc - (p + t dp)|
    a = np.array([[dc @ dc, -(dc @ dp)], [dc @ dp, -(dp @ dp)]])
    rhs = np.array([(p - c) @ dc, (p - c) @ dp])
    try:
        s, _ = np.linalg.solve(a, rhs)
    except np.linalg.LinAlgError:
        return DEFAULT_WORKING_DISTANCE_MM
    return float(s) if s > 0 else DEFAULT_WORKING_DISTANCE_MM
