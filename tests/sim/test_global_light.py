"""The virtual rig's global light: interreflections between diffuse patches and subsurface blur."""

from __future__ import annotations

import numpy as np
import pytest

from lightscan._core.errors import InputError
from lightscan.sim import Renderer, make_scene, scaled_rig_model
from lightscan.sim.global_light import GlobalLight, GlobalLightRenderer, concave_corner_scene

SEED = 99
#: Form factor from a point on the fold of a 90-degree wedge to the whole other (infinite) plane:
#: (1 - cos 90 deg) / 2 = 1/2. Near the fold each plane reflects about albedo * F of the other's light.
FOLD_FORM_FACTOR = 0.5
#: The camera sees a finite part of each plane and the patches are 6 px blocks: the indirect light at the fold
#: reaches this fraction of the one-bounce value at least.
FOLD_FRACTION_SEEN = 0.5


@pytest.fixture(scope="module")
def rig():
    return scaled_rig_model(0.25)


def _white(rig) -> np.ndarray:
    return np.full(rig.projector.size.shape, 255, np.uint8)


def test_a_plane_does_not_light_itself(rig) -> None:
    glr = GlobalLightRenderer(Renderer(make_scene("plane"), rig))
    direct = glr.renderer.expected(_white(rig))
    assert np.abs(glr.global_part(direct)).max() == 0.0


def test_corner_one_bounce_near_the_fold_follows_the_form_factor(rig) -> None:
    albedo = 0.9
    scene = concave_corner_scene(albedo=albedo)
    glr = GlobalLightRenderer(Renderer(scene, rig), GlobalLight(bounces=1))
    direct = glr.renderer.expected(_white(rig))
    indirect = glr.global_part(direct)
    truth = glr.truth
    # pixels within 10 px of the fold (where the planes meet: the object index changes along a row)
    fold_col = int(np.median(np.argmax(np.diff(truth.object_index, axis=1) != 0, axis=1)))
    near = np.zeros(truth.hit.shape, bool)
    near[:, fold_col - 10 : fold_col + 10] = True
    other_side = direct[:, fold_col + 15 : fold_col + 40].mean()  # the right plane's radiance in DN
    expected = albedo * FOLD_FORM_FACTOR * other_side  # upper estimate: the whole infinite plane
    got = float(indirect[near & (truth.object_index == 0)].mean())
    print(f"indirect light near the fold {got:.1f} DN, one-bounce form-factor bound {expected:.1f} DN")
    assert FOLD_FRACTION_SEEN * expected <= got <= expected


def test_more_bounces_add_light(rig) -> None:
    scene = concave_corner_scene()
    white = _white(rig)
    totals = [
        float(GlobalLightRenderer(Renderer(scene, rig), GlobalLight(bounces=n)).expected(white).sum())
        for n in (0, 1, 2, 3)
    ]
    assert totals[0] < totals[1] < totals[2] < totals[3]
    assert totals[3] - totals[2] < totals[2] - totals[1]  # each bounce brings less (albedo x form factor < 1)


def test_subsurface_blur_keeps_the_light_and_lowers_fine_stripes(rig) -> None:
    renderer = Renderer(make_scene("plane"), rig)
    stripes = np.zeros(rig.projector.size.shape, np.uint8)
    stripes[:, ::2] = 255
    plain = GlobalLightRenderer(renderer, GlobalLight(bounces=0)).expected(stripes)
    blurred = GlobalLightRenderer(
        renderer, GlobalLight(bounces=0, subsurface_fraction=0.6, subsurface_sigma_px=3.0)
    ).expected(stripes)
    inner = (slice(20, -20), slice(20, -20))
    assert blurred[inner].mean() == pytest.approx(plain[inner].mean(), rel=1e-3)
    assert blurred[inner].std() < 0.6 * plain[inner].std()


def test_render_adds_noise_like_the_renderer(rig) -> None:
    glr = GlobalLightRenderer(Renderer(make_scene("plane"), rig), GlobalLight(bounces=0))
    white = _white(rig)
    np.testing.assert_array_equal(glr.render(white, SEED), glr.renderer.render(white, SEED))
    assert glr.render_sequence(np.stack([white, white]), SEED).shape == (2, *rig.cameras[0].size.shape)


def test_bad_settings_are_named(rig) -> None:
    with pytest.raises(InputError, match="bounces"):
        GlobalLight(bounces=-1)
    with pytest.raises(InputError, match="subsurface_fraction"):
        GlobalLight(subsurface_fraction=1.5)
    with pytest.raises(InputError, match="yaw_deg"):
        concave_corner_scene(yaw_deg=80.0)
    with pytest.raises(InputError, match="renderer"):
        GlobalLightRenderer("renderer")  # type: ignore[arg-type]
