"""Scene objects of the virtual rig and exact ray casting against them.

Every object lives in the world frame (mm) and has an ``albedo``: a scalar in [0, 1]
(grey) or an RGB triple (reflectance in the bands of the projector's red, green and blue
primaries). :class:`Plane`, :class:`Sphere` and :class:`Box` may also carry a
``texture`` (:mod:`lightscan.sim.textures`) giving an RGB albedo per hit point in the
object's own frame (mm). The
primitives (:class:`Plane`, :class:`Sphere`, :class:`Box`, :class:`Cylinder`) are
intersected analytically in float64; :class:`MeshObject` is ray cast with Open3D's
``RaycastingScene`` (float32) and the distance is then recomputed in float64 on the
triangle that was hit, so every hit point lies on its surface to ~1e-12 mm.

All intersection routines take ray origins ``(N, 3)`` and directions ``(N, 3)`` in the
world frame; directions are normalized internally, so ``t_mm`` is a distance in mm.
Normals returned by :meth:`Scene.intersect` are unit vectors facing the ray origin
(``n . d <= 0``): surfaces are two-sided.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Protocol, runtime_checkable

import numpy as np

from lightscan._core.errors import FileFormatError, InputError, MissingFileError, ShapeError
from lightscan._core.validation import check_choice, check_positive, check_range, check_shape
from lightscan.geometry.pose import Pose
from lightscan.sim.textures import DEFAULT_PATCH_COLOURS, ColourPatches, Texture, check_rgb

__all__ = [
    "Box",
    "Cylinder",
    "Hit",
    "MONO_RESPONSE_RGB",
    "MeshObject",
    "Plane",
    "Scene",
    "SceneObject",
    "Sphere",
    "dumbbell",
    "make_scene",
    "step_block",
]

SCENE_NAMES = ("plane", "sphere", "steps", "dumbbell", "mesh", "textured", "pcb", "step_gauge")
#: Relative response of a monochrome sensor to the projector's red, green and blue primaries
#: (Rec. 601 luma weights, summing to 1): a grey albedo of a colour surface as a mono camera sees it.
MONO_RESPONSE_RGB = (0.299, 0.587, 0.114)
_PARALLEL_EPS = 1e-15  # |n . d| below which a ray counts as parallel to a plane
_MESH_SUFFIXES = (".ply", ".obj", ".stl")


# -- helpers ------------------------------------------------------------------------------------------------------------
def _as_vector(value: Any, name: str) -> np.ndarray:
    v = check_shape(np.asarray(value, dtype=np.float64).reshape(-1), (3,), name).copy()
    if not np.all(np.isfinite(v)):
        raise InputError(f"{name}: expected finite values, got {v.tolist()}")
    v.setflags(write=False)
    return v


def _as_unit(value: Any, name: str) -> np.ndarray:
    v = np.array(_as_vector(value, name))
    norm = np.linalg.norm(v)
    if norm == 0:
        raise InputError(f"{name}: expected a non-zero vector, got {v.tolist()}")
    v /= norm
    v.setflags(write=False)
    return v


def _albedo_value(value: Any, name: str) -> float | tuple[float, float, float]:
    """A scalar albedo in [0, 1] as a float, an RGB triple as a tuple of three floats."""
    if np.ndim(value) == 0:
        return float(check_range(value, 0.0, 1.0, name))
    return check_rgb(value, name)


def _check_albedo(obj: Any) -> None:
    object.__setattr__(obj, "albedo", _albedo_value(obj.albedo, f"{type(obj).__name__}.albedo"))
    texture = getattr(obj, "texture", None)
    if texture is not None and not isinstance(texture, Texture):
        raise InputError(
            f"{type(obj).__name__}.texture: expected a texture with rgb_at (e.g. ColourPatches), "
            f"got {type(texture).__name__}"
        )


def _constant_albedo(albedo: float | tuple[float, float, float], m: int) -> np.ndarray:
    """``(M,)`` for a grey albedo, ``(M, 3)`` for an RGB one."""
    if isinstance(albedo, tuple):
        return np.broadcast_to(np.asarray(albedo, dtype=np.float64), (m, 3)).copy()
    return np.full(m, albedo)


def _check_rays(origins: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    d = check_shape(np.asarray(dirs, dtype=np.float64), (None, 3), "dirs")
    o = np.asarray(origins, dtype=np.float64)
    if o.shape == (3,):
        o = np.broadcast_to(o, d.shape)
    check_shape(o, (d.shape[0], 3), "origins")
    if not np.all(np.isfinite(o)):
        raise InputError("origins: expected finite coordinates")
    norm = np.linalg.norm(d, axis=1, keepdims=True)
    if np.any(norm == 0) or not np.all(np.isfinite(norm)):
        raise InputError("dirs: expected finite, non-zero direction vectors")
    return o, d / norm


def _rotate(rotation: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``v @ rotation.T`` for ``(N, 3)`` without BLAS (its threads stall on busy machines; 3x3 needs none)."""
    out = np.empty_like(v)
    for i in range(3):
        np.multiply(v[:, 0], rotation[i, 0], out=out[:, i])
        out[:, i] += v[:, 1] * rotation[i, 1]
        out[:, i] += v[:, 2] * rotation[i, 2]
    return out


