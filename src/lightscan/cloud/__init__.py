"""Point clouds: file formats (PLY, XYZ) and depth pictures."""

from lightscan.cloud.depth_image import depth_range, depth_to_rgb, save_depth_figure, save_depth_png
from lightscan.cloud.io import PointCloudData, read_ply, read_xyz, write_ply, write_xyz

__all__ = [
    "PointCloudData",
    "depth_range",
    "depth_to_rgb",
    "read_ply",
    "read_xyz",
    "save_depth_figure",
    "save_depth_png",
    "write_ply",
    "write_xyz",
]
