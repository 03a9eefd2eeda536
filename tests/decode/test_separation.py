"""Direct/global separation (Nayar et al.) and the direct/global bit classification (Xu and Aliaga)."""

from __future__ import annotations

import numpy as np
import pytest

from lightscan._core.errors import InputError, ShapeError
from lightscan.decode.separation import DirectGlobal, classify_direct_global, separate_direct_global

SEED = 4242
#: float32 arithmetic on values of a few hundred DN.
FLOAT32_DN = 1e-3


def test_separation_recovers_direct_and_global_of_half_lit_patterns() -> None:
    rng = np.random.default_rng(SEED)
    direct = rng.uniform(5, 200, (16, 16)).astype(np.float32)
    global_ = rng.uniform(0, 150, (16, 16)).astype(np.float32)
    on = rng.random((4, 16, 16)) < 0.5
    on[1] = ~on[0]  # a pattern and its inverse: every pixel lit once and dark once
    frames = np.where(on, direct, 0.0) + global_ / 2
    sep = separate_direct_global(frames)
    np.testing.assert_allclose(sep.direct, direct, atol=FLOAT32_DN)
    np.testing.assert_allclose(sep.global_, global_, atol=FLOAT32_DN)
    np.testing.assert_allclose(sep.global_fraction, global_ / (direct + global_), atol=1e-5)


def test_separation_with_a_projector_black_level() -> None:
    b, ld, lg = 0.1, 120.0, 60.0
    # Nayar et al. with half the pixels on and a black level b: L+ = Ld + (1 + b) Lg / 2, L- = b Ld + (1 + b) Lg / 2
    lit = ld + (1 + b) * lg / 2
    dark = b * ld + (1 + b) * lg / 2
    sep = separate_direct_global(np.array([[[lit]], [[dark]]]), black_level=b)
    assert sep.direct[0, 0] == pytest.approx(ld, abs=FLOAT32_DN)
    assert sep.global_[0, 0] == pytest.approx(lg, abs=FLOAT32_DN)


def test_classification_table() -> None:
    sep = DirectGlobal(
        np.array([[100.0, 100.0, 30.0, 30.0, 2.0, 30.0]]), np.array([[20.0, 20.0, 80.0, 80.0, 5.0, 80.0]])
    )
    frame = np.array([[130.0, 10.0, 90.0, 20.0, 5.0, 60.0]])
    inverse = np.array([[10.0, 130.0, 20.0, 90.0, 5.0, 60.0]])
    bits, uncertain = classify_direct_global(frame, inverse, sep, min_direct=4.0)
    # strong direct: compare with the inverse; weak direct: the rules against d and g; too little direct; neither
    assert bits.tolist() == [[True, False, True, False, False, False]]
    assert uncertain.tolist() == [[False, False, False, False, True, True]]


def test_errors_name_the_parameter() -> None:
    with pytest.raises(ShapeError, match="frames"):
        separate_direct_global(np.zeros((1, 4, 4)))
    with pytest.raises(InputError, match="black_level"):
        separate_direct_global(np.zeros((2, 4, 4)), black_level=1.0)
    sep = DirectGlobal(np.ones((2, 2)), np.ones((2, 2)))
    with pytest.raises(ShapeError, match="frame"):
        classify_direct_global(np.ones((2, 3)), np.ones((2, 3)), sep, 1.0)
    with pytest.raises(InputError, match="min_direct"):
        classify_direct_global(np.ones((2, 2)), np.ones((2, 2)), sep, float("nan"))
