import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from fcservice.control.fuzzy import (
    FuzzyParameterError,
    MembershipFunctions,
    log_membership,
    membership,
    product_basis,
)

PI = math.pi


def test_thesis_functions_are_those_of_iii_2_4():
    chi = np.linspace(-4.0, 4.0, 41)
    mu = membership(MembershipFunctions.thesis(), chi)
    assert mu.shape == (41, 5)
    np.testing.assert_allclose(mu[:, 0], 1 / (1 + np.exp((3 * PI / 2) * (chi + 2 * PI / 3))))
    np.testing.assert_allclose(mu[:, 4], 1 / (1 + np.exp(-(3 * PI / 2) * (chi - 2 * PI / 3))))
    for j, c in zip((1, 2, 3), (-PI / 6, 0.0, PI / 6)):
        np.testing.assert_allclose(mu[:, j], np.exp(-(((chi - c) / (PI / 3)) ** 2)))


def test_gaussian_functions_of_iii_3_3():
    sets = MembershipFunctions.gaussian()
    np.testing.assert_allclose(sets.centres, np.linspace(-3, 3, 5))
    assert sets.std == 0.034 and sets.size == 5
    chi = np.array([-1.49, 0.02, 3.1])
    mu = membership(sets, chi)
    np.testing.assert_allclose(mu, np.exp(-0.5 * ((chi[:, None] - sets.centres) / 0.034) ** 2))


def test_product_basis_is_the_normalised_product():
    sets_1 = MembershipFunctions.thesis()
    sets_2 = MembershipFunctions.gaussian(std=1.0)
    x1 = np.array([0.3, -1.0])
    x2 = np.array([-0.7, 2.5])
    basis = product_basis(sets_1, x1, sets_2, x2)
    assert basis.shape == (2, 25)
    for b in range(2):
        rules = np.outer(membership(sets_1, x1[b]), membership(sets_2, x2[b])).ravel()
        np.testing.assert_allclose(basis[b], rules / rules.sum())


def test_basis_vectorised_over_subsystems_and_batch():
    rng = np.random.default_rng(5)
    x1 = rng.normal(size=(4, 3))
    x2 = rng.normal(size=(4, 3))
    sets = MembershipFunctions.thesis()
    basis = product_basis(sets, x1, sets, x2)
    assert basis.shape == (4, 3, 25)
    np.testing.assert_allclose(basis[2, 1], product_basis(sets, x1[2, 1], sets, x2[2, 1]))


def test_narrow_sets_far_from_every_centre_still_normalise_to_the_nearest_rule():
    sets = MembershipFunctions.gaussian()  # std 0.034: every degree underflows beyond the span
    assert np.all(membership(sets, 5.0) == 0.0) and np.all(membership(sets, -4.5) == 0.0)
    basis = product_basis(sets, np.array(5.0), sets, np.array(-4.5))
    # nearest centres: x1 -> 3 (index 4), x2 -> -3 (index 0)
    assert basis.argmax() == 4 * 5 + 0
    assert basis.max() == pytest.approx(1.0)
    assert basis.sum() == pytest.approx(1.0)


finite = st.floats(-1e308, 1e308, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(arrays(float, 3, elements=finite), arrays(float, 3, elements=finite), st.booleans())
def test_basis_sums_to_one_and_is_finite_for_any_finite_input(x1, x2, thesis):
    sets = MembershipFunctions.thesis() if thesis else MembershipFunctions.gaussian()
    basis = product_basis(sets, x1, sets, x2)
    assert np.all(np.isfinite(basis)) and np.all(basis >= 0)
    np.testing.assert_allclose(basis.sum(axis=-1), 1.0)
    assert np.all(np.isfinite(log_membership(sets, x1)))


@pytest.mark.parametrize(
    "kwargs",
    [
        {"centres": [0.0], "std": 0.0},
        {"centres": [np.nan], "std": 1.0},
        {"centres": [[0.0, 1.0]], "std": 1.0},
        {"centres": [0.0], "std": 1.0, "shoulders": (1.0, -1.0), "shoulder_slope": 1.0},
        {"centres": [0.0], "std": 1.0, "shoulders": (-1.0, 1.0), "shoulder_slope": 0.0},
    ],
)
def test_bad_parameters(kwargs):
    with pytest.raises(FuzzyParameterError):
        MembershipFunctions(**kwargs)
