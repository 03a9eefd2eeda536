"""Run a batch: every item one Dask task, each writing its scan into the store and recording its results.

:func:`run_batch` starts a local Dask cluster (worker *processes*, one thread each: the
numba kernels and the renderer hold the GIL), or joins an existing one by its scheduler
address, submits one task per item that the store does not hold complete yet, retries
failed tasks, and reports progress as tasks finish. Each task (:func:`process_item`)
runs the pipeline into a folder of the store's ``.partial``, seals it as ``scans/<key>``
and records its index row and measurement run in one transaction
(:class:`~lightscan.batch.store.ScanStore`).

Guarantees
----------
- Deterministic: an item's point maps are a pure function of the item (a virtual scan's
  seed, a capture folder's frames) and the pipeline, so any worker count, any order and
  a serial run give the same maps bit for bit.
- Resumable: a restart skips items whose scan is complete (``item.json`` there, every
  checksum matching), records the complete ones the index lacks, and redoes the rest
  (half-written scans are never in ``scans/``). An item never has two index rows or
  two runs.
- Bounded memory: each local worker gets ``memory_limit`` (Dask spills, pauses and
  finally restarts a worker above it; its task is then retried). On an existing cluster
  the cluster's own limits apply.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lightscan._core.errors import FileFormatError, InputError, LightscanError, MissingFileError
from lightscan.batch.spec import BatchSpec, CaptureItem, Item, MeasureStep, Pipeline, VirtualScan
from lightscan.batch.store import ScanStore

__all__ = ["BatchResult", "ItemResult", "ProgressCallback", "local_cluster", "process_item", "run_batch"]

#: ``progress(stage, done, total)``: called as items finish.
ProgressCallback = Callable[[str, int, int], None]

_STORES: dict[tuple[str, str | None], ScanStore] = {}


def _store(root: str, url: str | None) -> ScanStore:
    """One open store per process (a worker runs many tasks)."""
    key = (root, url)
    if key not in _STORES:
        _STORES[key] = ScanStore(root, url=url)
    return _STORES[key]


@dataclass(frozen=True)
class ItemResult:
    """The small summary a task returns (and the driver collects).

    ``status``: ``"done"`` (processed now), ``"skipped"`` (complete in the store already),
    ``"recorded"`` (complete in the store, now put into the index) or ``"failed"``
    (``error`` says why, after the retries).
    """

    key: str
    status: str
    n_points: int = 0
    valid_fraction: float = 0.0
    run_id: int | None = None
    values: dict[str, float] = field(default_factory=dict)
    error: str | None = None
    seconds: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        """JSON data."""
        return dict(self.__dict__)


@dataclass(frozen=True)
class BatchResult:
    """What a batch did: one :class:`ItemResult` per item of the spec, in spec order.

    ``workers`` is the number of Dask workers that ran it (1 for a serial run) and
    ``worker_memory_limit`` the smallest memory limit of those workers in bytes, as the
    cluster reports it (None for a serial run, or when no item needed running).
    """

    store: Path
    items: tuple[ItemResult, ...]
    elapsed_s: float
    workers: int
    worker_memory_limit: int | None = None

    def count(self, status: str) -> int:
        """How many items ended with ``status``."""
        return sum(1 for r in self.items if r.status == status)

    @property
    def failed(self) -> tuple[ItemResult, ...]:
        """The items that failed after their retries."""
        return tuple(r for r in self.items if r.status == "failed")

    def to_dict(self) -> dict[str, Any]:
        """JSON data."""
        return {"store": str(self.store), "elapsed_s": self.elapsed_s, "workers": self.workers,
                "worker_memory_limit": self.worker_memory_limit, "items": [r.to_dict() for r in self.items]}  # fmt: skip


# --------------------------------------------------------------------------- one item


def _read_bytes(url: str) -> bytes:
    import fsspec

    try:
        with fsspec.open(url, "rb") as f:
            return bytes(f.read())
    except FileNotFoundError:
        raise MissingFileError(f"captures: {url!r} does not exist") from None


def _decode_png(data: bytes, name: str) -> np.ndarray:
    import cv2

    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise FileFormatError(f"captures: {name!r} is not a readable image")
    if img.ndim == 3:
        img = cv2.cvtColor(img[..., :3], cv2.COLOR_BGR2RGB)
    return img


def _read_stack(fs: Any, folder: str, pattern: str) -> np.ndarray:
    from lightscan._core.images import natural_sort_key

    names = sorted(fs.glob(f"{folder.rstrip('/')}/{pattern}"), key=natural_sort_key)
    if not names:
        raise MissingFileError(f"captures: no {pattern} frames in {folder!r}")
    frames = [_decode_png(fs.cat_file(n), n) for n in names]
    shapes = {f.shape for f in frames}
    if len(shapes) != 1:
        raise FileFormatError(f"captures: frames of different sizes in {folder!r}: {sorted(shapes)}")
    return np.stack(frames)


def _load_calibration(url: str) -> Any:
    import tempfile

    from lightscan.calibrate.rig_file import load_rig_calibration

    if "://" not in url or url.startswith("file://"):
        return load_rig_calibration(url.removeprefix("file://"))
    suffix = Path(url).suffix or ".json"
    with tempfile.TemporaryDirectory() as tmp:
        local = Path(tmp) / f"rig{suffix}"
        local.write_bytes(_read_bytes(url))
        return load_rig_calibration(local)


def _reconstruct_captures(item: CaptureItem, out: Path) -> Any:
    """A capture folder (scan folder or frames) read through fsspec -> a scan folder at ``out``."""
    import fsspec

    from lightscan.patterns.registry import codec_from_dict, codec_from_name
    from lightscan.scan.folder import ScanFolder
    from lightscan.scan.workflow import reconstruct_stacks

    fs, root = fsspec.core.url_to_fs(item.path)
    if not fs.isdir(root):
        raise MissingFileError(f"captures: {item.path!r} is not a folder")
    manifest_path = f"{root.rstrip('/')}/manifest.json"
    protocol = fs.protocol if isinstance(fs.protocol, str) else fs.protocol[0]
    as_url = (lambda p: p) if protocol in ("file", "local") else (lambda p: f"{protocol}://{p}")
    if fs.isfile(manifest_path):
        try:
            manifest = json.loads(fs.cat_file(manifest_path))
        except ValueError as exc:
            raise FileFormatError(f"captures: {manifest_path!r} is not valid JSON: {exc}") from None
        cameras = manifest.get("cameras") or []
        if not cameras:
            raise FileFormatError(f"captures: the manifest of {item.path!r} lists no cameras")
        stacks = [_read_stack(fs, f"{root.rstrip('/')}/{c['captures']}", "frame_*.png") for c in cameras]
        codec_data = item.codec if item.codec is not None else manifest.get("codec")
        calibration = item.calibration or as_url(f"{root.rstrip('/')}/rig.json")
    else:
        if item.calibration is None or item.codec is None:
            raise InputError(
                f"captures: {item.path!r} is a folder of frames (no manifest.json): give calibration and codec"
            )
        stacks = [_read_stack(fs, root, "*.png")]
        codec_data, calibration = item.codec, item.calibration
    calib = _load_calibration(calibration)
    params = dict(codec_data or {})
    if "projector_size" in params:
        codec = codec_from_dict(params)
    else:
        codec = codec_from_name(params.pop("name"), calib.model.projector.size, **params)
    if codec.n_frames != stacks[0].shape[0]:
        raise InputError(
            f"captures: codec {codec.name!r} needs {codec.n_frames} frames, {item.path!r} has {stacks[0].shape[0]}"
        )
    folder = ScanFolder.stage(out, overwrite=True)  # put in place when complete
    with folder:
        return reconstruct_stacks(
            stacks, calib, codec, folder, rig_source=calibration, notes=f"batch, from {item.path}"
        )


def _clean(out: Path, pipeline: Pipeline) -> dict[str, Any]:
    """The clean step: outlier mask over camera 0's point map (``clean.npz``) and ``cloud_clean.ply``."""
    from lightscan.cloud.filters import remove_statistical_outliers, voxel_downsample
    from lightscan.cloud.io import PointCloudData, write_ply
    from lightscan.scan.folder import ScanFolder

    assert pipeline.clean is not None
    folder = ScanFolder(out, overwrite=True)
    pm = folder.read_maps("cam0/pointmap")
    valid = pm["valid"]
    cloud = PointCloudData(pm["points_mm"][valid], comments=("units mm", "frame world"), frame="world")
    kept, mask = remove_statistical_outliers(
        cloud, neighbors=pipeline.clean.neighbors, std_ratio=pipeline.clean.std_ratio
    )
    keep = np.zeros_like(valid)
    keep[valid] = mask
    folder.write_maps("clean", keep=keep)
    out_cloud = kept if pipeline.clean.voxel_mm is None else voxel_downsample(kept, pipeline.clean.voxel_mm)
    write_ply(folder.path_of("cloud_clean.ply"), out_cloud.points_mm, comments=out_cloud.comments)
    return {"n_input": int(valid.sum()), "n_kept": int(keep.sum()), "n_cloud_clean": out_cloud.count}