def _dot(v: np.ndarray, w: np.ndarray) -> np.ndarray:
    """``v @ w`` for ``(N, 3)`` and ``(3,)``, BLAS-free like :func:`_rotate`."""
    return v[:, 0] * w[0] + v[:, 1] * w[1] + v[:, 2] * w[2]


def _apply(pose: Pose, points: np.ndarray) -> np.ndarray:
    """``pose.apply(points)`` for ``(N, 3)``, BLAS-free like :func:`_rotate`."""
    out = _rotate(pose.rotation, points)
    out += pose.translation_mm
    return out


def _miss(n: int) -> tuple[np.ndarray, np.ndarray]:
    return np.full(n, np.inf), np.zeros((n, 3))


def _in_plane_axes(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors spanning the plane: ``e2`` is world +y projected onto it (or +z), ``e1 = e2 x n``."""
    for ref in (np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0])):
        e2 = ref - normal * (ref @ normal)
        norm = np.linalg.norm(e2)
        if norm > 1e-6:
            e2 = e2 / norm
            return np.cross(e2, normal), e2
    raise AssertionError("unreachable: +y and +z cannot both be parallel to a unit normal")


# -- objects ------------------------------------------------------------------------------------------------------------
@runtime_checkable
class SceneObject(Protocol):
    """Anything that can be ray cast: ``intersect`` returns ``(t_mm (N,), normals (N, 3))``.

    ``albedo`` is a scalar in [0, 1] or an RGB triple. An object may also have a method
    ``albedo_at(points_mm (M, 3)) -> (M,) or (M, 3)`` giving the grey or RGB albedo of each
    of its hit points (a texture); ``albedo`` is then a representative value.
    """

    albedo: float | tuple[float, float, float]

    def intersect(self, origins: np.ndarray, dirs: np.ndarray, t_min: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Nearest hit with ``t > t_min`` along unit ``dirs``; ``inf`` and zero normals where none."""
        ...


@dataclass(frozen=True)
class Plane:
    """A plane through ``point_mm`` with unit ``normal``; a square of half side ``half_extent_mm`` if bounded.

    The square's sides follow the in-plane axes ``e2`` (world +y projected onto the plane,
    or world +z when the normal is along y) and ``e1 = e2 x normal``; for a plane facing the
    camera these are the camera's x and y axes.

    A ``texture`` is indexed by ``(s, t) = ((p - point_mm) . e1, (p - point_mm) . e2)`` in mm.
    """

    point_mm: np.ndarray
    normal: np.ndarray
    albedo: float | tuple[float, float, float] = 0.9
    half_extent_mm: float | None = None
    texture: Texture | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "point_mm", _as_vector(self.point_mm, "Plane.point_mm"))
        object.__setattr__(self, "normal", _as_unit(self.normal, "Plane.normal"))
        _check_albedo(self)
        if self.half_extent_mm is not None:
            object.__setattr__(self, "half_extent_mm", check_positive(self.half_extent_mm, "Plane.half_extent_mm"))

    def intersect(self, origins: np.ndarray, dirs: np.ndarray, t_min: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        n = self.normal
        denom = _dot(dirs, n)
        dist = _dot(self.point_mm - origins, n)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(np.abs(denom) > _PARALLEL_EPS, dist / denom, np.inf)
        t = np.where(t > t_min, t, np.inf)
        if self.half_extent_mm is not None:
            e1, e2 = _in_plane_axes(n)
            finite = np.isfinite(t)
            rel = np.where(finite[:, None], origins + np.where(finite, t, 0.0)[:, None] * dirs - self.point_mm, 0.0)
            inside = (np.abs(_dot(rel, e1)) <= self.half_extent_mm) & (np.abs(_dot(rel, e2)) <= self.half_extent_mm)
            t = np.where(inside, t, np.inf)
        normals = np.broadcast_to(n, dirs.shape).copy()
        return t, normals

    def texture_coords(self, points_mm: np.ndarray) -> np.ndarray:
        """``(M, 2)`` texture coordinates ``(s, t)`` in mm of points on the plane."""
        e1, e2 = _in_plane_axes(self.normal)
        rel = np.asarray(points_mm, dtype=np.float64) - self.point_mm
        return np.stack([_dot(rel, e1), _dot(rel, e2)], axis=1)

    def albedo_at(self, points_mm: np.ndarray) -> np.ndarray:
        """Albedo of points on the plane: ``(M,)`` grey, or ``(M, 3)`` RGB (an RGB albedo or a texture)."""
        if self.texture is None:
            return _constant_albedo(self.albedo, len(points_mm))
        return np.asarray(self.texture.rgb_at(self.texture_coords(points_mm)), dtype=np.float64)


@dataclass(frozen=True)
class Sphere:
    """A sphere of radius ``radius_mm`` centred at ``center_mm``.

    A ``texture`` is indexed by ``(s, t) = (x - cx, y - cy)`` in mm (world axes): it is
    projected onto the sphere along world z, as a slide seen from the default camera.
    """

    center_mm: np.ndarray
    radius_mm: float
    albedo: float | tuple[float, float, float] = 0.9
    texture: Texture | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "center_mm", _as_vector(self.center_mm, "Sphere.center_mm"))
        object.__setattr__(self, "radius_mm", check_positive(self.radius_mm, "Sphere.radius_mm"))
        _check_albedo(self)

    def intersect(self, origins: np.ndarray, dirs: np.ndarray, t_min: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        oc = origins - self.center_mm
        b = np.einsum("ij,ij->i", oc, dirs)  # t of the closest approach is -b
        perp = oc - b[:, None] * dirs  # closest-approach offset: stable discriminant r^2 - |perp|^2
        disc = self.radius_mm**2 - np.einsum("ij,ij->i", perp, perp)
        hit = disc >= 0
        root = np.sqrt(np.where(hit, disc, 0.0))
        t_near = np.where(hit, -b - root, np.inf)
        t_far = np.where(hit, -b + root, np.inf)
        t = np.where(t_near > t_min, t_near, np.where(t_far > t_min, t_far, np.inf))
        finite = np.isfinite(t)
        points = origins + np.where(finite, t, 0.0)[:, None] * dirs
        normals = np.where(finite[:, None], (points - self.center_mm) / self.radius_mm, 0.0)
        return t, normals

    def texture_coords(self, points_mm: np.ndarray) -> np.ndarray:
        """``(M, 2)`` texture coordinates ``(s, t)`` in mm (world x and y relative to the centre)."""
        rel = np.asarray(points_mm, dtype=np.float64) - self.center_mm
        return np.ascontiguousarray(rel[:, :2])

    def albedo_at(self, points_mm: np.ndarray) -> np.ndarray:
        """Albedo of points on the sphere: ``(M,)`` grey, or ``(M, 3)`` RGB (an RGB albedo or a texture)."""
        if self.texture is None:
            return _constant_albedo(self.albedo, len(points_mm))
        return np.asarray(self.texture.rgb_at(self.texture_coords(points_mm)), dtype=np.float64)


@dataclass(frozen=True)
class Box:
    """A rectangular box of edge lengths ``size_mm`` (x, y, z of its own frame), centred on that frame's origin.

    ``world_from_box`` places it in the world. A ``texture`` is indexed on each face by
    the face's two in-plane box coordinates in mm (x, y on the z faces; x, z on the y
    faces; y, z on the x faces), measured from the box centre.
    """

    size_mm: np.ndarray
    world_from_box: Pose = field(default_factory=Pose)
    albedo: float | tuple[float, float, float] = 0.9
    texture: Texture | None = None

    def __post_init__(self) -> None:
        size = _as_vector(self.size_mm, "Box.size_mm")
        if np.any(size <= 0):
            raise InputError(f"Box.size_mm: expected three lengths > 0, got {size.tolist()}")
        object.__setattr__(self, "size_mm", size)
        if not isinstance(self.world_from_box, Pose):
            raise InputError(f"Box.world_from_box: expected a Pose, got {type(self.world_from_box).__name__}")
        _check_albedo(self)

    def intersect(self, origins: np.ndarray, dirs: np.ndarray, t_min: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        box_from_world = self.world_from_box.inverse()
        o = _apply(box_from_world, origins)
        d = _rotate(box_from_world.rotation, dirs)
        half = 0.5 * self.size_mm
        n = o.shape[0]
        t_enter = np.full(n, -np.inf)
        t_exit = np.full(n, np.inf)
        axis_enter = np.zeros(n, dtype=np.intp)
        axis_exit = np.zeros(n, dtype=np.intp)
        for k in range(3):
            dk, ok = d[:, k], o[:, k]
            parallel = dk == 0
            with np.errstate(divide="ignore", invalid="ignore"):
                t1 = (-half[k] - ok) / dk
                t2 = (half[k] - ok) / dk
            lo = np.where(parallel, np.where(np.abs(ok) <= half[k], -np.inf, np.inf), np.minimum(t1, t2))
            hi = np.where(parallel, np.where(np.abs(ok) <= half[k], np.inf, -np.inf), np.maximum(t1, t2))
            new_enter = lo > t_enter
            t_enter = np.where(new_enter, lo, t_enter)
            axis_enter = np.where(new_enter, k, axis_enter)
            new_exit = hi < t_exit
            t_exit = np.where(new_exit, hi, t_exit)
            axis_exit = np.where(new_exit, k, axis_exit)
        hit = t_enter <= t_exit
        use_enter = hit & (t_enter > t_min)
        use_exit = hit & ~use_enter & (t_exit > t_min)
        t = np.where(use_enter, t_enter, np.where(use_exit, t_exit, np.inf))
        axis = np.where(use_enter, axis_enter, axis_exit)
        normals_box = np.zeros((n, 3))
        rows = np.flatnonzero(np.isfinite(t))
        # outward normal of the face that was hit: sign of the hit point's coordinate on that axis
        points_box = o[rows] + t[rows, None] * d[rows]
        normals_box[rows, axis[rows]] = np.sign(points_box[np.arange(rows.size), axis[rows]])
        return t, _rotate(self.world_from_box.rotation, normals_box)

    def texture_coords(self, points_mm: np.ndarray) -> np.ndarray:
        """``(M, 2)`` texture coordinates in mm of points on the box's faces (see the class notes)."""
        local = _apply(self.world_from_box.inverse(), np.asarray(points_mm, dtype=np.float64))
        face_axis = np.argmax(np.abs(local) / (0.5 * self.size_mm), axis=1)
        others = np.array([[1, 2], [0, 2], [0, 1]])[face_axis]
        rows = np.arange(local.shape[0])
        return np.stack([local[rows, others[:, 0]], local[rows, others[:, 1]]], axis=1)

    def albedo_at(self, points_mm: np.ndarray) -> np.ndarray:
        """Albedo of points on the box: ``(M,)`` grey, or ``(M, 3)`` RGB (an RGB albedo or a texture)."""
        if self.texture is None:
            return _constant_albedo(self.albedo, len(points_mm))
        return np.asarray(self.texture.rgb_at(self.texture_coords(points_mm)), dtype=np.float64)


@dataclass(frozen=True)
class Cylinder:
    """A finite cylinder with flat caps: radius ``radius_mm``, length ``length_mm`` along its frame's z axis.

    The cylinder is centred on the origin of its frame; ``world_from_cylinder`` places it.
    """

    radius_mm: float
    length_mm: float
    world_from_cylinder: Pose = field(default_factory=Pose)
    albedo: float | tuple[float, float, float] = 0.9

    def __post_init__(self) -> None:
        object.__setattr__(self, "radius_mm", check_positive(self.radius_mm, "Cylinder.radius_mm"))
        object.__setattr__(self, "length_mm", check_positive(self.length_mm, "Cylinder.length_mm"))
        if not isinstance(self.world_from_cylinder, Pose):
            raise InputError(
                f"Cylinder.world_from_cylinder: expected a Pose, got {type(self.world_from_cylinder).__name__}"
            )
        _check_albedo(self)

    def intersect(self, origins: np.ndarray, dirs: np.ndarray, t_min: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        cyl_from_world = self.world_from_cylinder.inverse()
        o = _apply(cyl_from_world, origins)
        d = _rotate(cyl_from_world.rotation, dirs)
        r, half = self.radius_mm, 0.5 * self.length_mm
        n = o.shape[0]
        candidates = np.full((n, 4), np.inf)
        # side: 2D circle test with a stable discriminant (closest approach in the xy plane)
        s = np.hypot(d[:, 0], d[:, 1])
        side = s > 1e-12
        with np.errstate(divide="ignore", invalid="ignore"):
            d2 = d[:, :2] / np.where(side, s, 1.0)[:, None]
        b = np.einsum("ij,ij->i", o[:, :2], d2)
        perp = o[:, :2] - b[:, None] * d2
        disc = r * r - np.einsum("ij,ij->i", perp, perp)
        ok = side & (disc >= 0)
        root = np.sqrt(np.where(ok, disc, 0.0))
        safe_s = np.where(side, s, 1.0)
        for col, sign in ((0, -1.0), (1, 1.0)):
            t = np.where(ok, (-b + sign * root) / safe_s, np.inf)
            z = o[:, 2] + np.where(np.isfinite(t), t, 0.0) * d[:, 2]
            candidates[:, col] = np.where(np.abs(z) <= half, t, np.inf)
        # caps
        for col, zc in ((2, -half), (3, half)):
            with np.errstate(divide="ignore", invalid="ignore"):
                t = np.where(d[:, 2] != 0, (zc - o[:, 2]) / d[:, 2], np.inf)
            xy = o[:, :2] + np.where(np.isfinite(t), t, 0.0)[:, None] * d[:, :2]
            candidates[:, col] = np.where(np.einsum("ij,ij->i", xy, xy) <= r * r, t, np.inf)
        candidates = np.where(candidates > t_min, candidates, np.inf)
        which = np.argmin(candidates, axis=1)
        t = candidates[np.arange(n), which]
        finite = np.isfinite(t)
        p = o + np.where(finite, t, 0.0)[:, None] * d
        normals = np.zeros((n, 3))
        on_side = finite & (which < 2)
        normals[on_side, :2] = p[on_side, :2] / r
        normals[finite & (which == 2), 2] = -1.0
        normals[finite & (which == 3), 2] = 1.0
        return t, _rotate(self.world_from_cylinder.rotation, normals)


class MeshObject:
    """A triangle mesh, ray cast with Open3D and refined in float64 on the triangle hit.

    Parameters
    ----------
    vertices : (N, 3) array_like
        Vertex positions in the world frame (mm).
    triangles : (M, 3) array_like of int
        Vertex indices of each triangle.
    albedo : float or (3,) sequence of float
        Diffuse reflectance in [0, 1], grey or RGB.

    Raises
    ------
    ShapeError
        If ``vertices`` or ``triangles`` have the wrong shape.
    InputError
        If an index is out of range, there are no triangles or values are not finite.
    """

    def __init__(self, vertices: Any, triangles: Any, albedo: float | tuple[float, float, float] = 0.9) -> None:
        v = check_shape(np.asarray(vertices, dtype=np.float64), (None, 3), "MeshObject.vertices").copy()
        tri = check_shape(np.asarray(triangles), (None, 3), "MeshObject.triangles")
        if not np.issubdtype(tri.dtype, np.integer):
            raise InputError(f"MeshObject.triangles: expected integer indices, got dtype {tri.dtype}")
        if tri.shape[0] == 0:
            raise InputError("MeshObject.triangles: expected at least one triangle, got none")
        if not np.all(np.isfinite(v)):
            raise InputError("MeshObject.vertices: expected finite coordinates")
        if tri.min() < 0 or tri.max() >= v.shape[0]:
            raise InputError(
                f"MeshObject.triangles: indices must lie in [0, {v.shape[0] - 1}], got [{tri.min()}, {tri.max()}]"
            )
        self.vertices = v
        self.triangles = tri.astype(np.int64)
        self.vertices.setflags(write=False)
        self.triangles.setflags(write=False)
        self.albedo = _albedo_value(albedo, "MeshObject.albedo")
        self._offset = 0.5 * (v.min(axis=0) + v.max(axis=0))  # cast in a local frame for float32 precision
        self._raycaster: Any = None

    def __repr__(self) -> str:
        return (
            f"MeshObject({self.vertices.shape[0]} vertices, {self.triangles.shape[0]} triangles, albedo={self.albedo})"
        )

    @classmethod
    def from_file(cls, path: str | Path, albedo: float | tuple[float, float, float] = 0.9) -> MeshObject:
        """Read a triangle mesh (PLY, OBJ or STL, coordinates in mm) with Open3D.

        Raises
        ------
        MissingFileError
            If ``path`` does not exist.
        FileFormatError
            If the suffix is not .ply/.obj/.stl, or the file holds no triangles.
        """
        import open3d as o3d

        p = Path(path)
        if not p.is_file():
            raise MissingFileError(f"mesh file: {str(p)!r} does not exist")
        if p.suffix.lower() not in _MESH_SUFFIXES:
            raise FileFormatError(
                f"mesh file {str(p)!r}: expected one of {', '.join(_MESH_SUFFIXES)}, got {p.suffix!r}"
            )
        with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
            mesh = o3d.io.read_triangle_mesh(p)
        vertices = np.asarray(mesh.vertices, dtype=np.float64)
        triangles = np.asarray(mesh.triangles, dtype=np.int64)
        if triangles.shape[0] == 0 or vertices.shape[0] == 0:
            raise FileFormatError(f"mesh file {str(p)!r}: no triangles could be read")
        return cls(vertices, triangles, albedo=albedo)

    def _scene(self) -> Any:
        if self._raycaster is None:
            import open3d as o3d

            scene = o3d.t.geometry.RaycastingScene()
            verts = o3d.core.Tensor((self.vertices - self._offset).astype(np.float32))  # type: ignore[call-overload]
            tris = o3d.core.Tensor(self.triangles.astype(np.uint32))  # type: ignore[call-overload]
            scene.add_triangles(verts, tris)
            self._raycaster = scene
        return self._raycaster

    def intersect(self, origins: np.ndarray, dirs: np.ndarray, t_min: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        import open3d as o3d

        n = origins.shape[0]
        if n == 0:
            return _miss(0)
        start = origins + t_min * dirs - self._offset
        rays = np.concatenate([start, dirs], axis=1).astype(np.float32)
        result = self._scene().cast_rays(o3d.core.Tensor(rays))  # type: ignore[call-overload]
        t32 = result["t_hit"].numpy()
        prim = result["primitive_ids"].numpy().astype(np.int64)
        t = np.full(n, np.inf)
        normals = np.zeros((n, 3))
        rows = np.flatnonzero(np.isfinite(t32))
        if rows.size == 0:
            return t, normals
        tri = self.triangles[prim[rows]]
        a, b, c = self.vertices[tri[:, 0]], self.vertices[tri[:, 1]], self.vertices[tri[:, 2]]
        nrm = np.cross(b - a, c - a)
        nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
        denom = np.einsum("ij,ij->i", dirs[rows], nrm)
        with np.errstate(divide="ignore", invalid="ignore"):
            t64 = np.einsum("ij,ij->i", a - origins[rows], nrm) / denom
        good = np.isfinite(t64) & (t64 > t_min)
        t[rows[good]] = t64[good]
        normals[rows[good]] = nrm[good]
        return t, normals


# -- compound objects -----------------------------------------------------------------------------------------------------
def step_block(
    world_from_block: Pose,
    *,
    step_heights_mm: Sequence[float] = (5.0, 10.0, 15.0),
    step_width_mm: float = 20.0,
    depth_mm: float = 60.0,
    base_height_mm: float = 10.0,
    albedo: float = 0.9,
) -> tuple[Box, ...]:
    """A staircase of boxes standing on a base block.

    In the block frame the base's bottom face is the plane z = 0 centred on the origin,
    heights grow along +z, and the steps follow each other along +x (step ``i`` is a box
    ``step_width_mm`` wide whose top is at ``base_height_mm + step_heights_mm[i]``); ``y``
    runs along the steps (``depth_mm``).

    Returns
    -------
    tuple of Box
        The base first, then one box per step.
    """
    heights = [check_positive(h, "step_heights_mm") for h in step_heights_mm]
    if not heights:
        raise InputError("step_heights_mm: expected at least one step height, got none")
    w = check_positive(step_width_mm, "step_width_mm")
    depth = check_positive(depth_mm, "depth_mm")
    base_h = check_positive(base_height_mm, "base_height_mm")
    total = w * len(heights)
    boxes = [
        Box(
            np.array([total, depth, base_h]),
            world_from_block @ Pose(np.eye(3), np.array([0.0, 0.0, base_h / 2])),
            albedo,
        )
    ]
    for i, h in enumerate(heights):
        x = -total / 2 + (i + 0.5) * w
        boxes.append(
            Box(np.array([w, depth, h]), world_from_block @ Pose(np.eye(3), np.array([x, 0.0, base_h + h / 2])), albedo)
        )
    return tuple(boxes)


def dumbbell(
    center_mm: Any,
    sphere_radius_mm: float,
    gap_mm: float,
    bar_radius_mm: float,
    *,
    axis: Any = (1.0, 0.0, 0.0),
    albedo: float = 0.9,
) -> tuple[Sphere, Sphere, Cylinder]:
    """Two equal spheres joined by a bar (a ball-bar artefact).

    Parameters
    ----------
    center_mm : (3,) array_like
        Midpoint between the sphere centres (world, mm).
    sphere_radius_mm : float
    gap_mm : float
        Distance between the two sphere surfaces; the centre distance is ``2 r + gap``.
    bar_radius_mm : float
        Radius of the bar, smaller than the sphere radius.
    axis : (3,) array_like
        Direction from the first to the second sphere (world).

    Returns
    -------
    tuple
        ``(sphere_a, sphere_b, bar)``; the bar runs centre to centre.
    """
    c = _as_vector(center_mm, "center_mm")
    r = check_positive(sphere_radius_mm, "sphere_radius_mm")
    gap = check_positive(gap_mm, "gap_mm")
    rb = check_positive(bar_radius_mm, "bar_radius_mm")
    if rb >= r:
        raise InputError(f"bar_radius_mm: expected less than sphere_radius_mm={r}, got {rb}")
    a = _as_unit(axis, "axis")
    half = r + gap / 2
    # a rotation taking +z to the axis
    ref = np.array([0.0, 1.0, 0.0]) if abs(a[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(ref, a)
    x /= np.linalg.norm(x)
    y = np.cross(a, x)
    bar = Cylinder(rb, 2 * half, Pose(np.column_stack([x, y, a]), c), albedo)
    return Sphere(c - half * a, r, albedo), Sphere(c + half * a, r, albedo), bar


# -- the scene ---------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Hit:
    """Nearest intersection of each ray with a scene.

    Attributes
    ----------
    t_mm : (N,) float64
        Distance along the ray (mm), ``inf`` where nothing is hit.
    points_mm : (N, 3) float64
        World hit points, NaN where nothing is hit.
    normals : (N, 3) float64
        Unit surface normals facing the ray origin, NaN where nothing is hit.
    albedo : (N,) float64
        Grey albedo of the surface hit (for a colour surface what a mono sensor sees under
        white light: ``MONO_RESPONSE_RGB @ albedo_rgb``), NaN where nothing is hit.
    object_index : (N,) int64
        Index into ``Scene.objects``, -1 where nothing is hit.
    albedo_rgb : (N, 3) float64 or None
        RGB albedo of the surface hit (grey surfaces have three equal channels), NaN where
        nothing is hit; ``None`` when every surface hit is grey.
    """

    t_mm: np.ndarray
    points_mm: np.ndarray
    normals: np.ndarray
    albedo: np.ndarray
    object_index: np.ndarray
    albedo_rgb: np.ndarray | None = None

    @property
    def hit(self) -> np.ndarray:
        """``(N,)`` bool: the ray hit something."""
        return self.object_index >= 0


@dataclass(frozen=True)
class Scene:
    """A set of objects in the world frame (mm).

    Parameters
    ----------
    objects : sequence of SceneObject
        Planes, spheres, boxes, cylinders, meshes (anything with ``albedo`` and ``intersect``).
    """

    objects: tuple[Any, ...]

    def __post_init__(self) -> None:
        objs = tuple(self.objects)
        if not objs:
            raise InputError("Scene.objects: expected at least one object, got none")
        for i, obj in enumerate(objs):
            if not isinstance(obj, SceneObject):
                raise InputError(
                    f"Scene.objects[{i}]: expected a scene object with albedo and intersect, got {type(obj).__name__}"
                )
        object.__setattr__(self, "objects", objs)

    def intersect(self, origins: np.ndarray, dirs: np.ndarray, *, t_min: float = 0.0) -> Hit:
        """Nearest hit of each ray with any object, beyond ``t_min`` mm.

        Parameters
        ----------
        origins : (N, 3) or (3,) array_like
            Ray origins (world, mm); a single origin is shared by every ray.
        dirs : (N, 3) array_like
            Ray directions (world), normalized internally.
        t_min : float
            Hits at distances ``<= t_min`` (mm) are ignored.

        Returns
        -------
        Hit

        Raises
        ------
        ShapeError
            If the arrays are not (N, 3).
        InputError
            If a direction is zero or not finite.
        """
        o, d = _check_rays(origins, dirs)
        o = np.ascontiguousarray(np.broadcast_to(o, d.shape))
        n = d.shape[0]
        best_t = np.full(n, np.inf)
        best_n = np.full((n, 3), np.nan)
        index = np.full(n, -1, dtype=np.int64)
        for k, obj in enumerate(self.objects):
            t, normals = obj.intersect(o, d, float(t_min))
            if t.shape != (n,) or normals.shape != (n, 3):
                raise ShapeError(
                    f"Scene.objects[{k}].intersect: expected ((N,), (N, 3)) with N={n}, got {t.shape}, {normals.shape}"
                )
            closer = t < best_t
            best_t = np.where(closer, t, best_t)
            best_n[closer] = normals[closer]
            index[closer] = k
        hit = index >= 0
        points = np.where(hit[:, None], o + np.where(hit, best_t, 0.0)[:, None] * d, np.nan)
        facing = np.einsum("ij,ij->i", np.where(hit[:, None], best_n, 0.0), d)
        best_n = np.where((facing > 0)[:, None], -best_n, best_n)
        albedo, albedo_rgb = self._albedo(points, index)
        return Hit(best_t, points, best_n, albedo, index, albedo_rgb)

    def _albedo(self, points: np.ndarray, index: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """Grey ``(N,)`` and RGB ``(N, 3)`` (or ``None``: all grey) albedo of each hit point."""
        n = index.shape[0]
        grey = np.full(n, np.nan)
        rgb = np.full((n, 3), np.nan)
        coloured = False
        mono = np.asarray(MONO_RESPONSE_RGB)
        for k, obj in enumerate(self.objects):
            mine = index == k
            if not np.any(mine):
                continue
            # textured objects (calibration boards, colour patches) give the albedo of each hit point
            albedo_at = getattr(obj, "albedo_at", None)
            m = int(mine.sum())
            if albedo_at is None:
                values = np.asarray(obj.albedo, dtype=np.float64)
                values = np.broadcast_to(values, (m,) if values.ndim == 0 else (m, 3))
            else:
                values = np.asarray(albedo_at(points[mine]), dtype=np.float64)
            if values.shape == (m,):
                grey[mine] = values
                rgb[mine] = values[:, None]
            elif values.shape == (m, 3):
                coloured = True
                rgb[mine] = values
                grey[mine] = _dot(values, mono)
            else:
                raise ShapeError(f"Scene.objects[{k}].albedo_at: expected ({m},) or ({m}, 3), got {values.shape}")
        return grey, (rgb if coloured else None)


def make_scene(
    name: Literal["plane", "sphere", "steps", "dumbbell", "mesh", "textured", "pcb", "step_gauge"],
    *,
    working_distance_mm: float = 500.0,
    mesh_path: str | Path | None = None,
) -> Scene:
    """Demo scenes in front of the default rig (camera 0 at the origin looking along +z).

    ========== ==========================================================================
    name       contents (``d`` = working distance)
    ========== ==========================================================================
    plane      one unbounded plane z = d facing the camera (fills the view)
    sphere     sphere r = 40 mm centred at (0, 0, d), back plane at z = d + 60
    steps      step block (base 10 mm, steps 5/10/15 mm, 20 mm wide) on a table at z = d + 20
    dumbbell   two r = 15 mm spheres, gap 30 mm, bar r = 4 mm, at z = d; back plane z = d + 50
    mesh       the mesh of ``mesh_path`` (a torus of radii 40/12 mm if ``None``), its
               bounding box centred at (0, 0, d); back plane 30 mm behind it
    textured   the sphere scene in colour: :class:`~lightscan.sim.textures.ColourPatches`
               of 20 mm on the sphere (the default palette) and 30 mm patches of the
               same palette, shifted, on the back plane
    pcb        a board with 5 x 4 pins (2 mm square tops, one raised by 0.050 mm), its
               top face at z = d on a table (:class:`~lightscan.sim.parts.PcbPart`)
    step_gauge a 2.00 mm step between two lands, the lower one at z = d
               (:class:`~lightscan.sim.parts.StepGauge`)
    ========== ==========================================================================

    Raises
    ------
    InputError
        Unknown ``name`` or bad distance.
    MissingFileError, FileFormatError
        If ``mesh_path`` cannot be read.
    """
    check_choice(name, SCENE_NAMES, "name")
    d = check_positive(working_distance_mm, "working_distance_mm")
    toward_camera = np.array([0.0, 0.0, -1.0])

    def back_plane(z: float) -> Plane:
        return Plane(np.array([0.0, 0.0, z]), toward_camera, albedo=0.8)

    if name in ("pcb", "step_gauge"):
        from lightscan.sim.parts import part_scene

        return part_scene(name, working_distance_mm=d)
    if name == "plane":
        return Scene((Plane(np.array([0.0, 0.0, d]), toward_camera, albedo=0.9),))
    if name == "textured":
        sphere_tex = ColourPatches(patch_mm=20.0, origin_mm=(-10.0, -10.0))
        back_tex = ColourPatches(patch_mm=30.0, colours=DEFAULT_PATCH_COLOURS[3:] + DEFAULT_PATCH_COLOURS[:3])
        return Scene(
            (
                Sphere(np.array([0.0, 0.0, d]), 40.0, albedo=0.9, texture=sphere_tex),
                Plane(np.array([0.0, 0.0, d + 60.0]), toward_camera, albedo=0.8, texture=back_tex),
            )
        )
    if name == "sphere":
        return Scene((Sphere(np.array([0.0, 0.0, d]), 40.0, albedo=0.9), back_plane(d + 60.0)))
    if name == "steps":
        table_z = d + 20.0
        # block frame: z toward the camera (world -z), x along world +x
        world_from_block = Pose(np.diag([1.0, -1.0, -1.0]), np.array([0.0, 0.0, table_z]))
        return Scene((*step_block(world_from_block), back_plane(table_z)))
    if name == "dumbbell":
        return Scene((*dumbbell((0.0, 0.0, d), 15.0, 30.0, 4.0), back_plane(d + 50.0)))
    # mesh
    if mesh_path is None:
        import open3d as o3d

        torus = o3d.geometry.TriangleMesh.create_torus(
            torus_radius=40.0, tube_radius=12.0, radial_resolution=60, tubular_resolution=30
        )
        mesh = MeshObject(np.asarray(torus.vertices), np.asarray(torus.triangles))
        # the torus is created around +z; tilt it 30 degrees about x so it shows relief
        tilt = Pose.from_rvec_tvec((np.deg2rad(30.0), 0.0, 0.0), (0.0, 0.0, 0.0))
        verts = tilt.apply(mesh.vertices)
    else:
        mesh = MeshObject.from_file(mesh_path)
        verts = np.array(mesh.vertices)
    centre = 0.5 * (verts.min(axis=0) + verts.max(axis=0))
    verts = verts - centre + np.array([0.0, 0.0, d])
    placed = MeshObject(verts, mesh.triangles, albedo=mesh.albedo)
    return Scene((placed, back_plane(float(verts[:, 2].max()) + 30.0)))
