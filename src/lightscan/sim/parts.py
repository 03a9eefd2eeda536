"""Test parts for the virtual rig with exact truth: a PCB with pins, a step gauge, a block.

Each part is a frozen dataclass describing its geometry in its own frame (mm; ``z`` up,
out of the part toward the camera) and placed in the world by ``world_from_part``. Its
``objects()`` are ordinary scene objects (:class:`~lightscan.sim.scene.Box`,
:class:`~lightscan.sim.scene.Cylinder`) and its ``truth()`` gives the values an
inspection should measure, computed from the geometry alone.

========================== ===============================================================
part                       what it is
========================== ===============================================================
:class:`PcbPart`           a board with ``n_cols x n_rows`` pins in a grid, square or round
                           flat tops; each pin's height is configurable (e.g. one raised by
                           0.050 mm); truth: pin-top centres, coplanarity, deviations
:class:`StepGauge`         a lower land and an upper land one step higher (2.00 mm by
                           default); truth: the step height and the upper land's volume
:class:`BlockPart`         a rectangular block standing on the table; truth: its volume
:class:`SpherePart`        a 20 mm probing sphere in front of a back plane; truth: its diameter
========================== ===============================================================

The parts are small (a few cm): the default desktop rig (0.2 mm camera pixels at 500 mm)
images a 2 mm pin top with ~10 x 10 pixels. :func:`bench_rig_model` is a close-range bench
rig -- the default rig's cameras at :data:`BENCH_WORKING_DISTANCE_MM` = 150 mm with a
45 mm baseline (the same triangulation angle) -- on which a pixel covers 0.06 mm
(``scale=1``) or 0.12 mm (``scale=0.5``): the rig for accuracy work on these parts.

Examples
--------
>>> from lightscan.sim.default_rig import make_virtual_rig
>>> rig = make_virtual_rig("pcb", model=bench_rig_model(0.25), rng=0)
>>> PcbPart().truth().n_pins
20
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from lightscan._core.errors import InputError
from lightscan._core.validation import check_choice, check_positive
from lightscan.geometry.pose import Pose
from lightscan.geometry.rig_model import RigModel
from lightscan.sim.scene import Box, Cylinder, Plane, Scene, Sphere

__all__ = [
    "BENCH_BASELINE_MM",
    "BENCH_WORKING_DISTANCE_MM",
    "BlockPart",
    "BlockTruth",
    "DEFAULT_RAISED_PIN",
    "PART_SCENE_NAMES",
    "PcbPart",
    "PcbTruth",
    "SpherePart",
    "StepGauge",
    "StepGaugeTruth",
    "bench_rig_model",
    "facing_camera",
    "part_scene",
    "plane_through",
]

#: Working distance of :func:`bench_rig_model` (mm).
BENCH_WORKING_DISTANCE_MM = 150.0
#: Camera-to-projector baseline of :func:`bench_rig_model` (mm): 0.3 x the distance, as the default rig.
BENCH_BASELINE_MM = 45.0
#: Scene names served by :func:`part_scene` (and :func:`~lightscan.sim.scene.make_scene`).
PART_SCENE_NAMES = ("pcb", "step_gauge")
#: The pin raised by 0.050 mm on the ``"pcb"`` scene (row-major index: row 1, column 2).
DEFAULT_RAISED_PIN = 7
#: Reflectance of the table plane the parts rest on.
_TABLE_ALBEDO = 0.6


def facing_camera(distance_mm: float, *, x_mm: float = 0.0, y_mm: float = 0.0) -> Pose:
    """``world_from_part`` placing a part's ``z = 0`` at depth ``distance_mm``, its ``+z`` toward the camera.

    The part's x axis follows world x (camera u), its y axis world -y (camera -v).
    """
    d = check_positive(distance_mm, "distance_mm")
    return Pose(np.diag([1.0, -1.0, -1.0]), np.array([float(x_mm), float(y_mm), d]))


def plane_through(points_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares plane of ``(N, 3)`` points: ``(centroid, unit normal)`` (normal with ``z < 0``: toward the camera)."""
    p = np.asarray(points_mm, dtype=np.float64)
    c = p.mean(axis=0)
    _, _, vt = np.linalg.svd(p - c, full_matrices=False)
    n = vt[-1]
    return c, (-n if n[2] > 0 else n)


