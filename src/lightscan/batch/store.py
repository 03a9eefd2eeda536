"""The scan store: many scans in one folder, an index of them, and their results.

Layout (``<key>`` is an item's key, see :meth:`~lightscan.batch.spec.BatchSpec.item_key`)::

    store.json                  the store's own description: format "lightscan-scan-store", version 1
    index.sqlite                the index and the results (when no results database URL is given)
    scans/<key>/                one complete scan folder (lightscan.scan.folder layout: manifest.json,
                                cam<i>/..., cloud.ply, rig.json ...) and, from the batch pipeline,
                                clean.npz / cloud_clean.ply (clean step)
    scans/<key>/item.json       the store's manifest of the scan: the item and pipeline that made it,
                                the SHA-256 of every other file, the summary and the measurement run
    .partial/<key>.<random>/    scans being written; a finished one is renamed to scans/<key>

A scan is written into ``.partial`` and renamed to ``scans/<key>`` in one step once its
``item.json`` is there, so ``scans/`` only ever holds complete scans; their files are then
made read-only and never written again (a scan is immutable). A scan is *complete* when
its ``item.json`` is readable and every file's checksum matches.

The index is the table ``batch_scans`` (one row per key: the key is the primary key, so
an item can never have two rows) in the results database
(:class:`~lightscan.measure.store.ResultsStore`): the database at ``url`` when one is
given, else the store's ``index.sqlite``. An item's index row and its measurement run
are written in one transaction, so a batch killed at any moment leaves either both or
neither. :meth:`ScanStore.rebuild_index` rebuilds the index (and the runs) from the
scan folders alone.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import os
import secrets
import shutil
import stat
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

import sqlalchemy as sa
from sqlalchemy.exc import IntegrityError, OperationalError

from lightscan._core.errors import FileFormatError, InputError, MissingFileError, StoreError
from lightscan._core.files import atomic_write_text
from lightscan.measure.store import METADATA, MeasurementRun, ResultsStore

__all__ = [
    "INDEX_TABLE",
    "ITEM_FILE",
    "STORE_FORMAT",
    "STORE_VERSION",
    "IndexEntry",
    "RebuildReport",
    "ScanStore",
    "StoredItem",
]

STORE_FORMAT = "lightscan-scan-store"
STORE_VERSION = 1
ITEM_FORMAT = "lightscan-store-item"
ITEM_VERSION = 1
#: The store's manifest of one scan, inside its folder.
ITEM_FILE = "item.json"
_STORE_FILE = "store.json"
_INDEX_FILE = "index.sqlite"
_SCANS = "scans"
_PARTIAL = ".partial"
_CHUNK = 1 << 20

_INDEX_METADATA = sa.MetaData()
#: The index table (in the results database, beside ``runs`` and ``measurements``).
INDEX_TABLE = sa.Table(
    "batch_scans",
    _INDEX_METADATA,
    sa.Column("key", sa.String(), primary_key=True),
    sa.Column("scan", sa.String(), nullable=False),
    sa.Column("item", sa.JSON(), nullable=False),
    sa.Column("item_sha256", sa.String(), nullable=False),
    sa.Column("n_points", sa.Integer(), nullable=False),
    sa.Column("valid_fraction", sa.Double(), nullable=False),
    sa.Column("run_id", sa.Integer(), nullable=True),
    sa.Column("recorded_at", sa.String(), nullable=False),
)
_RUNS = METADATA.tables["runs"]
_MEASUREMENTS = METADATA.tables["measurements"]


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(_CHUNK):
            h.update(chunk)
    return h.hexdigest()


def _files(folder: Path) -> Iterator[tuple[str, Path]]:
    for p in sorted(folder.rglob("*")):
        if p.is_file():
            rel = p.relative_to(folder).as_posix()
            if rel != ITEM_FILE:
                yield rel, p


def _check_key(key: Any) -> str:
    if not isinstance(key, str) or not key or "/" in key or "\\" in key or key.startswith("."):
        raise InputError(f"key: expected an item key such as 'plane-gray-seed0000-0123abcd4567', got {key!r}")
    return key


@dataclass(frozen=True)
class StoredItem:
    """The content of a scan's ``item.json``.

    Attributes
    ----------
    key : str
    item, pipeline : dict
        What made the scan (:meth:`Item.to_dict`, :meth:`Pipeline.to_dict`).
    files : dict of str to str
        Path relative to the scan folder -> SHA-256 (hex) of every file but ``item.json``.
    summary : dict
        ``n_points``, ``valid_fraction`` and the figures of each step (JSON data).
    run : dict or None
        The measurement run (:meth:`MeasurementRun.to_dict`) when the pipeline measured.
    created : str
        ISO 8601 UTC time the scan was finished.
    """

    key: str
    item: dict[str, Any]
    pipeline: dict[str, Any]
    files: dict[str, str]
    summary: dict[str, Any]
    run: dict[str, Any] | None
    created: str

    def __post_init__(self) -> None:
        _check_key(self.key)
        for name in ("item", "pipeline", "files", "summary"):
            if not isinstance(getattr(self, name), Mapping):
                raise InputError(f"StoredItem.{name}: expected a dict, got {type(getattr(self, name)).__name__}")
        for k in ("n_points", "valid_fraction"):
            if k not in self.summary:
                raise InputError(f"StoredItem.summary: missing {k!r}")
        if self.run is not None:
            MeasurementRun.from_dict(self.run)

    def to_dict(self) -> dict[str, Any]:
        """JSON data with ``format`` and ``version``."""
        return {"format": ITEM_FORMAT, "version": ITEM_VERSION, "key": self.key, "created": self.created,
                "item": self.item, "pipeline": self.pipeline, "summary": self.summary, "run": self.run,
                "files": self.files}  # fmt: skip

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> StoredItem:
        """Inverse of :meth:`to_dict`.

        Raises
        ------
        FileFormatError
            Another format or version, missing keys, bad values.
        """
        if not isinstance(data, Mapping) or data.get("format") != ITEM_FORMAT:
            raise FileFormatError(f"{ITEM_FILE}: expected format {ITEM_FORMAT!r}")
        if data.get("version") != ITEM_VERSION:
            raise FileFormatError(f"{ITEM_FILE}: expected version {ITEM_VERSION}, got {data.get('version')!r}")
        try:
            return cls(**{k: data[k] for k in ("key", "item", "pipeline", "files", "summary", "run", "created")})
        except (KeyError, InputError, TypeError) as exc:
            raise FileFormatError(f"{ITEM_FILE}: {exc}") from None


@dataclass(frozen=True)
class IndexEntry:
    """One row of the index: a complete scan, recorded (with its run when measured)."""

    key: str
    scan: str
    item: dict[str, Any]
    item_sha256: str
    n_points: int
    valid_fraction: float
    run_id: int | None
    recorded_at: str

    def to_dict(self) -> dict[str, Any]:
        """JSON data."""
        return dict(self.__dict__)


@dataclass(frozen=True)
class RebuildReport:
    """What :meth:`ScanStore.rebuild_index` found: complete scans, rows added, rows removed, folders refused."""

    n_scans: int
    n_added: int
    n_removed: int
    invalid: tuple[str, ...]

    def to_dict(self) -> dict[str, Any]:
        """JSON data."""
        return {"n_scans": self.n_scans, "n_added": self.n_added, "n_removed": self.n_removed,
                "invalid": list(self.invalid)}  # fmt: skip


class ScanStore:
    """A scan store on a local or shared file system (layout in the module docstring).

    Parameters
    ----------
    root : path
        The store's folder; created with its layout when absent (or empty).
    url : str or None
        SQLAlchemy URL of the results database for the index and the runs; None: the
        SQLite file ``index.sqlite`` in the store.

    Raises
    ------
    FileFormatError
        ``root`` is a non-empty folder that is not a scan store.
    StoreError, InputError, MissingFileError
        As for :class:`~lightscan.measure.store.ResultsStore`.

    Examples
    --------
    >>> import tempfile
    >>> with ScanStore(tempfile.mkdtemp() + "/store") as store:
    ...     store.entries()
    []
    """

    def __init__(self, root: str | os.PathLike[str], *, url: str | None = None) -> None:
        self._root = Path(root).resolve()
        self._open_layout()
        self._results = ResultsStore(url if url is not None else f"sqlite:///{self._root / _INDEX_FILE}")
        self._create_index()

    def _open_layout(self) -> None:
        info = self._root / _STORE_FILE
        if self._root.is_file():
            raise FileFormatError(f"root: {str(self._root)!r} is a file, expected a scan store folder")
        if not info.is_file():
            if self._root.is_dir() and any(p.name != _INDEX_FILE for p in self._root.iterdir()):
                raise FileFormatError(
                    f"root: {str(self._root)!r} is a non-empty folder without {_STORE_FILE}: not a scan store"
                )
            self._root.mkdir(parents=True, exist_ok=True)
            text = json.dumps({"format": STORE_FORMAT, "version": STORE_VERSION}, indent=2) + "\n"
            try:
                atomic_write_text(info, text)
            except FileExistsError:
                pass  # another process made it at the same moment
        try:
            data = json.loads(info.read_text(encoding="utf-8"))
        except ValueError as exc:
            raise FileFormatError(f"root: {str(info)!r} is not valid JSON: {exc}") from None
        if data.get("format") != STORE_FORMAT or data.get("version") != STORE_VERSION:
            raise FileFormatError(
                f"root: {str(info)!r} is not a version {STORE_VERSION} {STORE_FORMAT!r} file, got {data!r}"
            )
        (self._root / _SCANS).mkdir(exist_ok=True)
        (self._root / _PARTIAL).mkdir(exist_ok=True)

    def _create_index(self) -> None:
        for _attempt in range(5):
            try:
                _INDEX_METADATA.create_all(self._results.engine, checkfirst=True)
                return
            except OperationalError as exc:  # two processes creating the table at once
                if "already exists" not in str(exc):
                    raise StoreError(f"url: cannot create the scan index in {self.url}: {exc}") from None

    # ---- properties and paths

    @property
    def root(self) -> Path:
        """The store's folder."""
        return self._root

    @property
    def url(self) -> str:
        """The URL of the index's database (password hidden)."""
        return self._results.url

    @property
    def results(self) -> ResultsStore:
        """The results database the index lives in (query the runs with it)."""
        return self._results

    def scan_path(self, key: str) -> Path:
        """``scans/<key>``: where the scan of ``key`` is (or will be)."""
        return self._root / _SCANS / _check_key(key)

    def new_partial(self, key: str) -> Path:
        """A new empty folder in ``.partial`` to write the scan of ``key`` into."""
        p = self._root / _PARTIAL / f"{_check_key(key)}.{secrets.token_hex(6)}"
        p.mkdir(parents=True)
        return p

    def clear_partial(self) -> int:
        """Remove every scan left half-written in ``.partial``; return how many.

        Only call it when no batch is writing into this store.
        """
        n = 0
        for p in (self._root / _PARTIAL).iterdir():
            shutil.rmtree(p, ignore_errors=True)
            n += 1
        return n

    # ---- writing

    def publish(
        self,
        partial: str | os.PathLike[str],
        key: str,
        *,
        item: Mapping[str, Any],
        pipeline: Mapping[str, Any],
        summary: Mapping[str, Any],
        run: MeasurementRun | None,
    ) -> StoredItem:
        """Seal a finished partial folder as the scan of ``key``: checksums, ``item.json``, rename, read-only.

        When ``scans/<key>`` is already complete (another attempt finished it first) the
        partial folder is discarded and the existing scan's item returned; an incomplete
        one (damaged since) is replaced.

        Raises
        ------
        InputError
            ``partial`` is not a folder of this store's ``.partial``.
        """
        src = Path(partial).resolve()
        if src.parent != self._root / _PARTIAL or not src.is_dir():
            raise InputError(f"partial: expected a folder made by new_partial, got {str(src)!r}")
        files = {rel: _sha256(p) for rel, p in _files(src)}
        stored = StoredItem(
            key=_check_key(key),
            item=json.loads(json.dumps(dict(item))),
            pipeline=json.loads(json.dumps(dict(pipeline))),
            files=files,
            summary=json.loads(json.dumps(dict(summary), allow_nan=False)),
            run=None if run is None else run.to_dict(),
            created=_dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        )
        atomic_write_text(src / ITEM_FILE, json.dumps(stored.to_dict(), indent=2, allow_nan=False) + "\n")
        dest = self.scan_path(key)
        for _attempt in range(2):
            try:
                os.rename(src, dest)
                break
            except OSError:
                existing = self.verify(key)
                if existing is not None:
                    shutil.rmtree(src, ignore_errors=True)
                    return existing
                self._discard(dest)
        else:
            raise StoreError(f"cannot publish the scan {key!r} into {str(dest)!r}")
        for _rel, p in _files(dest):
            p.chmod(stat.S_IRUSR | stat.S_IRGRP | stat.S_IROTH)
        (dest / ITEM_FILE).chmod(stat.S_IRUSR | stat.S_IRGRP | stat.S_IROTH)
        return stored

    def _discard(self, folder: Path) -> None:
        """Take a damaged scan out of ``scans/`` and its row (and run) out of the index."""
        entry = self.entry(folder.name)
        if entry is not None:
            self._drop(entry)
        if folder.exists():
            aside = self._root / _PARTIAL / f"{folder.name}.damaged-{secrets.token_hex(4)}"
            os.rename(folder, aside)
            for p in [aside, *aside.rglob("*")]:
                p.chmod(p.stat().st_mode | stat.S_IWUSR)
            shutil.rmtree(aside, ignore_errors=True)

    # ---- reading and checking

    def read_item(self, key: str) -> StoredItem:
        """The ``item.json`` of the scan of ``key``.

        Raises
        ------
        MissingFileError
            No scan of ``key`` in the store.
        FileFormatError
            An unreadable ``item.json``.
        """
        path = self.scan_path(key) / ITEM_FILE
        if not path.is_file():
            raise MissingFileError(f"key: no scan {key!r} in the store {str(self._root)!r}")
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except ValueError as exc:
            raise FileFormatError(f"{str(path)!r} is not valid JSON: {exc}") from None
        return StoredItem.from_dict(data)

    def verify(self, key: str) -> StoredItem | None:
        """The scan's item when the scan of ``key`` is complete (every checksum matches), else None."""
        folder = self.scan_path(key)
        try:
            stored = self.read_item(key)
        except (MissingFileError, FileFormatError):
            return None
        if stored.key != key:
            return None
        found = {rel: p for rel, p in _files(folder)}
        if set(found) != set(stored.files):
            return None
        if any(_sha256(found[rel]) != digest for rel, digest in stored.files.items()):
            return None
        return stored

    def keys(self) -> list[str]:
        """The keys of the scan folders in ``scans/`` (complete or not), sorted."""
        return sorted(p.name for p in (self._root / _SCANS).iterdir() if p.is_dir())

    # ---- the index

    def entry(self, key: str) -> IndexEntry | None:
        """The index row of ``key``, or None."""
        with self._results.engine.connect() as conn:
            conn.execution_options(lightscan_read=True)
            row = conn.execute(sa.select(INDEX_TABLE).where(INDEX_TABLE.c.key == _check_key(key))).first()
        return None if row is None else IndexEntry(**row._mapping)

    def entries(self) -> list[IndexEntry]:
        """Every index row, by key."""
        with self._results.engine.connect() as conn:
            conn.execution_options(lightscan_read=True)
            rows = conn.execute(sa.select(INDEX_TABLE).order_by(INDEX_TABLE.c.key)).all()
        return [IndexEntry(**r._mapping) for r in rows]

    def record(self, key: str) -> IndexEntry:
        """Put the complete scan of ``key`` into the index, with its run, in one transaction.

        An item already in the index with this scan is left as it is (its row is
        returned); a row of an earlier scan of the key (lost or damaged since, and made
        again) is replaced with its run. An item never gets two rows or two runs.

        Raises
        ------
        StoreError
            The scan of ``key`` is not complete, or the database refused the write.
        """
        stored = self.verify(key)
        if stored is None:
            raise StoreError(f"key: the scan {key!r} is not complete in {str(self._root)!r}; it cannot be recorded")
        digest = _sha256(self.scan_path(key) / ITEM_FILE)
        existing = self.entry(key)
        if existing is not None and existing.item_sha256 == digest:
            return existing
        if existing is not None:  # the row of a scan made again since (its folder was lost or damaged)
            self._drop(existing)
        try:
            with self._results.engine.begin() as conn:
                run_id = None if stored.run is None else _insert_run(conn, MeasurementRun.from_dict(stored.run))
                conn.execute(
                    sa.insert(INDEX_TABLE).values(
                        key=key,
                        scan=str(self.scan_path(key)),
                        item=stored.item,
                        item_sha256=digest,
                        n_points=int(stored.summary["n_points"]),
                        valid_fraction=float(stored.summary["valid_fraction"]),
                        run_id=run_id,
                        recorded_at=_dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
                    )
                )
        except IntegrityError:
            pass  # recorded meanwhile by another attempt: the transaction (run included) was rolled back
        entry = self.entry(key)
        if entry is None:
            raise StoreError(f"cannot record the scan {key!r} in {self.url}")
        return entry

    def rebuild_index(self) -> RebuildReport:
        """Make the index match the scan folders: add complete scans it lacks, drop rows of missing or damaged ones.

        A dropped row's run goes with it. Folders in ``scans/`` that are not complete are
        listed in the report (and left alone: remove them, and the batch makes them again).
        """
        complete: dict[str, StoredItem] = {}
        invalid = []
        for key in self.keys():
            stored = self.verify(key)
            if stored is None:
                invalid.append(key)
            else:
                complete[key] = stored
        removed = 0
        for entry in self.entries():
            digest_ok = entry.key in complete and entry.item_sha256 == _sha256(self.scan_path(entry.key) / ITEM_FILE)
            if not digest_ok:
                self._drop(entry)
                removed += 1
        known = {e.key for e in self.entries()}
        added = 0
        for key in complete:
            if key not in known:
                self.record(key)
                added += 1
        return RebuildReport(len(complete), added, removed, tuple(invalid))

    def _drop(self, entry: IndexEntry) -> None:
        """Remove an index row and its run, in one transaction."""
        with self._results.engine.begin() as conn:
            if entry.run_id is not None:
                conn.execute(sa.delete(_MEASUREMENTS).where(_MEASUREMENTS.c.run_id == entry.run_id))
                conn.execute(sa.delete(_RUNS).where(_RUNS.c.id == entry.run_id))
            conn.execute(sa.delete(INDEX_TABLE).where(INDEX_TABLE.c.key == entry.key))

    def close(self) -> None:
        """Close the database connections."""
        self._results.close()

    def __enter__(self) -> ScanStore:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"ScanStore({str(self._root)!r}, url={self.url!r})"


def _insert_run(conn: sa.Connection, run: MeasurementRun) -> int:
    """Insert a run and its records on ``conn`` (inside the caller's transaction), as ``ResultsStore.add`` does."""
    row = {c: getattr(run, c) for c in ("inspection", "scan", "rig", "calibration", "codec", "measured_at",
                                         "lightscan_version", "extra", "station")}  # fmt: skip
    pk = conn.execute(sa.insert(_RUNS).values(**row)).inserted_primary_key
    if pk is None or pk[0] is None:
        raise StoreError("cannot add the run: the database returned no run id")
    run_id = int(pk[0])
    rows = [{"run_id": run_id, "position": i, **r.to_dict()} for i, r in enumerate(run.records)]
    if rows:
        conn.execute(sa.insert(_MEASUREMENTS), rows)
    return run_id
