"""Scans on disk: image stacks and the scan folder (manifest, captures, maps, outputs).

The end-to-end workflows are in :mod:`lightscan.scan.workflow` (not imported here,
since they pull in every stage).
"""

from lightscan._core.images import natural_sort_key, read_image, read_image_stack, write_image_stack
from lightscan.scan.folder import MANIFEST_NAME, ScanFolder, ScanManifest, camera_entry

__all__ = [
    "MANIFEST_NAME",
    "ScanFolder",
    "ScanManifest",
    "camera_entry",
    "natural_sort_key",
    "read_image",
    "read_image_stack",
    "write_image_stack",
]