def _measure(out: Path, step: MeasureStep, key: str, scan_id: str) -> Any:
    """The measure step: the inspection on camera 0's (cleaned) points -> a MeasurementRun."""
    from lightscan.measure.inspect import flatness, step_height
    from lightscan.measure.roi import ScanPoints, load_scan_points, roi_from_string
    from lightscan.measure.store import MeasurementRun
    from lightscan.scan.folder import ScanFolder

    folder = ScanFolder.open(out)
    scan = load_scan_points(out)
    if (out / "clean.npz").is_file():
        keep = folder.read_maps("clean")["keep"]
        scan = ScanPoints(scan.points_mm, scan.valid & keep, scan.sigma_mm, scan.frame, scan.source, scan.viewpoint_mm)
    if step.inspection == "flatness":
        roi = None if step.roi is None else roi_from_string(step.roi)
        result: Any = flatness(scan.points(roi), exclude_fraction=step.exclude_fraction)
    else:
        assert step.base_roi is not None and step.top_roi is not None
        result = step_height(scan.points(roi_from_string(step.base_roi)), scan.points(roi_from_string(step.top_roi)))
    manifest = folder.read_manifest()
    return MeasurementRun(
        inspection=step.inspection,
        scan=scan_id,
        rig=manifest.rig_source,
        calibration="rig.json",
        codec=str(manifest.codec.get("name")) if manifest.codec.get("name") else None,
        records=tuple(result.records(lower_limit=step.lower_limit, upper_limit=step.upper_limit)),
        extra={"batch_key": key},
    )


