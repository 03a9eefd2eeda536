"""The batch spec: which scans to process, through which pipeline, into which store.

A spec is a TOML (or YAML, with PyYAML installed) file::

    version = 1

    [output]
    store = "line3-store"             # the scan store (a folder; relative to the spec file)
    # results_url = "postgresql://user@host/results"   # index and results in this database

    [run]
    retries = 2                       # times a failed item is tried again
    memory_limit = "2GiB"             # per worker of the local cluster ("auto", bytes, "500MB" ...)
    workers = 2                       # local cluster size (default: the CPU count)

    [[virtual]]                       # virtual scans: count N gives the seeds seed .. seed + N - 1
    scene = "plane"
    codec = "gray"
    codec_params = {}
    rig_scale = 0.25
    seed = 0
    count = 20

    [[captures]]                      # capture folders, read where they lie (a path or an fsspec URL)
    path = "/mnt/line3/part-0001"     # a scan folder (manifest.json, rig.json, cam<i>/captures) ...
    [[captures]]
    path = "memory://line3/part-0002" # ... or a folder of frames with a calibration and a codec
    calibration = "/mnt/line3/rig.json"
    codec = {name = "gray"}

    [pipeline]
    steps = ["decode", "reconstruct", "clean", "measure"]
    clean = {std_ratio = 3.0, neighbors = 20}
    measure = {inspection = "flatness", roi = "pixels:10,10,70,50"}

Every part is a frozen dataclass validated on construction, with ``to_dict`` /
``from_dict``; :func:`load_spec` reads a file, :func:`parse_spec` a string.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from lightscan._core.errors import FileFormatError, InputError, MissingFileError

__all__ = [
    "CLEAN_STEP",
    "INSPECTIONS",
    "PIPELINE_STEPS",
    "SPEC_VERSION",
    "BatchSpec",
    "CaptureItem",
    "CleanStep",
    "Item",
    "MeasureStep",
    "Pipeline",
    "VirtualItems",
    "VirtualScan",
    "load_spec",
    "parse_spec",
]

#: Version of the spec format.
SPEC_VERSION = 1
#: The pipeline's steps, in their order; ``decode`` and ``reconstruct`` are always run.
PIPELINE_STEPS = ("decode", "reconstruct", "clean", "measure")
#: The cleaning step's name (its settings are :class:`CleanStep`).
CLEAN_STEP = "clean"
#: Inspections the measure step runs: name -> the ROIs it takes.
INSPECTIONS: dict[str, tuple[str, ...]] = {"flatness": ("roi",), "step_height": ("base_roi", "top_roi")}
_SCENES = ("plane", "sphere", "steps", "dumbbell", "textured", "pcb", "step_gauge")
_KEY_SAFE = re.compile(r"[^A-Za-z0-9_\-]+")
#: Most scans one ``[[virtual]]`` table may ask for.
MAX_COUNT = 100_000


def _int(value: Any, name: str, *, lo: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < lo:
        raise InputError(f"{name}: expected an integer >= {lo}, got {value!r}")
    return int(value)


def _number(value: Any, name: str, *, optional: bool = False, positive: bool = False) -> float | None:
    if value is None and optional:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise InputError(f"{name}: expected a finite number, got {value!r}")
    if positive and not value > 0:
        raise InputError(f"{name}: expected a number > 0, got {value!r}")
    return float(value)


def _text(value: Any, name: str, *, optional: bool = False) -> str | None:
    if value is None and optional:
        return None
    if not isinstance(value, str) or not value.strip():
        raise InputError(f"{name}: expected a non-empty str, got {value!r}")
    return value


def _json(value: Any, name: str) -> dict[str, Any]:
    if not isinstance(value, Mapping):
        raise InputError(f"{name}: expected a table of parameters, got {type(value).__name__}")
    try:
        return dict(json.loads(json.dumps(dict(value), allow_nan=False)))
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name}: expected plain data (numbers, str, bool, lists, tables): {exc}") from None


def _only(data: Any, where: str, allowed: Sequence[str], required: Sequence[str] = ()) -> dict[str, Any]:
    if not isinstance(data, Mapping):
        raise InputError(f"{where}: expected a table, got {type(data).__name__}")
    unknown = sorted(set(data) - set(allowed))
    if unknown:
        raise InputError(f"{where}: unknown keys {unknown}; expected some of {sorted(allowed)}")
    missing = [k for k in required if k not in data]
    if missing:
        raise InputError(f"{where}: missing keys {missing}")
    return dict(data)


def _digest(data: Mapping[str, Any]) -> str:
    return hashlib.sha256(json.dumps(data, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


# --------------------------------------------------------------------------- items


@dataclass(frozen=True)
class VirtualScan:
    """One virtual scan: a scene on the default virtual rig, scanned with a codec.

    ==============  ======  ================================================================
    field           unit    meaning
    ==============  ======  ================================================================
    scene           --      scene of the virtual rig (``"plane"``, ``"sphere"``, ``"steps"`` ...)
    codec           --      registered codec name (``"gray"``, ``"phase"`` ...)
    codec_params    --      the codec's parameters besides the projector size
    rig_scale       --      resolution scale of the default rig (0.25: 320 x 256 px)
    seed            --      seed of the camera noise (the scan is a pure function of it)
    ==============  ======  ================================================================

    Raises
    ------
    InputError
        A field outside its domain.
    """

    scene: str = "plane"
    codec: str = "gray"
    codec_params: dict[str, Any] = field(default_factory=dict)
    rig_scale: float = 0.25
    seed: int = 0

    def __post_init__(self) -> None:
        if self.scene not in _SCENES:
            raise InputError(f"scene: expected one of {list(_SCENES)}, got {self.scene!r}")
        _text(self.codec, "codec")
        object.__setattr__(self, "codec_params", _json(self.codec_params, "codec_params"))
        object.__setattr__(self, "rig_scale", _number(self.rig_scale, "rig_scale", positive=True))
        object.__setattr__(self, "seed", _int(self.seed, "seed", lo=0))

    @property
    def kind(self) -> Literal["virtual"]:
        """``"virtual"``."""
        return "virtual"

    def to_dict(self) -> dict[str, Any]:
        """JSON data, with ``kind``."""
        return {"kind": "virtual", "scene": self.scene, "codec": self.codec, "codec_params": self.codec_params,
                "rig_scale": self.rig_scale, "seed": self.seed}  # fmt: skip

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> VirtualScan:
        """Inverse of :meth:`to_dict` (``kind`` optional)."""
        d = _only(data, "virtual scan", ("kind", "scene", "codec", "codec_params", "rig_scale", "seed"))
        d.pop("kind", None)
        return cls(**d)

    def label(self) -> str:
        """A readable name: ``plane-gray-seed0003``."""
        return f"{self.scene}-{self.codec}-seed{self.seed:04d}"


@dataclass(frozen=True)
class CaptureItem:
    """One capture folder, read where it lies.

    ``path`` is a local path or an fsspec URL (``file://``, ``memory://``, ``s3://`` with
    its fsspec backend installed ...). It is either a lightscan scan folder
    (``manifest.json``, ``rig.json``, ``cam<i>/captures/frame_*.png``) or a folder of
    frames ``*.png`` of one camera in pattern order, which then needs ``calibration``
    (a rig file, path or URL) and ``codec`` (``{"name": ..., **params}``). A scan folder
    takes ``calibration`` and ``codec`` as overrides of its own.

    Raises
    ------
    InputError
        A field outside its domain.
    """

    path: str
    calibration: str | None = None
    codec: dict[str, Any] | None = None

    def __post_init__(self) -> None:
        _text(self.path, "path")
        _text(self.calibration, "calibration", optional=True)
        if self.codec is not None:
            codec = _json(self.codec, "codec")
            if not isinstance(codec.get("name"), str):
                raise InputError(f"codec: expected a table with a 'name' (e.g. {{name = 'gray'}}), got {codec!r}")
            object.__setattr__(self, "codec", codec)

    @property
    def kind(self) -> Literal["captures"]:
        """``"captures"``."""
        return "captures"

    def to_dict(self) -> dict[str, Any]:
        """JSON data, with ``kind``."""
        return {"kind": "captures", "path": self.path, "calibration": self.calibration, "codec": self.codec}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> CaptureItem:
        """Inverse of :meth:`to_dict` (``kind`` optional)."""
        d = _only(data, "captures", ("kind", "path", "calibration", "codec"), ("path",))
        d.pop("kind", None)
        return cls(**d)

    def label(self) -> str:
        """The folder's last name, made safe for a folder name."""
        name = self.path.rstrip("/").rsplit("/", 1)[-1] or "captures"
        return _KEY_SAFE.sub("_", name)[:60] or "captures"


