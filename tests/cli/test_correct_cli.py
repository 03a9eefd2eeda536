"""``lightscan correct detect | warp | live`` on the virtual rig (a typer app with only these commands)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from lightscan.cli import correct_cmd
from lightscan.correct.model import DetectionResult

runner = CliRunner()
#: a small projector keeps the CLI tests quick (the default is the paper's 1024x768)
SIZE = "640x400"


@pytest.fixture(scope="module")
def app() -> typer.Typer:
    the_app = typer.Typer(add_completion=False, pretty_exceptions_enable=False)
    correct_cmd.register(the_app)
    return the_app


@pytest.fixture(scope="module")
def detection(app, tmp_path_factory) -> object:
    out = tmp_path_factory.mktemp("det") / "detection.json"
    result = runner.invoke(app, ["correct", "detect", "--out", str(out), "--projector-size", SIZE, "--refine"])
    assert result.exit_code == 0, result.output
    return out


def test_detect_writes_both_boards(detection) -> None:
    det = DetectionResult.load_json(detection)
    assert [b.status for b in det.boards] == ["ok", "ok"] and det.projector_size.width == 640


def test_detect_refuses_to_overwrite(app, detection) -> None:
    before = detection.read_bytes()
    result = runner.invoke(app, ["correct", "detect", "--out", str(detection), "--projector-size", SIZE])
    assert result.exit_code == 1 and "already exists" in result.output and "Traceback" not in result.output
    assert detection.read_bytes() == before


def test_warp_image_and_video(app, detection, tmp_path) -> None:
    card = tmp_path / "card.png"
    cv2.imwrite(str(card), np.full((120, 160, 3), 200, np.uint8))
    out = tmp_path / "frame.png"
    result = runner.invoke(app, ["correct", "warp", str(card), "--detection", str(detection), "--out", str(out)])
    assert result.exit_code == 0, result.output
    frame = cv2.imread(str(out))
    assert frame.shape == (400, 640, 3) and frame.max() == 200 and (frame == 0).mean() > 0.3
    # with the boards' sizes the content fills each whole board, not only the rectangle of its sensors
    boards = tmp_path / "boards.json"
    boards.write_text(
        '[{"board_id": 0, "width_mm": 200, "height_mm": 150}, {"board_id": 1, "width_mm": 120, "height_mm": 90}]'
    )
    whole = tmp_path / "whole.png"
    args = ["correct", "warp", str(card), "--detection", str(detection), "--out", str(whole), "--boards", str(boards)]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    assert (cv2.imread(str(whole)) > 0).sum() > (frame > 0).sum()

    clip = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(clip), cv2.VideoWriter.fourcc(*"MJPG"), 30.0, (160, 120))
    for i in range(4):
        writer.write(np.full((120, 160, 3), 50 * i, np.uint8))
    writer.release()
    frames = tmp_path / "frames"
    result = runner.invoke(app, ["correct", "warp", str(clip), "--detection", str(detection), "--out", str(frames)])
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in frames.iterdir()) == [f"frame_{i:06d}.png" for i in range(4)]
    video = tmp_path / "warped.avi"
    result = runner.invoke(app, ["correct", "warp", str(clip), "--detection", str(detection), "--out", str(video)])
    assert result.exit_code == 0, result.output
    cap = cv2.VideoCapture(str(video))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 4 and int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)) == 640
    cap.release()


def test_warp_bad_input_leaves_nothing(app, detection, tmp_path) -> None:
    out = tmp_path / "x.png"
    for args, message in (
        (
            ["correct", "warp", str(tmp_path / "none.png"), "--detection", str(detection), "--out", str(out)],
            "does not exist",
        ),
        (["correct", "warp", str(detection), "--detection", str(detection), "--out", str(out)], "not a video"),
        (
            ["correct", "warp", str(detection), "--detection", str(tmp_path / "no.json"), "--out", str(out)],
            "does not exist",
        ),
    ):
        result = runner.invoke(app, args)
        assert result.exit_code == 1 and message in result.output and "Traceback" not in result.output
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"not an image")
    result = runner.invoke(app, ["correct", "warp", str(bad), "--detection", str(detection), "--out", str(out)])
    assert result.exit_code == 1 and "not a readable image" in result.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.png"]  # no partial output


def test_warp_with_every_board_failed(app, detection, tmp_path) -> None:
    det = DetectionResult.load_json(detection)
    data = det.to_dict()
    for b in data["boards"]:
        b["status"], b["reason"] = "failed", "sensor 0: dark"
        b["ok"][0] = False
        b["proj_px"][0] = [None, None]
    failed = tmp_path / "failed.json"
    DetectionResult.from_dict(data).save_json(failed)
    card = tmp_path / "card.png"
    cv2.imwrite(str(card), np.full((120, 160), 200, np.uint8))
    result = runner.invoke(
        app, ["correct", "warp", str(card), "--detection", str(failed), "--out", str(tmp_path / "f.png")]
    )
    assert result.exit_code == 1 and "every board failed" in result.output
    assert not (tmp_path / "f.png").exists()


def test_live_runs_and_redetects(app) -> None:
    result = runner.invoke(
        app, ["correct", "live", "--seconds", "0.6", "--redetect-every", "0.3", "--projector-size", SIZE]
    )
    assert result.exit_code == 0, result.output
    assert "frames shown" in result.output and "boards warped" in result.output
    line = next(x for x in result.output.splitlines() if "detections" in x)
    assert int(line.split()[-2]) >= 2


def test_live_through_a_projector_window(app, monkeypatch) -> None:
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    monkeypatch.setenv("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    pygame = pytest.importorskip("pygame")
    pygame.display.quit()
    try:
        args = ["correct", "live", "--seconds", "0.3", "--window", "preview", "--projector-size", SIZE]
        result = runner.invoke(app, args)
        assert result.exit_code == 0, result.output
        assert "frames shown" in result.output
        # a full-screen window has the display's size (1024x768 with SDL's dummy driver): it must match
        result = runner.invoke(app, ["correct", "live", "--seconds", "0.3", "--window", "0", "--projector-size", SIZE])
        assert result.exit_code == 1 and "--projector-size 1024x768" in result.output
    finally:
        pygame.display.quit()


def test_detect_on_a_serial_port_reports_silent_boards(app, monkeypatch, tmp_path) -> None:
    pytest.importorskip("serial")
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    monkeypatch.setenv("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    pygame = pytest.importorskip("pygame")
    pygame.display.quit()
    boards = tmp_path / "boards.json"
    boards.write_text('[{"board_id": 1, "width_mm": 120, "height_mm": 90}]')
    out = tmp_path / "hw.json"
    # pyserial's loop:// port echoes every request: no board answers, every line read back is garbled
    args = ["correct", "detect", "--serial", "loop://", "--boards", str(boards), "--projector", "preview"]
    try:
        result = runner.invoke(app, [*args, "--out", str(out), "--settle", "0"])
    finally:
        pygame.display.quit()
    assert result.exit_code == 0, result.output
    det = DetectionResult.load_json(out)
    assert det.boards[0].status == "failed" and "no reply" in (det.boards[0].reason or "")
    result = runner.invoke(app, ["correct", "detect", "--serial", "loop://", "--out", str(tmp_path / "x.json")])
    assert result.exit_code == 1 and "--boards" in result.output
    bad = tmp_path / "bad.json"
    bad.write_text("{")
    result = runner.invoke(app, [*args[:4], "--boards", str(bad), "--out", str(tmp_path / "x.json")])
    assert result.exit_code == 1 and "not JSON" in result.output and not (tmp_path / "x.json").exists()
