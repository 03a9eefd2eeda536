"""Virtual projection boards: light sensors placed in the virtual rig that read the projector's light.

Each sensor of a placed board sits at a 3D point of the rig's world. Under the image the
projector shows, it reads (sensor counts of a 10-bit ADC by default)

    reading = ambient + white * response(theta) * (d_ref / d)**2 * light(u, v) + noise

rounded and clipped to ``0 .. full_scale``, where

- ``(u, v)`` is the sensor's projection into the projector model (:mod:`lightscan.geometry`,
  distortion included) and ``light(u, v)`` the projector's relative light there: each
  projector pixel a square of light ``black + (1 - black) * (level / 255) ** gamma``, blurred
  by the projector's defocus (Gaussian, ``blur_sigma_px``) and integrated exactly at
  ``(u, v)``; no light outside the projector's image;
- ``theta`` is the incidence angle between the board's normal and the ray to the projector
  and ``response(theta) = cos(theta) ** angular_exponent`` the sensor's angular response
  (a fibre tip or photodiode set into the board accepts light well only near its axis:
  the received light decays with tilt, and beyond about 70 degrees the contrast sinks
  below what the detection accepts);
- ``d`` is the distance to the projector centre, ``d_ref`` the distance at which a white
  frame at normal incidence reads ``white`` counts above ambient;
- noise is Gaussian with ``noise_counts`` standard deviation (ADC and amplifier noise, the
  flicker of room light), drawn fresh at every reading.

A sensor in shadow (the segment from the projector centre to it crosses an object of the
optional ``occluders`` scene) or on the back of its board receives ambient light only.

=========================== ======== ==============================================================
SensorLightModel field      unit     meaning
=========================== ======== ==============================================================
full_scale_counts           counts   largest ADC reading (1023: 10 bit)
white_counts                counts   white frame, normal incidence, at ``reference_distance_mm``,
                                     above ambient
reference_distance_mm       mm       distance where ``white_counts`` holds
ambient_counts              counts   room light reading (no projector light)
projector_black_level       --       light of a black projector pixel, fraction of white
projector_gamma             --       ``(level / 255) ** gamma``
blur_sigma_px               px       projector defocus (Gaussian sigma); 0 = sharp pixels
angular_exponent            --       ``n`` of the ``cos(theta) ** n`` angular response
noise_counts                counts   reading noise (standard deviation); 0 = none
=========================== ======== ==============================================================
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.special import ndtr

from lightscan._core.colour import LUMA_WEIGHTS_RGB
from lightscan._core.errors import InputError
from lightscan._core.sensor_boards import SensorBoard
from lightscan._core.validation import as_rng, check_positive, check_range
from lightscan.geometry.pose import Pose
from lightscan.geometry.rig_model import RigModel
from lightscan.sim.devices import VirtualProjector
from lightscan.sim.scene import Scene

__all__ = [
    "PlacedBoard",
    "SensorLightModel",
    "VirtualSensorBoards",
    "board_grid",
    "board_pose",
    "random_board_placements",
]

#: Shadow test: an occluder closer than the sensor by more than this shadows it (mm).
SHADOW_EPS_MM = 0.5


@dataclass(frozen=True)
class SensorLightModel:
    """Photometric model of the boards' light sensors (see the module table).

    Raises
    ------
    InputError
        Values outside their domains.
    """

    full_scale_counts: int = 1023
    white_counts: float = 800.0
    reference_distance_mm: float = 500.0
    ambient_counts: float = 60.0
    projector_black_level: float = 0.01
    projector_gamma: float = 2.2
    blur_sigma_px: float = 1.0
    angular_exponent: float = 3.0
    noise_counts: float = 3.0

    def __post_init__(self) -> None:
        fs = self.full_scale_counts
        if isinstance(fs, bool) or not isinstance(fs, (int, np.integer)) or fs < 1:
            raise InputError(f"SensorLightModel.full_scale_counts: expected an integer >= 1, got {fs!r}")
        check_positive(self.white_counts, "SensorLightModel.white_counts")
        check_positive(self.reference_distance_mm, "SensorLightModel.reference_distance_mm")
        check_positive(self.ambient_counts, "SensorLightModel.ambient_counts", allow_zero=True)
        check_range(self.projector_black_level, 0.0, 1.0, "SensorLightModel.projector_black_level")
        check_positive(self.projector_gamma, "SensorLightModel.projector_gamma")
        check_positive(self.blur_sigma_px, "SensorLightModel.blur_sigma_px", allow_zero=True)
        check_positive(self.angular_exponent, "SensorLightModel.angular_exponent", allow_zero=True)
        check_positive(self.noise_counts, "SensorLightModel.noise_counts", allow_zero=True)

    def response(self, theta_rad: np.ndarray) -> np.ndarray:
        """Angular response ``cos(theta) ** n`` (0 from 90 degrees on)."""
        c = np.clip(np.cos(np.asarray(theta_rad, dtype=np.float64)), 0.0, 1.0)
        return c**self.angular_exponent


@dataclass(frozen=True)
class PlacedBoard:
    """A sensor board at a pose in the rig's world: ``world_from_board`` (board frame of :class:`SensorBoard`)."""

    board: SensorBoard
    world_from_board: Pose

    def __post_init__(self) -> None:
        if not isinstance(self.board, SensorBoard):
            raise InputError(f"PlacedBoard.board: expected a SensorBoard, got {type(self.board).__name__}")
        if not isinstance(self.world_from_board, Pose):
            raise InputError(
                f"PlacedBoard.world_from_board: expected a Pose, got {type(self.world_from_board).__name__}"
            )

    def sensors_world_mm(self) -> np.ndarray:
        """``(K, 3)`` sensor positions in the world (mm)."""
        return self.world_from_board.apply(self.board.sensors_3d_mm())

    def corners_world_mm(self) -> np.ndarray:
        """``(4, 3)`` board corners (top-left, top-right, bottom-right, bottom-left) in the world (mm)."""
        w, h = self.board.width_mm, self.board.height_mm
        return self.world_from_board.apply(np.array([[0, 0, 0], [w, 0, 0], [w, h, 0], [0, h, 0]], dtype=np.float64))

    def normal_world(self) -> np.ndarray:
        """Unit normal of the lit face in the world (``-z`` of the board frame)."""
        return -self.world_from_board.rotation[:, 2]


