"""The projector window under SDL's dummy video driver: exactly the pattern's pixels, read back from the window."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from lightscan._core.errors import DeviceError, InputError, ShapeError
from lightscan._core.types import ImageSize
from lightscan.patterns.registry import codec_from_name
from lightscan.rig.devices import Projector
from lightscan.rig.sequencer import Sequencer

#: The dummy driver's one display (SDL fixes its desktop at 1024x768).
DUMMY_DESKTOP = ImageSize(1024, 768)
PREVIEW = ImageSize(320, 200)


@pytest.fixture
def pw(monkeypatch):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    monkeypatch.setenv("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    pygame = pytest.importorskip("pygame")
    from lightscan.rig import projector_window

    pygame.display.quit()  # the driver is chosen at display init
    yield projector_window
    if projector_window.ProjectorWindow._open_window is not None:
        projector_window.ProjectorWindow._open_window.close()
    pygame.display.quit()


def test_list_displays(pw) -> None:
    displays = pw.list_displays()
    assert len(displays) >= 1
    d = displays[0]
    assert d.index == 0 and d.size == DUMMY_DESKTOP and d.driver == "dummy"
    assert d.to_dict()["width"] == DUMMY_DESKTOP.width


def test_full_screen_window_shows_exactly_the_pattern(pw) -> None:
    rng = np.random.default_rng(0)
    with pw.ProjectorWindow(0) as window:
        assert isinstance(window, Projector)
        assert window.size == DUMMY_DESKTOP  # the display's own resolution: no scaling
        grey = rng.integers(0, 256, DUMMY_DESKTOP.shape, dtype=np.uint8)
        window.show(grey)
        t0 = window.last_presented_s
        shown = window.read_back()
        assert shown.dtype == np.uint8 and shown.shape == (*DUMMY_DESKTOP.shape, 3)
        np.testing.assert_array_equal(shown, np.repeat(grey[:, :, None], 3, axis=2))  # grey -> R = G = B
        colour = rng.integers(0, 256, (*DUMMY_DESKTOP.shape, 3), dtype=np.uint8)
        window.show(colour)
        t1 = window.last_presented_s
        np.testing.assert_array_equal(window.read_back(), colour)  # RGB order kept
        assert t0 is not None and t1 is not None and t1 >= t0 and window.frames_shown == 2


def test_preview_window_shows_every_gray_code_frame_exactly(pw) -> None:
    codec = codec_from_name("gray", PREVIEW, axes="uv")
    with pw.ProjectorWindow(0, preview=True, size=PREVIEW) as window:
        assert window.size == PREVIEW
        for frame in codec.generate():
            window.show(frame)
            np.testing.assert_array_equal(window.read_back()[:, :, 0], frame)


def test_the_sequencer_drives_the_window(pw) -> None:
    """A camera that reads the window back sees each frame of the sequence, in order."""
    codec = codec_from_name("gray", PREVIEW)

    class ScreenCamera:
        def __init__(self, window) -> None:
            self.window = window

        size = PREVIEW
        bit_depth = 8

        def grab(self) -> np.ndarray:
            return self.window.read_back()[:, :, 1]

    with pw.ProjectorWindow(0, preview=True, size=PREVIEW) as window:
        capture = Sequencer(window, [ScreenCamera(window)]).run(codec.generate())
    np.testing.assert_array_equal(capture.stacks[0], codec.generate())


def test_wrong_patterns_are_refused(pw) -> None:
    with pw.ProjectorWindow(0, preview=True, size=PREVIEW) as window:
        with pytest.raises(ShapeError, match=r"\(200, 320\).*got \(100, 160\)"):
            window.show(np.zeros((100, 160), np.uint8))
        with pytest.raises(InputError, match="uint8"):
            window.show(np.zeros(PREVIEW.shape, np.float32))


def test_window_errors(pw) -> None:
    with pytest.raises(DeviceError, match=r"display: expected an index in \[0, 0\]"):
        pw.ProjectorWindow(3)
    with pytest.raises(InputError, match="display"):
        pw.ProjectorWindow(-1)
    window = pw.ProjectorWindow(0, preview=True, size=PREVIEW)
    with pytest.raises(DeviceError, match="already open"):
        pw.ProjectorWindow(0)
    window.close()
    with pytest.raises(DeviceError, match="closed"):
        window.show(np.zeros(PREVIEW.shape, np.uint8))
    window.close()  # idempotent


def test_missing_pygame_is_explained(pw, monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "pygame", None)
    with pytest.raises(DeviceError, match=r"lightscan\[hardware\]"):
        pw.ProjectorWindow(0)
