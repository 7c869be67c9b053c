import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from numpy.polynomial import chebyshev

from fcservice.control.chebyshev import ChebyshevParameterError, chebyshev_terms


@pytest.mark.parametrize("order", [0, 1, 2, 5, 12])
def test_matches_numpy_chebyshev(order):
    x = np.linspace(-1.0, 1.0, 101)
    np.testing.assert_allclose(chebyshev_terms(x, order), chebyshev.chebvander(x, order), atol=1e-12)


def test_scaling_and_clipping():
    chi = np.array([-10.0, -2.0, 0.5, 2.0, 7.0])
    terms = chebyshev_terms(chi, 4, scale=2.0)
    x = np.clip(chi / 2.0, -1.0, 1.0)
    np.testing.assert_allclose(terms, chebyshev.chebvander(x, 4))
    np.testing.assert_allclose(terms[0], [1, -1, 1, -1, 1])  # T_l(-1) = (-1)^l


def test_vectorised_with_per_subsystem_scale():
    chi = np.arange(12.0).reshape(4, 3) - 5.0
    scale = np.array([1.0, 5.0, 10.0])
    terms = chebyshev_terms(chi, 3, scale)
    assert terms.shape == (4, 3, 4)
    np.testing.assert_allclose(terms[2, 1], chebyshev.chebvander([np.clip(chi[2, 1] / 5.0, -1, 1)], 3)[0])


@settings(max_examples=200, deadline=None)
@given(arrays(float, 6, elements=st.floats(-1e308, 1e308, allow_nan=False)))
def test_bounded_by_one_for_any_finite_input(chi):
    terms = chebyshev_terms(chi, 8)
    assert np.all(np.isfinite(terms)) and np.all(np.abs(terms) <= 1.0 + 1e-12)


@pytest.mark.parametrize("order, scale", [(-1, 1.0), (2.0, 1.0), (True, 1.0), (3, 0.0), (3, np.inf)])
def test_bad_arguments(order, scale):
    with pytest.raises(ChebyshevParameterError):
        chebyshev_terms(np.zeros(3), order, scale)