def _rotation_about(axis: np.ndarray, angle_rad: float) -> np.ndarray:
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(angle_rad) * k + (1 - math.cos(angle_rad)) * (k @ k)


def board_pose(
    rig: RigModel,
    board: SensorBoard,
    *,
    centre_px: tuple[float, float],
    distance_mm: float,
    tilt_rad: float = 0.0,
    tilt_axis_rad: float = 0.0,
    spin_rad: float = 0.0,
) -> Pose:
    """``world_from_board`` of a board whose centre lies on a projector pixel's ray.

    Parameters
    ----------
    rig : RigModel
        The rig (its projector model and pose).
    board : SensorBoard
    centre_px : (u, v)
        Projector pixel whose ray passes through the board's centre.
    distance_mm : float
        Distance from the projector centre to the board's centre along that ray.
    tilt_rad : float
        Angle between the board's normal and the line of sight from the projector to its
        centre (the incidence angle at the centre), in [0, pi/2).
    tilt_axis_rad : float
        Direction of the tilt axis in the board's plane: 0 tilts about the board's ``y`` axis
        (the board turns left/right), pi/2 about its ``x`` axis (it leans back/forward).
    spin_rad : float
        Rotation of the board about its normal before tilting.

    Returns
    -------
    Pose

    Raises
    ------
    InputError
        A non-positive distance, a tilt outside [0, pi/2), a pixel outside the projector.
    """
    if not isinstance(rig, RigModel):
        raise InputError(f"rig: expected a RigModel, got {type(rig).__name__}")
    d = check_positive(distance_mm, "distance_mm")
    t = float(tilt_rad)
    if not (math.isfinite(t) and -math.pi / 2 < t < math.pi / 2):
        raise InputError(f"tilt_rad: expected a number in (-pi/2, pi/2), got {tilt_rad!r}")
    uv = np.asarray(centre_px, dtype=np.float64).reshape(2)
    if not bool(rig.projector.contains(uv[None])[0]):
        raise InputError(f"centre_px: expected a pixel of the {rig.projector.size} projector, got {uv.tolist()}")
    world_from_proj = rig.proj_from_world.inverse()
    ray = world_from_proj.apply_direction(rig.projector.pixel_rays(uv[None]))[0]
    centre = world_from_proj.translation_mm + d * ray
    x_proj = world_from_proj.rotation[:, 0]
    z0 = ray
    x0 = x_proj - (x_proj @ z0) * z0
    x0 /= np.linalg.norm(x0)
    y0 = np.cross(z0, x0)
    r0 = np.column_stack([x0, y0, z0]) @ _rotation_about(np.array([0.0, 0.0, 1.0]), float(spin_rad))
    axis = math.cos(tilt_axis_rad) * r0[:, 1] + math.sin(tilt_axis_rad) * r0[:, 0]
    r = _rotation_about(axis, t) @ r0
    half = np.array([board.width_mm / 2, board.height_mm / 2, 0.0])
    return Pose(r, centre - r @ half)


