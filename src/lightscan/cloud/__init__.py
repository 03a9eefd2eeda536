"""Point clouds: file formats (PLY, XYZ), depth pictures, and fusion of several cameras' point maps."""

from lightscan.cloud.depth_image import depth_range, depth_to_rgb, save_depth_figure, save_depth_png
from lightscan.cloud.fusion import depth_along_camera, fuse_pointmaps, grey_colors, pointmap_in_world
from lightscan.cloud.io import PointCloudData, read_ply, read_xyz, write_ply, write_xyz

__all__ = [
    "PointCloudData",
    "depth_along_camera",
    "depth_range",
    "depth_to_rgb",
    "fuse_pointmaps",
    "grey_colors",
    "pointmap_in_world",
    "read_ply",
    "read_xyz",
    "save_depth_figure",
    "save_depth_png",
    "write_ply",
    "write_xyz",
]
