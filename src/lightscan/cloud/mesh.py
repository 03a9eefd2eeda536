"""Triangle meshes from point clouds: ball pivoting and screened Poisson (Open3D).

:func:`mesh_cloud` turns a :class:`~lightscan.cloud.io.PointCloudData` (mm) into a
:class:`~lightscan.cloud.io.MeshData`; :func:`mesh_report` describes a mesh's topology.

==============  =================================================================
step            what happens
==============  =================================================================
down-sampling   optional voxel grid (``voxel_mm``), colours averaged per voxel
normals         estimated from the neighbours within ``normal_radius_mm`` (the
                cloud's own normals are kept when it has them) and turned toward
                ``viewpoint_mm``: the camera that saw the points (the origin of a
                camera-frame cloud)
surface         ``"ball_pivoting"``: balls of ``ball_radii`` x the mean point
                spacing roll over the points; the vertices *are* input points, so
                the surface never leaves the data. ``"poisson"``: screened Poisson
                reconstruction of octree depth ``poisson_depth``; a smooth,
                watertight implicit surface that is then trimmed
trimming        Poisson only: vertices whose octree density is in the lowest
                ``density_quantile`` and vertices farther than
                ``trim_distance_factor`` x the point spacing from every input point
                are removed (Poisson closes the surface where there is no data);
                vertices closer than 0.001 x the spacing are merged (the slivers
                of marching cubes, which cross their neighbours)
holes           ``fill_holes_mm``: holes whose boundary fits in a sphere of this
                radius (mm) are triangulated
components      ``keep_largest_component``: only the connected component with the
                most triangles is kept
==============  =================================================================

Colours follow the points: ball pivoting keeps each point's colour, Poisson
interpolates them (Open3D), a hole fill gives new vertices their neighbours' colour.

For measuring on the mesh, prefer Poisson on noisy clouds: ball pivoting keeps the
points its balls touch, and when the noise exceeds the point spacing they roll on the
outer envelope of the points (on the virtual sphere, noise 0.75 mm at 1 mm spacing: a
radius fitted to the vertices 0.65 % short, Poisson's 0.06 %). A coarser ``voxel_mm``
(a few times the noise) averages the noise before pivoting.

References
----------
F. Bernardini et al., "The ball-pivoting algorithm for surface reconstruction", IEEE
TVCG 5 (1999). M. Kazhdan and H. Hoppe, "Screened Poisson surface reconstruction",
ACM TOG 32 (2013).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from lightscan._core.errors import InputError
from lightscan._core.validation import check_choice, check_positive, check_range
from lightscan.cloud.io import MeshData, PointCloudData

__all__ = [
    "MESH_METHODS",
    "MeshData",
    "MeshReport",
    "MeshSettings",
    "mesh_cloud",
    "mesh_from_open3d",
    "mesh_report",
    "mesh_to_open3d",
]

MESH_METHODS = ("poisson", "ball_pivoting")
_SETTINGS_VERSION = 1
_REPORT_VERSION = 1
#: Poisson vertices closer than this many point spacings are merged (sliver triangles).
_SLIVER_MERGE = 1e-3
#: Fewest points a surface is built from.
_MIN_POINTS = 10


@dataclass(frozen=True)
class MeshSettings:
    """How :func:`mesh_cloud` builds a surface (see the module docstring for each step).

    ======================  =======  ====================================================
    field                   unit     meaning
    ======================  =======  ====================================================
    method                  --       ``"poisson"`` or ``"ball_pivoting"``
    voxel_mm                mm       voxel edge of the down-sampling; ``None``: none
    normal_radius_mm        mm       neighbourhood of the normal estimate; ``None``: 3 x
                                     the mean point spacing
    normal_neighbors        --       at most this many neighbours per normal
    viewpoint_mm            mm       where the camera was, in the cloud's frame; normals
                                     point toward it
    ball_radii              spacing  ball radii as multiples of the mean point spacing
    poisson_depth           --       octree depth (8: coarse, 10: fine)
    density_quantile        --       fraction of lowest-density Poisson vertices removed
    trim_distance_factor    spacing  Poisson vertices farther than this x the spacing
                                     from every point are removed; ``None``: kept
    fill_holes_mm           mm       fill holes up to this radius; ``None``: no filling
    keep_largest_component  --       keep only the largest connected component
    ======================  =======  ====================================================
    """

    method: Literal["poisson", "ball_pivoting"] = "poisson"
    voxel_mm: float | None = None
    normal_radius_mm: float | None = None
    normal_neighbors: int = 30
    viewpoint_mm: tuple[float, float, float] = (0.0, 0.0, 0.0)
    ball_radii: tuple[float, ...] = (1.5, 3.0)
    poisson_depth: int = 9
    density_quantile: float = 0.02
    trim_distance_factor: float | None = 3.0
    fill_holes_mm: float | None = None
    keep_largest_component: bool = False

    def __post_init__(self) -> None:
        check_choice(self.method, MESH_METHODS, "MeshSettings.method")
        if self.voxel_mm is not None:
            object.__setattr__(self, "voxel_mm", check_positive(self.voxel_mm, "MeshSettings.voxel_mm"))
        if self.normal_radius_mm is not None:
            radius = check_positive(self.normal_radius_mm, "MeshSettings.normal_radius_mm")
            object.__setattr__(self, "normal_radius_mm", radius)
        if isinstance(self.normal_neighbors, bool) or not isinstance(self.normal_neighbors, (int, np.integer)):
            raise InputError(f"MeshSettings.normal_neighbors: expected an integer >= 3, got {self.normal_neighbors!r}")
        if self.normal_neighbors < 3:
            raise InputError(f"MeshSettings.normal_neighbors: expected an integer >= 3, got {self.normal_neighbors}")
        view = np.asarray(self.viewpoint_mm, dtype=np.float64)
        if view.shape != (3,) or not np.isfinite(view).all():
            raise InputError(f"MeshSettings.viewpoint_mm: expected 3 finite numbers (mm), got {self.viewpoint_mm!r}")
        object.__setattr__(self, "viewpoint_mm", tuple(float(x) for x in view))
        radii = tuple(check_positive(r, "MeshSettings.ball_radii") for r in self.ball_radii)
        if not radii:
            raise InputError("MeshSettings.ball_radii: expected at least one radius factor, got none")
        object.__setattr__(self, "ball_radii", tuple(sorted(radii)))
        if isinstance(self.poisson_depth, bool) or not isinstance(self.poisson_depth, (int, np.integer)):
            raise InputError(f"MeshSettings.poisson_depth: expected an integer in 4..12, got {self.poisson_depth!r}")
        if not 4 <= self.poisson_depth <= 12:
            raise InputError(f"MeshSettings.poisson_depth: expected an integer in 4..12, got {self.poisson_depth}")
        object.__setattr__(
            self, "density_quantile", check_range(self.density_quantile, 0.0, 0.5, "MeshSettings.density_quantile")
        )
        if self.trim_distance_factor is not None:
            factor = check_positive(self.trim_distance_factor, "MeshSettings.trim_distance_factor")
            object.__setattr__(self, "trim_distance_factor", factor)
        if self.fill_holes_mm is not None:
            object.__setattr__(self, "fill_holes_mm", check_positive(self.fill_holes_mm, "MeshSettings.fill_holes_mm"))
        object.__setattr__(self, "keep_largest_component", bool(self.keep_largest_component))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict with a ``version`` field."""
        return {
            "version": _SETTINGS_VERSION,
            "method": self.method,
            "voxel_mm": self.voxel_mm,
            "normal_radius_mm": self.normal_radius_mm,
            "normal_neighbors": int(self.normal_neighbors),
            "viewpoint_mm": list(self.viewpoint_mm),
            "ball_radii": list(self.ball_radii),
            "poisson_depth": int(self.poisson_depth),
            "density_quantile": self.density_quantile,
            "trim_distance_factor": self.trim_distance_factor,
            "fill_holes_mm": self.fill_holes_mm,
            "keep_largest_component": self.keep_largest_component,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> MeshSettings:
        """Inverse of :meth:`to_dict`.

        Raises
        ------
        InputError
            Another version, unknown keys or invalid values.
        """
        d = dict(data)
        version = d.pop("version", None)
        if version != _SETTINGS_VERSION:
            raise InputError(f"MeshSettings: expected version {_SETTINGS_VERSION}, got {version!r}")
        known = set(cls.__dataclass_fields__)
        unknown = sorted(set(d) - known)
        if unknown:
            raise InputError(f"MeshSettings: unknown keys {unknown}; expected some of {sorted(known)}")
        if "viewpoint_mm" in d:
            d["viewpoint_mm"] = tuple(d["viewpoint_mm"])
        if "ball_radii" in d:
            d["ball_radii"] = tuple(d["ball_radii"])
        return cls(**d)


@dataclass(frozen=True)
class MeshReport:
    """Topology of a triangle mesh.

    Attributes
    ----------
    n_vertices, n_triangles : int
        Sizes of the mesh.
    n_components : int
        Connected components (triangles sharing edges).
    largest_component_triangles : int
        Triangles of the largest component.
    largest_component_fraction : float
        Its share of all triangles (0 for an empty mesh).
    non_manifold_edges : int
        Edges shared by more than two triangles.
    non_manifold_vertices : int
        Vertices whose triangles do not form one fan.
    boundary_edges : int
        Edges of only one triangle (the rims of holes and of the surface).
    self_intersecting : bool
        Some triangles cross each other (Open3D ``is_self_intersecting``).
    watertight : bool
        Closed, edge-manifold and not self-intersecting.
    area_mm2 : float
        Surface area.
    """

    n_vertices: int
    n_triangles: int
    n_components: int
    largest_component_triangles: int
    largest_component_fraction: float
    non_manifold_edges: int
    non_manifold_vertices: int
    boundary_edges: int
    self_intersecting: bool
    watertight: bool
    area_mm2: float

    def __post_init__(self) -> None:
        for name in (
            "n_vertices",
            "n_triangles",
            "n_components",
            "largest_component_triangles",
            "non_manifold_edges",
            "non_manifold_vertices",
            "boundary_edges",
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
                raise InputError(f"MeshReport.{name}: expected an integer >= 0, got {value!r}")
            object.__setattr__(self, name, int(value))
        if self.largest_component_triangles > self.n_triangles:
            raise InputError(
                f"MeshReport.largest_component_triangles: expected at most n_triangles ({self.n_triangles}), "
                f"got {self.largest_component_triangles}"
            )
        frac = check_range(self.largest_component_fraction, 0.0, 1.0, "MeshReport.largest_component_fraction")
        object.__setattr__(self, "largest_component_fraction", frac)
        object.__setattr__(self, "area_mm2", check_positive(self.area_mm2, "MeshReport.area_mm2", allow_zero=True))
        object.__setattr__(self, "self_intersecting", bool(self.self_intersecting))
        object.__setattr__(self, "watertight", bool(self.watertight))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict with a ``version`` field."""
        return {"version": _REPORT_VERSION, **{k: getattr(self, k) for k in self.__dataclass_fields__}}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> MeshReport:
        """Inverse of :meth:`to_dict`.

        Raises
        ------
        InputError
            Another version, missing or unknown keys, invalid values.
        """
        d = dict(data)
        version = d.pop("version", None)
        if version != _REPORT_VERSION:
            raise InputError(f"MeshReport: expected version {_REPORT_VERSION}, got {version!r}")
        known = set(cls.__dataclass_fields__)
        if set(d) != known:
            raise InputError(f"MeshReport: expected the keys {sorted(known)}, got {sorted(d)}")
        return cls(**d)


# --------------------------------------------------------------------------- Open3D conversions


def _cloud_to_open3d(cloud: PointCloudData) -> Any:
    import open3d as o3d

    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(cloud.points_mm))
    if cloud.colors is not None:
        pc.colors = o3d.utility.Vector3dVector(cloud.colors.astype(np.float64) / 255.0)
    if cloud.normals is not None:
        pc.normals = o3d.utility.Vector3dVector(cloud.normals)
    return pc


def mesh_to_open3d(mesh: MeshData) -> Any:
    """An ``open3d.geometry.TriangleMesh`` with the vertices, triangles, colours and normals of ``mesh``."""
    import open3d as o3d

    m = o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(mesh.vertices_mm), o3d.utility.Vector3iVector(mesh.triangles.astype(np.int32))
    )
    if mesh.colors is not None:
        m.vertex_colors = o3d.utility.Vector3dVector(mesh.colors.astype(np.float64) / 255.0)
    if mesh.normals is not None:
        m.vertex_normals = o3d.utility.Vector3dVector(mesh.normals)
    return m


def mesh_from_open3d(m: Any, *, colors: bool, frame: str | None = None, comments: tuple[str, ...] = ()) -> MeshData:
    """A :class:`MeshData` from an ``open3d.geometry.TriangleMesh`` (colours only if ``colors``)."""
    vertices = np.asarray(m.vertices, dtype=np.float64).copy()
    triangles = np.asarray(m.triangles, dtype=np.int64).copy()
    col = None
    if colors and m.has_vertex_colors():
        col = np.clip(np.rint(np.asarray(m.vertex_colors) * 255.0), 0, 255).astype(np.uint8)
    normals = None
    if m.has_vertex_normals() and len(vertices):
        normals = np.asarray(m.vertex_normals, dtype=np.float64).copy()
    return MeshData(vertices, triangles, colors=col, normals=normals, comments=comments, frame=frame)


# --------------------------------------------------------------------------- meshing


def _mean_spacing(pc: Any) -> float:
    spacing = np.asarray(pc.compute_nearest_neighbor_distance())
    spacing = spacing[np.isfinite(spacing) & (spacing > 0)]
    if spacing.size == 0:
        raise InputError("cloud: all points coincide; cannot build a surface")
    return float(np.mean(spacing))


def _prepare(cloud: PointCloudData, settings: MeshSettings) -> tuple[Any, float]:
    import open3d as o3d

    pc = _cloud_to_open3d(cloud)
    if settings.voxel_mm is not None:
        pc = pc.voxel_down_sample(settings.voxel_mm)
    if len(pc.points) < _MIN_POINTS:
        raise InputError(f"cloud: expected at least {_MIN_POINTS} points to mesh, got {len(pc.points)}")
    spacing = _mean_spacing(pc)
    if not pc.has_normals():
        radius = settings.normal_radius_mm if settings.normal_radius_mm is not None else 3.0 * spacing
        pc.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=radius, max_nn=int(settings.normal_neighbors)))
    pc.orient_normals_towards_camera_location(np.asarray(settings.viewpoint_mm, dtype=np.float64))
    pc.normalize_normals()
    return pc, spacing


def _poisson(pc: Any, spacing: float, settings: MeshSettings) -> Any:
    import open3d as o3d

    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        m, densities = o3d.geometry.TriangleMesh.create_from_point_cloud_poisson(pc, depth=int(settings.poisson_depth))
    remove = np.zeros(len(m.vertices), dtype=bool)
    dens = np.asarray(densities)
    if settings.density_quantile > 0 and dens.size:
        remove |= dens < np.quantile(dens, settings.density_quantile)
    if settings.trim_distance_factor is not None and len(m.vertices):
        from scipy.spatial import cKDTree

        dist, _ = cKDTree(np.asarray(pc.points)).query(np.asarray(m.vertices), k=1)
        remove |= dist > settings.trim_distance_factor * spacing
    m.remove_vertices_by_mask(remove.tolist())
    # Marching cubes leaves slivers whose corners nearly coincide with other vertices; they cross
    # their neighbours. Merging vertices closer than a thousandth of the spacing removes them.
    m.merge_close_vertices(_SLIVER_MERGE * spacing)
    return m


def _ball_pivoting(pc: Any, spacing: float, settings: MeshSettings) -> Any:
    import open3d as o3d

    radii = o3d.utility.DoubleVector([r * spacing for r in settings.ball_radii])
    return o3d.geometry.TriangleMesh.create_from_point_cloud_ball_pivoting(pc, radii)


def _fill_holes(m: Any, hole_mm: float) -> Any:
    """Triangulate holes up to ``hole_mm`` (Open3D's tensor ``fill_holes``), keeping our own vertices.

    The filter adds triangles between existing vertices only; the vertex positions it hands
    back are not reliable (they come back altered in Open3D 0.18 - 0.20), so only its
    triangles are taken, and the mesh is left as it was if they name vertices it lacks.
    """
    import open3d as o3d

    n_vertices = len(m.vertices)
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        filled = o3d.t.geometry.TriangleMesh.from_legacy(m).fill_holes(hole_size=hole_mm)
    triangles = filled.triangle.indices.numpy().astype(np.int64)
    if triangles.size == 0 or triangles.min() < 0 or triangles.max() >= n_vertices:
        return m
    m.triangles = o3d.utility.Vector3iVector(triangles.astype(np.int32))
    m.triangle_normals = o3d.utility.Vector3dVector()  # stale; recomputed with the vertex normals
    return m


def _keep_largest(m: Any) -> Any:
    if len(m.triangles) == 0:
        return m
    labels, counts, _ = m.cluster_connected_triangles()
    labels = np.asarray(labels)
    keep = int(np.argmax(np.asarray(counts)))
    m.remove_triangles_by_mask(labels != keep)
    m.remove_unreferenced_vertices()
    return m


def mesh_cloud(cloud: PointCloudData, settings: MeshSettings | None = None) -> MeshData:
    """Build a triangle mesh from a point cloud.

    Parameters
    ----------
    cloud : PointCloudData
        Points in mm (colours and normals used when present). A camera-frame scan
        cloud sees its camera at the origin, the default ``settings.viewpoint_mm``.
    settings : MeshSettings, optional
        Method and parameters; the defaults build a screened Poisson surface trimmed
        to the data.

    Returns
    -------
    MeshData
        Vertices (mm) in the cloud's frame, triangles, vertex normals, and vertex
        colours when the cloud has colours. Comments and frame are the cloud's.

    Raises
    ------
    InputError
        Fewer than 10 points (after down-sampling), all points coincident, a
        ``settings`` that is not a :class:`MeshSettings`.

    Examples
    --------
    >>> import numpy as np
    >>> from lightscan.cloud.io import PointCloudData
    >>> u, v = np.meshgrid(np.linspace(-20, 20, 41), np.linspace(-20, 20, 41))
    >>> cloud = PointCloudData(np.column_stack([u.ravel(), v.ravel(), np.full(u.size, 500.0)]))
    >>> mesh = mesh_cloud(cloud, MeshSettings(method="ball_pivoting"))
    >>> mesh.n_triangles > 2000
    True
    """
    settings = MeshSettings() if settings is None else settings
    if not isinstance(settings, MeshSettings):
        raise InputError(f"settings: expected a MeshSettings, got {type(settings).__name__}")
    if not isinstance(cloud, PointCloudData):
        raise InputError(f"cloud: expected a PointCloudData, got {type(cloud).__name__}")
    pc, spacing = _prepare(cloud, settings)
    m = _poisson(pc, spacing, settings) if settings.method == "poisson" else _ball_pivoting(pc, spacing, settings)
    m.remove_degenerate_triangles()
    m.remove_duplicated_triangles()
    m.remove_unreferenced_vertices()
    if settings.fill_holes_mm is not None and len(m.triangles):
        m = _fill_holes(m, settings.fill_holes_mm)
    if settings.keep_largest_component:
        m = _keep_largest(m)
    if len(m.triangles):
        m.compute_vertex_normals()
    return mesh_from_open3d(m, colors=cloud.colors is not None, frame=cloud.frame, comments=cloud.comments)


#: Triangles per block of the self-intersection test (Open3D's test is quadratic in a block).
_TRIANGLES_PER_BLOCK = 1500
#: On average a triangle may be tested in at most this many blocks.
_MAX_BLOCKS_PER_TRIANGLE = 8


def _is_self_intersecting(mesh: MeshData) -> bool:
    """Open3D's ``is_self_intersecting`` on spatial blocks of the mesh.

    Two crossing triangles have overlapping bounding boxes that both contain a point of
    their crossing, so both are in the block holding that point: testing each block
    (every triangle whose box touches it) finds every crossing that one test of the
    whole mesh finds, at a fraction of the quadratic cost.
    """
    import open3d as o3d

    corners = mesh.vertices_mm[mesh.triangles]  # (F, 3, 3)
    lo, hi = corners.min(axis=1), corners.max(axis=1)
    span = np.maximum(hi.max(axis=0) - lo.min(axis=0), 1e-9)
    n_blocks = max(1.0, mesh.n_triangles / _TRIANGLES_PER_BLOCK)
    # Blocks of equal edge over a roughly two-dimensional surface: cells ~ span^2 / edge^2.
    area = np.sort(span)[1:].prod()
    edge = max(float(np.sqrt(area / n_blocks)), float(span.max()) * 1e-6)
    origin = lo.min(axis=0)
    while True:
        # A triangle goes to every block its box touches (triangles are small: mostly one). Large
        # triangles against small blocks would multiply the work: then the blocks grow.
        shape = np.maximum(np.ceil(span / edge).astype(np.int64), 1)
        first = np.clip(np.floor((lo - origin) / edge).astype(np.int64), 0, shape - 1)
        last = np.clip(np.floor((hi - origin) / edge).astype(np.int64), 0, shape - 1)
        dims = last - first + 1
        counts = dims.prod(axis=1)
        if counts.sum() <= _MAX_BLOCKS_PER_TRIANGLE * mesh.n_triangles:
            break
        edge *= 2.0
    vertices = o3d.utility.Vector3dVector(mesh.vertices_mm)
    owner = np.repeat(np.arange(mesh.n_triangles), counts)
    offset = np.arange(owner.size) - np.repeat(np.cumsum(counts) - counts, counts)
    d = dims[owner]
    di, rem = np.divmod(offset, d[:, 1] * d[:, 2])
    dj, dk = np.divmod(rem, d[:, 2])
    cell = np.ravel_multi_index(tuple((first[owner] + np.column_stack([di, dj, dk])).T), tuple(shape))
    order = np.argsort(cell, kind="stable")
    bounds = np.flatnonzero(np.diff(cell[order])) + 1
    cells = np.split(owner[order], bounds)
    for members in cells:
        if len(members) < 2:
            continue
        block = o3d.geometry.TriangleMesh(
            vertices, o3d.utility.Vector3iVector(mesh.triangles[members].astype(np.int32))
        )
        if block.is_self_intersecting():
            return True
    return False


def mesh_report(mesh: MeshData) -> MeshReport:
    """Components, manifoldness, holes and self-intersections of a mesh.

    Parameters
    ----------
    mesh : MeshData

    Returns
    -------
    MeshReport

    Raises
    ------
    InputError
        ``mesh`` is not a :class:`MeshData`.
    """
    if not isinstance(mesh, MeshData):
        raise InputError(f"mesh: expected a MeshData, got {type(mesh).__name__}")
    m = mesh_to_open3d(mesh)
    n_tri = mesh.n_triangles
    if n_tri:
        _, counts, _ = m.cluster_connected_triangles()
        counts = np.asarray(counts)
        n_components, largest = int(counts.size), int(counts.max())
    else:
        n_components, largest = 0, 0
    edges = np.sort(mesh.triangles[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    _, edge_use = np.unique(edges, axis=0, return_counts=True) if n_tri else (None, np.zeros(0, int))
    self_intersecting = _is_self_intersecting(mesh) if n_tri else False
    non_manifold_edges = int(np.count_nonzero(edge_use > 2))
    boundary = int(np.count_nonzero(edge_use == 1))
    return MeshReport(
        n_vertices=mesh.n_vertices,
        n_triangles=n_tri,
        n_components=n_components,
        largest_component_triangles=largest,
        largest_component_fraction=largest / n_tri if n_tri else 0.0,
        non_manifold_edges=non_manifold_edges,
        non_manifold_vertices=len(np.asarray(m.get_non_manifold_vertices())) if n_tri else 0,
        boundary_edges=boundary,
        self_intersecting=self_intersecting,
        watertight=bool(n_tri and boundary == 0 and non_manifold_edges == 0 and not self_intersecting),
        area_mm2=float(m.get_surface_area()) if n_tri else 0.0,
    )