def random_board_placements(
    rig: RigModel,
    boards: Sequence[SensorBoard],
    *,
    max_tilt_rad: float,
    distance_mm: float,
    rng: np.random.Generator | int | None = None,
    margin_px: float = 8.0,
    max_tries: int = 200,
) -> tuple[PlacedBoard, ...]:
    """Boards side by side over the projector's image at random tilts up to ``max_tilt_rad``.

    The image is cut into a grid of about square cells, one per board (``ceil(sqrt(n W / H))``
    columns, filled row by row); each board's centre is drawn near its cell's centre (within
    15 % of the cell), it is tilted by a random angle in ``[-max_tilt_rad, max_tilt_rad]``
    about a random in-plane axis and spun by up to 0.3 rad. A draw whose corners leave the
    cell (less ``margin_px``) is drawn again.

    Returns
    -------
    tuple of PlacedBoard
        In the order of ``boards``.

    Raises
    ------
    InputError
        No boards, or no draw fits after ``max_tries`` (boards too large for their cell).
    """
    items = tuple(boards)
    if not items:
        raise InputError("boards: expected at least one SensorBoard, got none")
    gen = as_rng(rng)
    size = rig.projector.size
    cols, rows = board_grid(len(items), size.width, size.height)
    cell_w, cell_h = size.width / cols, size.height / rows
    out: list[PlacedBoard] = []
    for i, board in enumerate(items):
        row, col = divmod(i, cols)
        lo_u, hi_u = col * cell_w + margin_px, (col + 1) * cell_w - margin_px
        lo_v, hi_v = row * cell_h + margin_px, (row + 1) * cell_h - margin_px
        for _ in range(max_tries):
            centre = (
                (col + 0.5 + gen.uniform(-0.15, 0.15)) * cell_w - 0.5,
                (row + 0.5 + gen.uniform(-0.15, 0.15)) * cell_h - 0.5,
            )
            pose = board_pose(
                rig,
                board,
                centre_px=centre,
                distance_mm=distance_mm,
                tilt_rad=float(gen.uniform(-max_tilt_rad, max_tilt_rad)),
                tilt_axis_rad=float(gen.uniform(0, math.pi)),
                spin_rad=float(gen.uniform(-0.3, 0.3)),
            )
            placed = PlacedBoard(board, pose)
            uv = rig.projector.project(rig.proj_from_world.apply(placed.corners_world_mm()))
            if (
                np.isfinite(uv).all()
                and uv[:, 0].min() >= lo_u
                and uv[:, 0].max() <= hi_u
                and uv[:, 1].min() >= lo_v
                and uv[:, 1].max() <= hi_v
            ):
                out.append(placed)
                break
        else:
            raise InputError(
                f"boards: board {board.board_id} ({board.width_mm} x {board.height_mm} mm) does not fit its "
                f"{cell_w:.0f} x {cell_h:.0f} px cell at {distance_mm} mm after {max_tries} draws"
            )
    return tuple(out)


def board_grid(n: int, width: float, height: float) -> tuple[int, int]:
    """``(columns, rows)`` of about square cells for ``n`` boards on a ``width`` x ``height`` image."""
    cols = max(1, min(n, math.ceil(math.sqrt(n * width / height))))
    return cols, math.ceil(n / cols)