#: One unit of work of a batch (one Dask task, one scan in the store).
Item = VirtualScan | CaptureItem


@dataclass(frozen=True)
class VirtualItems:
    """``count`` virtual scans of one kind, with the seeds ``seed``, ``seed + 1`` ... (spec table ``[[virtual]]``)."""

    scene: str = "plane"
    codec: str = "gray"
    codec_params: dict[str, Any] = field(default_factory=dict)
    rig_scale: float = 0.25
    seed: int = 0
    count: int = 1

    def __post_init__(self) -> None:
        object.__setattr__(self, "count", _int(self.count, "count", lo=1))
        if self.count > MAX_COUNT:
            raise InputError(f"count: expected at most {MAX_COUNT} scans per [[virtual]] table, got {self.count}")
        self.expand()  # validates every other field

    def expand(self) -> tuple[VirtualScan, ...]:
        """The ``count`` scans."""
        return tuple(
            VirtualScan(self.scene, self.codec, self.codec_params, self.rig_scale, self.seed + i)
            for i in range(self.count)
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON data."""
        return {"scene": self.scene, "codec": self.codec, "codec_params": self.codec_params,
                "rig_scale": self.rig_scale, "seed": self.seed, "count": self.count}  # fmt: skip

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> VirtualItems:
        """Inverse of :meth:`to_dict`."""
        return cls(**_only(data, "[[virtual]]", ("scene", "codec", "codec_params", "rig_scale", "seed", "count")))


# --------------------------------------------------------------------------- pipeline


@dataclass(frozen=True)
class CleanStep:
    """The clean step: statistical outlier removal on camera 0's points (then an optional voxel grid for the cloud).

    ``std_ratio`` and ``neighbors`` as in :func:`lightscan.cloud.filters.remove_statistical_outliers`;
    the points kept are a mask over the point map (``clean.npz``: ``keep``), so the
    measure step sees the cleaned points at their pixels. ``voxel_mm`` (mm) down-samples
    the cleaned cloud written as ``cloud_clean.ply``.
    """

    std_ratio: float = 3.0
    neighbors: int = 20
    voxel_mm: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "std_ratio", _number(self.std_ratio, "clean.std_ratio", positive=True))
        object.__setattr__(self, "neighbors", _int(self.neighbors, "clean.neighbors", lo=1))
        object.__setattr__(self, "voxel_mm", _number(self.voxel_mm, "clean.voxel_mm", optional=True, positive=True))

    def to_dict(self) -> dict[str, Any]:
        """JSON data."""
        return {"std_ratio": self.std_ratio, "neighbors": self.neighbors, "voxel_mm": self.voxel_mm}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> CleanStep:
        """Inverse of :meth:`to_dict`."""
        return cls(**_only(data, "pipeline.clean", ("std_ratio", "neighbors", "voxel_mm")))


@dataclass(frozen=True)
class MeasureStep:
    """The measure step: one inspection of :mod:`lightscan.measure.inspect` on camera 0's points.

    ==============  =====================================================================
    inspection      ROIs (strings of :func:`lightscan.measure.roi.roi_from_string`)
    ==============  =====================================================================
    ``flatness``    ``roi`` (optional: all points); ``exclude_fraction`` (0 .. 0.5)
    ``step_height`` ``base_roi`` and ``top_roi`` (both required)
    ==============  =====================================================================

    ``lower_limit`` / ``upper_limit`` (the value's unit, mm) judge the value.

    Raises
    ------
    InputError
        An unknown inspection, a missing ROI, an ROI the inspection does not take.
    """

    inspection: str = "flatness"
    roi: str | None = None
    base_roi: str | None = None
    top_roi: str | None = None
    exclude_fraction: float = 0.0
    lower_limit: float | None = None
    upper_limit: float | None = None

    def __post_init__(self) -> None:
        if self.inspection not in INSPECTIONS:
            raise InputError(f"measure.inspection: expected one of {list(INSPECTIONS)}, got {self.inspection!r}")
        takes = INSPECTIONS[self.inspection]
        for name in ("roi", "base_roi", "top_roi"):
            value = getattr(self, name)
            _text(value, f"measure.{name}", optional=True)
            if value is not None and name not in takes:
                raise InputError(f"measure.{name}: {self.inspection!r} takes {list(takes)}, got {name} = {value!r}")
        if self.inspection == "step_height" and (self.base_roi is None or self.top_roi is None):
            raise InputError("measure: step_height needs base_roi and top_roi")
        frac = _number(self.exclude_fraction, "measure.exclude_fraction")
        if frac is None or not 0 <= frac < 0.5:
            raise InputError(f"measure.exclude_fraction: expected 0 <= value < 0.5, got {self.exclude_fraction!r}")
        object.__setattr__(self, "exclude_fraction", frac)
        lo = _number(self.lower_limit, "measure.lower_limit", optional=True)
        hi = _number(self.upper_limit, "measure.upper_limit", optional=True)
        if lo is not None and hi is not None and lo > hi:
            raise InputError(f"measure.lower_limit, upper_limit: expected lower <= upper, got {lo} > {hi}")
        object.__setattr__(self, "lower_limit", lo)
        object.__setattr__(self, "upper_limit", hi)

    def to_dict(self) -> dict[str, Any]:
        """JSON data."""
        return {"inspection": self.inspection, "roi": self.roi, "base_roi": self.base_roi, "top_roi": self.top_roi,
                "exclude_fraction": self.exclude_fraction, "lower_limit": self.lower_limit,
                "upper_limit": self.upper_limit}  # fmt: skip

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> MeasureStep:
        """Inverse of :meth:`to_dict`."""
        keys = ("inspection", "roi", "base_roi", "top_roi", "exclude_fraction", "lower_limit", "upper_limit")
        return cls(**_only(data, "pipeline.measure", keys))


@dataclass(frozen=True)
class Pipeline:
    """The steps every item goes through: ``decode -> reconstruct [-> clean] [-> measure]``.

    ``steps`` is a sub-sequence of :data:`PIPELINE_STEPS` in that order, with
    ``decode`` and ``reconstruct`` (the store keeps point maps). ``clean`` and ``measure``
    hold the settings of those steps (defaults when the step is listed without them).

    Raises
    ------
    InputError
        Steps out of order, unknown, repeated or missing ``decode`` / ``reconstruct``;
        settings for a step that is not listed.
    """

    steps: tuple[str, ...] = ("decode", "reconstruct")
    clean: CleanStep | None = None
    measure: MeasureStep | None = None

    def __post_init__(self) -> None:
        if isinstance(self.steps, str) or not isinstance(self.steps, Sequence):
            raise InputError(f"pipeline.steps: expected a list such as {list(PIPELINE_STEPS)}, got {self.steps!r}")
        steps = tuple(self.steps)
        unknown = [s for s in steps if s not in PIPELINE_STEPS]
        order = [PIPELINE_STEPS.index(s) for s in steps if s in PIPELINE_STEPS]
        if unknown or order != sorted(set(order)) or not {"decode", "reconstruct"} <= set(steps):
            raise InputError(
                f"pipeline.steps: expected {list(PIPELINE_STEPS[:2])} followed by any of "
                f"{list(PIPELINE_STEPS[2:])} in this order, got {list(steps)}"
            )
        object.__setattr__(self, "steps", steps)
        for name, cls in (("clean", CleanStep), ("measure", MeasureStep)):
            value = getattr(self, name)
            if value is not None and not isinstance(value, cls):
                raise InputError(f"pipeline.{name}: expected a {cls.__name__}, got {type(value).__name__}")
            if value is not None and name not in steps:
                raise InputError(f"pipeline.{name}: settings given but {name!r} is not in pipeline.steps {list(steps)}")
            if value is None and name in steps:
                object.__setattr__(self, name, cls())

    def to_dict(self) -> dict[str, Any]:
        """JSON data."""
        return {
            "steps": list(self.steps),
            "clean": None if self.clean is None else self.clean.to_dict(),
            "measure": None if self.measure is None else self.measure.to_dict(),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Pipeline:
        """Inverse of :meth:`to_dict`."""
        d = _only(data, "pipeline", ("steps", "clean", "measure"))
        clean = d.get("clean")
        measure = d.get("measure")
        return cls(
            steps=tuple(d.get("steps", ("decode", "reconstruct"))),
            clean=None if clean is None else CleanStep.from_dict(clean),
            measure=None if measure is None else MeasureStep.from_dict(measure),
        )


# --------------------------------------------------------------------------- spec


@dataclass(frozen=True)
class BatchSpec:
    """A whole batch: the items, the pipeline, the store and how to run.

    ==============  ======  ================================================================
    field           unit    meaning
    ==============  ======  ================================================================
    store           --      folder of the scan store (:class:`~lightscan.batch.store.ScanStore`)
    virtual         --      :class:`VirtualItems` groups (expanded by seed)
    captures        --      :class:`CaptureItem` folders
    pipeline        --      :class:`Pipeline`
    results_url     --      SQLAlchemy URL of the results database holding the index and the
                            results; None: the store's own SQLite file
    retries         --      times a failed item is tried again (>= 0)
    memory_limit    bytes   per worker of a local cluster: ``"auto"``, an int or ``"2GiB"``
    workers         --      local cluster size; None: the CPU count
    ==============  ======  ================================================================

    Raises
    ------
    InputError
        No items, two items that are the same scan, or a field outside its domain.
    """

    store: str
    virtual: tuple[VirtualItems, ...] = ()
    captures: tuple[CaptureItem, ...] = ()
    pipeline: Pipeline = field(default_factory=Pipeline)
    results_url: str | None = None
    retries: int = 1
    memory_limit: str | int = "auto"
    workers: int | None = None

    def __post_init__(self) -> None:
        _text(self.store, "output.store")
        _text(self.results_url, "output.results_url", optional=True)
        for name, cls in (("virtual", VirtualItems), ("captures", CaptureItem)):
            value = getattr(self, name)
            if isinstance(value, (str, Mapping)) or not isinstance(value, Sequence):
                raise InputError(f"{name}: expected a list of {cls.__name__}, got {type(value).__name__}")
            value = tuple(value)
            if not all(isinstance(v, cls) for v in value):
                raise InputError(f"{name}: expected {cls.__name__} items")
            object.__setattr__(self, name, value)
        if not isinstance(self.pipeline, Pipeline):
            raise InputError(f"pipeline: expected a Pipeline, got {type(self.pipeline).__name__}")
        object.__setattr__(self, "retries", _int(self.retries, "run.retries", lo=0))
        if self.workers is not None:
            object.__setattr__(self, "workers", _int(self.workers, "run.workers", lo=1))
        mem = self.memory_limit
        if isinstance(mem, bool) or not (
            (isinstance(mem, int) and mem > 0)
            or (isinstance(mem, str) and re.fullmatch(r"auto|\d+(\.\d+)?\s*[KMGT]?i?B", mem))
        ):
            raise InputError(f"run.memory_limit: expected 'auto', a byte count > 0 or a size like '2GiB', got {mem!r}")
        items = self.items()
        if not items:
            raise InputError("spec: expected at least one [[virtual]] or [[captures]] item, got none")
        keys = [self.item_key(i) for i in items]
        dupes = sorted({k for k in keys if keys.count(k) > 1})
        if dupes:
            raise InputError(f"spec: the same scan is listed more than once: {dupes}")

    def items(self) -> tuple[Item, ...]:
        """Every item in spec order: the expanded virtual groups, then the capture folders."""
        out: list[Item] = [scan for group in self.virtual for scan in group.expand()]
        out.extend(self.captures)
        return tuple(out)

    def item_key(self, item: Item) -> str:
        """The item's key in the store: its label and a digest of the item and the pipeline.

        The same item through the same pipeline has the same key in every run of every
        spec, so a restart finds its finished scans; change the pipeline and it is a new scan.
        """
        digest = _digest({"item": item.to_dict(), "pipeline": self.pipeline.to_dict()})
        return f"{item.label()}-{digest[:12]}"

    def to_dict(self) -> dict[str, Any]:
        """JSON data with ``version`` (the spec file's tables)."""
        return {
            "version": SPEC_VERSION,
            "output": {"store": self.store, "results_url": self.results_url},
            "run": {"retries": self.retries, "memory_limit": self.memory_limit, "workers": self.workers},
            "virtual": [v.to_dict() for v in self.virtual],
            "captures": [c.to_dict() for c in self.captures],
            "pipeline": self.pipeline.to_dict(),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, base: str | os.PathLike[str] | None = None) -> BatchSpec:
        """Build a spec from parsed TOML / YAML (or :meth:`to_dict`) data.

        ``base``: the folder relative local paths (store, capture folders, calibrations)
        are taken from; default the current folder. URLs (``scheme://``) are kept as given.

        Raises
        ------
        InputError
            Unknown or missing keys, a wrong version, a value outside its domain.
        """
        d = _only(data, "spec", ("version", "output", "run", "virtual", "captures", "pipeline"), ("output",))
        if d.get("version", SPEC_VERSION) != SPEC_VERSION:
            raise InputError(f"version: expected {SPEC_VERSION}, got {d.get('version')!r}")
        out = _only(d["output"], "[output]", ("store", "results_url"), ("store",))
        run = _only(d.get("run", {}), "[run]", ("retries", "memory_limit", "workers"))
        root = Path(base) if base is not None else None

        def where(p: Any, name: str) -> Any:
            if not isinstance(p, str) or root is None or "://" in p or Path(p).is_absolute():
                return p
            return str((root / p).resolve())

        captures = []
        for c in d.get("captures", []):
            c = _only(c, "[[captures]]", ("kind", "path", "calibration", "codec"), ("path",))
            c["path"] = where(c["path"], "path")
            if c.get("calibration") is not None:
                c["calibration"] = where(c["calibration"], "calibration")
            captures.append(CaptureItem.from_dict(c))
        return cls(
            store=where(out["store"], "store"),
            results_url=out.get("results_url"),
            virtual=tuple(VirtualItems.from_dict(v) for v in d.get("virtual", [])),
            captures=tuple(captures),
            pipeline=Pipeline.from_dict(d.get("pipeline", {})),
            **run,
        )


def parse_spec(
    text: str, *, format: Literal["toml", "yaml"] = "toml", base: str | os.PathLike[str] | None = None
) -> BatchSpec:
    r"""Parse a spec from TOML or YAML text (see the module docstring).

    Raises
    ------
    FileFormatError
        The text is not valid TOML / YAML, or PyYAML is missing for YAML.
    InputError
        As for :meth:`BatchSpec.from_dict`.

    Examples
    --------
    >>> spec = parse_spec('[output]\nstore = "store"\n[[virtual]]\nscene = "sphere"\ncount = 3\n')
    >>> [item.seed for item in spec.items()]
    [0, 1, 2]
    >>> spec.item_key(spec.items()[0])[:20]
    'sphere-gray-seed0000'
    """
    if format == "toml":
        try:
            data: Any = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise FileFormatError(f"spec: not valid TOML: {exc}") from None
    elif format == "yaml":
        try:
            import yaml
        except ModuleNotFoundError:
            raise FileFormatError("spec: YAML needs PyYAML (pip install pyyaml); or write the spec in TOML") from None
        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise FileFormatError(f"spec: not valid YAML: {exc}") from None
    else:
        raise InputError(f"format: expected 'toml' or 'yaml', got {format!r}")
    try:
        return BatchSpec.from_dict(data, base=base)
    except (TypeError, ValueError, AttributeError, KeyError) as exc:
        if isinstance(exc, (InputError, FileFormatError)):
            raise
        raise InputError(f"spec: a value has the wrong type or form ({type(exc).__name__}: {exc})") from None


def load_spec(path: str | os.PathLike[str]) -> BatchSpec:
    """Read a spec file (``.toml``, or ``.yaml`` / ``.yml``); relative paths in it are taken from its folder.

    Raises
    ------
    MissingFileError
        No such file.
    FileFormatError
        Another suffix, or text that does not parse.
    InputError
        As for :meth:`BatchSpec.from_dict`.
    """
    p = Path(path)
    if not p.is_file():
        raise MissingFileError(f"spec: no such file {str(p)!r}")
    suffix = p.suffix.lower()
    if suffix not in (".toml", ".yaml", ".yml"):
        raise FileFormatError(f"spec: expected a .toml, .yaml or .yml file, got {p.name!r}")
    fmt: Literal["toml", "yaml"] = "toml" if suffix == ".toml" else "yaml"
    try:
        text = p.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise FileFormatError(f"spec: {str(p)!r} is not UTF-8 text: {exc}") from None
    return parse_spec(text, format=fmt, base=p.parent.resolve())
