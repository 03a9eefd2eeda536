"""Moving objects on the virtual rig: a velocity per scene object across the frames of a sequence.

A :class:`SceneMotion` gives some objects of a :class:`~lightscan.sim.scene.Scene` a constant
velocity (mm per frame, or mm/s with a frame rate). Frame ``k`` of a sequence (0-based) sees
each moving object displaced by ``v * k``; the others stay where they are.

The hook into the rig is a camera: :class:`MovingCamera` is a
:class:`~lightscan.sim.devices.VirtualCamera` whose ``k``-th grab renders the scene as it is
at frame ``k``, and :func:`make_moving_rig` builds a
:class:`~lightscan.sim.default_rig.VirtualRig` of such cameras. Everything that takes a virtual
rig (``scan_virtual(rig=...)``, the :class:`~lightscan.rig.sequencer.Sequencer`) then scans a
moving scene unchanged; the rig's ``truth()`` is the scene at frame 0.
:func:`render_moving_sequence` renders a frame stack directly (no devices).

Examples
--------
>>> import numpy as np
>>> from lightscan.sim import make_scene, scaled_rig_model
>>> motion = SceneMotion.per_second({0: (30.0, 0.0, 0.0)}, frame_rate_hz=60.0)
>>> motion.velocity_mm_per_frame(0)
(0.5, 0.0, 0.0)
>>> scene = make_scene("sphere")
>>> [float(o.center_mm[0]) for o in motion.scene_at(scene, 4).objects[:1]]
[2.0]
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from lightscan._core.errors import InputError, ShapeError
from lightscan._core.validation import as_rng, check_positive
from lightscan.geometry.pose import Pose
from lightscan.geometry.rig_model import RigModel
from lightscan.sim.devices import VirtualCamera, VirtualProjector
from lightscan.sim.renderer import Renderer, RenderSettings
from lightscan.sim.scene import Box, Cylinder, MeshObject, Plane, Scene, Sphere

__all__ = [
    "MOTION_FORMAT_VERSION",
    "MovingCamera",
    "SceneMotion",
    "make_moving_rig",
    "render_moving_sequence",
    "translate_object",
]

#: Version of the :meth:`SceneMotion.to_dict` layout.
MOTION_FORMAT_VERSION = 1


def _velocity(value: Any, name: str) -> tuple[float, float, float]:
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (3,):
        raise ShapeError(f"{name}: expected a velocity (vx, vy, vz) of 3 numbers, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name}: expected finite numbers, got {arr.tolist()}")
    return (float(arr[0]), float(arr[1]), float(arr[2]))


@dataclass(frozen=True)
class SceneMotion:
    """Constant velocities of scene objects across the frames of a sequence.

    Parameters
    ----------
    velocities_mm_per_frame : tuple of (int, (vx, vy, vz))
        ``(object index, velocity)`` pairs: the index into ``Scene.objects`` and the velocity
        in world mm per frame. Objects not listed stand still. A mapping is accepted too.

    Raises
    ------
    InputError
        For a negative or repeated object index or a non-finite velocity.
    ShapeError
        For a velocity that is not 3 numbers.
    """

    velocities_mm_per_frame: tuple[tuple[int, tuple[float, float, float]], ...] = ()

    def __post_init__(self) -> None:
        raw = self.velocities_mm_per_frame
        items = list(raw.items()) if isinstance(raw, Mapping) else list(raw)
        out: list[tuple[int, tuple[float, float, float]]] = []
        seen: set[int] = set()
        for item in items:
            try:
                index, vel = item
            except (TypeError, ValueError):
                raise InputError(
                    f"SceneMotion.velocities_mm_per_frame: expected (object index, velocity) pairs, got {item!r}"
                ) from None
            if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or index < 0:
                raise InputError(f"SceneMotion: expected object indices >= 0, got {index!r}")
            if int(index) in seen:
                raise InputError(f"SceneMotion: object {int(index)} has two velocities")
            seen.add(int(index))
            out.append((int(index), _velocity(vel, f"SceneMotion velocity of object {int(index)}")))
        object.__setattr__(self, "velocities_mm_per_frame", tuple(sorted(out)))

    @classmethod
    def per_frame(cls, velocities: Mapping[int, Any]) -> SceneMotion:
        """Velocities in mm per frame, ``{object index: (vx, vy, vz)}``."""
        return cls(tuple(velocities.items()))

    @classmethod
    def per_second(cls, velocities_mm_s: Mapping[int, Any], *, frame_rate_hz: float) -> SceneMotion:
        """Velocities in mm/s at a frame rate (Hz): ``v / frame_rate_hz`` mm per frame.

        Raises
        ------
        InputError
            For a frame rate that is not > 0.
        """
        rate = check_positive(frame_rate_hz, "frame_rate_hz")
        return cls(
            tuple((i, tuple(np.asarray(_velocity(v, "velocity"), float) / rate)) for i, v in velocities_mm_s.items())
        )

    @property
    def moving_objects(self) -> tuple[int, ...]:
        """Indices of the objects that move."""
        return tuple(i for i, _ in self.velocities_mm_per_frame)

    def velocity_mm_per_frame(self, index: int) -> tuple[float, float, float]:
        """Velocity of object ``index`` (mm per frame; zero if it stands still)."""
        return dict(self.velocities_mm_per_frame).get(int(index), (0.0, 0.0, 0.0))

    def speed_mm_per_frame(self) -> float:
        """The largest speed of any object (mm per frame)."""
        return max((float(np.linalg.norm(v)) for _, v in self.velocities_mm_per_frame), default=0.0)

    def scene_at(self, scene: Scene, frame: float) -> Scene:
        """The scene at frame ``frame`` (0-based; fractional frames allowed): moving objects displaced by ``v * frame``.

        Raises
        ------
        InputError
            If an index is not an object of ``scene`` or an object cannot be moved.
        """
        if not isinstance(scene, Scene):
            raise InputError(f"scene: expected a Scene, got {type(scene).__name__}")
        objects = list(scene.objects)
        for index, vel in self.velocities_mm_per_frame:
            if index >= len(objects):
                raise InputError(f"SceneMotion: object {index} is not in the scene (it has {len(objects)} objects)")
            if frame != 0:
                objects[index] = translate_object(objects[index], np.asarray(vel) * float(frame))
        return Scene(tuple(objects))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: ``{"version": 1, "velocities_mm_per_frame": [[index, [vx, vy, vz]], ...]}``."""
        return {
            "version": MOTION_FORMAT_VERSION,
            "velocities_mm_per_frame": [[i, list(v)] for i, v in self.velocities_mm_per_frame],
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SceneMotion:
        """Inverse of :meth:`to_dict`.

        Raises
        ------
        InputError
            For another version or a malformed mapping.
        """
        if not isinstance(data, dict) or data.get("version") != MOTION_FORMAT_VERSION:
            raise InputError(f"data: expected a SceneMotion mapping of version {MOTION_FORMAT_VERSION}, got {data!r}")
        return cls(tuple((int(i), tuple(v)) for i, v in data.get("velocities_mm_per_frame", [])))


def translate_object(obj: Any, offset_mm: Any) -> Any:
    """A copy of a scene object moved by ``offset_mm`` (world mm); textures move with it.

    Planes, spheres, boxes, cylinders and meshes are moved here; any other object must
    have a ``translated(offset_mm)`` method.

    Raises
    ------
    InputError
        For an object that cannot be moved.
    ShapeError
        For an offset that is not 3 numbers.
    """
    off = np.asarray(_velocity(offset_mm, "offset_mm"))
    if isinstance(obj, Plane):
        return replace(obj, point_mm=np.asarray(obj.point_mm) + off)
    if isinstance(obj, Sphere):
        return replace(obj, center_mm=np.asarray(obj.center_mm) + off)
    shift = Pose(np.eye(3), off)
    if isinstance(obj, Box):
        return replace(obj, world_from_box=shift @ obj.world_from_box)
    if isinstance(obj, Cylinder):
        return replace(obj, world_from_cylinder=shift @ obj.world_from_cylinder)
    if isinstance(obj, MeshObject):
        return MeshObject(np.asarray(obj.vertices) + off, obj.triangles, albedo=obj.albedo)
    translated = getattr(obj, "translated", None)
    if translated is None:
        raise InputError(
            f"obj: expected a plane, sphere, box, cylinder, mesh or an object with translated(), got {type(obj).__name__}"
        )
    return translated(off)


class _FrameRenderers:
    """Renderers of one camera for the scene at each frame (built on first use; frame 0 and the newest kept)."""

    def __init__(
        self,
        scene: Scene,
        motion: SceneMotion,
        model: RigModel,
        camera_index: int,
        settings: RenderSettings | None,
        lights: Sequence[Any] = (),
    ) -> None:
        self.scene, self.motion, self.model = scene, motion, model
        self.camera_index, self.settings, self.lights = camera_index, settings, tuple(lights)
        self._cache: dict[int, Renderer] = {}

    def at(self, frame: int) -> Renderer:
        if frame not in self._cache:
            if not self.motion.velocities_mm_per_frame and self._cache:
                return next(iter(self._cache.values()))
            scene = self.motion.scene_at(self.scene, frame)
            renderer = Renderer(scene, self.model, self.camera_index, self.settings, self.lights)
            if len(self._cache) > 1:  # frames come in order: keep frame 0 and the newest (memory stays small)
                self._cache = {k: v for k, v in self._cache.items() if k == 0}
            self._cache[frame] = renderer
        return self._cache[frame]


class MovingCamera(VirtualCamera):
    """A virtual camera whose ``k``-th grab sees the scene as it is at frame ``k``.

    Parameters
    ----------
    scene : Scene
        The scene at frame 0.
    motion : SceneMotion
        Velocities of its objects.
    model : RigModel
    projector : VirtualProjector
    camera_index : int
    settings : RenderSettings, optional
    rng : Generator or int or None
        Noise source.

    Notes
    -----
    :attr:`renderer` is the frame-0 renderer (its ``truth`` is the scene at frame 0);
    :meth:`restart` makes the next grab frame 0 again.
    """

    def __init__(
        self,
        scene: Scene,
        motion: SceneMotion,
        model: RigModel,
        projector: VirtualProjector,
        camera_index: int = 0,
        settings: RenderSettings | None = None,
        rng: np.random.Generator | int | None = None,
    ) -> None:
        if not isinstance(motion, SceneMotion):
            raise InputError(f"motion: expected a SceneMotion, got {type(motion).__name__}")
        self._frames = _FrameRenderers(scene, motion, model, camera_index, settings)
        super().__init__(self._frames.at(0), projector, rng)
        self.motion = motion
        self.frame = 0

    def restart(self) -> None:
        """The next grab renders frame 0."""
        self.frame = 0

    def grab(self) -> np.ndarray:
        """Render the projector's current image on the scene at the current frame, then advance one frame."""
        image = self._frames.at(self.frame).render(self.projector.current, self._rng)
        self.frame += 1
        return image


def make_moving_rig(
    scene: Scene,
    motion: SceneMotion,
    *,
    model: RigModel | None = None,
    settings: RenderSettings | None = None,
    rng: np.random.Generator | int | None = None,
) -> Any:
    """A :class:`~lightscan.sim.default_rig.VirtualRig` whose cameras see ``scene`` move by ``motion``.

    Pass it as ``scan_virtual(out, rig=make_moving_rig(...), codec=...)``: frame ``k`` of the
    sequence is grabbed with the moving objects displaced by ``v * k``. ``truth()`` is frame 0.

    Raises
    ------
    InputError
        For arguments of the wrong type or an object index the scene does not have.
    """
    from lightscan.sim.default_rig import VirtualRig, default_rig_model

    model = default_rig_model() if model is None else model
    if not isinstance(model, RigModel):
        raise InputError(f"model: expected a RigModel, got {type(model).__name__}")
    motion.scene_at(scene, 1)  # validates the indices and objects
    projector = VirtualProjector(model.projector.size)
    gens = as_rng(rng).spawn(len(model.cameras))
    cameras = tuple(MovingCamera(scene, motion, model, projector, i, settings, gen) for i, gen in enumerate(gens))
    return VirtualRig(model, scene, tuple(c.renderer for c in cameras), projector, cameras)


def render_moving_sequence(
    frames: np.ndarray,
    scene: Scene,
    motion: SceneMotion,
    model: RigModel,
    *,
    camera_index: int = 0,
    settings: RenderSettings | None = None,
    rng: np.random.Generator | int | None = None,
    renderer_factory: Any = None,
) -> np.ndarray:
    """Camera frames of projector ``frames``, frame ``k`` rendered on the scene at frame ``k``.

    Parameters
    ----------
    frames : (T, Hp, Wp) or (T, Hp, Wp, 3) uint8
    scene, motion, model, camera_index, settings
        As :class:`MovingCamera`.
    rng : Generator or int or None
        One noise source for the whole stack.
    renderer_factory : callable ``(renderer) -> renderer``, optional
        Wraps each frame's renderer (e.g. ``GlobalLightRenderer``); it must have ``render(pattern, rng)``.

    Returns
    -------
    (T, H, W) or (T, H, W, 3) camera frames

    Raises
    ------
    InputError, ShapeError
        As :meth:`Renderer.render` and :meth:`SceneMotion.scene_at`.
    """
    gen = as_rng(rng)
    stack = np.asarray(frames)
    if stack.ndim not in (3, 4):
        raise ShapeError(f"frames: expected (T, Hp, Wp) or (T, Hp, Wp, 3), got shape {stack.shape}")
    per_frame = _FrameRenderers(scene, motion, model, camera_index, settings)
    out = []
    for k in range(stack.shape[0]):
        renderer: Any = per_frame.at(k)
        if renderer_factory is not None:
            renderer = renderer_factory(renderer)
        out.append(renderer.render(stack[k], gen))
    return np.stack(out)
