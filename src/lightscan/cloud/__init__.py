"""Point clouds and meshes: file formats (PLY, XYZ, E57, OBJ, STL), depth pictures, fusion, cleaning, meshing, pictures."""

from lightscan.cloud.depth_image import depth_range, depth_to_rgb, save_depth_figure, save_depth_png
from lightscan.cloud.filters import CleanReport, clean_cloud, remove_statistical_outliers, voxel_downsample
from lightscan.cloud.fusion import depth_along_camera, fuse_pointmaps, grey_colors, pointmap_in_world
from lightscan.cloud.io import (
    MeshData,
    PointCloudData,
    read_cloud,
    read_e57,
    read_mesh,
    read_ply,
    read_xyz,
    write_cloud,
    write_e57,
    write_mesh,
    write_ply,
    write_xyz,
)
from lightscan.cloud.mesh import MeshReport, MeshSettings, mesh_cloud, mesh_report
from lightscan.cloud.render import render_cloud, render_mesh, save_png

__all__ = [
    "CleanReport",
    "MeshData",
    "MeshReport",
    "MeshSettings",
    "PointCloudData",
    "clean_cloud",
    "depth_along_camera",
    "depth_range",
    "depth_to_rgb",
    "fuse_pointmaps",
    "grey_colors",
    "mesh_cloud",
    "mesh_report",
    "pointmap_in_world",
    "read_cloud",
    "read_e57",
    "read_mesh",
    "read_ply",
    "read_xyz",
    "remove_statistical_outliers",
    "render_cloud",
    "render_mesh",
    "save_depth_figure",
    "save_depth_png",
    "save_png",
    "voxel_downsample",
    "write_cloud",
    "write_e57",
    "write_mesh",
    "write_ply",
    "write_xyz",
]