def bench_rig_model(scale: float = 0.5) -> RigModel:
    """A close-range bench rig: the default rig's devices at 150 mm with a 45 mm baseline.

    Parameters
    ----------
    scale : float
        Resolution scale of camera and projector (as :func:`~lightscan.sim.default_rig.scaled_rig_model`):
        1 gives 1280x1024 camera pixels of 0.06 mm at 150 mm, 0.5 gives 640x512 of 0.12 mm.

    Returns
    -------
    RigModel
        World frame = the camera's frame; optical axes meet at (0, 0, 150) mm.
    """
    from lightscan.sim.default_rig import scaled_rig_model

    return scaled_rig_model(
        check_positive(scale, "scale"), working_distance_mm=BENCH_WORKING_DISTANCE_MM, baseline_mm=BENCH_BASELINE_MM
    )


def _check_pose(pose: Any, name: str) -> None:
    if not isinstance(pose, Pose):
        raise InputError(f"{name}: expected a Pose, got {type(pose).__name__}")


def _table(world_from_part: Pose, z_part: float) -> Plane:
    point = world_from_part.apply(np.array([[0.0, 0.0, z_part]]))[0]
    normal = world_from_part.rotation @ np.array([0.0, 0.0, 1.0])
    return Plane(point, normal, albedo=_TABLE_ALBEDO)


# -- PCB ----------------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PcbTruth:
    """Exact values of a :class:`PcbPart` (world frame, mm).

    Attributes
    ----------
    pin_top_centres_mm : (N, 3) array
        Centre of each pin's flat top, pins in row-major grid order.
    pin_heights_mm : (N,) array
        Height of each pin top above the board's top face.
    board_point_mm, board_normal : (3,) arrays
        The board's top face (normal toward the camera).
    common_point_mm, common_normal : (3,) arrays
        Least-squares plane through the pin-top centres (normal toward the camera).
    deviations_mm : (N,) array
        Signed distance of each pin-top centre to the common plane.
    coplanarity_mm : float
        ``max(deviations_mm) - min(deviations_mm)``.
    """

    pin_top_centres_mm: np.ndarray
    pin_heights_mm: np.ndarray
    board_point_mm: np.ndarray
    board_normal: np.ndarray
    common_point_mm: np.ndarray
    common_normal: np.ndarray
    deviations_mm: np.ndarray
    coplanarity_mm: float

    @property
    def n_pins(self) -> int:
        return int(self.pin_heights_mm.shape[0])

    def to_dict(self) -> dict[str, Any]:
        return {
            "pin_top_centres_mm": self.pin_top_centres_mm.tolist(),
            "pin_heights_mm": self.pin_heights_mm.tolist(),
            "deviations_mm": self.deviations_mm.tolist(),
            "coplanarity_mm": self.coplanarity_mm,
        }


