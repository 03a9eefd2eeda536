"""Camera and projector models, rigid poses, rays and triangulation."""

from lightscan.geometry.camera import CameraModel
from lightscan.geometry.pointmap import PointMap
from lightscan.geometry.pose import Pose
from lightscan.geometry.rig_model import RigModel
from lightscan.geometry.triangulate import closest_point_rays, intersect_ray_plane, triangulate

__all__ = ["CameraModel", "PointMap", "Pose", "RigModel", "closest_point_rays", "intersect_ray_plane", "triangulate"]