class VirtualSensorBoards:
    """Placed boards whose sensors read what a :class:`VirtualProjector` currently shows.

    Parameters
    ----------
    rig : RigModel
        Projector model and pose (world frame).
    projector : VirtualProjector
        The projector whose current image the sensors read (the rig projector's size).
    placements : sequence of PlacedBoard
        Distinct board ids.
    light : SensorLightModel, optional
    occluders : Scene, optional
        Objects that may shadow sensors.
    rng : numpy.random.Generator or int or None
        Noise source.

    Raises
    ------
    InputError
        Wrong types, repeated board ids, a projector of another size.

    Examples
    --------
    >>> from lightscan._core.types import ImageSize
    >>> from lightscan.sim import default_rig_model
    >>> rig = default_rig_model(projector_size=ImageSize(1024, 768))
    >>> board = SensorBoard(1, 120.0, 90.0)
    >>> placed = PlacedBoard(board, board_pose(rig, board, centre_px=(511.5, 383.5), distance_mm=500.0))
    >>> projector = VirtualProjector(rig.projector.size)
    >>> boards = VirtualSensorBoards(rig, projector, [placed], rng=0)
    >>> projector.show(np.full((768, 1024), 255, np.uint8))
    >>> bool((boards.sample(1) > 800).all())
    True
    """

    def __init__(
        self,
        rig: RigModel,
        projector: VirtualProjector,
        placements: Sequence[PlacedBoard],
        *,
        light: SensorLightModel | None = None,
        occluders: Scene | None = None,
        rng: np.random.Generator | int | None = None,
    ) -> None:
        if not isinstance(rig, RigModel):
            raise InputError(f"rig: expected a RigModel, got {type(rig).__name__}")
        if not isinstance(projector, VirtualProjector):
            raise InputError(f"projector: expected a VirtualProjector, got {type(projector).__name__}")
        if projector.size != rig.projector.size:
            raise InputError(f"projector: expected size {rig.projector.size} (the rig's), got {projector.size}")
        items = tuple(placements)
        for i, p in enumerate(items):
            if not isinstance(p, PlacedBoard):
                raise InputError(f"placements[{i}]: expected a PlacedBoard, got {type(p).__name__}")
        ids = [p.board.board_id for p in items]
        if len(set(ids)) != len(ids):
            raise InputError(f"placements: expected distinct board ids, got {ids}")
        if occluders is not None and not isinstance(occluders, Scene):
            raise InputError(f"occluders: expected a Scene or None, got {type(occluders).__name__}")
        self.rig = rig
        self.projector = projector
        self.placements = items
        self.light = SensorLightModel() if light is None else light
        if not isinstance(self.light, SensorLightModel):
            raise InputError(f"light: expected a SensorLightModel or None, got {type(self.light).__name__}")
        self._rng = as_rng(rng)
        self._by_id = {p.board.board_id: p for p in items}
        self._geometry = {p.board.board_id: self._sensor_geometry(p, occluders) for p in items}
        levels = np.arange(256, dtype=np.float64) / 255.0
        black = self.light.projector_black_level
        self._level_light = black + (1.0 - black) * levels**self.light.projector_gamma
        self._light_of: np.ndarray | None = None
        self._light = np.zeros(rig.projector.size.shape)

    @property
    def board_ids(self) -> tuple[int, ...]:
        return tuple(self._by_id)

    def placement(self, board_id: int) -> PlacedBoard:
        """The placement of board ``board_id``.

        Raises
        ------
        InputError
            No such board.
        """
        if board_id not in self._by_id:
            raise InputError(f"board_id: expected one of {list(self._by_id)}, got {board_id!r}")
        return self._by_id[board_id]

    def _sensor_geometry(self, placed: PlacedBoard, occluders: Scene | None) -> dict[str, np.ndarray]:
        rig = self.rig
        pts = placed.sensors_world_mm()
        proj_centre = rig.proj_from_world.inverse().translation_mm
        to_proj = proj_centre - pts
        dist = np.linalg.norm(to_proj, axis=1)
        cos_t = (to_proj / dist[:, None]) @ placed.normal_world()
        theta = np.arccos(np.clip(cos_t, -1.0, 1.0))
        uv = rig.projector.project(rig.proj_from_world.apply(pts))
        shadow = np.zeros(len(pts), dtype=bool)
        if occluders is not None:
            dirs = -to_proj / dist[:, None]
            hit = occluders.intersect(np.repeat(proj_centre[None], len(pts), axis=0), dirs)
            shadow = hit.t_mm < dist - SHADOW_EPS_MM
        gain = self.light.white_counts * self.light.response(theta) * (self.light.reference_distance_mm / dist) ** 2
        gain = np.where((cos_t > 0) & ~shadow & np.isfinite(uv).all(axis=1), gain, 0.0)
        return {"uv": uv, "theta": theta, "distance": dist, "shadow": shadow, "gain": gain}

    def true_proj_px(self, board_id: int) -> np.ndarray:
        """``(K, 2)`` exact projector coordinates ``(u, v)`` of the board's sensors (px)."""
        self.placement(board_id)
        return self._geometry[board_id]["uv"].copy()

    def incidence_rad(self, board_id: int) -> np.ndarray:
        """``(K,)`` incidence angle of the projector's light at each sensor (rad)."""
        self.placement(board_id)
        return self._geometry[board_id]["theta"].copy()

    def shadowed(self, board_id: int) -> np.ndarray:
        """``(K,)`` bool: the sensor is in the shadow of an occluder."""
        self.placement(board_id)
        return self._geometry[board_id]["shadow"].copy()

    def relative_light(self, board_id: int) -> np.ndarray:
        """``(K,)`` projector light at each sensor under the current image (fraction of white, before fall-off)."""
        self.placement(board_id)
        light = self._current_light()
        return np.array([self._integrate(light, uv) for uv in self._geometry[board_id]["uv"]])

    def _current_light(self) -> np.ndarray:
        """Relative light of every projector pixel of the current image (computed once per image shown)."""
        image = self.projector.current
        if self._light_of is not image:
            grey = image
            if image.ndim == 3:
                grey = np.rint(image.astype(np.float64) @ np.asarray(LUMA_WEIGHTS_RGB)).astype(np.uint8)
            self._light = self._level_light[grey]
            self._light_of = image
        return self._light

    def _integrate(self, light: np.ndarray, uv: np.ndarray) -> float:
        """Light of square pixels blurred by a Gaussian, integrated at ``uv`` (0 outside the image)."""
        if not np.isfinite(uv).all():
            return 0.0
        h, w = light.shape
        sigma = self.light.blur_sigma_px
        radius = math.ceil(4 * sigma) + 1
        u, v = float(uv[0]), float(uv[1])
        cols = np.arange(math.floor(u) - radius, math.floor(u) + radius + 2)
        rows = np.arange(math.floor(v) - radius, math.floor(v) + radius + 2)
        wu = _box_gauss_weights(cols, u, sigma)
        wv = _box_gauss_weights(rows, v, sigma)
        keep_c = (cols >= 0) & (cols < w)
        keep_r = (rows >= 0) & (rows < h)
        if not keep_c.any() or not keep_r.any():
            return 0.0
        patch = light[np.ix_(rows[keep_r], cols[keep_c])]
        return float(wv[keep_r] @ patch @ wu[keep_c])

    def sample(self, board_id: int) -> np.ndarray:
        """Read every sensor of board ``board_id`` under the projector's current image.

        Returns
        -------
        (K,) int64
            Readings in sensor counts, ``0 .. full_scale_counts``.

        Raises
        ------
        InputError
            No such board.
        """
        rel = self.relative_light(board_id)
        m = self.light
        signal = m.ambient_counts + self._geometry[board_id]["gain"] * rel
        if m.noise_counts > 0:
            signal = signal + self._rng.normal(0.0, m.noise_counts, size=signal.shape)
        return np.clip(np.rint(signal), 0, m.full_scale_counts).astype(np.int64)


def _box_gauss_weights(centres: np.ndarray, x: float, sigma: float) -> np.ndarray:
    """Weight of unit-wide pixels at ``centres`` for a point at ``x`` seen through a Gaussian blur ``sigma``."""
    lo = centres - 0.5 - x
    hi = centres + 0.5 - x
    if sigma <= 0:
        return ((lo <= 0) & (hi > 0)).astype(np.float64)
    return np.asarray(ndtr(hi / sigma) - ndtr(lo / sigma), dtype=np.float64)
