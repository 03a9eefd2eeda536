"""The geometric model of a rig: cameras and a projector in one world frame."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from lightscan._core.errors import CalibrationError, InputError
from lightscan.geometry.camera import CameraModel
from lightscan.geometry.pose import Pose

__all__ = ["RigModel"]


@dataclass(frozen=True, eq=False)
class RigModel:
    """Intrinsics and poses of every device of a rig.

    The world frame is camera 0's frame unless a calibration says otherwise.

    Attributes
    ----------
    projector : CameraModel
        The projector as an inverse camera.
    cameras : tuple of CameraModel
    proj_from_world : Pose
    cams_from_world : tuple of Pose
        One pose per camera (``cam_i_from_world``).
    """

    projector: CameraModel
    cameras: tuple[CameraModel, ...]
    proj_from_world: Pose
    cams_from_world: tuple[Pose, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "cameras", tuple(self.cameras))
        object.__setattr__(self, "cams_from_world", tuple(self.cams_from_world))
        if not self.cameras:
            raise InputError("RigModel.cameras: expected at least one camera, got none")
        if len(self.cameras) != len(self.cams_from_world):
            raise InputError(
                f"RigModel: expected one pose per camera, got {len(self.cameras)} cameras and {len(self.cams_from_world)} poses"
            )

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, RigModel):
            return NotImplemented
        return (
            self.projector == other.projector
            and self.cameras == other.cameras
            and self.proj_from_world == other.proj_from_world
            and self.cams_from_world == other.cams_from_world
        )

    __hash__ = None  # type: ignore[assignment]

    @classmethod
    def single(cls, camera: CameraModel, projector: CameraModel, proj_from_cam: Pose) -> RigModel:
        """One camera and one projector; the world frame is the camera frame."""
        return cls(projector, (camera,), proj_from_cam, (Pose.identity(),))

    def proj_from_cam(self, index: int = 0) -> Pose:
        """Pose of the projector relative to camera ``index``."""
        self._check_index(index)
        return self.proj_from_world @ self.cams_from_world[index].inverse()

    def _check_index(self, index: int) -> None:
        if not 0 <= index < len(self.cameras):
            raise InputError(f"camera index: expected 0..{len(self.cameras) - 1}, got {index}")

    def check_capture_size(self, index: int, height: int, width: int) -> None:
        """Raise :class:`CalibrationError` when captures do not match camera ``index``."""
        self._check_index(index)
        size = self.cameras[index].size
        if (size.height, size.width) != (height, width):
            raise CalibrationError(
                f"camera {index}: the calibration is for {size.width}x{size.height} images, the captures are {width}x{height}"
            )

    def to_dict(self) -> dict[str, Any]:
        return {
            "projector": self.projector.to_dict(),
            "proj_from_world": self.proj_from_world.to_dict(),
            "cameras": [
                {"model": c.to_dict(), "cam_from_world": p.to_dict()}
                for c, p in zip(self.cameras, self.cams_from_world, strict=False)
            ],
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RigModel:
        try:
            cams = data["cameras"]
            return cls(
                CameraModel.from_dict(data["projector"]),
                tuple(CameraModel.from_dict(c["model"]) for c in cams),
                Pose.from_dict(data["proj_from_world"]),
                tuple(Pose.from_dict(c["cam_from_world"]) for c in cams),
            )
        except (KeyError, TypeError) as exc:
            raise InputError(f"RigModel: malformed rig description ({exc})") from None
