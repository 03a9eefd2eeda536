"""Point clouds: file formats (PLY, XYZ), depth pictures, fusion of several cameras' point maps, cleaning."""

from lightscan.cloud.depth_image import depth_range, depth_to_rgb, save_depth_figure, save_depth_png
from lightscan.cloud.filters import CleanReport, clean_cloud, remove_statistical_outliers, voxel_downsample
from lightscan.cloud.fusion import depth_along_camera, fuse_pointmaps, grey_colors, pointmap_in_world
from lightscan.cloud.io import PointCloudData, read_ply, read_xyz, write_ply, write_xyz

__all__ = [
    "CleanReport",
    "PointCloudData",
    "clean_cloud",
    "depth_along_camera",
    "depth_range",
    "depth_to_rgb",
    "fuse_pointmaps",
    "grey_colors",
    "pointmap_in_world",
    "read_ply",
    "read_xyz",
    "remove_statistical_outliers",
    "save_depth_figure",
    "save_depth_png",
    "voxel_downsample",
    "write_ply",
    "write_xyz",
]