@dataclass(frozen=True)
class PcbPart:
    """A printed circuit board with a grid of pins with flat tops.

    Part frame: the board's top face is ``z = 0``, the pins stand on it along ``+z``,
    the pin grid is centred on the origin (columns along x, rows along y).

    Parameters
    ----------
    n_cols, n_rows : int
        Pins per row and per column (default 5 x 4 = 20 pins).
    pitch_mm : float
        Distance between neighbouring pins' centres.
    pin_size_mm : float
        Side of a square pin top, or diameter of a round one.
    pin_shape : {"square", "round"}
    pin_height_mm : float
        Nominal height of the pin tops above the board.
    pin_offsets_mm : sequence of float, optional
        Extra height of each pin (row-major, ``n_cols * n_rows`` values), e.g. one pin
        raised by 0.050 mm; zeros by default.
    margin_mm : float
        Board border around the pin grid (from the outer pins' edges).
    board_thickness_mm : float
        The board lies on a table plane this far below its top face.
    world_from_part : Pose
        Placement in the world (default: :func:`facing_camera` at 150 mm).
    albedo, board_albedo : float
        Reflectance of the pins and of the board.
    """

    n_cols: int = 5
    n_rows: int = 4
    pitch_mm: float = 6.0
    pin_size_mm: float = 2.0
    pin_shape: Literal["square", "round"] = "square"
    pin_height_mm: float = 1.5
    pin_offsets_mm: tuple[float, ...] | None = None
    margin_mm: float = 3.0
    board_thickness_mm: float = 1.6
    world_from_part: Pose = field(default_factory=lambda: facing_camera(BENCH_WORKING_DISTANCE_MM))
    albedo: float = 0.85
    board_albedo: float = 0.5

    def __post_init__(self) -> None:
        for name in ("n_cols", "n_rows"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise InputError(f"PcbPart.{name}: expected an integer >= 1, got {v!r}")
        for name in ("pitch_mm", "pin_size_mm", "pin_height_mm", "board_thickness_mm"):
            object.__setattr__(self, name, check_positive(getattr(self, name), f"PcbPart.{name}"))
        object.__setattr__(self, "margin_mm", check_positive(self.margin_mm, "PcbPart.margin_mm", allow_zero=True))
        check_choice(self.pin_shape, ("square", "round"), "PcbPart.pin_shape")
        if self.pin_size_mm >= self.pitch_mm:
            raise InputError(
                f"PcbPart.pin_size_mm: expected less than pitch_mm={self.pitch_mm}, got {self.pin_size_mm}"
            )
        n = self.n_cols * self.n_rows
        offsets = (0.0,) * n if self.pin_offsets_mm is None else tuple(float(x) for x in self.pin_offsets_mm)
        if len(offsets) != n:
            raise InputError(f"PcbPart.pin_offsets_mm: expected {n} values (one per pin), got {len(offsets)}")
        if not all(np.isfinite(offsets)) or min(self.pin_height_mm + o for o in offsets) <= 0:
            raise InputError(
                f"PcbPart.pin_offsets_mm: expected finite offsets leaving every pin above the board, got {offsets}"
            )
        object.__setattr__(self, "pin_offsets_mm", offsets)
        _check_pose(self.world_from_part, "PcbPart.world_from_part")

    @classmethod
    def with_raised_pin(cls, index: int, raise_mm: float = 0.050, **kwargs: Any) -> PcbPart:
        """A board whose pin ``index`` (row-major) stands ``raise_mm`` higher than the others."""
        n = int(kwargs.get("n_cols", 5)) * int(kwargs.get("n_rows", 4))
        if not 0 <= index < n:
            raise InputError(f"index: expected a pin index in 0..{n - 1}, got {index!r}")
        offsets = [0.0] * n
        offsets[index] = float(raise_mm)
        return cls(pin_offsets_mm=tuple(offsets), **kwargs)

    @property
    def n_pins(self) -> int:
        return self.n_cols * self.n_rows

    def pin_centres_part(self) -> np.ndarray:
        """``(N, 2)`` pin centres (x, y) in the part frame (mm), row-major."""
        xs = (np.arange(self.n_cols) - (self.n_cols - 1) / 2) * self.pitch_mm
        ys = (np.arange(self.n_rows) - (self.n_rows - 1) / 2) * self.pitch_mm
        gx, gy = np.meshgrid(xs, ys)
        return np.stack([gx.ravel(), gy.ravel()], axis=1)

    def pin_heights(self) -> np.ndarray:
        """``(N,)`` height of each pin top above the board (mm)."""
        assert self.pin_offsets_mm is not None
        return self.pin_height_mm + np.asarray(self.pin_offsets_mm)

    def board_size_mm(self) -> tuple[float, float]:
        """Board extent (x, y) in mm."""
        extra = 2 * self.margin_mm + self.pin_size_mm
        return (self.n_cols - 1) * self.pitch_mm + extra, (self.n_rows - 1) * self.pitch_mm + extra

    def objects(self) -> tuple[Any, ...]:
        """The board (a box) and one box or cylinder per pin, in the world frame."""
        w = self.world_from_part
        bx, by = self.board_size_mm()
        t = self.board_thickness_mm
        objs: list[Any] = [
            Box(np.array([bx, by, t]), w @ Pose(np.eye(3), np.array([0.0, 0.0, -t / 2])), self.board_albedo)
        ]
        for (x, y), h in zip(self.pin_centres_part(), self.pin_heights(), strict=True):
            place = w @ Pose(np.eye(3), np.array([x, y, h / 2]))
            if self.pin_shape == "square":
                objs.append(Box(np.array([self.pin_size_mm, self.pin_size_mm, h]), place, self.albedo))
            else:
                objs.append(Cylinder(self.pin_size_mm / 2, h, place, self.albedo))
        return tuple(objs)

    def scene(self) -> Scene:
        """The board, its pins and the table plane it lies on."""
        return Scene((*self.objects(), _table(self.world_from_part, -self.board_thickness_mm)))

    def truth(self) -> PcbTruth:
        """The exact pin tops, their common least-squares plane, deviations and coplanarity."""
        w = self.world_from_part
        xy = self.pin_centres_part()
        tops = w.apply(np.column_stack([xy, self.pin_heights()]))
        normal = w.rotation @ np.array([0.0, 0.0, 1.0])
        c, n = plane_through(tops)
        dev = (tops - c) @ n
        return PcbTruth(
            tops,
            self.pin_heights(),
            w.translation_mm.copy(),
            normal,
            c,
            n,
            dev,
            float(dev.max() - dev.min()),
        )


# -- step gauge ---------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class StepGaugeTruth:
    """Exact values of a :class:`StepGauge` (world frame, mm).

    Attributes
    ----------
    step_mm : float
        Height of the upper land above the lower land.
    lower_point_mm, upper_point_mm : (3,) arrays
        Centres of the lower and upper lands' top faces.
    normal : (3,) array
        Normal of both lands (toward the camera).
    upper_volume_mm3 : float
        Volume of the upper land above the lower land's plane.
    """

    step_mm: float
    lower_point_mm: np.ndarray
    upper_point_mm: np.ndarray
    normal: np.ndarray
    upper_volume_mm3: float

    def to_dict(self) -> dict[str, Any]:
        return {
            "step_mm": self.step_mm,
            "lower_point_mm": self.lower_point_mm.tolist(),
            "upper_point_mm": self.upper_point_mm.tolist(),
            "upper_volume_mm3": self.upper_volume_mm3,
        }


@dataclass(frozen=True)
class StepGauge:
    """A step gauge: a lower land (``x < 0``) and an upper land (``x > 0``) one step higher.

    Part frame: the lower land's top face is ``z = 0`` over ``-land_width_mm <= x <= 0``,
    the upper land's top is ``z = step_mm`` over ``0 <= x <= land_width_mm``, both
    ``depth_mm`` long in y; the gauge stands ``base_height_mm`` high on a table plane.

    Parameters
    ----------
    step_mm : float
    land_width_mm : float
    depth_mm : float
    base_height_mm : float
    world_from_part : Pose
        Default: :func:`facing_camera` at 150 mm.
    albedo : float
    """

    step_mm: float = 2.0
    land_width_mm: float = 15.0
    depth_mm: float = 20.0
    base_height_mm: float = 5.0
    world_from_part: Pose = field(default_factory=lambda: facing_camera(BENCH_WORKING_DISTANCE_MM))
    albedo: float = 0.85

    def __post_init__(self) -> None:
        for name in ("step_mm", "land_width_mm", "depth_mm", "base_height_mm"):
            object.__setattr__(self, name, check_positive(getattr(self, name), f"StepGauge.{name}"))
        _check_pose(self.world_from_part, "StepGauge.world_from_part")

    def objects(self) -> tuple[Box, Box]:
        """The base (both lands' body) and the upper land on its ``+x`` half."""
        w, d, b, s = self.land_width_mm, self.depth_mm, self.base_height_mm, self.step_mm
        base = Box(
            np.array([2 * w, d, b]), self.world_from_part @ Pose(np.eye(3), np.array([0.0, 0.0, -b / 2])), self.albedo
        )
        upper = Box(
            np.array([w, d, s]), self.world_from_part @ Pose(np.eye(3), np.array([w / 2, 0.0, s / 2])), self.albedo
        )
        return base, upper

    def scene(self) -> Scene:
        """The gauge and the table plane it stands on."""
        return Scene((*self.objects(), _table(self.world_from_part, -self.base_height_mm)))

    def truth(self) -> StepGaugeTruth:
        w = self.world_from_part
        w2 = self.land_width_mm / 2
        lower, upper = w.apply(np.array([[-w2, 0.0, 0.0], [w2, 0.0, self.step_mm]]))
        normal = w.rotation @ np.array([0.0, 0.0, 1.0])
        return StepGaugeTruth(self.step_mm, lower, upper, normal, self.land_width_mm * self.depth_mm * self.step_mm)


# -- block --------------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class BlockTruth:
    """Exact values of a :class:`BlockPart`: its volume (mm^3) and the table plane (world, mm)."""

    volume_mm3: float
    table_point_mm: np.ndarray
    table_normal: np.ndarray
    footprint_mm2: float
    perimeter_mm: float
    height_mm: float


@dataclass(frozen=True)
class BlockPart:
    """A rectangular block ``size_mm`` (x, y, height) standing on a table plane (part frame: table at ``z = 0``)."""

    size_mm: tuple[float, float, float] = (12.0, 8.0, 3.0)
    world_from_part: Pose = field(default_factory=lambda: facing_camera(BENCH_WORKING_DISTANCE_MM))
    albedo: float = 0.85

    def __post_init__(self) -> None:
        size = tuple(float(x) for x in self.size_mm)
        if len(size) != 3:
            raise InputError(f"BlockPart.size_mm: expected three lengths, got {self.size_mm!r}")
        for i, v in enumerate(size):
            check_positive(v, f"BlockPart.size_mm[{i}]")
        object.__setattr__(self, "size_mm", size)
        _check_pose(self.world_from_part, "BlockPart.world_from_part")

    def objects(self) -> tuple[Box]:
        h = self.size_mm[2]
        return (
            Box(
                np.array(self.size_mm), self.world_from_part @ Pose(np.eye(3), np.array([0.0, 0.0, h / 2])), self.albedo
            ),
        )

    def scene(self) -> Scene:
        return Scene((*self.objects(), _table(self.world_from_part, 0.0)))

    def truth(self) -> BlockTruth:
        x, y, h = self.size_mm
        w = self.world_from_part
        return BlockTruth(
            x * y * h, w.translation_mm.copy(), w.rotation @ np.array([0.0, 0.0, 1.0]), x * y, 2 * (x + y), h
        )


# -- sphere ------------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SpherePart:
    """A matte sphere (a probing artefact) in front of a back plane.

    Parameters
    ----------
    diameter_mm : float
        Calibrated diameter (default 20 mm: 0.1-0.2 of the bench rig's measuring volume diagonal).
    centre_mm : (3,) sequence of float
        World position of its centre (default on the bench rig's axis at 150 mm).
    back_distance_mm : float
        Distance of the back plane behind the centre.
    albedo : float
    """

    diameter_mm: float = 20.0
    centre_mm: tuple[float, float, float] = (0.0, 0.0, BENCH_WORKING_DISTANCE_MM)
    back_distance_mm: float = 20.0
    albedo: float = 0.85

    def __post_init__(self) -> None:
        object.__setattr__(self, "diameter_mm", check_positive(self.diameter_mm, "SpherePart.diameter_mm"))
        c = tuple(float(x) for x in self.centre_mm)
        if len(c) != 3 or not all(np.isfinite(c)):
            raise InputError(f"SpherePart.centre_mm: expected three finite coordinates, got {self.centre_mm!r}")
        object.__setattr__(self, "centre_mm", c)
        b = check_positive(self.back_distance_mm, "SpherePart.back_distance_mm")
        if b <= self.diameter_mm / 2:
            raise InputError(
                f"SpherePart.back_distance_mm: expected more than the radius {self.diameter_mm / 2}, got {b}"
            )
        object.__setattr__(self, "back_distance_mm", b)

    def scene(self) -> Scene:
        """The sphere and a back plane facing the camera."""
        c = np.array(self.centre_mm)
        back = Plane(c + np.array([0.0, 0.0, self.back_distance_mm]), np.array([0.0, 0.0, -1.0]), albedo=_TABLE_ALBEDO)
        return Scene((Sphere(c, self.diameter_mm / 2, albedo=self.albedo), back))


def part_scene(name: str, *, working_distance_mm: float = BENCH_WORKING_DISTANCE_MM) -> Scene:
    """The scene of a part by name, centred on the camera axis at ``working_distance_mm``.

    ========== =================================================================
    name       contents
    ========== =================================================================
    pcb        :class:`PcbPart` defaults: 5 x 4 pins, 2 mm square tops 1.5 mm
               high on a 6 mm pitch, pin 7 (row 1, column 2) raised by 0.050 mm
    step_gauge :class:`StepGauge` defaults: a 2.00 mm step between two 15 x 20 mm lands
    ========== =================================================================

    Raises
    ------
    InputError
        Unknown name or bad distance.
    """
    check_choice(name, PART_SCENE_NAMES, "name")
    pose = facing_camera(working_distance_mm)
    if name == "pcb":
        return PcbPart.with_raised_pin(DEFAULT_RAISED_PIN, 0.050, world_from_part=pose).scene()
    return StepGauge(world_from_part=pose).scene()
