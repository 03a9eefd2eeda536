"""Registration of scans of one object taken from several poses (turntable or by hand), through Open3D.

A pair of clouds is aligned in two stages, then several scans are refined together:

1. **Global alignment** (no initial guess needed): both clouds are voxel down-sampled
   (``voxel_mm``), their normals and FPFH features computed (radii ``normal_radius`` and
   ``feature_radius`` voxels), and RANSAC on mutual feature matches finds a rigid transform
   (Open3D ``registration_ransac_based_on_feature_matching`` with edge-length and distance
   checkers).
2. **Refinement**: point-to-plane ICP on the full clouds (normals from the target),
   starting from the global alignment, first with a wide then with a tight
   correspondence distance (``icp_distance`` voxels, then ``icp_distance / 4``).
3. **Several scans**: every pair with enough overlap (``min_fitness``) becomes an edge of an
   Open3D pose graph (consecutive scans always, others as loop closures), whose global
   optimization (Levenberg-Marquardt, information matrices from the point pairs) makes
   the poses consistent; each edge's residuals are then measured at the final poses.

Residuals are reported as Open3D defines them: ``fitness`` is the fraction of source points
with a target point within the correspondence distance, ``rms_mm`` the RMS distance of those
pairs (point to point).

RANSAC draws random samples: the ``rng`` parameter seeds Open3D's generator, so a run is
repeatable.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from lightscan._core.errors import InputError, ShapeError
from lightscan._core.validation import as_rng, check_positive, check_range
from lightscan.geometry.pose import Pose

__all__ = [
    "REGISTRATION_FORMAT_VERSION",
    "PairRegistration",
    "RegistrationSettings",
    "ScanRegistration",
    "register_pair",
    "register_scans",
]

REGISTRATION_FORMAT_VERSION = 1


@dataclass(frozen=True)
class RegistrationSettings:
    """Parameters of :func:`register_pair` and :func:`register_scans`.

    =================== ====== ===================================================================
    field               unit   meaning
    =================== ====== ===================================================================
    voxel_mm            mm     down-sampling voxel of the global stage (sets every other radius)
    normal_radius       voxel  radius of the normals' neighbourhood
    feature_radius      voxel  radius of the FPFH features' neighbourhood
    ransac_distance     voxel  inlier distance of RANSAC
    ransac_iterations   --     most RANSAC iterations
    ransac_confidence   --     RANSAC stops when this sure of its best model
    icp_distance        voxel  correspondence distance of the first ICP pass (the second: 1/4)
    icp_iterations      --     most iterations per ICP pass
    min_fitness         --     least overlap (fitness) for a pair to join the pose graph
    =================== ====== ===================================================================
    """

    voxel_mm: float = 3.0
    normal_radius: float = 2.5
    feature_radius: float = 5.0
    ransac_distance: float = 1.5
    ransac_iterations: int = 100_000
    ransac_confidence: float = 0.999
    icp_distance: float = 1.5
    icp_iterations: int = 60
    min_fitness: float = 0.3

    def __post_init__(self) -> None:
        for name in ("voxel_mm", "normal_radius", "feature_radius", "ransac_distance", "icp_distance"):
            object.__setattr__(self, name, check_positive(getattr(self, name), f"RegistrationSettings.{name}"))
        for name in ("ransac_iterations", "icp_iterations"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise InputError(f"RegistrationSettings.{name}: expected an integer >= 1, got {value!r}")
        check_range(self.ransac_confidence, 0.0, 1.0, "RegistrationSettings.ransac_confidence")
        check_range(self.min_fitness, 0.0, 1.0, "RegistrationSettings.min_fitness")

    def to_dict(self) -> dict[str, Any]:
        return {
            "version": REGISTRATION_FORMAT_VERSION,
            **{k: getattr(self, k) for k in self.__dataclass_fields__},
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RegistrationSettings:
        if not isinstance(data, dict):
            raise InputError(f"RegistrationSettings: expected a mapping, got {type(data).__name__}")
        version = data.get("version", REGISTRATION_FORMAT_VERSION)
        if version != REGISTRATION_FORMAT_VERSION:
            raise InputError(f"RegistrationSettings.version: expected {REGISTRATION_FORMAT_VERSION}, got {version!r}")
        known = set(cls.__dataclass_fields__)
        unknown = set(data) - known - {"version"}
        if unknown:
            raise InputError(f"RegistrationSettings: unknown keys {sorted(unknown)}, expected some of {sorted(known)}")
        return cls(**{k: data[k] for k in known if k in data})


def _pose_dict(pose: Pose) -> dict[str, Any]:
    return {"rotation": pose.rotation.tolist(), "translation_mm": pose.translation_mm.tolist()}


def _pose_from(data: Any, name: str) -> Pose:
    try:
        return Pose(np.asarray(data["rotation"], np.float64), np.asarray(data["translation_mm"], np.float64))
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"{name}: expected a pose with 'rotation' and 'translation_mm', got {data!r}") from exc


@dataclass(frozen=True)
class PairRegistration:
    """The alignment of one cloud (source) onto another (target) and its residuals.

    Attributes
    ----------
    target_from_source : Pose
        Maps source points into the target's frame (mm).
    fitness : float
        Fraction of source points with a target point within ``max_distance_mm`` after alignment.
    rms_mm : float
        RMS distance of those point pairs (mm).
    max_distance_mm : float
        Correspondence distance the residuals are measured with (mm).
    global_fitness, global_rms_mm : float
        The same after the global (feature) stage alone, at its voxel size and distance.
    source, target : int
        Indices of the two scans (0 and 1 for a lone pair).
    """

    target_from_source: Pose
    fitness: float
    rms_mm: float
    max_distance_mm: float
    global_fitness: float
    global_rms_mm: float
    source: int = 1
    target: int = 0

    def __post_init__(self) -> None:
        if not isinstance(self.target_from_source, Pose):
            raise InputError(
                f"PairRegistration.target_from_source: expected a Pose, got {type(self.target_from_source).__name__}"
            )
        check_range(self.fitness, 0.0, 1.0, "PairRegistration.fitness")
        check_range(self.global_fitness, 0.0, 1.0, "PairRegistration.global_fitness")
        for name in ("rms_mm", "global_rms_mm"):
            check_positive(getattr(self, name), f"PairRegistration.{name}", allow_zero=True)
        check_positive(self.max_distance_mm, "PairRegistration.max_distance_mm")

    def to_dict(self) -> dict[str, Any]:
        return {
            "version": REGISTRATION_FORMAT_VERSION,
            "source": int(self.source),
            "target": int(self.target),
            "target_from_source": _pose_dict(self.target_from_source),
            "fitness": float(self.fitness),
            "rms_mm": float(self.rms_mm),
            "max_distance_mm": float(self.max_distance_mm),
            "global_fitness": float(self.global_fitness),
            "global_rms_mm": float(self.global_rms_mm),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PairRegistration:
        if not isinstance(data, dict) or data.get("version") != REGISTRATION_FORMAT_VERSION:
            raise InputError(
                f"PairRegistration: expected a mapping with version {REGISTRATION_FORMAT_VERSION}, got {data!r}"
            )
        return cls(
            _pose_from(data.get("target_from_source"), "PairRegistration.target_from_source"),
            float(data["fitness"]),
            float(data["rms_mm"]),
            float(data["max_distance_mm"]),
            float(data["global_fitness"]),
            float(data["global_rms_mm"]),
            int(data.get("source", 1)),
            int(data.get("target", 0)),
        )


@dataclass(frozen=True)
class ScanRegistration:
    """Several scans in one frame: each scan's pose and the residuals of every registered pair.

    Attributes
    ----------
    world_from_scan : tuple of Pose
        Maps scan ``i``'s points into the common frame, which is scan 0's (the first is the identity).
    pairs : tuple of PairRegistration
        Every edge of the pose graph, its residuals measured at the final poses
        (``target_from_source = inverse(world_from_scan[target]) @ world_from_scan[source]``).
    """

    world_from_scan: tuple[Pose, ...]
    pairs: tuple[PairRegistration, ...]

    def __post_init__(self) -> None:
        if not self.world_from_scan:
            raise InputError("ScanRegistration.world_from_scan: expected one pose per scan, got none")
        n = len(self.world_from_scan)
        for p in self.pairs:
            if not (0 <= p.source < n and 0 <= p.target < n):
                raise InputError(f"ScanRegistration.pairs: scan indices {p.source}, {p.target} outside 0..{n - 1}")

    @property
    def rms_mm(self) -> float:
        """The largest pair RMS (mm): the worst residual of the registration."""
        return max((p.rms_mm for p in self.pairs), default=0.0)

    def to_dict(self) -> dict[str, Any]:
        return {
            "version": REGISTRATION_FORMAT_VERSION,
            "world_from_scan": [_pose_dict(p) for p in self.world_from_scan],
            "pairs": [p.to_dict() for p in self.pairs],
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ScanRegistration:
        if not isinstance(data, dict) or data.get("version") != REGISTRATION_FORMAT_VERSION:
            raise InputError(
                f"ScanRegistration: expected a mapping with version {REGISTRATION_FORMAT_VERSION}, got {data!r}"
            )
        poses = tuple(
            _pose_from(p, f"ScanRegistration.world_from_scan[{i}]") for i, p in enumerate(data["world_from_scan"])
        )
        return cls(poses, tuple(PairRegistration.from_dict(p) for p in data.get("pairs", [])))


def _check_points(points: Any, name: str) -> np.ndarray:
    pts = np.asarray(points, np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ShapeError(f"{name}: expected shape (N, 3), got {pts.shape}")
    pts = pts[np.isfinite(pts).all(axis=1)]
    if pts.shape[0] < 10:
        raise InputError(f"{name}: expected at least 10 finite points to register, got {pts.shape[0]}")
    return pts


def _cloud(points: np.ndarray, normal_radius_mm: float) -> Any:
    import open3d as o3d

    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    pc.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=normal_radius_mm, max_nn=30))
    return pc


def _seed(rng: np.random.Generator | int | None) -> None:
    import open3d as o3d

    o3d.utility.random.seed(int(as_rng(rng).integers(0, 2**31 - 1)))


def _global_alignment(source: Any, target: Any, s: RegistrationSettings) -> Any:
    import open3d as o3d

    reg = o3d.pipelines.registration
    v = s.voxel_mm
    down = []
    for pc in (source, target):
        d = pc.voxel_down_sample(v)
        d.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=s.normal_radius * v, max_nn=30))
        search = o3d.geometry.KDTreeSearchParamHybrid(radius=s.feature_radius * v, max_nn=100)
        feat = reg.compute_fpfh_feature(d, search)  # type: ignore[call-arg]
        down.append((d, feat))
    (src, src_f), (tgt, tgt_f) = down
    distance = s.ransac_distance * v
    result = reg.registration_ransac_based_on_feature_matching(
        src,
        tgt,
        src_f,
        tgt_f,
        True,
        distance,
        reg.TransformationEstimationPointToPoint(False),
        3,
        [reg.CorrespondenceCheckerBasedOnEdgeLength(0.9), reg.CorrespondenceCheckerBasedOnDistance(distance)],
        reg.RANSACConvergenceCriteria(int(s.ransac_iterations), float(s.ransac_confidence)),
    )
    return result


def _icp(source: Any, target: Any, init: np.ndarray, s: RegistrationSettings) -> tuple[np.ndarray, float]:
    import open3d as o3d

    reg = o3d.pipelines.registration
    transform = init
    distance = s.icp_distance * s.voxel_mm
    for dist in (distance, distance / 4):
        result = reg.registration_icp(
            source,
            target,
            dist,
            transform,
            reg.TransformationEstimationPointToPlane(),
            reg.ICPConvergenceCriteria(relative_fitness=1e-9, relative_rmse=1e-9, max_iteration=int(s.icp_iterations)),
        )
        transform = np.asarray(result.transformation)
    return transform, distance / 4


def _pose(matrix: np.ndarray) -> Pose:
    m = np.asarray(matrix, np.float64)
    u, _, vt = np.linalg.svd(m[:3, :3])
    rot = u @ np.diag([1.0, 1.0, np.linalg.det(u @ vt)]) @ vt  # exactly orthonormal
    return Pose(rot, m[:3, 3].copy())


def _evaluate(source: Any, target: Any, distance: float, transform: np.ndarray) -> tuple[float, float]:
    import open3d as o3d

    ev = o3d.pipelines.registration.evaluate_registration(source, target, distance, transform)
    return float(ev.fitness), float(ev.inlier_rmse)


def register_pair(
    source_mm: np.ndarray,
    target_mm: np.ndarray,
    settings: RegistrationSettings | None = None,
    *,
    initial: Pose | None = None,
    rng: np.random.Generator | int | None = 0,
) -> PairRegistration:
    """Align ``source_mm`` onto ``target_mm``: FPFH + RANSAC, then point-to-plane ICP (see the module docstring).

    Parameters
    ----------
    source_mm, target_mm : (N, 3) array
        The two clouds (mm; non-finite rows are ignored).
    settings : RegistrationSettings, optional
    initial : Pose, optional
        A known approximate ``target_from_source`` (e.g. a turntable's angle): the global
        stage is skipped and ICP starts here.
    rng : Generator or int or None
        Seeds RANSAC.

    Returns
    -------
    PairRegistration

    Raises
    ------
    ShapeError
        Clouds that are not (N, 3).
    InputError
        Fewer than 10 finite points in a cloud.

    Examples
    --------
    >>> import numpy as np
    >>> xy = np.random.default_rng(1).uniform(-50, 50, (20000, 2))
    >>> z = 8 * np.sin(xy[:, 0] / 9) * np.cos(xy[:, 1] / 13) + 0.1 * xy[:, 0]
    >>> pts = np.column_stack([xy, z])
    >>> moved = Pose.from_rvec_tvec((0.0, np.deg2rad(20), 0.0), (5.0, 0.0, 2.0))
    >>> result = register_pair(moved.apply(pts), pts, RegistrationSettings(voxel_mm=2.0))
    >>> err = result.target_from_source @ moved
    >>> bool(np.abs(err.rvec).max() < 1e-3 and result.fitness > 0.9)
    True
    """
    s = RegistrationSettings() if settings is None else settings
    src_pts, tgt_pts = _check_points(source_mm, "source_mm"), _check_points(target_mm, "target_mm")
    if initial is not None and not isinstance(initial, Pose):
        raise InputError(f"initial: expected a Pose, got {type(initial).__name__}")
    _seed(rng)
    source = _cloud(src_pts, s.normal_radius * s.voxel_mm)
    target = _cloud(tgt_pts, s.normal_radius * s.voxel_mm)
    if initial is None:
        coarse = _global_alignment(source, target, s)
        init = np.asarray(coarse.transformation)
        g_fit, g_rms = float(coarse.fitness), float(coarse.inlier_rmse)
    else:
        init = initial.matrix
        g_fit, g_rms = _evaluate(source, target, s.icp_distance * s.voxel_mm, init)
    transform, distance = _icp(source, target, init, s)
    fitness, rms = _evaluate(source, target, distance, transform)
    return PairRegistration(_pose(transform), fitness, rms, distance, g_fit, g_rms)


def register_scans(
    clouds: Sequence[np.ndarray],
    settings: RegistrationSettings | None = None,
    *,
    rng: np.random.Generator | int | None = 0,
) -> ScanRegistration:
    """Bring several scans of one object into scan 0's frame: pairwise registration plus pose-graph refinement.

    Consecutive scans (``i`` onto ``i - 1``) are always registered; every other pair joins as a
    loop closure when its fitness reaches ``settings.min_fitness``. Open3D's global
    optimization then spreads the disagreement around the loops.

    Parameters
    ----------
    clouds : sequence of (N_i, 3) arrays
        Two or more scans (mm), each in its own frame.
    settings : RegistrationSettings, optional
    rng : Generator or int or None
        Seeds RANSAC.

    Returns
    -------
    ScanRegistration

    Raises
    ------
    InputError
        Fewer than two clouds, too few points, or a consecutive pair that does not overlap
        (its fitness below ``settings.min_fitness``).
    ShapeError
        A cloud that is not (N, 3).
    """
    import open3d as o3d

    s = RegistrationSettings() if settings is None else settings
    if len(clouds) < 2:
        raise InputError(f"clouds: expected at least two scans to register, got {len(clouds)}")
    pts = [_check_points(c, f"clouds[{i}]") for i, c in enumerate(clouds)]
    gen = as_rng(rng)
    n = len(pts)
    edges: list[PairRegistration] = []
    for target in range(n):
        for source in range(target + 1, n):
            pair = register_pair(pts[source], pts[target], s, rng=gen)
            pair = PairRegistration(
                pair.target_from_source, pair.fitness, pair.rms_mm, pair.max_distance_mm,
                pair.global_fitness, pair.global_rms_mm, source, target,
            )  # fmt: skip
            if source == target + 1 and pair.fitness < s.min_fitness:
                raise InputError(
                    f"clouds: scans {target} and {source} overlap too little to register "
                    f"(fitness {pair.fitness:.3f}, expected at least min_fitness {s.min_fitness})"
                )
            if pair.fitness >= s.min_fitness:
                edges.append(pair)
    reg = o3d.pipelines.registration
    clouds_o3d = [_cloud(p, s.normal_radius * s.voxel_mm) for p in pts]
    graph = reg.PoseGraph()
    world_from = [np.eye(4)]
    for i in range(1, n):  # odometry: chain the consecutive pairs
        step = next(e for e in edges if e.source == i and e.target == i - 1)
        world_from.append(world_from[-1] @ step.target_from_source.matrix)
    for m in world_from:
        graph.nodes.append(reg.PoseGraphNode(m))
    for e in edges:
        info = reg.get_information_matrix_from_point_clouds(
            clouds_o3d[e.source], clouds_o3d[e.target], e.max_distance_mm, e.target_from_source.matrix
        )
        graph.edges.append(
            reg.PoseGraphEdge(e.source, e.target, e.target_from_source.matrix, info, uncertain=e.source != e.target + 1)
        )
    if len(edges) > n - 1:
        option = reg.GlobalOptimizationOption(
            max_correspondence_distance=s.icp_distance * s.voxel_mm / 4, edge_prune_threshold=0.25, reference_node=0
        )
        with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
            reg.global_optimization(
                graph, reg.GlobalOptimizationLevenbergMarquardt(), reg.GlobalOptimizationConvergenceCriteria(), option
            )
    poses = [_pose(np.asarray(node.pose)) for node in graph.nodes]
    first = poses[0].inverse()
    poses = [Pose.identity()] + [first @ p for p in poses[1:]]
    final = []
    for e in edges:
        rel = poses[e.target].inverse() @ poses[e.source]
        fitness, rms = _evaluate(clouds_o3d[e.source], clouds_o3d[e.target], e.max_distance_mm, rel.matrix)
        final.append(
            PairRegistration(
                rel, fitness, rms, e.max_distance_mm, e.global_fitness, e.global_rms_mm, e.source, e.target
            )
        )
    return ScanRegistration(tuple(poses), tuple(final))
