"""The studio's web application: a FastAPI app over the scans folder and the virtual rig.

Endpoints (all JSON unless stated; errors are ``{"detail": "..."}`` with a 4xx status):

=========================================  ==================================================================
``GET /``                                  the page
``GET /api/status``                        rig, calibration, codecs, scenes, limits, the current job
``GET /api/camera.png``                    a live frame of the virtual camera (PNG; ``scene``, ``pattern``)
``GET /api/job``                           the current job's state; ``GET /api/events`` pushes each change (SSE)
``POST /api/scans``                        start a scan (background job; 202, 409 while a job runs)
``GET /api/scans``                         the scans in the scans folder, newest first
``GET /api/scans/{name}``                  one scan's manifest figures and contrast range
``GET /api/scans/{name}/maps/{kind}.png``  a colour-mapped map with a scale bar (``threshold``)
``GET /api/scans/{name}/mask``             the mask's pixel count at ``threshold``; ``mask.png`` the picture
``GET /api/scans/{name}/points``           masked points as float32 x y z (binary, ``X-Point-Count``)
``POST /api/scans/{name}/measure``         plane / sphere fit or step height on pixel regions
``POST /api/scans/{name}/mesh``            mesh the masked cloud (background job, ``lightscan.cloud.mesh``)
``GET /api/scans/{name}/export/{fmt}``     ``ply``, ``xyz`` (masked cloud), ``report`` (Markdown); ``obj``, ``stl``,
                                           ``mesh_ply`` (the mesh)
``GET /api/scans/{name}/files/{path}``     a file inside the scan folder
``POST /api/calibrations``                 start a virtual-rig calibration (background job)
``GET /api/calibrations``                  past calibrations; ``.../{name}/report`` one report
``POST /api/uploads``                      upload a mesh (PLY/OBJ/STL) to scan with scene ``mesh``
=========================================  ==================================================================
"""

from __future__ import annotations

import asyncio
import datetime as _dt
import json
import math
import re
import tempfile
import threading
from collections.abc import AsyncIterator
from pathlib import Path
from typing import Annotated, Any, Literal

import cv2
import numpy as np
from fastapi import FastAPI, File, Query, Request, UploadFile
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, HTMLResponse, JSONResponse, Response, StreamingResponse
from fastapi.staticfiles import StaticFiles
from pydantic import BaseModel, ConfigDict, Field
from starlette.exceptions import HTTPException as StarletteHTTPException

from lightscan import __version__
from lightscan._core.errors import (
    FileFormatError,
    InputError,
    LightscanError,
    MissingFileError,
    OutputExistsError,
)
from lightscan._core.files import atomic_write_text, is_staging_name
from lightscan.web.config import StudioConfig
from lightscan.web.jobs import JobBoard, JobBusyError, Report
from lightscan.web.maps import MAP_KINDS, ScanMaps, load_scan_maps, map_png, mask_png, points_payload
from lightscan.web.security import LOOPBACK_HOSTS, GuardMiddleware, check_name, confined_path

__all__ = ["CALIBRATIONS_DIR", "CODECS", "SCENES", "UPLOADS_DIR", "create_app"]

STATIC_DIR = Path(__file__).parent / "static"
#: Sub-folders of the scans folder the studio keeps its calibrations and uploads in.
CALIBRATIONS_DIR = "_calibrations"
UPLOADS_DIR = "_uploads"
#: Codecs offered by the scan button.
CODECS = ("gray", "binary", "gray_phase", "heterodyne", "phase_cue")
FRINGE_CODECS = frozenset({"gray_phase", "heterodyne", "phase_cue"})
#: Virtual scenes offered.
SCENES = ("sphere", "plane", "steps", "dumbbell", "textured", "mesh")
MESH_SUFFIXES = (".ply", ".obj", ".stl")
#: The mesh the studio makes of a scan, in the scan folder (replaced when the scan is meshed again).
MESH_NAME = "studio_mesh.ply"
#: Contrast threshold (DN) of the scans the studio makes: low, so the slider can explore the whole range.
SCAN_MIN_CONTRAST_DN = 1.0


