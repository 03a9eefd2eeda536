"""Many scans: batch processing on Dask and a scan store that scales.

A :class:`BatchSpec` (TOML or YAML, :func:`load_spec`) names capture folders and virtual
scans and a pipeline (decode -> reconstruct -> clean -> measure); :func:`run_batch` runs
each item as one Dask task into a :class:`ScanStore` (one folder per scan, an index in
the results database) and records the measurements. Needs the ``batch`` extra
(``pip install lightscan[batch]``: Dask distributed and fsspec).
"""

from lightscan.batch.run import BatchResult, ItemResult, process_item, run_batch
from lightscan.batch.spec import (
    BatchSpec,
    CaptureItem,
    CleanStep,
    MeasureStep,
    Pipeline,
    VirtualItems,
    VirtualScan,
    load_spec,
    parse_spec,
)
from lightscan.batch.store import IndexEntry, RebuildReport, ScanStore, StoredItem

__all__ = [
    "BatchResult",
    "BatchSpec",
    "CaptureItem",
    "CleanStep",
    "IndexEntry",
    "ItemResult",
    "MeasureStep",
    "Pipeline",
    "RebuildReport",
    "ScanStore",
    "StoredItem",
    "VirtualItems",
    "VirtualScan",
    "load_spec",
    "parse_spec",
    "process_item",
    "run_batch",
]