def _run_pipeline(item: Item, pipeline: Pipeline, out: Path, key: str, scan_id: str) -> tuple[dict[str, Any], Any]:
    from lightscan.scan.workflow import scan_virtual

    if isinstance(item, VirtualScan):
        summary = scan_virtual(
            out, scene=item.scene, codec=item.codec, codec_params=item.codec_params, rng=item.seed,  # type: ignore[arg-type]
            rig_scale=item.rig_scale, n_cameras=1, overwrite=True,
        )  # fmt: skip
    else:
        summary = _reconstruct_captures(item, out)
    figures: dict[str, Any] = {"n_points": int(summary.n_points), "valid_fraction": float(summary.valid_fraction)}
    if pipeline.clean is not None:
        figures["clean"] = _clean(out, pipeline)
    run = None
    if pipeline.measure is not None:
        run = _measure(out, pipeline.measure, key, scan_id)
        figures["values"] = {r.quantity: r.value for r in run.records}
    return figures, run


def _item_from_dict(data: Mapping[str, Any]) -> Item:
    if data.get("kind") == "virtual":
        return VirtualScan.from_dict(data)
    if data.get("kind") == "captures":
        return CaptureItem.from_dict(data)
    raise InputError(f"item: expected kind 'virtual' or 'captures', got {data.get('kind')!r}")


def _result(key: str, status: str, entry: Any, stored: Any, t0: float) -> ItemResult:
    values = dict(stored.summary.get("values", {})) if stored is not None else {}
    return ItemResult(key, status, int(entry.n_points), float(entry.valid_fraction), entry.run_id, values,
                      seconds=time.perf_counter() - t0)  # fmt: skip


