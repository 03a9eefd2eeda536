"""detect_boards on the virtual rig: accuracy, tilt and shadow failures, many boards, faulty links, files."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lightscan._core.errors import FileFormatError, InputError, MissingFileError, OutputExistsError
from lightscan._core.types import ImageSize
from lightscan.correct import (
    BoardDetection,
    DetectionResult,
    DetectionSettings,
    InProcessTransport,
    LinkFaults,
    SensorBoard,
    detect_boards,
)
from lightscan.correct.protocol import BoardFirmware, encode_line
from lightscan.geometry.pose import Pose
from lightscan.sim import VirtualProjector, default_rig_model
from lightscan.sim.scene import Box, Scene
from lightscan.sim.sensor_boards import (
    PlacedBoard,
    SensorLightModel,
    VirtualSensorBoards,
    board_pose,
    random_board_placements,
)

PROJECTOR = ImageSize(1024, 768)  # an XGA projector
DISTANCE_MM = 500.0
#: 8 Gray-code bits on a 1024 px axis: 4 px stripes, the stripe centre is within 2 px of a sensor
#: classified right and within 4 px of one on a stripe edge (only one bit is in doubt there).
GRAY_BOUND_PX = 4.0
#: With phase refinement: the bound asked of the sub-pixel coordinates.
PHASE_BOUND_PX = 0.5
MAX_TILT_DEG = 60.0
SEEDS = range(6)
BOARDS = (SensorBoard(1, 120.0, 90.0), SensorBoard(2, 80.0, 60.0))


@pytest.fixture(scope="module")
def rig():
    return default_rig_model(projector_size=PROJECTOR)


def _run(rig, placed, *, rng=0, faults=None, occluders=None, boards=None, **kwargs):
    projector = VirtualProjector(rig.projector.size)
    virtual = VirtualSensorBoards(rig, projector, placed, occluders=occluders, rng=rng)
    transport = InProcessTransport.for_virtual_boards(virtual, faults=faults, rng=rng)
    wanted = [p.board for p in placed] if boards is None else boards
    return detect_boards(wanted, transport, projector, **kwargs), virtual, projector


def _errors(result, virtual):
    return np.concatenate([np.abs(b.proj_px - virtual.true_proj_px(b.board_id)).ravel() for b in result.boards])


@pytest.mark.parametrize("refine", [False, True], ids=["gray", "phase"])
def test_two_boards_of_different_sizes_at_random_poses_up_to_60_degrees(rig, refine):
    bound = PHASE_BOUND_PX if refine else GRAY_BOUND_PX
    worst, incidences = 0.0, []
    for seed in SEEDS:
        placed = random_board_placements(
            rig, BOARDS, max_tilt_rad=math.radians(MAX_TILT_DEG), distance_mm=DISTANCE_MM, rng=seed
        )
        result, virtual, projector = _run(rig, placed, rng=100 + seed, refine=refine)
        assert [b.status for b in result.boards] == ["ok", "ok"], [b.reason for b in result.boards]
        assert all(b.refined == refine for b in result.boards)
        assert result.n_frames == projector.frames_shown == (34 if refine else 18)
        worst = max(worst, float(_errors(result, virtual).max()))
        incidences += [math.degrees(virtual.incidence_rad(b.board_id).max()) for b in BOARDS]
    print(
        f"\n{'phase' if refine else 'gray'}: worst sensor error {worst:.3f} px over {len(SEEDS)} runs of 2 boards, "
        f"sensor incidence up to {max(incidences):.1f} deg"
    )
    assert worst <= bound
    assert max(incidences) > 50.0  # the poses do reach steep tilts


def test_boards_tilted_beyond_70_degrees_fail_and_say_why(rig):
    board = SensorBoard(1, 120.0, 90.0)
    status = {}
    for tilt_deg in (0, 30, 45, 60, 72, 75, 80):
        for axis in (0.0, math.pi / 2):
            pose = board_pose(
                rig,
                board,
                centre_px=(511.5, 383.5),
                distance_mm=DISTANCE_MM,
                tilt_rad=math.radians(tilt_deg),
                tilt_axis_rad=axis,
            )
            result, virtual, _ = _run(rig, [PlacedBoard(board, pose)], rng=tilt_deg)
            det = result.boards[0]
            status[tilt_deg, axis] = det.status
            if tilt_deg >= 72:
                assert det.status == "failed" and not det.ok.all()
                assert "contrast too low" in det.reason or "shadowed or outside the image" in det.reason
                assert np.isnan(det.proj_px[~det.ok]).all()
            else:
                assert det.status == "ok", det.reason
                assert _errors(result, virtual).max() <= GRAY_BOUND_PX
    print("\nstatus by tilt:", {k[0]: v for k, v in status.items()})


def test_a_sensor_in_shadow_fails_its_board_only(rig):
    placed = random_board_placements(rig, BOARDS, max_tilt_rad=math.radians(30), distance_mm=DISTANCE_MM, rng=4)
    sensor = placed[0].sensors_world_mm()[2]
    proj_centre = rig.proj_from_world.inverse().translation_mm
    blocker = Box(np.array([10.0, 10.0, 10.0]), Pose(np.eye(3), proj_centre + 0.6 * (sensor - proj_centre)))
    result, virtual, _ = _run(rig, placed, occluders=Scene((blocker,)))
    shadowed, other = result.boards
    assert virtual.shadowed(1).tolist() == [False, False, True, False]
    assert shadowed.status == "failed" and shadowed.ok.tolist() == [True, True, False, True]
    assert shadowed.reason.startswith("sensor 2: shadowed or outside the image")
    assert other.status == "ok" and other.reason is None
    assert result.usable == (other,)


def test_ten_boards_cost_the_frames_of_one(rig):
    boards = [SensorBoard(i + 1, 60.0, 45.0) for i in range(10)]
    placed = random_board_placements(rig, boards, max_tilt_rad=math.radians(45), distance_mm=DISTANCE_MM, rng=7)
    one, _, _ = _run(rig, placed[:1])
    ten, virtual, _ = _run(rig, placed)
    assert all(b.status == "ok" for b in ten.boards), [b.reason for b in ten.boards]
    assert _errors(ten, virtual).max() <= GRAY_BOUND_PX
    assert ten.n_frames == one.n_frames == 18
    refined, _, _ = _run(rig, placed, refine=True)
    print(
        f"\nframes: 1 board {one.n_frames}, 10 boards {ten.n_frames}; duration at 60 Hz: 1 board "
        f"{one.duration_s_at_60hz:.3f} s, 10 boards {ten.duration_s_at_60hz:.3f} s, "
        f"10 boards refined ({refined.n_frames} frames) {refined.duration_s_at_60hz:.3f} s"
    )
    assert one.duration_s_at_60hz > 18 / 60 and ten.duration_s_at_60hz > one.duration_s_at_60hz
    assert ten.duration_s_at_60hz < 4.0  # published sensor-board systems: 3-4 s from instruction to projection


def test_lost_garbled_and_late_replies_are_retried_never_used(rig):
    placed = random_board_placements(rig, BOARDS, max_tilt_rad=math.radians(45), distance_mm=DISTANCE_MM, rng=2)
    faults = LinkFaults(drop=0.15, corrupt=0.15, late=0.1)
    clean, _, _ = _run(rig, placed, rng=3)
    result, virtual, projector = _run(rig, placed, rng=3, faults=faults, settings=DetectionSettings(max_retries=8))
    assert [b.status for b in result.boards] == ["ok", "ok"], [b.reason for b in result.boards]
    assert all(b.retries > 0 for b in result.boards) and all(b.retries == 0 for b in clean.boards)
    assert _errors(result, virtual).max() <= GRAY_BOUND_PX
    assert result.n_frames == projector.frames_shown == 18  # retries re-ask while the frame is shown
    assert result.duration_s_at_60hz > clean.duration_s_at_60hz  # timeouts waited for
    print(
        f"\nfaulty link: retries {[b.retries for b in result.boards]}, duration {result.duration_s_at_60hz:.3f} s "
        f"(clean {clean.duration_s_at_60hz:.3f} s)"
    )


def test_a_board_that_never_answers_fails_and_the_others_carry_on(rig):
    placed = random_board_placements(rig, BOARDS, max_tilt_rad=math.radians(30), distance_mm=DISTANCE_MM, rng=5)
    result, _, _ = _run(rig, placed, faults=LinkFaults(dead_boards=(2,)))
    alive, dead = result.boards
    assert alive.status == "ok"
    assert dead.status == "failed" and dead.reason == "no reply to HELLO after 3 retries" and dead.retries == 3
    assert not dead.ok.any() and np.isnan(dead.proj_px).all()
    assert result.n_frames == 18


def test_garbled_replies_to_the_end_fail_the_board_with_the_reason(rig):
    placed = random_board_placements(rig, BOARDS[:1], max_tilt_rad=0.1, distance_mm=DISTANCE_MM, rng=1)
    result, _, _ = _run(rig, placed, faults=LinkFaults(corrupt=1.0), settings=DetectionSettings(max_retries=2))
    det = result.boards[0]
    assert det.status == "failed" and det.retries == 2
    assert det.reason == "no reply to HELLO after 2 retries (3 garbled lines received meanwhile)"
    assert result.n_frames == 0  # nobody left to read: no frame shown


class _ShortReplies(BoardFirmware):
    """A faulty board: its HELLO is right, its readings lack the last sensor (with a valid checksum)."""

    def handle(self, line):
        out = []
        for reply in super().handle(line):
            fields = reply.rpartition(" *")[0].split(" ")
            out.append(encode_line(" ".join(fields[:-1])) if fields[0] == "R" else reply)
        return out


def test_boards_whose_replies_do_not_match_their_description_fail(rig):
    projector = VirtualProjector(PROJECTOR)
    liar = _ShortReplies(1, 4, lambda: np.array([500, 500, 500, 500]))  # says 4 sensors, sends 3 readings
    five = SensorBoard(2, 80.0, 60.0, [[5, 5], [75, 5], [75, 55], [5, 55], [40, 30]])
    four = BoardFirmware(2, 4, lambda: np.array([500, 500, 500, 500]))
    result = detect_boards([SensorBoard(1, 80.0, 60.0), five], InProcessTransport([liar, four]), projector)
    assert result.boards[0].reason == "garbled reply to ID W (white frame) after 3 retries (3 readings for 4 sensors)"
    assert result.boards[1].reason == "the board has 4 sensors, its description 5"
    assert result.n_frames == 1


def test_detection_results_round_trip_through_json(rig, tmp_path):
    placed = random_board_placements(rig, BOARDS, max_tilt_rad=math.radians(30), distance_mm=DISTANCE_MM, rng=5)
    result, _, _ = _run(rig, placed, faults=LinkFaults(dead_boards=(2,)))
    path = result.save_json(tmp_path / "detection.json")
    assert DetectionResult.load_json(path) == result
    assert BoardDetection.from_dict(result.boards[1].to_dict()) == result.boards[1]
    with pytest.raises(OutputExistsError):
        result.save_json(path)
    result.save_json(path, overwrite=True)
    with pytest.raises(MissingFileError):
        DetectionResult.load_json(tmp_path / "none.json")
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(FileFormatError):
        DetectionResult.load_json(tmp_path / "bad.json")
    newer = {**result.to_dict(), "version": 99}
    with pytest.raises(FileFormatError, match="version"):
        DetectionResult.from_dict(newer)


def test_bad_input_is_rejected(rig):
    projector = VirtualProjector(PROJECTOR)
    transport = InProcessTransport([])
    with pytest.raises(InputError, match="at least one"):
        detect_boards([], transport, projector)
    with pytest.raises(InputError, match="distinct"):
        detect_boards([BOARDS[0], BOARDS[0]], transport, projector)
    with pytest.raises(InputError, match="Transport"):
        detect_boards(BOARDS, object(), projector)  # type: ignore[arg-type]
    with pytest.raises(InputError, match="bits"):
        detect_boards(BOARDS, transport, projector, bits=12)
    with pytest.raises(InputError, match="shadow_contrast_counts"):
        DetectionSettings(min_contrast_counts=10.0, shadow_contrast_counts=20.0)
    with pytest.raises(InputError, match="status"):
        BoardDetection(1, np.zeros((4, 2)), np.zeros((4, 2)), np.ones(4, bool), "maybe", None)
    with pytest.raises(InputError, match="reason"):
        BoardDetection(1, np.zeros((4, 2)), np.full((4, 2), np.nan), np.zeros(4, bool), "failed", None)


def test_a_dark_sensor_is_reported_and_progress_is_told_per_frame():
    projector = VirtualProjector(PROJECTOR)
    fw = BoardFirmware(
        1, 4, lambda: np.array([0, 500, 500, 500]) if projector.current.max() else np.array([0, 60, 60, 60])
    )
    seen = []
    result = detect_boards(
        [SensorBoard(1, 80.0, 60.0)], InProcessTransport([fw]), projector, progress=lambda i, n: seen.append((i, n))
    )
    det = result.boards[0]
    assert det.status == "failed" and det.ok.tolist()[0] is False
    assert det.reason.startswith("sensor 0: dark (white reads 0 counts")
    assert seen == [(i, 18) for i in range(1, 19)]


def test_public_names_of_correct_stay():
    import lightscan.correct as correct

    for name in (
        "SensorBoard",
        "BoardDetection",
        "DetectionResult",
        "DetectionSettings",
        "detect_boards",
        "CorrectionPatterns",
        "PatternParams",
        "InProcessTransport",
        "SerialTransport",
        "Transport",
        "LinkFaults",
        "LinkTiming",
        "PROTOCOL_VERSION",
    ):
        assert name in correct.__all__ and hasattr(correct, name)


def test_a_sensor_fails_exactly_when_its_expected_contrast_is_below_the_limit(rig):
    """Each sensor's expected white - black from the light model decides, up to the reading noise."""
    light = SensorLightModel()
    limit = DetectionSettings().min_contrast_counts
    noise = 4 * math.sqrt(2) * light.noise_counts  # 4 sigma of a difference of two readings
    board = SensorBoard(1, 120.0, 90.0)
    tilts, axes = range(58, 82, 2), (0.0, math.pi / 2)
    decided = 0
    ok_max, failed_min = 0.0, 90.0
    for tilt_deg in tilts:
        for axis in axes:
            pose = board_pose(
                rig,
                board,
                centre_px=(511.5, 383.5),
                distance_mm=DISTANCE_MM,
                tilt_rad=math.radians(tilt_deg),
                tilt_axis_rad=axis,
            )
            placed = PlacedBoard(board, pose)
            result, virtual, _ = _run(rig, [placed], rng=tilt_deg)
            det = result.boards[0]
            dist = np.linalg.norm(rig.proj_from_world.apply(placed.sensors_world_mm()), axis=1)
            expected = (
                light.white_counts
                * light.response(virtual.incidence_rad(1))
                * (light.reference_distance_mm / dist) ** 2
                * (1 - light.projector_black_level)
            )
            sure_ok, sure_fail = expected > limit + noise, expected < limit - noise
            assert det.ok[sure_ok].all() and not det.ok[sure_fail].any()
            assert (det.status == "ok") == bool(det.ok.all())
            decided += int(sure_ok.sum() + sure_fail.sum())
            incidence = np.degrees(virtual.incidence_rad(1))
            ok_max = max(ok_max, float(incidence[det.ok].max(initial=0.0)))
            failed_min = min(failed_min, float(incidence[~det.ok].min(initial=90.0)))
    # the incidence where 800 cos^3 = 30 counts at 500 mm
    predicted = math.degrees(math.acos((limit / light.white_counts) ** (1 / light.angular_exponent)))
    print(
        f"\npredicted sensor cut-off {predicted:.1f} deg of incidence; {decided} of {len(tilts) * len(axes) * 4} "
        f"sensors decided by the model alone; sensors read up to {ok_max:.1f} deg, failed from {failed_min:.1f} deg"
    )
    assert 69.0 < predicted < 72.0
    assert failed_min > 65.0 and ok_max < 75.0