class UploadTooLargeError(InputError):
    """An uploaded file is larger than the studio accepts."""


# ----------------------------------------------------------------------------------------------- request bodies
class ScanRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")

    name: str | None = Field(default=None, description="Scan folder name (default: scan-<UTC time>)")
    scene: Literal["sphere", "plane", "steps", "dumbbell", "textured", "mesh"] = "sphere"
    codec: Literal["gray", "binary", "gray_phase", "heterodyne", "phase_cue"] = "gray"
    mesh: str | None = Field(default=None, description="Uploaded mesh file name for scene 'mesh'")
    seed: int = Field(default=0, ge=0, le=2**31 - 1)


class Region(BaseModel):
    model_config = ConfigDict(extra="forbid")

    u_min: float
    v_min: float
    u_max: float
    v_max: float


class MeasureRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")

    kind: Literal["plane", "sphere", "step_height"]
    region: Region
    top_region: Region | None = Field(default=None, description="step_height: the top region")
    threshold: float | None = Field(default=None, ge=0.0, allow_inf_nan=False)
    method: Literal["lsq", "ransac"] = "lsq"


class MeshRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")

    method: Literal["ball_pivoting", "poisson"] = "ball_pivoting"
    voxel_mm: float | None = Field(default=3.0, gt=0.0, le=100.0, allow_inf_nan=False)
    threshold: float | None = Field(default=None, ge=0.0, allow_inf_nan=False)


class CalibrationRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")

    name: str | None = None
    n_views: int | None = Field(default=None, ge=4, le=40)
    seed: int = Field(default=0, ge=0, le=2**31 - 1)


# ----------------------------------------------------------------------------------------------- helpers
def _utc_stamp() -> str:
    return _dt.datetime.now(_dt.UTC).strftime("%Y%m%d-%H%M%S")


def _json_safe(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    if isinstance(value, np.ndarray):
        return _json_safe(value.tolist())
    if isinstance(value, (np.floating, float)):
        f = float(value)
        return f if math.isfinite(f) else None
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.bool_,)):
        return bool(value)
    return value


def _codec_params(codec: str) -> dict[str, Any]:
    if codec in FRINGE_CODECS:
        return {"axes": "u", "min_modulation": SCAN_MIN_CONTRAST_DN / 2.0}
    return {"axes": "u", "inverse": True, "min_contrast": SCAN_MIN_CONTRAST_DN}


def _fit_summary(fit: Any) -> dict[str, Any]:
    return {
        "kind": fit.kind,
        "n_points": fit.n_points,
        "n_inliers": fit.n_inliers,
        "rms_mm": fit.rms_mm,
        "parameters": dict(fit.parameters),
        "std": dict(fit.std),
    }


def _validation_detail(exc: RequestValidationError) -> str:
    parts = []
    for err in exc.errors():
        loc = ".".join(str(x) for x in err.get("loc", ()) if x not in ("body",)) or "request"
        given = err.get("input")
        shown = repr(given) if not isinstance(given, (dict, list)) else type(given).__name__
        if err.get("type") == "missing":
            parts.append(f"{loc}: expected a value, got none")
        else:
            parts.append(
                f"{loc}: expected {err.get('msg', 'a valid value').removeprefix('Input should be ')}, got {shown}"
            )
    return "; ".join(parts) or "request: expected a valid request"


