"""A textured calibration board for the virtual rig, and calibration capture sets rendered with it.

:class:`BoardObject` is a scene object: a flat board carrying the printed pattern of a
:class:`~lightscan.calibrate.boards.Board` (checkerboard squares, circles or a ChArUco
pattern) as an albedo texture, posed anywhere in the world. Its edges are smooth over
``edge_mm`` (a ``tanh`` profile) so that sampling the texture at pixel centres does not
alias: the corners of a checkerboard stay exact saddle points and circles stay
symmetric, which keeps the ground truth of the features exact.

:func:`render_calibration_captures` renders a calibration capture set: the board at
several poses, lit by every frame of a codec, grabbed through the virtual devices
(:class:`~lightscan.rig.Sequencer` on a :class:`~lightscan.sim.VirtualRig`) exactly as
on a live rig, together with the ground truth of every view: the true pixel of each
board feature in each camera and its true projector coordinates.
:func:`random_board_poses` draws board poses that every camera and the projector see.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np

from lightscan._core.boards import Board
from lightscan._core.errors import InputError
from lightscan._core.validation import as_rng, check_positive, check_range
from lightscan.geometry.pose import Pose
from lightscan.geometry.rig_model import RigModel
from lightscan.patterns._base import Codec
from lightscan.rig.sequencer import Sequencer
from lightscan.sim.default_rig import make_virtual_rig
from lightscan.sim.renderer import RenderSettings
from lightscan.sim.scene import Scene

__all__ = [
    "BoardObject",
    "CalibrationCaptureSet",
    "CalibrationView",
    "random_board_poses",
    "render_calibration_captures",
]

#: Default width of the smooth edges of the printed pattern, as a fraction of the pitch.
EDGE_FRACTION = 0.04
#: Texture resolution of rasterized ChArUco patterns (texels per mm).
CHARUCO_TEXELS_PER_MM = 8.0
_PARALLEL_EPS = 1e-15


def _soft_square_wave(x: np.ndarray, pitch: float, edge: float) -> np.ndarray:
    """+-1 square wave of period ``2 pitch`` with transitions at multiples of ``pitch``, ``tanh`` edges of width ``edge``."""
    return np.tanh(np.sin(np.pi * x / pitch) * (pitch / (np.pi * edge)))


@dataclass(frozen=True, eq=False)
class BoardObject:
    """A calibration board in the scene.

    Parameters
    ----------
    board : Board
        The printed pattern.
    world_from_board : Pose
        Pose of the board frame (features at z = 0, see :meth:`Board.object_points`).
    white_albedo, black_albedo : float
        Albedo of the paper and of the print, in [0, 1].
    edge_mm : float or None
        Width of the smooth edges of the print (mm); default ``EDGE_FRACTION * pitch``.
    margin_mm : float or None
        White border around the pattern (mm); default one pitch.

    Attributes
    ----------
    albedo : float
        Mean albedo (what a textureless renderer would use).
    """

    board: Board
    world_from_board: Pose = field(default_factory=Pose.identity)
    white_albedo: float = 0.85
    black_albedo: float = 0.15
    edge_mm: float | None = None
    margin_mm: float | None = None
    albedo: float = field(init=False)

    def __post_init__(self) -> None:
        if not isinstance(self.board, Board):
            raise InputError(f"BoardObject.board: expected a Board, got {type(self.board).__name__}")
        if not isinstance(self.world_from_board, Pose):
            raise InputError(
                f"BoardObject.world_from_board: expected a Pose, got {type(self.world_from_board).__name__}"
            )
        w = check_range(self.white_albedo, 0.0, 1.0, "BoardObject.white_albedo")
        b = check_range(self.black_albedo, 0.0, 1.0, "BoardObject.black_albedo")
        edge = EDGE_FRACTION * self.board.pitch_mm if self.edge_mm is None else self.edge_mm
        margin = self.board.pitch_mm if self.margin_mm is None else self.margin_mm
        object.__setattr__(self, "white_albedo", w)
        object.__setattr__(self, "black_albedo", b)
        object.__setattr__(self, "edge_mm", check_positive(edge, "BoardObject.edge_mm"))
        object.__setattr__(self, "margin_mm", check_positive(margin, "BoardObject.margin_mm", allow_zero=True))
        object.__setattr__(self, "albedo", 0.5 * (w + b))
        object.__setattr__(self, "_board_from_world", self.world_from_board.inverse())
        object.__setattr__(self, "_texture", self._charuco_texture() if self.board.kind == "charuco" else None)

    @property
    def bounds_mm(self) -> tuple[float, float, float, float]:
        """The board's outline ``(x_min, x_max, y_min, y_max)`` in the board frame (mm), margin included."""
        x0, x1, y0, y1 = self.board.extent_mm()
        m = float(self.margin_mm)  # type: ignore[arg-type]
        return (x0 - m, x1 + m, y0 - m, y1 + m)

    def intersect(self, origins: np.ndarray, dirs: np.ndarray, t_min: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Nearest hit with the board's rectangle beyond ``t_min`` (mm); ``inf`` and zero normals where none."""
        n = self.world_from_board.rotation[:, 2]
        p0 = self.world_from_board.translation_mm
        denom = dirs @ n
        dist = (p0 - origins) @ n
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(np.abs(denom) > _PARALLEL_EPS, dist / denom, np.inf)
        t = np.where(t > t_min, t, np.inf)
        finite = np.isfinite(t)
        pts = origins + np.where(finite, t, 0.0)[:, None] * dirs
        local = self._board_from_world.apply(pts)  # type: ignore[attr-defined]
        x0, x1, y0, y1 = self.bounds_mm
        inside = finite & (local[:, 0] >= x0) & (local[:, 0] <= x1) & (local[:, 1] >= y0) & (local[:, 1] <= y1)
        t = np.where(inside, t, np.inf)
        normals = np.where(inside[:, None], n, 0.0)
        return t, normals

    def albedo_at(self, points_mm: np.ndarray) -> np.ndarray:
        """Albedo ``(M,)`` of the board at world points ``(M, 3)`` on it."""
        local = self._board_from_world.apply(np.asarray(points_mm, dtype=np.float64))  # type: ignore[attr-defined]
        x, y = local[:, 0], local[:, 1]
        ink = self.ink(x, y)
        return self.white_albedo + (self.black_albedo - self.white_albedo) * ink

    def ink(self, x_mm: np.ndarray, y_mm: np.ndarray) -> np.ndarray:
        """Fraction of print (0 = paper, 1 = ink) at board coordinates (mm)."""
        board, edge = self.board, float(self.edge_mm)  # type: ignore[arg-type]
        p = board.pitch_mm
        x0, x1, y0, y1 = board.extent_mm()
        # inside the printed area (soft outline)
        inside = 0.25 * (1 + np.tanh((x_mm - x0) / edge)) * (1 + np.tanh((x1 - x_mm) / edge))
        inside *= 0.25 * (1 + np.tanh((y_mm - y0) / edge)) * (1 + np.tanh((y1 - y_mm) / edge))
        if board.kind == "checkerboard":
            # the square whose top-left corner is the first inner corner is black: ink where the product is < 0
            checker = _soft_square_wave(x_mm, p, edge) * _soft_square_wave(y_mm, p, edge)
            return inside * 0.5 * (1 + checker)
        if board.kind in ("circles", "asymmetric_circles"):
            pts = board.object_points()
            r = board.circle_radius_mm()
            d2 = np.full(x_mm.shape, np.inf)
            for cx, cy, _ in pts:
                np.minimum(d2, (x_mm - cx) ** 2 + (y_mm - cy) ** 2, out=d2)
            return 0.5 * (1 - np.tanh((np.sqrt(d2) - r) / edge))
        return self._sample_texture(x_mm, y_mm)

    # -- ChArUco --------------------------------------------------------------------------------------------------------
    def _charuco_texture(self) -> np.ndarray:
        board = self.board
        s = CHARUCO_TEXELS_PER_MM
        width = round(board.columns * board.pitch_mm * s)
        height = round(board.rows * board.pitch_mm * s)
        img = board.aruco_board().generateImage((width, height), marginSize=0, borderBits=1)
        ink = 1.0 - img.astype(np.float32) / 255.0
        sigma = max(0.5, 0.5 * float(self.edge_mm) * s)  # type: ignore[arg-type]
        return cv2.GaussianBlur(ink, (0, 0), sigma)

    def _sample_texture(self, x_mm: np.ndarray, y_mm: np.ndarray) -> np.ndarray:
        from scipy.ndimage import map_coordinates

        s = CHARUCO_TEXELS_PER_MM
        # texel (i, j) covers [j/s, (j+1)/s) mm: its centre is at (j + 0.5) / s
        coords = np.stack([y_mm * s - 0.5, x_mm * s - 0.5])
        tex = self._texture  # type: ignore[attr-defined]
        return map_coordinates(tex, coords, order=1, mode="constant", cval=0.0).astype(np.float64)


@dataclass(frozen=True, eq=False)
class CalibrationView:
    """One pose of the board and what every camera captured of it.

    Attributes
    ----------
    name : str
        ``"view_00"``, ...
    world_from_board : Pose
    stacks : tuple of (T, H, W) ndarray
        The captured frames of each camera, in the codec's frame order.
    image_points : tuple of (N, 2) ndarray
        True pixel ``(u, v)`` of every board feature in each camera (distortion applied), NaN
        where the feature falls outside the image or behind the camera.
    projector_points : (N, 2) ndarray
        True projector pixel of every board feature (the projector's distortion applied).
    """

    name: str
    world_from_board: Pose
    stacks: tuple[np.ndarray, ...]
    image_points: tuple[np.ndarray, ...]
    projector_points: np.ndarray


@dataclass(frozen=True, eq=False)
class CalibrationCaptureSet:
    """A rendered calibration capture set with its ground truth.

    Attributes
    ----------
    rig : RigModel
        The true rig.
    board : Board
    codec : Codec
        The patterns the board was lit with.
    views : tuple of CalibrationView
    settings : RenderSettings
    """

    rig: RigModel
    board: Board
    codec: Codec
    views: tuple[CalibrationView, ...]
    settings: RenderSettings

    def stacks(self, camera_index: int = 0) -> list[np.ndarray]:
        """The capture stack of camera ``camera_index`` in every view."""
        return [v.stacks[camera_index] for v in self.views]

    @property
    def names(self) -> list[str]:
        return [v.name for v in self.views]


def _visible(rig: RigModel, board: Board, world_from_board: Pose, margin_px: float) -> bool:
    pts = world_from_board.apply(_outline_points(board))
    devices = [(rig.projector, rig.proj_from_world), *list(zip(rig.cameras, rig.cams_from_world, strict=True))]
    for model, pose in devices:
        local = pose.apply(pts)
        if np.any(local[:, 2] <= 0):
            return False
        uv = model.project(local)
        w, h = model.size.width, model.size.height
        if not (
            np.all(np.isfinite(uv))
            and np.all(uv[:, 0] >= margin_px)
            and np.all(uv[:, 0] <= w - 1 - margin_px)
            and np.all(uv[:, 1] >= margin_px)
            and np.all(uv[:, 1] <= h - 1 - margin_px)
        ):
            return False
    return True


def _outline_points(board: Board) -> np.ndarray:
    x0, x1, y0, y1 = board.extent_mm()
    return np.array([[x0, y0, 0.0], [x1, y0, 0.0], [x0, y1, 0.0], [x1, y1, 0.0]])


def random_board_poses(
    rig: RigModel,
    board: Board,
    n_views: int,
    *,
    distance_mm: float | None = None,
    distance_jitter_mm: float = 60.0,
    max_tilt_deg: float = 35.0,
    max_spin_deg: float = 15.0,
    margin_px: float = 8.0,
    rng: np.random.Generator | int | None = None,
    max_tries: int = 5000,
) -> list[Pose]:
    """Board poses (``world_from_board``) seen whole by every camera and the projector.

    The board faces camera 0, its centre is drawn around camera 0's optical axis at
    ``distance_mm`` (default: where the optical axes of camera 0 and the projector
    meet) within ``+-distance_jitter_mm``, shifted sideways within the field of view,
    tilted about x and y by up to ``max_tilt_deg`` and spun about its normal by up to
    ``max_spin_deg``. The tilts alternate in sign so that every set has views tilted
    both ways (Zhang's method needs views that are not parallel).

    Raises
    ------
    InputError
        Bad arguments, or no pose could be found in ``max_tries`` draws (the board is
        too big for the fields of view).
    """
    from lightscan.sim.default_rig import _working_distance

    if isinstance(n_views, bool) or not isinstance(n_views, (int, np.integer)) or n_views < 1:
        raise InputError(f"n_views: expected a positive integer, got {n_views!r}")
    gen = as_rng(rng)
    d = _working_distance(rig) if distance_mm is None else check_positive(distance_mm, "distance_mm")
    cam0 = rig.cameras[0]
    world_from_cam = rig.cams_from_world[0].inverse()
    x0, x1, y0, y1 = board.extent_mm()
    centre_board = np.array([(x0 + x1) / 2, (y0 + y1) / 2, 0.0])
    poses: list[Pose] = []
    tries = 0
    while len(poses) < n_views:
        tries += 1
        if tries > max_tries:
            raise InputError(
                f"board: could not place a {board.describe()} board whole in every field of view "
                f"after {max_tries} draws ({len(poses)} of {n_views} found); use a smaller board or a larger distance"
            )
        k = len(poses)
        sign_x = 1.0 if k % 2 == 0 else -1.0
        sign_y = 1.0 if (k // 2) % 2 == 0 else -1.0
        ax = sign_x * np.deg2rad(gen.uniform(0.3, 1.0) * max_tilt_deg)
        ay = sign_y * np.deg2rad(gen.uniform(0.3, 1.0) * max_tilt_deg)
        az = np.deg2rad(gen.uniform(-max_spin_deg, max_spin_deg))
        rot = Pose.from_rvec_tvec((ax, 0, 0), (0, 0, 0)).rotation @ Pose.from_rvec_tvec((0, ay, 0), (0, 0, 0)).rotation
        rot = rot @ Pose.from_rvec_tvec((0, 0, az), (0, 0, 0)).rotation
        z = d + gen.uniform(-distance_jitter_mm, distance_jitter_mm)
        half_w = 0.5 * cam0.size.width / cam0.fx * z
        half_h = 0.5 * cam0.size.height / cam0.fy * z
        centre_cam = np.array([gen.uniform(-0.3, 0.3) * half_w, gen.uniform(-0.3, 0.3) * half_h, z])
        cam_from_board = Pose(rot, centre_cam - rot @ centre_board)
        pose = world_from_cam @ cam_from_board
        if _visible(rig, board, pose, margin_px):
            poses.append(pose)
    return poses


def render_calibration_captures(
    rig: RigModel,
    board: Board,
    poses: Sequence[Pose],
    codec: Codec,
    *,
    settings: RenderSettings | None = None,
    white_albedo: float = 0.85,
    black_albedo: float = 0.15,
    rng: np.random.Generator | int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> CalibrationCaptureSet:
    """Render the board at each pose under every frame of ``codec``, through the virtual devices.

    Parameters
    ----------
    rig : RigModel
        The true rig (any number of cameras).
    board : Board
    poses : sequence of Pose
        ``world_from_board`` of each view (e.g. from :func:`random_board_poses`).
    codec : Codec
        The patterns to project (its projector size must be the rig's).
    settings : RenderSettings, optional
        Photometric model (default: 8-bit camera with noise).
    white_albedo, black_albedo : float
        Albedo of the paper and of the print.
    rng : numpy.random.Generator or int or None
        Camera noise.
    progress : callable, optional
        ``progress(done_views, total_views)``.

    Returns
    -------
    CalibrationCaptureSet

    Raises
    ------
    InputError
        Wrong argument types, no poses, or a codec for another projector size.
    """
    if not isinstance(rig, RigModel):
        raise InputError(f"rig: expected a RigModel, got {type(rig).__name__}")
    if not isinstance(board, Board):
        raise InputError(f"board: expected a Board, got {type(board).__name__}")
    poses = list(poses)
    if not poses:
        raise InputError("poses: expected at least one board pose, got none")
    if codec.projector_size != rig.projector.size:
        raise InputError(
            f"codec: expected patterns for the rig's {rig.projector.size} projector, got {codec.projector_size}"
        )
    gen = as_rng(rng)
    settings = RenderSettings() if settings is None else settings
    frames = codec.generate()
    obj = board.object_points()
    views = []
    for k, pose in enumerate(poses):
        target = BoardObject(board, pose, white_albedo, black_albedo)
        vrig = make_virtual_rig(Scene((target,)), model=rig, settings=settings, rng=gen.spawn(1)[0])
        capture = Sequencer(vrig.projector, vrig.cameras).run(frames)
        pts_world = pose.apply(obj)
        image_points = []
        for cam, cam_from_world in zip(rig.cameras, rig.cams_from_world, strict=True):
            uv = cam.project(cam_from_world.apply(pts_world))
            uv[~cam.contains(uv)] = np.nan
            image_points.append(uv)
        proj_points = rig.projector.project(rig.proj_from_world.apply(pts_world))
        views.append(CalibrationView(f"view_{k:02d}", pose, capture.stacks, tuple(image_points), proj_points))
        if progress is not None:
            progress(k + 1, len(poses))
    return CalibrationCaptureSet(rig, board, codec, tuple(views), settings)