def process_item(
    item: Mapping[str, Any], pipeline: Mapping[str, Any], key: str, store_root: str, results_url: str | None = None
) -> ItemResult:
    """Run the pipeline on one item into the store (the body of one Dask task); return its summary.

    Parameters
    ----------
    item, pipeline : dict
        :meth:`VirtualScan.to_dict` / :meth:`CaptureItem.to_dict` and :meth:`Pipeline.to_dict`
        (plain data: cheap to send to a worker).
    key : str
        The item's key (:meth:`BatchSpec.item_key`).
    store_root, results_url
        The :class:`~lightscan.batch.store.ScanStore`.

    Returns
    -------
    ItemResult
        ``"done"``, or ``"skipped"`` / ``"recorded"`` when the store held the scan already.

    Raises
    ------
    LightscanError
        Whatever the pipeline raises for this item (the driver retries, then reports it).
    """
    t0 = time.perf_counter()
    store = _store(store_root, results_url)
    the_item, the_pipeline = _item_from_dict(item), Pipeline.from_dict(pipeline)
    stored = store.verify(key)
    if stored is not None:
        had = store.entry(key) is not None
        return _result(key, "skipped" if had else "recorded", store.record(key), stored, t0)
    partial = store.new_partial(key)
    try:
        figures, run = _run_pipeline(the_item, the_pipeline, partial, key, str(store.scan_path(key)))
    except BaseException:
        shutil.rmtree(partial, ignore_errors=True)
        raise
    stored = store.publish(partial, key, item=the_item.to_dict(), pipeline=the_pipeline.to_dict(), summary=figures,
                           run=run)  # fmt: skip
    return _result(key, "done", store.record(key), stored, t0)


# --------------------------------------------------------------------------- the driver


def _no_progress(stage: str, done: int, total: int) -> None:
    return None


def _failed(key: str, exc: BaseException) -> ItemResult:
    return ItemResult(key, "failed", error=f"{type(exc).__name__}: {exc}".splitlines()[0])


def run_batch(
    spec: BatchSpec,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    retries: int | None = None,
    serial: bool = False,
    progress: ProgressCallback | None = None,
) -> BatchResult:
    """Process every item of ``spec`` into its store, on Dask (or serially in this process).

    Parameters
    ----------
    spec : BatchSpec
    scheduler : str, optional
        Address of a running Dask scheduler (``"tcp://host:8786"``); its workers must have
        lightscan installed and see the store's folder at the same path. Default: a local
        cluster of ``workers`` processes with ``spec.memory_limit`` each.
    workers : int, optional
        Local cluster size (default ``spec.workers``, else the CPU count). Not with ``scheduler``.
    retries : int, optional
        Times a failed item is tried again (default ``spec.retries``).
    serial : bool
        Run the items one after the other in this process, without Dask (the reference run).
    progress : callable, optional
        ``progress("scans", done, total)`` as items finish (skipped ones first).

    Returns
    -------
    BatchResult
        One :class:`ItemResult` per item, in spec order; failures are in it (status
        ``"failed"``), not raised.

    Raises
    ------
    InputError
        ``workers`` with ``scheduler`` or ``serial``, or a bad value.
    StoreError, FileFormatError
        The store or its index cannot be opened.

    Examples
    --------
    >>> import tempfile
    >>> from lightscan.batch import BatchSpec, VirtualItems
    >>> spec = BatchSpec(store=tempfile.mkdtemp() + "/store", virtual=(VirtualItems(rig_scale=0.125, count=2),))
    >>> [r.status for r in run_batch(spec, serial=True).items]
    ['done', 'done']
    >>> [r.status for r in run_batch(spec, serial=True).items]
    ['skipped', 'skipped']
    """
    if not isinstance(spec, BatchSpec):
        raise InputError(f"spec: expected a BatchSpec, got {type(spec).__name__}")
    if workers is not None and (scheduler is not None or serial):
        raise InputError("workers: a local cluster size; not with scheduler or serial")
    if scheduler is not None and serial:
        raise InputError("scheduler: not with serial")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise InputError(f"workers: expected an integer >= 1, got {workers!r}")
    n_retries = spec.retries if retries is None else retries
    if isinstance(n_retries, bool) or not isinstance(n_retries, int) or n_retries < 0:
        raise InputError(f"retries: expected an integer >= 0, got {n_retries!r}")
    report = progress or _no_progress
    t0 = time.perf_counter()
    store = ScanStore(spec.store, url=spec.results_url)
    root = str(store.root)
    store.clear_partial()
    items = spec.items()
    keys = [spec.item_key(i) for i in items]
    results: dict[str, ItemResult] = {}
    todo = []
    for item, key in zip(items, keys, strict=True):
        stored = store.verify(key)
        if stored is None:
            todo.append((item, key))
            continue
        had = store.entry(key) is not None
        results[key] = _result(key, "skipped" if had else "recorded", store.record(key), stored, t0)
    total = len(items)
    report("scans", len(results), total)
    pipeline = spec.pipeline.to_dict()
    n_workers, memory = 1, None
    if serial:
        for item, key in todo:
            try:
                results[key] = _with_retries(item, pipeline, key, root, spec.results_url, n_retries)
            except LightscanError as exc:
                results[key] = _failed(key, exc)
            report("scans", len(results), total)
        cached = _STORES.pop((root, spec.results_url), None)
        if cached is not None:
            cached.close()
    elif todo:
        n_workers, memory = _run_dask(todo, pipeline, root, spec, scheduler, workers, n_retries, results, report, total)
    store.close()
    return BatchResult(store.root, tuple(results[k] for k in keys), time.perf_counter() - t0, n_workers, memory)


