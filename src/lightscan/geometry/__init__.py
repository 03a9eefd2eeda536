"""Camera and projector models, rigid poses, rays and triangulation."""

from lightscan.geometry.camera import CameraModel
from lightscan.geometry.pointmap import PointMap
from lightscan.geometry.pose import Pose
from lightscan.geometry.rig_model import RigModel

__all__ = ["CameraModel", "PointMap", "Pose", "RigModel"]
