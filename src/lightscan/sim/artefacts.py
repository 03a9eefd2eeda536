"""The measuring volume of a rig and the acceptance-test artefacts placed in it (VDI/VDE 2634 Part 2).

The *measuring volume* is a box in camera 0's frame: depths ``near_mm`` .. ``far_mm`` along
camera 0's axis and the largest lateral extent, centred on the overlap of the camera's and the
projector's fields, whose eight corners every device sees (a box is inside the two convex
fields exactly when its corners are). Its diagonal is ``L0``.

The artefacts follow the guideline's proportions, relative to ``L0``:

=========== ======================================================= =================================
artefact    dimensions (calibrated)                                 positions
=========== ======================================================= =================================
sphere      diameter 0.15 L0 (guideline: 0.10 - 0.20 L0), matte     11: the centre, the centres of the
                                                                    near and far faces, the 8 corners
dumbbell    two spheres of diameter 0.12 L0, centre distance        7: the 4 space diagonals, the
            0.35 L0 (guideline: >= 0.30 L0), a thin bar between     horizontal, the vertical, the
            them                                                    in-plane diagonal
plane       a flat plate 0.6 L0 long (guideline: >= 0.5 L0),        6: facing the camera at the near,
            max(50 mm, 0.2 L0) wide, 0.03 L0 thick                  middle and far depth; tilted
                                                                    along both image diagonals and the
                                                                    vertical, end to end over the depth
=========== ======================================================= =================================

Every pose is a :class:`~lightscan.sim.scene.Scene` holding the artefact alone (no background
in the way of segmentation) in the world frame, with its calibrated dimensions and its true
placement. All lengths in mm.

Examples
--------
>>> from lightscan.sim.default_rig import scaled_rig_model
>>> volume = measuring_volume(scaled_rig_model(0.25))
>>> round(volume.diagonal_mm)
300
>>> poses = acceptance_poses(volume)
>>> [sum(p.kind == k for p in poses) for k in ("sphere", "dumbbell", "plane")]
[11, 7, 6]
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from lightscan._core.errors import FileFormatError, InputError
from lightscan._core.validation import check_positive, check_range
from lightscan.geometry.camera import CameraModel
from lightscan.geometry.pose import Pose
from lightscan.geometry.rig_model import RigModel
from lightscan.sim.default_rig import _working_distance
from lightscan.sim.scene import Box, Scene, Sphere, dumbbell

__all__ = [
    "ARTEFACT_KINDS",
    "ArtefactPose",
    "Artefacts",
    "DEPTH_FRACTION",
    "FIELD_MARGIN",
    "MAX_PLATE_WIDTH_FRACTION",
    "MeasuringVolume",
    "acceptance_poses",
    "measuring_volume",
]

ARTEFACT_KINDS = ("sphere", "dumbbell", "plane")
#: Default depth of the measuring volume: this fraction of the working distance, centred on it.
DEPTH_FRACTION = 0.2
#: Corners of the volume stay this fraction of each device's image width inside its image.
FIELD_MARGIN = 0.02
#: The lateral extent shrinks by this factor per step until every corner is seen.
_SHRINK = 0.995
#: Largest tilt of a plate (rad): steeper plates catch little light and are seen at grazing angles.
MAX_PLATE_TILT_RAD = np.deg2rad(35.0)
#: Artefacts stay this fraction of L0 inside the volume's faces (placement clearance).
_CLEARANCE = 0.01
#: A plate is at most this fraction of the volume's smaller lateral side wide (it must fit along the diagonals).
MAX_PLATE_WIDTH_FRACTION = 0.35
#: Grey albedo of every artefact (a matte white-grey coating).
ARTEFACT_ALBEDO = 0.8


# -- the measuring volume -----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class MeasuringVolume:
    """A box in camera 0's frame: ``x_mm`` x ``y_mm`` (lateral ranges) x ``near_mm`` .. ``far_mm`` (depth).

    Attributes
    ----------
    near_mm, far_mm : float
        Depth range along camera 0's axis (mm).
    x_mm, y_mm : tuple of float
        ``(min, max)`` lateral ranges in camera 0's frame (mm; x right, y down in the image).
    world_from_cam : Pose
        Camera 0's pose in the world (the identity when the world frame is camera 0's).
    """

    near_mm: float
    far_mm: float
    x_mm: tuple[float, float]
    y_mm: tuple[float, float]
    world_from_cam: Pose = field(default_factory=Pose)

    def __post_init__(self) -> None:
        near = check_positive(self.near_mm, "MeasuringVolume.near_mm")
        far = check_positive(self.far_mm, "MeasuringVolume.far_mm")
        if far <= near:
            raise InputError(f"MeasuringVolume.far_mm: expected more than near_mm={near}, got {far}")
        object.__setattr__(self, "near_mm", near)
        object.__setattr__(self, "far_mm", far)
        for name in ("x_mm", "y_mm"):
            lo, hi = _pair(getattr(self, name), f"MeasuringVolume.{name}")
            object.__setattr__(self, name, (lo, hi))
        if not isinstance(self.world_from_cam, Pose):
            raise InputError(
                f"MeasuringVolume.world_from_cam: expected a Pose, got {type(self.world_from_cam).__name__}"
            )

    @property
    def size_mm(self) -> np.ndarray:
        """``(3,)`` edge lengths (x, y, depth) in mm."""
        return np.array([self.x_mm[1] - self.x_mm[0], self.y_mm[1] - self.y_mm[0], self.far_mm - self.near_mm])

    @property
    def diagonal_mm(self) -> float:
        """``L0``, the space diagonal (mm)."""
        return float(np.linalg.norm(self.size_mm))

    @property
    def centre_cam(self) -> np.ndarray:
        """``(3,)`` centre in camera 0's frame (mm)."""
        return np.array([np.mean(self.x_mm), np.mean(self.y_mm), 0.5 * (self.near_mm + self.far_mm)])

    @property
    def centre_mm(self) -> np.ndarray:
        """``(3,)`` centre in the world frame (mm)."""
        return self.world_from_cam.apply(self.centre_cam)

    def corners_cam(self) -> np.ndarray:
        """``(8, 3)`` corners in camera 0's frame; index bits (x, y, z) = (4, 2, 1), 0 = min, 1 = max."""
        xs, ys, zs = self.x_mm, self.y_mm, (self.near_mm, self.far_mm)
        return np.array([[xs[i >> 2 & 1], ys[i >> 1 & 1], zs[i & 1]] for i in range(8)], dtype=np.float64)

    def corners_mm(self) -> np.ndarray:
        """``(8, 3)`` corners in the world frame (same order as :meth:`corners_cam`)."""
        return self.world_from_cam.apply(self.corners_cam())

    def contains(self, points_mm: np.ndarray) -> np.ndarray:
        """``(N,)`` bool: world points ``(N, 3)`` inside the box (faces included)."""
        p = self.world_from_cam.inverse().apply(np.asarray(points_mm, dtype=np.float64).reshape(-1, 3))
        lo = np.array([self.x_mm[0], self.y_mm[0], self.near_mm]) - 1e-9
        hi = np.array([self.x_mm[1], self.y_mm[1], self.far_mm]) + 1e-9
        return np.all((p >= lo) & (p <= hi), axis=1)

    def to_dict(self) -> dict[str, Any]:
        return {
            "near_mm": self.near_mm,
            "far_mm": self.far_mm,
            "x_mm": list(self.x_mm),
            "y_mm": list(self.y_mm),
            "world_from_cam": self.world_from_cam.to_dict(),
            "size_mm": self.size_mm.tolist(),
            "diagonal_mm": self.diagonal_mm,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> MeasuringVolume:
        """Inverse of :meth:`to_dict` (the derived ``size_mm`` and ``diagonal_mm`` are ignored).

        Raises
        ------
        FileFormatError
            A key is missing.
        """
        try:
            return cls(
                float(data["near_mm"]),
                float(data["far_mm"]),
                tuple(data["x_mm"]),  # type: ignore[arg-type]
                tuple(data["y_mm"]),  # type: ignore[arg-type]
                Pose.from_dict(data["world_from_cam"]),
            )
        except (KeyError, TypeError) as exc:
            raise FileFormatError(f"MeasuringVolume: malformed description ({exc!r})") from None


def _pair(value: Any, name: str) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected two numbers (min, max) in mm, got {value!r}") from None
    if not (np.isfinite(lo) and np.isfinite(hi) and hi > lo):
        raise InputError(f"{name}: expected finite (min, max) with max > min, got {value!r}")
    return lo, hi


def _inside(model: CameraModel, points: np.ndarray, margin_px: float) -> np.ndarray:
    """``(N,)`` bool: points in the device's frame project at least ``margin_px`` inside its image."""
    uv = model.project(points)
    w, h = model.size.width, model.size.height
    with np.errstate(invalid="ignore"):
        return (
            np.all(np.isfinite(uv), axis=1)
            & (points[:, 2] > 0)
            & (uv[:, 0] >= margin_px - 0.5)
            & (uv[:, 0] <= w - 0.5 - margin_px)
            & (uv[:, 1] >= margin_px - 0.5)
            & (uv[:, 1] <= h - 0.5 - margin_px)
        )


def measuring_volume(
    model: RigModel,
    *,
    near_mm: float | None = None,
    far_mm: float | None = None,
    margin: float = FIELD_MARGIN,
) -> MeasuringVolume:
    """The measuring volume of a rig: the box between two depths that camera 0 and the projector both see.

    Parameters
    ----------
    model : RigModel
        The rig (camera 0 and the projector are used).
    near_mm, far_mm : float, optional
        Depth range along camera 0's axis (mm). Default: :data:`DEPTH_FRACTION` of the working
        distance (where the camera's and the projector's axes meet), centred on it.
    margin : float
        Fraction of each device's image width kept free around the corners' images, in [0, 0.4].

    Returns
    -------
    MeasuringVolume
        The lateral extent is the largest box (same aspect as the camera image's overlap with the
        projector's field) whose 8 corners fall inside both images.

    Raises
    ------
    InputError
        Bad depths, or no box between them is seen by both devices.
    """
    if not isinstance(model, RigModel):
        raise InputError(f"model: expected a RigModel, got {type(model).__name__}")
    frac = check_range(margin, 0.0, 0.4, "margin")
    d = _working_distance(model)
    near = check_positive(near_mm, "near_mm") if near_mm is not None else d * (1 - DEPTH_FRACTION / 2)
    far = check_positive(far_mm, "far_mm") if far_mm is not None else d * (1 + DEPTH_FRACTION / 2)
    if far <= near:
        raise InputError(f"far_mm: expected more than near_mm={near}, got {far}")
    cam, proj = model.cameras[0], model.projector
    world_from_cam = model.cams_from_world[0].inverse()
    proj_from_cam = model.proj_from_world @ world_from_cam
    cam_margin, proj_margin = frac * cam.size.width, frac * proj.size.width

    def seen(points_cam: np.ndarray) -> np.ndarray:
        return _inside(cam, points_cam, cam_margin) & _inside(proj, proj_from_cam.apply(points_cam), proj_margin)

    # the lateral overlap on the axis rows/columns at both depths: a fine scan of x at y = 0 and y at x = x_mid
    half_w = 0.5 * cam.size.width / cam.fx * far * 1.5
    half_h = 0.5 * cam.size.height / cam.fy * far * 1.5
    xs = np.linspace(-half_w, half_w, 4001)
    ys = np.linspace(-half_h, half_h, 4001)
    ok_x = np.ones(xs.size, bool)
    for z in (near, far):
        ok_x &= seen(np.column_stack([xs, np.zeros_like(xs), np.full_like(xs, z)]))
    if not ok_x.any():
        raise InputError(
            f"near_mm/far_mm: no point between {near:.1f} and {far:.1f} mm is seen by camera and projector"
        )
    x_lo, x_hi = float(xs[ok_x].min()), float(xs[ok_x].max())
    x_mid = 0.5 * (x_lo + x_hi)
    ok_y = np.ones(ys.size, bool)
    for z in (near, far):
        ok_y &= seen(np.column_stack([np.full_like(ys, x_mid), ys, np.full_like(ys, z)]))
    if not ok_y.any():
        raise InputError(
            f"near_mm/far_mm: no point between {near:.1f} and {far:.1f} mm is seen by camera and projector"
        )
    y_lo, y_hi = float(ys[ok_y].min()), float(ys[ok_y].max())
    y_mid = 0.5 * (y_lo + y_hi)
    hx, hy = 0.5 * (x_hi - x_lo), 0.5 * (y_hi - y_lo)
    for _ in range(2000):
        volume = MeasuringVolume(near, far, (x_mid - hx, x_mid + hx), (y_mid - hy, y_mid + hy), world_from_cam)
        if np.all(seen(volume.corners_cam())):
            return volume
        hx *= _SHRINK
        hy *= _SHRINK
    raise InputError(f"near_mm/far_mm: no box between {near:.1f} and {far:.1f} mm is seen by camera and projector")


# -- the artefacts ------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Artefacts:
    """Calibrated dimensions of the three artefacts (mm).

    Attributes
    ----------
    sphere_diameter_mm : float
    dumbbell_diameter_mm : float
        Diameter of each of the dumbbell's two spheres.
    dumbbell_distance_mm : float
        Centre distance of the dumbbell's spheres.
    dumbbell_bar_radius_mm : float
        Radius of the bar joining them (not measured; segmentation leaves it out).
    plane_length_mm, plane_width_mm, plane_thickness_mm : float
        The flat plate; its front face is the measured plane.
    albedo : float
        Grey albedo of every artefact (matte, Lambertian).
    """

    sphere_diameter_mm: float
    dumbbell_diameter_mm: float
    dumbbell_distance_mm: float
    dumbbell_bar_radius_mm: float
    plane_length_mm: float
    plane_width_mm: float
    plane_thickness_mm: float
    albedo: float = ARTEFACT_ALBEDO

    def __post_init__(self) -> None:
        for name in (
            "sphere_diameter_mm",
            "dumbbell_diameter_mm",
            "dumbbell_distance_mm",
            "dumbbell_bar_radius_mm",
            "plane_length_mm",
            "plane_width_mm",
            "plane_thickness_mm",
        ):
            object.__setattr__(self, name, check_positive(getattr(self, name), f"Artefacts.{name}"))
        object.__setattr__(self, "albedo", check_range(self.albedo, 0.0, 1.0, "Artefacts.albedo"))
        if self.dumbbell_distance_mm <= self.dumbbell_diameter_mm:
            raise InputError(
                f"Artefacts.dumbbell_distance_mm: expected more than the sphere diameter "
                f"{self.dumbbell_diameter_mm}, got {self.dumbbell_distance_mm}"
            )
        if self.dumbbell_bar_radius_mm >= 0.5 * self.dumbbell_diameter_mm:
            raise InputError(
                f"Artefacts.dumbbell_bar_radius_mm: expected less than the sphere radius "
                f"{0.5 * self.dumbbell_diameter_mm}, got {self.dumbbell_bar_radius_mm}"
            )
        if self.plane_width_mm > self.plane_length_mm:
            raise InputError(
                f"Artefacts.plane_width_mm: expected at most plane_length_mm={self.plane_length_mm}, "
                f"got {self.plane_width_mm}"
            )

    @classmethod
    def for_volume(cls, volume: MeasuringVolume) -> Artefacts:
        """The guideline's proportions for a measuring volume (see the module docstring).

        In a volume too small for a 50 mm wide plate in every pose (50 mm above
        :data:`MAX_PLATE_WIDTH_FRACTION` of its smaller lateral side) the plate is 0.2 L0 wide;
        :meth:`check_guideline` reports it.
        """
        l0 = volume.diagonal_mm
        d_dumbbell = 0.12 * l0
        wide = max(50.0, 0.2 * l0)
        if wide > MAX_PLATE_WIDTH_FRACTION * float(min(volume.size_mm[:2])):
            wide = 0.2 * l0
        return cls(
            sphere_diameter_mm=0.15 * l0,
            dumbbell_diameter_mm=d_dumbbell,
            dumbbell_distance_mm=0.35 * l0,
            dumbbell_bar_radius_mm=0.1 * d_dumbbell,
            plane_length_mm=0.6 * l0,
            plane_width_mm=wide,
            plane_thickness_mm=0.03 * l0,
        )

    def check_guideline(self, volume: MeasuringVolume) -> list[str]:
        """What departs from the guideline's proportions for ``volume`` (empty: all within)."""
        l0 = volume.diagonal_mm
        problems = []
        for name, d in (("sphere", self.sphere_diameter_mm), ("dumbbell sphere", self.dumbbell_diameter_mm)):
            if not 0.10 * l0 <= d <= 0.20 * l0:
                problems.append(f"{name} diameter {d:.1f} mm outside 0.10-0.20 L0 ({0.1 * l0:.1f}-{0.2 * l0:.1f} mm)")
        if self.dumbbell_distance_mm < 0.30 * l0:
            problems.append(f"dumbbell distance {self.dumbbell_distance_mm:.1f} mm below 0.30 L0 ({0.3 * l0:.1f} mm)")
        if self.plane_length_mm < 0.5 * l0:
            problems.append(f"plane length {self.plane_length_mm:.1f} mm below 0.5 L0 ({0.5 * l0:.1f} mm)")
        if self.plane_width_mm < 50.0:
            problems.append(f"plane width {self.plane_width_mm:.1f} mm below 50 mm")
        return problems

    def to_dict(self) -> dict[str, Any]:
        return {
            "sphere_diameter_mm": self.sphere_diameter_mm,
            "dumbbell_diameter_mm": self.dumbbell_diameter_mm,
            "dumbbell_distance_mm": self.dumbbell_distance_mm,
            "dumbbell_bar_radius_mm": self.dumbbell_bar_radius_mm,
            "plane_length_mm": self.plane_length_mm,
            "plane_width_mm": self.plane_width_mm,
            "plane_thickness_mm": self.plane_thickness_mm,
            "albedo": self.albedo,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Artefacts:
        """Inverse of :meth:`to_dict`.

        Raises
        ------
        FileFormatError
            A key is missing or unknown.
        """
        try:
            return cls(**{k: float(v) for k, v in data.items()})
        except (KeyError, TypeError) as exc:
            raise FileFormatError(f"Artefacts: malformed description ({exc})") from None


@dataclass(frozen=True)
class ArtefactPose:
    """One artefact in one position: its scene and its true (calibrated) geometry, world frame (mm).

    Attributes
    ----------
    kind : {"sphere", "dumbbell", "plane"}
    label : str
        Where it stands, e.g. ``"sphere 3: corner near top left"``.
    scene : Scene
        The artefact alone.
    centres_mm : (K, 3) float64
        Sphere centres: one for a sphere, two for a dumbbell, none ``(0, 3)`` for a plane.
    radius_mm : float or None
        Calibrated sphere radius (sphere, dumbbell).
    distance_mm : float or None
        Calibrated centre distance (dumbbell).
    bar_radius_mm : float or None
        The dumbbell's bar radius.
    plane_point_mm, plane_normal : (3,) float64 or None
        The plate's front face: its centre and unit normal toward the camera.
    plane_axes : (2, 3) float64 or None
        Unit vectors along the face's length and width.
    plane_size_mm : tuple of float or None
        ``(length, width)`` of the face.
    plate_thickness_mm : float or None
        The plate's thickness.
    albedo : float
        Grey albedo of the artefact's surface.
    """

    kind: Literal["sphere", "dumbbell", "plane"]
    label: str
    scene: Scene
    centres_mm: np.ndarray
    radius_mm: float | None = None
    distance_mm: float | None = None
    bar_radius_mm: float | None = None
    plane_point_mm: np.ndarray | None = None
    plane_normal: np.ndarray | None = None
    plane_axes: np.ndarray | None = None
    plane_size_mm: tuple[float, float] | None = None
    plate_thickness_mm: float | None = None
    albedo: float = ARTEFACT_ALBEDO

    def __post_init__(self) -> None:
        if self.kind not in ARTEFACT_KINDS:
            raise InputError(f"ArtefactPose.kind: expected one of {ARTEFACT_KINDS}, got {self.kind!r}")
        centres = np.asarray(self.centres_mm, dtype=np.float64).reshape(-1, 3)
        expected = {"sphere": 1, "dumbbell": 2, "plane": 0}[self.kind]
        if centres.shape[0] != expected:
            raise InputError(
                f"ArtefactPose.centres_mm: expected {expected} centres for a {self.kind}, got {len(centres)}"
            )
        object.__setattr__(self, "centres_mm", centres)
        if self.kind != "plane" and self.radius_mm is None:
            raise InputError(f"ArtefactPose.radius_mm: expected the sphere radius for a {self.kind}, got None")
        if self.kind == "dumbbell" and self.distance_mm is None:
            raise InputError("ArtefactPose.distance_mm: expected the centre distance for a dumbbell, got None")
        if self.kind == "plane" and (self.plane_point_mm is None or self.plane_normal is None):
            raise InputError("ArtefactPose.plane_point_mm/plane_normal: expected the face of the plate, got None")

    def to_dict(self) -> dict[str, Any]:
        """The pose's geometry, JSON-ready (:meth:`from_dict` rebuilds the scene from it)."""
        data: dict[str, Any] = {
            "kind": self.kind,
            "label": self.label,
            "centres_mm": self.centres_mm.tolist(),
            "albedo": self.albedo,
        }
        for name in ("radius_mm", "distance_mm", "bar_radius_mm", "plate_thickness_mm"):
            if getattr(self, name) is not None:
                data[name] = float(getattr(self, name))
        if self.kind == "plane":
            assert self.plane_point_mm is not None and self.plane_normal is not None
            data["plane_point_mm"] = np.asarray(self.plane_point_mm).tolist()
            data["plane_normal"] = np.asarray(self.plane_normal).tolist()
            if self.plane_axes is not None:
                data["plane_axes"] = np.asarray(self.plane_axes).tolist()
            if self.plane_size_mm is not None:
                data["plane_size_mm"] = list(self.plane_size_mm)
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ArtefactPose:
        """Inverse of :meth:`to_dict`: the pose with its scene rebuilt.

        Raises
        ------
        FileFormatError
            A key is missing or malformed.
        """
        try:
            kind, label, albedo = str(data["kind"]), str(data["label"]), float(data["albedo"])
            centres = np.asarray(data["centres_mm"], dtype=np.float64).reshape(-1, 3)
            if kind == "sphere":
                return _sphere_pose(label, centres[0], float(data["radius_mm"]), albedo)
            if kind == "dumbbell":
                axis = centres[1] - centres[0]
                return _dumbbell_pose(
                    label,
                    0.5 * (centres[0] + centres[1]),
                    axis / np.linalg.norm(axis),
                    float(data["radius_mm"]),
                    float(data["distance_mm"]),
                    float(data["bar_radius_mm"]),
                    albedo,
                )
            if kind == "plane":
                axes = np.asarray(data["plane_axes"], dtype=np.float64)
                length, width = (float(x) for x in data["plane_size_mm"])
                return _plate_pose(
                    label,
                    np.asarray(data["plane_point_mm"], dtype=np.float64),
                    axes[0],
                    np.asarray(data["plane_normal"], dtype=np.float64),
                    (length, width, float(data["plate_thickness_mm"])),
                    albedo,
                )
        except (KeyError, TypeError, ValueError, IndexError) as exc:
            raise FileFormatError(f"ArtefactPose: malformed description ({exc!r})") from None
        raise FileFormatError(f"ArtefactPose: expected kind one of {ARTEFACT_KINDS}, got {kind!r}")


def _sphere_pose(label: str, centre: np.ndarray, radius: float, albedo: float) -> ArtefactPose:
    return ArtefactPose(
        "sphere", label, Scene((Sphere(centre, radius, albedo),)), centre[None, :], radius_mm=radius, albedo=albedo
    )


def _dumbbell_pose(
    label: str,
    centre: np.ndarray,
    axis: np.ndarray,
    radius: float,
    distance: float,
    bar_radius: float,
    albedo: float,
) -> ArtefactPose:
    a, b, bar = dumbbell(centre, radius, distance - 2 * radius, bar_radius, axis=axis, albedo=albedo)
    return ArtefactPose(
        "dumbbell",
        label,
        Scene((a, b, bar)),
        np.stack([a.center_mm, b.center_mm]),
        radius_mm=radius,
        distance_mm=distance,
        bar_radius_mm=bar_radius,
        albedo=albedo,
    )


def _plate_pose(
    label: str,
    face_centre: np.ndarray,
    length_axis: np.ndarray,
    normal: np.ndarray,
    size: tuple[float, float, float],
    albedo: float,
) -> ArtefactPose:
    """A plate whose front face (centre ``face_centre``, unit ``normal`` toward the camera) is the plane."""
    n = normal / np.linalg.norm(normal)
    e1 = length_axis - n * (length_axis @ n)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    length, width, t = size
    # box frame: x along the length, y along the width, z along the normal; +z face is the front face
    world_from_box = Pose(np.column_stack([e1, e2, n]), face_centre - 0.5 * t * n)
    box = Box(np.array([length, width, t]), world_from_box, albedo)
    return ArtefactPose(
        "plane",
        label,
        Scene((box,)),
        np.zeros((0, 3)),
        plane_point_mm=face_centre,
        plane_normal=n,
        plane_axes=np.stack([e1, e2]),
        plane_size_mm=(length, width),
        plate_thickness_mm=t,
        albedo=albedo,
    )


_CORNER_NAMES = {0: "left", 1: "right"}, {0: "top", 1: "bottom"}, {0: "near", 1: "far"}


def _check_fits(volume: MeasuringVolume, points_mm: np.ndarray, what: str, name: str) -> None:
    """Raise when any extreme point of an artefact (world, mm) lies outside the volume."""
    if not np.all(volume.contains(points_mm)):
        size = volume.size_mm
        raise InputError(
            f"artefacts: the {what} does not fit in the {size[0]:.0f} x {size[1]:.0f} x {size[2]:.0f} mm "
            f"measuring volume at {name!r}"
        )


def _sphere_extremes(centre: np.ndarray, radius: float, world_from_cam: Pose) -> np.ndarray:
    """``(6, 3)`` world points of a sphere at +-radius along camera 0's axes (its bounding box's faces)."""
    offsets = radius * np.vstack([np.eye(3), -np.eye(3)])
    return centre + world_from_cam.apply_direction(offsets)


def _plate_tilt(length: float, thickness: float, depth: float) -> float:
    """Largest tilt (rad, capped at :data:`MAX_PLATE_TILT_RAD`) with ``length sin + thickness cos <= depth``."""
    hyp = float(np.hypot(length, thickness))
    if depth >= hyp:
        return float(MAX_PLATE_TILT_RAD)
    return float(min(MAX_PLATE_TILT_RAD, max(0.0, np.arcsin(depth / hyp) - np.arctan2(thickness, length))))


def acceptance_poses(volume: MeasuringVolume, artefacts: Artefacts | None = None) -> tuple[ArtefactPose, ...]:
    """Every artefact pose of the acceptance test: 11 sphere positions, 7 dumbbell and 6 plane orientations.

    Each artefact lies wholly inside the measuring volume, at least 1 % of ``L0`` from its
    faces: spheres at the centre, the centres of the near and far faces and the 8 corners;
    dumbbells centred in the volume along its 4 space diagonals, the horizontal, the vertical
    and the image diagonal; plates facing the camera at the near, middle and far depth, and
    centred with their length along an image diagonal (two) or the vertical, tilted so that
    they span the depth (at most 35 degrees), the far end away from the camera.

    Parameters
    ----------
    volume : MeasuringVolume
    artefacts : Artefacts, optional
        Default: :meth:`Artefacts.for_volume`.

    Returns
    -------
    tuple of ArtefactPose
        Spheres first, then dumbbells, then planes.

    Raises
    ------
    InputError
        An artefact does not fit in the volume at one of its positions.
    """
    if not isinstance(volume, MeasuringVolume):
        raise InputError(f"volume: expected a MeasuringVolume, got {type(volume).__name__}")
    art = Artefacts.for_volume(volume) if artefacts is None else artefacts
    if not isinstance(art, Artefacts):
        raise InputError(f"artefacts: expected Artefacts, got {type(art).__name__}")
    to_world = volume.world_from_cam
    size = volume.size_mm
    centre = volume.centre_cam
    clearance = _CLEARANCE * volume.diagonal_mm
    poses: list[ArtefactPose] = []

    # spheres: centre, near and far face centres, 8 corners; each inset by its radius + clearance
    r = 0.5 * art.sphere_diameter_mm
    half_free = np.maximum(0.5 * size - (r + clearance), 0.0)
    spots = [
        ("centre", centre),
        ("near face centre", centre - np.array([0.0, 0.0, half_free[2]])),
        ("far face centre", centre + np.array([0.0, 0.0, half_free[2]])),
    ]
    for i in range(8):
        bits = (i >> 2 & 1, i >> 1 & 1, i & 1)
        signs = np.array([2 * b - 1 for b in bits], dtype=np.float64)
        name = " ".join(_CORNER_NAMES[k][bits[k]] for k in (2, 1, 0))
        spots.append((f"corner {name}", centre + signs * half_free))
    for k, (name, c) in enumerate(spots, start=1):
        c_world = to_world.apply(c)
        _check_fits(volume, _sphere_extremes(c_world, r, to_world), f"{art.sphere_diameter_mm:.1f} mm sphere", name)
        poses.append(_sphere_pose(f"sphere {k}: {name}", c_world, r, art.albedo))

    # dumbbells at the volume centre
    axes_cam = [
        ("space diagonal 1", np.array([size[0], size[1], size[2]])),
        ("space diagonal 2", np.array([-size[0], size[1], size[2]])),
        ("space diagonal 3", np.array([size[0], -size[1], size[2]])),
        ("space diagonal 4", np.array([-size[0], -size[1], size[2]])),
        ("horizontal", np.array([1.0, 0.0, 0.0])),
        ("vertical", np.array([0.0, 1.0, 0.0])),
        ("image diagonal", np.array([size[0], size[1], 0.0])),
    ]
    centre_world = to_world.apply(centre)
    for k, (name, axis) in enumerate(axes_cam, start=1):
        u = to_world.apply_direction(axis / np.linalg.norm(axis))
        pose = _dumbbell_pose(
            f"dumbbell {k}: {name}",
            centre_world,
            u,
            0.5 * art.dumbbell_diameter_mm,
            art.dumbbell_distance_mm,
            art.dumbbell_bar_radius_mm,
            art.albedo,
        )
        rd = 0.5 * art.dumbbell_diameter_mm
        ends = np.vstack([_sphere_extremes(c, rd + clearance, to_world) for c in pose.centres_mm])
        _check_fits(volume, ends, f"{art.dumbbell_distance_mm:.1f} mm dumbbell", name)
        poses.append(pose)

    # plates: facing the camera at three depths, then tilted end to end over the depth
    t = art.plane_thickness_mm
    facing = np.array([0.0, 0.0, -1.0])
    horizontal = np.array([1.0, 0.0, 0.0])
    depths = [
        ("facing the camera, near", volume.near_mm + clearance),
        ("facing the camera, middle", centre[2] - 0.5 * t),
        ("facing the camera, far", volume.far_mm - clearance - t),
    ]
    plates: list[tuple[str, np.ndarray, np.ndarray, np.ndarray]] = [
        (name, np.array([centre[0], centre[1], z]), horizontal, facing) for name, z in depths
    ]
    tilt = _plate_tilt(art.plane_length_mm, t, size[2] - 2 * clearance)
    diag = np.hypot(size[0], size[1])
    tilted = [
        ("image diagonal, far end bottom right", np.array([size[0], size[1], 0.0]) / diag),
        ("other image diagonal, far end top right", np.array([size[0], -size[1], 0.0]) / diag),
        ("vertical, far end at the bottom", np.array([0.0, 1.0, 0.0])),
    ]
    for name, in_plane in tilted:
        axis = np.cos(tilt) * in_plane + np.sin(tilt) * np.array([0.0, 0.0, 1.0])
        normal = np.sin(tilt) * in_plane - np.cos(tilt) * np.array([0.0, 0.0, 1.0])  # toward the camera
        # centre the whole plate (face and thickness) in depth
        face_centre = centre - 0.5 * t * (-normal)
        plates.append((f"tilted along the {name}", face_centre, axis, normal))
    for k, (name, c, axis, normal) in enumerate(plates, start=1):
        pose = _plate_pose(
            f"plane {k}: {name}",
            to_world.apply(c),
            to_world.apply_direction(axis),
            to_world.apply_direction(normal),
            (art.plane_length_mm, art.plane_width_mm, t),
            art.albedo,
        )
        box = pose.scene.objects[0]
        signs = np.array([[(i >> 2 & 1) * 2 - 1, (i >> 1 & 1) * 2 - 1, (i & 1) * 2 - 1] for i in range(8)], float)
        _check_fits(
            volume, box.world_from_box.apply(0.5 * signs * box.size_mm), f"{art.plane_length_mm:.1f} mm plate", name
        )
        poses.append(pose)
    return tuple(poses)