def _with_retries(item: Item, pipeline: dict[str, Any], key: str, root: str, url: str | None, n: int) -> ItemResult:
    for attempt in range(n + 1):
        try:
            return process_item(item.to_dict(), pipeline, key, root, url)
        except LightscanError:
            if attempt == n:
                raise
    raise AssertionError("unreachable")


def local_cluster(n_workers: int, *, memory_limit: str | int = "auto") -> Any:
    """The local Dask cluster a batch runs on: ``n_workers`` processes of one thread, ``memory_limit`` each.

    Each worker's compiled kernels get an equal share of the CPUs
    (``NUMBA_NUM_THREADS = max(1, CPUs // n_workers)``), so the workers do not fight over
    the cores; the results do not depend on it (every kernel computes each pixel on its own).

    Returns
    -------
    distributed.LocalCluster
        Close it when done (it is a context manager).

    Raises
    ------
    InputError
        ``n_workers`` not an integer >= 1.
    """
    from distributed import LocalCluster

    if isinstance(n_workers, bool) or not isinstance(n_workers, int) or n_workers < 1:
        raise InputError(f"n_workers: expected an integer >= 1, got {n_workers!r}")
    threads = max(1, (os.cpu_count() or 1) // n_workers)
    return LocalCluster(
        n_workers=n_workers,
        threads_per_worker=1,
        processes=True,
        memory_limit=memory_limit,
        dashboard_address=None,
        silence_logs=40,
        env={"NUMBA_NUM_THREADS": str(threads)},
    )


def _run_dask(
    todo: list[tuple[Item, str]],
    pipeline: dict[str, Any],
    root: str,
    spec: BatchSpec,
    scheduler: str | None,
    workers: int | None,
    retries: int,
    results: dict[str, ItemResult],
    report: ProgressCallback,
    total: int,
) -> tuple[int, int | None]:
    """Submit the items to a Dask cluster and collect them as they finish; return the worker count and memory limit."""
    from distributed import Client, as_completed

    cluster = None
    if scheduler is None:
        cluster = local_cluster(workers or spec.workers or os.cpu_count() or 1, memory_limit=spec.memory_limit)
        client = Client(cluster)
    else:
        client = Client(scheduler)
    try:
        info = client.scheduler_info().get("workers", {})
        n_workers = len(info) or 1
        limits = [int(w["memory_limit"]) for w in info.values() if w.get("memory_limit")]
        memory = min(limits) if limits else None
        futures = {
            client.submit(process_item, item.to_dict(), pipeline, key, root, spec.results_url,
                          key=f"lightscan-batch-{key}", retries=retries, pure=False): key
            for item, key in todo
        }  # fmt: skip
        for fut in as_completed(futures):
            key = futures[fut]
            try:
                results[key] = fut.result()
            except Exception as exc:  # a task's error after its retries, or a worker lost for good
                results[key] = _failed(key, exc)
            report("scans", len(results), total)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    return n_workers, memory
