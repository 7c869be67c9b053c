import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from fcservice.control.rbf import RbfLayer, RbfParameterError, rbf_basis


def test_default_is_the_2_5_1_network():
    layer = RbfLayer()
    levels = np.linspace(-3, 3, 5)
    np.testing.assert_array_equal(layer.centres, np.stack([levels, levels], axis=1))
    assert layer.width == 1.0 and layer.nodes == 5 and layer.inputs == 2


def test_values_against_the_formula():
    layer = RbfLayer()
    chi = np.array([0.4, -1.2])
    expected = [np.exp(-np.sum((chi - c) ** 2) / 2.0) for c in layer.centres]
    np.testing.assert_allclose(rbf_basis(layer, chi), expected)
    assert rbf_basis(layer, np.array([1.5, 1.5]))[3] == pytest.approx(1.0)


def test_width_and_input_scale():
    narrow = RbfLayer.on_diagonal(5, width=0.03)
    assert narrow.centres.shape == (5, 5)
    chi = np.full(5, 0.01)
    assert rbf_basis(narrow, chi)[2] == pytest.approx(np.exp(-5 * 0.01**2 / (2 * 0.03**2)))
    scaled = RbfLayer(input_scale=np.array([10.0, 2.0]))
    np.testing.assert_allclose(
        rbf_basis(scaled, np.array([15.0, 3.0])), rbf_basis(RbfLayer(), np.array([1.5, 1.5]))
    )


def test_vectorised_over_leading_axes_with_per_subsystem_scale():
    rng = np.random.default_rng(4)
    chi = rng.normal(size=(7, 3, 2))
    scale = np.array([[1.0, 2.0], [0.5, 0.5], [3.0, 1.0]])  # one row per subsystem
    layer = RbfLayer(input_scale=scale)
    out = rbf_basis(layer, chi)
    assert out.shape == (7, 3, 5)
    for i in range(3):
        np.testing.assert_allclose(out[4, i], rbf_basis(RbfLayer(input_scale=scale[i]), chi[4, i]))


@settings(max_examples=200, deadline=None)
@given(arrays(float, (4, 2), elements=st.floats(-1e300, 1e300, allow_nan=False)))
def test_bounded_and_finite_for_finite_input(chi):
    with np.errstate(over="ignore"):
        out = rbf_basis(RbfLayer(), chi)
    assert np.all(np.isfinite(out)) and np.all((out >= 0) & (out <= 1))


@pytest.mark.parametrize(
    "kwargs",
    [
        {"centres": np.zeros(5)},
        {"centres": np.zeros((0, 2))},
        {"width": 0.0},
        {"width": float("nan")},
        {"input_scale": 0.0},
        {"input_scale": np.ones(3)},
    ],
)
def test_bad_parameters(kwargs):
    with pytest.raises(RbfParameterError):
        RbfLayer(**kwargs)


def test_wrong_input_size():
    with pytest.raises(RbfParameterError, match=r"\(\.\.\., 2\)"):
        rbf_basis(RbfLayer(), np.zeros(3))
