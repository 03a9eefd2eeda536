"""The virtual calibration board: texture, scene integration, poses and rendered capture sets with truth."""

from __future__ import annotations

import numpy as np
import pytest

from lightscan._core.boards import Board
from lightscan._core.errors import InputError
from lightscan.geometry.pose import Pose
from lightscan.patterns.registry import codec_from_name
from lightscan.sim import Plane, Renderer, RenderSettings, Scene, scaled_rig_model
from lightscan.sim.board import BoardObject, random_board_poses, render_calibration_captures

BOARD = Board("checkerboard", 6, 5, 10.0)
#: The exact projector coordinates the renderer computes per pixel, bilinearly interpolated at a
#: corner, differ from the corner's exact projection only by the curvature of the mapping over
#: one pixel (well below 1e-3 projector px at these scales).
MAX_TRUTH_MISMATCH_PX = 2e-3


def test_albedo_texture() -> None:
    obj = BoardObject(BOARD, Pose.identity(), white_albedo=0.9, black_albedo=0.1)
    centres = np.array([[5.0, 5.0, 0.0], [15.0, 5.0, 0.0], [-20.0, 5.0, 0.0]])  # black, white, margin
    a = obj.albedo_at(centres)
    assert a[0] == pytest.approx(0.1, abs=1e-6)
    assert a[1] == pytest.approx(0.9, abs=1e-6)
    assert a[2] == pytest.approx(0.9, abs=1e-6)
    # corners are saddle points at mid grey
    assert obj.albedo_at(np.array([[10.0, 10.0, 0.0]]))[0] == pytest.approx(0.5, abs=1e-9)
    assert obj.albedo == pytest.approx(0.5)


def test_scene_uses_per_point_albedo() -> None:
    pose = Pose(np.eye(3), (-20.0, -20.0, 300.0))
    obj = BoardObject(BOARD, pose)
    scene = Scene((obj, Plane(np.array([0.0, 0.0, 400.0]), np.array([0.0, 0.0, -1.0]), albedo=0.3)))
    dirs = np.array([[-15.0, -15.0, 300.0], [-5.0, -15.0, 300.0], [0.0, 300.0, 400.0]])
    hit = scene.intersect(np.zeros(3), dirs)
    assert hit.object_index.tolist() == [0, 0, 1]
    assert hit.albedo[0] == pytest.approx(obj.black_albedo, abs=1e-6)
    assert hit.albedo[1] == pytest.approx(obj.white_albedo, abs=1e-6)
    assert hit.albedo[2] == pytest.approx(0.3)


def test_board_outline_limits_hits() -> None:
    obj = BoardObject(BOARD, Pose(np.eye(3), (0.0, 0.0, 100.0)))
    x0, x1, y0, y1 = obj.bounds_mm
    dirs = np.array([[(x0 + x1) / 2, (y0 + y1) / 2, 100.0], [x1 + 1.0, 0.0, 100.0]])
    t, _ = obj.intersect(np.zeros((2, 3)), dirs / np.linalg.norm(dirs, axis=1, keepdims=True))
    assert np.isfinite(t[0]) and np.isinf(t[1])


def test_random_poses_are_visible_and_reproducible() -> None:
    rig = scaled_rig_model(0.25)
    poses = random_board_poses(rig, BOARD, 5, rng=4)
    again = random_board_poses(rig, BOARD, 5, rng=4)
    assert all(p == q for p, q in zip(poses, again, strict=True))
    for p in poses:
        uv = rig.cameras[0].project(rig.cams_from_world[0].apply(p.apply(BOARD.object_points())))
        assert rig.cameras[0].contains(uv).all()
    with pytest.raises(InputError, match="could not place"):
        random_board_poses(rig, Board("checkerboard", 30, 30, 20.0), 1, rng=0, max_tries=50)


def test_capture_set_truth_matches_renderer() -> None:
    rig = scaled_rig_model(0.25)
    codec = codec_from_name("gray", rig.projector.size, axes="uv")
    poses = random_board_poses(rig, BOARD, 2, rng=1)
    cs = render_calibration_captures(rig, BOARD, poses, codec, rng=2)
    assert len(cs.views) == 2 and cs.views[0].stacks[0].shape == (codec.n_frames, 256, 320)
    view = cs.views[0]
    truth = Renderer(Scene((BoardObject(BOARD, view.world_from_board),)), rig, 0, RenderSettings()).truth
    uv = view.image_points[0]
    # bilinear interpolation of the per-pixel exact projector coordinates at the true corner pixels
    u0 = np.floor(uv).astype(int)
    f = uv - u0
    for m, col in ((truth.u_proj, 0), (truth.v_proj, 1)):
        vals = (
            m[u0[:, 1], u0[:, 0]] * (1 - f[:, 0]) * (1 - f[:, 1])
            + m[u0[:, 1], u0[:, 0] + 1] * f[:, 0] * (1 - f[:, 1])
            + m[u0[:, 1] + 1, u0[:, 0]] * (1 - f[:, 0]) * f[:, 1]
            + m[u0[:, 1] + 1, u0[:, 0] + 1] * f[:, 0] * f[:, 1]
        )
        assert np.nanmax(np.abs(vals - view.projector_points[:, col])) < MAX_TRUTH_MISMATCH_PX
    with pytest.raises(InputError, match="codec"):
        render_calibration_captures(rig, BOARD, poses, codec_from_name("gray", scaled_rig_model(0.5).projector.size))