class _Studio:
    """The state behind the app: settings, the job board, cached maps, the live camera rigs."""

    def __init__(self, config: StudioConfig) -> None:
        self.config = config
        self.root = config.scans_dir.resolve()
        self.board = JobBoard()
        self._maps: dict[str, tuple[float, ScanMaps]] = {}
        self._maps_lock = threading.Lock()
        self._rigs: dict[str, Any] = {}
        self._rig_lock = threading.Lock()
        self.measurements: dict[str, list[dict[str, Any]]] = {}

    # -- paths
    def scan_dir(self, name: str, *, must_exist: bool = True) -> Path:
        check_name(name, "name")
        path = confined_path(self.root, name, "name")
        if must_exist and not (path / "manifest.json").is_file():
            raise MissingFileError(f"name: expected a scan in the scans folder, got {name!r}, which is not one")
        return path

    def scans(self) -> list[dict[str, Any]]:
        out: list[dict[str, Any]] = []
        if not self.root.is_dir():
            return out
        for child in self.root.iterdir():
            manifest = child / "manifest.json"
            if (
                not child.is_dir()
                or not manifest.is_file()
                or child.name.startswith(("_", "."))
                or is_staging_name(child.name)
            ):
                continue
            try:
                data = json.loads(manifest.read_text())
            except (OSError, ValueError):
                continue
            stats = data.get("stats", {})
            out.append(
                {
                    "name": child.name,
                    "created": data.get("created", ""),
                    "codec": data.get("codec", {}).get("name", ""),
                    "notes": data.get("notes", ""),
                    "points": stats.get("valid_pixels"),
                    "truth_rms_error_mm": stats.get("truth_rms_error_mm"),
                }
            )
        out.sort(key=lambda s: (s["created"], s["name"]), reverse=True)
        return out

    def maps(self, name: str) -> ScanMaps:
        folder = self.scan_dir(name)
        stamp = (folder / "manifest.json").stat().st_mtime
        with self._maps_lock:
            cached = self._maps.get(name)
            if cached is not None and cached[0] == stamp:
                return cached[1]
        maps = load_scan_maps(folder)
        with self._maps_lock:
            self._maps[name] = (stamp, maps)
            while len(self._maps) > 4:
                self._maps.pop(next(iter(self._maps)))
        return maps

    # -- the virtual rig
    def rig_model(self) -> Any:
        from lightscan.sim.default_rig import scaled_rig_model

        return scaled_rig_model(float(self.config.rig_scale))

    def live_frame(self, scene: str, pattern: str) -> np.ndarray:
        from lightscan.sim.default_rig import make_virtual_rig

        with self._rig_lock:
            rig = self._rigs.get(scene)
            if rig is None:
                rig = make_virtual_rig(scene, model=self.rig_model(), rng=0)  # type: ignore[arg-type]
                self._rigs = {scene: rig}
            size = rig.model.projector.size
            if pattern == "white":
                image = np.full((size.height, size.width), 255, np.uint8)
            elif pattern == "black":
                image = np.zeros((size.height, size.width), np.uint8)
            else:
                cols = np.arange(size.width)
                image = np.where((cols // 32) % 2 == 0, 255, 0).astype(np.uint8)[None, :].repeat(size.height, 0)
            rig.projector.show(image)
            return np.asarray(rig.cameras[0].grab())

    # -- jobs
    def start_scan(self, req: ScanRequest) -> Any:
        from lightscan.scan.workflow import scan_virtual

        name = check_name(req.name, "name") if req.name is not None else f"scan-{_utc_stamp()}"
        out = self.scan_dir(name, must_exist=False)
        if out.exists() and any(out.iterdir()):
            raise OutputExistsError(f"name: expected a new scan name, got {name!r}, which exists")
        mesh_path = None
        if req.scene == "mesh":
            if req.mesh is None:
                raise InputError("mesh: expected the name of an uploaded mesh for scene 'mesh', got none")
            mesh_path = confined_path(self.root, f"{UPLOADS_DIR}/{check_name(req.mesh, 'mesh')}", "mesh")
            if not mesh_path.is_file():
                raise MissingFileError(f"mesh: expected an uploaded mesh, got {req.mesh!r}, which was not uploaded")
        elif req.mesh is not None:
            raise InputError(
                f"mesh: expected none for scene {req.scene!r} (only scene 'mesh' takes one), got {req.mesh!r}"
            )
        self.root.mkdir(parents=True, exist_ok=True)
        scale = float(self.config.rig_scale)

        def work(report: Report) -> dict[str, Any]:
            summary = scan_virtual(
                out,
                scene=req.scene,  # type: ignore[arg-type]
                codec=req.codec,
                codec_params=_codec_params(req.codec),
                mesh_path=mesh_path,
                rng=req.seed,
                progress=report,
                rig_scale=scale,
            )
            rms = summary.stats.get("truth_rms_error_mm")
            line = f"scan {name}: {summary.n_points:,} points"
            if rms is not None:
                line += f", RMS error against the virtual truth {rms:.4f} mm"
            return {"summary": line, "name": name, "points": summary.n_points, "stats": _json_safe(summary.stats)}

        return self.board.start("scan", name, work)

    def start_mesh(self, name: str, req: MeshRequest) -> Any:
        from lightscan.cloud.io import PointCloudData, write_mesh
        from lightscan.cloud.mesh import MeshSettings, mesh_cloud

        folder = self.scan_dir(name)
        maps = self.maps(name)
        points = maps.points_mm[maps.mask(req.threshold)]
        if len(points) < 10:
            raise InputError(f"threshold: expected a mask with at least 10 points to mesh, got {len(points)}")
        settings = MeshSettings(method=req.method, voxel_mm=req.voxel_mm)

        def work(report: Report) -> dict[str, Any]:
            report("meshing", 0, 1)
            mesh = mesh_cloud(PointCloudData(points, frame="world"), settings)
            if mesh.n_triangles == 0:
                raise InputError(
                    f"method: expected a surface from {req.method!r} with voxel_mm={req.voxel_mm}, got no triangles "
                    "(try the other method or a smaller voxel)"
                )
            write_mesh(folder / MESH_NAME, mesh, overwrite=True)
            report("meshing", 1, 1)
            line = f"mesh of {name}: {mesh.n_triangles:,} triangles, {mesh.n_vertices:,} vertices ({req.method})"
            return {"summary": line, "name": name, "triangles": mesh.n_triangles, "vertices": mesh.n_vertices}

        return self.board.start("mesh", name, work)

    def calibrations_dir(self) -> Path:
        return confined_path(self.root, CALIBRATIONS_DIR, "calibrations")

    def start_calibration(self, req: CalibrationRequest) -> Any:
        from lightscan.calibrate.workflow import calibrate_virtual

        name = check_name(req.name, "name") if req.name is not None else f"calibration-{_utc_stamp()}"
        out = confined_path(self.root, f"{CALIBRATIONS_DIR}/{name}", "name")
        if out.exists():
            raise OutputExistsError(f"name: expected a new calibration name, got {name!r}, which exists")
        n_views = req.n_views or self.config.calibration_views
        model = self.rig_model()
        out.parent.mkdir(parents=True, exist_ok=True)

        def work(report: Report) -> dict[str, Any]:
            run = calibrate_virtual(out, rig=model, n_views=n_views, rng=req.seed, progress=report)
            result = run.result
            figures: dict[str, Any] = {
                "reprojection_rms_px": getattr(result, "stereo_rms_px", getattr(result, "rms_px", None)),
                "camera_rms_px": getattr(result, "camera_rms_px", None),
                "projector_rms_px": getattr(result, "projector_rms_px", None),
                **run.extra,
            }
            figures = _json_safe(figures)
            rms = figures["reprojection_rms_px"]
            line = f"calibration {name}: {n_views} views"
            if rms is not None:
                line += f", reprojection RMS {float(rms):.3f} px"
            atomic_write_text(
                out / "studio.json", json.dumps({"version": 1, "name": name, "figures": figures}), overwrite=True
            )
            return {"summary": line, "name": name, "figures": figures, "not_used": dict(run.not_used)}

        return self.board.start("calibration", name, work)

    def calibrations(self) -> list[dict[str, Any]]:
        root = self.calibrations_dir()
        out = []
        if root.is_dir():
            for child in sorted(root.iterdir(), reverse=True):
                info = child / "studio.json"
                if child.is_dir() and info.is_file():
                    try:
                        data = json.loads(info.read_text())
                    except (OSError, ValueError):
                        continue
                    out.append({"name": child.name, "figures": data.get("figures", {})})
        return out


# ----------------------------------------------------------------------------------------------- the app
def create_app(config: StudioConfig) -> FastAPI:
    """The studio's FastAPI application for ``config``.

    Parameters
    ----------
    config : StudioConfig

    Returns
    -------
    FastAPI
        With the token and request-size guards (see :class:`~lightscan.web.security.GuardMiddleware`).

    Raises
    ------
    InputError
        ``config`` is not a :class:`StudioConfig`.

    Examples
    --------
    >>> import tempfile
    >>> app = create_app(StudioConfig(scans_dir=tempfile.mkdtemp(), rig_scale=0.25))
    >>> [r.path for r in app.routes if r.path.startswith("/api/scans")][:3]
    ['/api/scans', '/api/scans', '/api/scans/{name}']
    """
    if not isinstance(config, StudioConfig):
        raise InputError(f"config: expected a StudioConfig, got {type(config).__name__}")
    studio = _Studio(config)
    app = FastAPI(title="lightscan studio", version=__version__, docs_url=None, redoc_url=None, openapi_url=None)
    app.state.studio = studio

    # -- errors: one JSON shape, 4xx for every bad request
    @app.exception_handler(LightscanError)
    async def _lightscan_error(request: Request, exc: LightscanError) -> JSONResponse:
        status = 400
        if isinstance(exc, UploadTooLargeError):
            status = 413
        elif isinstance(exc, JobBusyError | OutputExistsError):
            status = 409
        elif isinstance(exc, MissingFileError):
            status = 404
        return JSONResponse({"detail": str(exc)}, status_code=status)

    @app.exception_handler(RequestValidationError)
    async def _validation_error(request: Request, exc: RequestValidationError) -> JSONResponse:
        return JSONResponse({"detail": _validation_detail(exc)}, status_code=422)

    @app.exception_handler(StarletteHTTPException)
    async def _http_error(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        detail = exc.detail
        if exc.status_code == 404 and detail == "Not Found":
            detail = f"path: expected a studio endpoint (see GET /api/status), got {request.url.path!r}"
        elif exc.status_code == 405:
            detail = f"method: expected another method for {request.url.path!r}, got {request.method}"
        return JSONResponse({"detail": str(detail)}, status_code=exc.status_code)

    token_query = "" if config.token is None else f"?token={config.token}"
    index_html = (STATIC_DIR / "index.html").read_text().replace("__TOKEN_QUERY__", token_query)
    index_html = index_html.replace("__TOKEN__", "" if config.token is None else config.token)

    @app.get("/", response_class=HTMLResponse)
    def index() -> HTMLResponse:
        return HTMLResponse(index_html, headers={"Cache-Control": "no-store"})

    app.mount("/static", StaticFiles(directory=STATIC_DIR), name="static")

    # -- status and live view
    @app.get("/api/status")
    def status() -> dict[str, Any]:
        model = studio.rig_model()
        cam, proj = model.cameras[0].size, model.projector.size
        cals = studio.calibrations()
        return {
            "version": __version__,
            "rig": {
                "kind": "virtual",
                "scale": config.rig_scale,
                "camera": {"width": cam.width, "height": cam.height},
                "projector": {"width": proj.width, "height": proj.height},
                "cameras": len(model.cameras),
            },
            "calibration": {
                "in_use": "the virtual rig's true model (exact)",
                "last_run": cals[0] if cals else None,
            },
            "codecs": list(CODECS),
            "scenes": list(SCENES),
            "map_kinds": {k: {"label": v[0], "unit": v[1]} for k, v in MAP_KINDS.items()},
            "limits": {
                "max_request_bytes": config.max_request_bytes,
                "max_upload_bytes": config.max_upload_bytes,
                "max_points": config.max_points,
            },
            "scans_dir": str(studio.root),
            "job": studio.board.state.to_dict(),
        }

    @app.get("/api/camera.png")
    def camera_png(
        scene: Literal["sphere", "plane", "steps", "dumbbell", "textured"] = "sphere",
        pattern: Literal["white", "black", "stripes"] = "white",
    ) -> Response:
        frame = studio.live_frame(scene, pattern)
        if frame.dtype != np.uint8:
            frame = (frame >> 8).astype(np.uint8)
        image = frame if frame.ndim == 2 else np.ascontiguousarray(frame[..., ::-1])
        ok, buf = cv2.imencode(".png", image)
        if not ok:  # pragma: no cover
            raise FileFormatError("camera frame: OpenCV could not encode it as PNG")
        return Response(buf.tobytes(), media_type="image/png", headers={"Cache-Control": "no-store"})

    # -- jobs
    @app.get("/api/job")
    def job() -> dict[str, Any]:
        return studio.board.state.to_dict()

    @app.get("/api/events")
    async def events(request: Request, max_events: int | None = Query(None, ge=1)) -> StreamingResponse:
        async def stream() -> AsyncIterator[str]:
            last = -1
            sent = 0
            while max_events is None or sent < max_events:
                state = studio.board.state
                if state.version != last or state.status == "running":
                    yield f"data: {json.dumps(state.to_dict())}\n\n"
                    last = state.version
                    sent += 1
                    if max_events is not None and sent >= max_events:
                        return
                if await request.is_disconnected():
                    return
                await asyncio.sleep(0.25 if state.status == "running" else 0.1)

        return StreamingResponse(
            stream(), media_type="text/event-stream", headers={"Cache-Control": "no-store", "X-Accel-Buffering": "no"}
        )

    # -- scans
    @app.post("/api/scans", status_code=202)
    def start_scan(req: ScanRequest) -> dict[str, Any]:
        return studio.start_scan(req).to_dict()

    @app.get("/api/scans")
    def list_scans() -> dict[str, Any]:
        return {"scans": studio.scans()}

    def _threshold(threshold: float | None) -> float | None:
        if threshold is not None and not (math.isfinite(threshold) and threshold >= 0):
            raise InputError(f"threshold: expected a finite contrast >= 0 in DN, got {threshold!r}")
        return threshold

    @app.get("/api/scans/{name}")
    def scan_info(name: str) -> dict[str, Any]:
        folder = studio.scan_dir(name)
        manifest = json.loads((folder / "manifest.json").read_text())
        maps = studio.maps(name)
        lo, hi = maps.contrast_limits()
        h, w = maps.shape
        kinds = [k for k in MAP_KINDS if not (k == "projector_v" and maps.v_proj is None)]
        kinds = [k for k in kinds if not (k == "projector_u" and maps.u_proj is None)]
        return {
            "name": name,
            "created": manifest.get("created"),
            "codec": manifest.get("codec", {}),
            "notes": manifest.get("notes", ""),
            "stats": _json_safe(manifest.get("stats", {})),
            "outputs": manifest.get("outputs", {}),
            "image": {"width": w, "height": h},
            "contrast_range": {"min": lo, "max": hi},
            "default_threshold": round(0.04 * 255.0, 2),
            "map_kinds": kinds,
            "measurements": studio.measurements.get(name, []),
        }

    @app.get("/api/scans/{name}/maps/{kind}.png")
    def scan_map(name: str, kind: str, threshold: float | None = None) -> Response:
        png, limits = map_png(studio.maps(name), kind, _threshold(threshold))
        return Response(
            png,
            media_type="image/png",
            headers={"X-Map-Min": f"{limits['min']:.6g}", "X-Map-Max": f"{limits['max']:.6g}"},
        )

    @app.get("/api/scans/{name}/mask")
    def scan_mask(name: str, threshold: float | None = None) -> dict[str, Any]:
        maps = studio.maps(name)
        mask = maps.mask(_threshold(threshold))
        count = int(np.count_nonzero(mask))
        return {"threshold": threshold, "count": count, "total": int(mask.size), "fraction": count / mask.size}

    @app.get("/api/scans/{name}/mask.png")
    def scan_mask_png(name: str, threshold: float | None = None) -> Response:
        return Response(mask_png(studio.maps(name), _threshold(threshold)), media_type="image/png")

    @app.get("/api/scans/{name}/points")
    def scan_points(name: str, threshold: float | None = None, max_points: int | None = Query(None, ge=1)) -> Response:
        limit = config.max_points if max_points is None else min(max_points, config.max_points)
        payload, n, n_total = points_payload(studio.maps(name), _threshold(threshold), limit)
        return Response(
            payload,
            media_type="application/octet-stream",
            headers={"X-Point-Count": str(n), "X-Point-Total": str(n_total)},
        )

    @app.post("/api/scans/{name}/measure")
    def measure(name: str, req: MeasureRequest) -> dict[str, Any]:
        from lightscan.measure.fit import fit_plane, fit_sphere
        from lightscan.measure.inspect import step_height
        from lightscan.measure.roi import PixelROI, ScanPoints

        maps = studio.maps(name)
        scan = ScanPoints(maps.points_mm, maps.mask(_threshold(req.threshold)), source=name)

        def region_points(region: Region, what: str) -> np.ndarray:
            roi = PixelROI(region.u_min, region.v_min, region.u_max, region.v_max)
            pts = scan.points(roi)
            if len(pts) < 3:
                raise InputError(f"{what}: expected at least 3 points in the picked region, got {len(pts)}")
            return pts

        base = region_points(req.region, "region")
        result: dict[str, Any]
        if req.kind == "plane":
            result = _fit_summary(fit_plane(base, method=req.method))
        elif req.kind == "sphere":
            if len(base) < 4:
                raise InputError(f"region: expected at least 4 points for a sphere, got {len(base)}")
            fit = fit_sphere(base, method=req.method)
            result = {**_fit_summary(fit), "radius_mm": fit.radius_mm, "centre_mm": fit.centre_mm.tolist()}
        else:
            if req.top_region is None:
                raise InputError("top_region: expected the top region of the step, got none")
            top = region_points(req.top_region, "top_region")
            step = step_height(base, top, method=req.method)
            result = {
                "kind": "step_height",
                "value_mm": step.value,
                "uncertainty_mm": step.uncertainty,
                "angle_rad": step.angle_rad,
                "base": _fit_summary(step.base),
                "top": _fit_summary(step.top),
            }
        entry = _json_safe(
            {**result, "region": req.region.model_dump(), "threshold": req.threshold, "method": req.method}
        )
        studio.measurements.setdefault(name, []).append(entry)
        return entry

    @app.post("/api/scans/{name}/mesh", status_code=202)
    def start_mesh(name: str, req: MeshRequest) -> dict[str, Any]:
        return studio.start_mesh(name, req).to_dict()

    @app.get("/api/scans/{name}/export/{fmt}")
    def export(
        name: str, fmt: Literal["ply", "xyz", "report", "obj", "stl", "mesh_ply"], threshold: float | None = None
    ) -> Response:
        from lightscan.cloud.io import read_mesh, write_mesh, write_ply, write_xyz

        if fmt in ("obj", "stl", "mesh_ply"):
            source = studio.scan_dir(name) / MESH_NAME
            if not source.is_file():
                raise MissingFileError(
                    f"fmt: expected a meshed scan for {fmt!r} (POST /api/scans/{name}/mesh first), got no mesh of {name!r}"
                )
            suffix = "ply" if fmt == "mesh_ply" else fmt
            with tempfile.TemporaryDirectory() as tmp:
                path = Path(tmp) / f"mesh.{suffix}"
                write_mesh(path, read_mesh(source))
                data = path.read_bytes()
            filename = f"{name}-mesh.{suffix}"
            return Response(
                data,
                media_type="application/octet-stream",
                headers={"Content-Disposition": f'attachment; filename="{filename}"'},
            )
        maps = studio.maps(name)
        mask = maps.mask(_threshold(threshold))
        if fmt == "report":
            text = _report(name, studio, maps, mask, threshold)
            return Response(
                text,
                media_type="text/markdown; charset=utf-8",
                headers={"Content-Disposition": f'attachment; filename="{name}-report.md"'},
            )
        pts = maps.points_mm[mask]
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / f"cloud.{fmt}"
            if fmt == "ply":
                comments = (f"lightscan {__version__}", "frame world", "units mm", f"contrast threshold {threshold}")
                write_ply(path, pts, comments=comments)
            else:
                write_xyz(path, pts)
            data = path.read_bytes()
        media = "application/octet-stream" if fmt == "ply" else "text/plain"
        return Response(data, media_type=media, headers={"Content-Disposition": f'attachment; filename="{name}.{fmt}"'})

    @app.get("/api/scans/{name}/files/{path:path}")
    def scan_file(name: str, path: str) -> FileResponse:
        folder = studio.scan_dir(name)
        target = confined_path(folder, path, "path")
        if not target.is_file():
            raise MissingFileError(f"path: expected a file of scan {name!r}, got {path!r}, which is not one")
        return FileResponse(target)

    # -- calibrations
    @app.post("/api/calibrations", status_code=202)
    def start_calibration(req: CalibrationRequest) -> dict[str, Any]:
        return studio.start_calibration(req).to_dict()

    @app.get("/api/calibrations")
    def list_calibrations() -> dict[str, Any]:
        return {"calibrations": studio.calibrations()}

    @app.get("/api/calibrations/{name}/report")
    def calibration_report(name: str) -> Response:
        folder = confined_path(studio.calibrations_dir(), check_name(name, "name"), "name")
        report = folder / "report.md"
        if not report.is_file():
            raise MissingFileError(f"name: expected a calibration with a report, got {name!r}, which has none")
        return Response(report.read_text(), media_type="text/markdown; charset=utf-8")

    # -- uploads
    @app.post("/api/uploads", status_code=201)
    async def upload(file: Annotated[UploadFile, File()]) -> dict[str, Any]:
        raw_name = file.filename or ""
        safe = re.sub(r"[^A-Za-z0-9_.\-]", "_", Path(raw_name).name).lstrip(".")
        if not safe.lower().endswith(MESH_SUFFIXES):
            raise InputError(f"file: expected a mesh file ending in {', '.join(MESH_SUFFIXES)}, got {raw_name!r}")
        check_name(safe, "file")
        limit = config.max_upload_bytes
        data = await file.read(limit + 1)
        if len(data) > limit:
            raise UploadTooLargeError(f"file: expected at most {limit} bytes, got more than that")
        target = confined_path(studio.root, f"{UPLOADS_DIR}/{safe}", "file")
        target.parent.mkdir(parents=True, exist_ok=True)
        from lightscan._core.files import atomic_write_bytes

        atomic_write_bytes(target, data, overwrite=True)
        return {"name": safe, "bytes": len(data)}

    allowed = None if config.token is not None else LOOPBACK_HOSTS | {config.host.lower()}
    app.add_middleware(
        GuardMiddleware, token=config.token, max_request_bytes=config.max_request_bytes, allowed_hosts=allowed
    )
    return app


def _report(name: str, studio: _Studio, maps: ScanMaps, mask: np.ndarray, threshold: float | None) -> str:
    folder = studio.scan_dir(name)
    manifest = json.loads((folder / "manifest.json").read_text())
    stats = manifest.get("stats", {})
    lines = [
        f"# Scan {name}",
        "",
        f"- created: {manifest.get('created', '')}",
        f"- codec: {manifest.get('codec', {}).get('name', '')}",
        f"- notes: {manifest.get('notes', '')}",
        f"- contrast threshold: {threshold if threshold is not None else 'none'} DN",
        f"- points kept: {int(np.count_nonzero(mask)):,} of {mask.size:,} pixels",
        "",
        "## Figures of the scan",
        "",
        "| figure | value |",
        "| --- | --- |",
    ]
    for key, value in stats.items():
        if isinstance(value, (int, float)):
            lines.append(f"| {key} | {value:.6g} |")
    meas = studio.measurements.get(name, [])
    if meas:
        lines += ["", "## Measurements", "", "| kind | value | points | RMS (mm) |", "| --- | --- | --- | --- |"]
        for m in meas:
            if m["kind"] == "step_height":
                lines.append(f"| step height | {m['value_mm']:.4f} mm | - | - |")
            elif m["kind"] == "sphere":
                lines.append(f"| sphere | radius {m['radius_mm']:.4f} mm | {m['n_points']} | {m['rms_mm']:.4f} |")
            else:
                lines.append(f"| plane | - | {m['n_points']} | {m['rms_mm']:.4f} |")
    return "\n".join(lines) + "\n"
