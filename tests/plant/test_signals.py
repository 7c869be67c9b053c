import math

import numpy as np
import pytest

from plant.signals import Signal, SignalError, Term


def numeric_derivative(signal, t, h=1e-5):
    return (signal(t + h) - signal(t - h)) / (2 * h)


@pytest.mark.parametrize(
    "table",
    [
        {"kind": "sin", "amplitude": 1.5, "period": 7.0, "phase": 0.3},
        {"kind": "cos", "amplitude": -1.0, "omega": 0.7},
        {"kind": "ramp", "value": 0.1, "slope": 0.05},
        {"kind": "sine_product", "amplitude": 2.0, "omegas": [0.5, 1.3, 2.1]},
    ],
)
def test_derivatives_are_the_analytic_ones(table):
    signal = Signal.from_toml(table)
    for t in np.linspace(0.3, 20.0, 17):
        y, dy, ddy = signal.evaluate(t)
        assert dy == pytest.approx(numeric_derivative(signal, t), abs=1e-6)
        assert ddy == pytest.approx(
            (signal.evaluate(t + 1e-5)[1] - signal.evaluate(t - 1e-5)[1]) / 2e-5, abs=1e-5)


def test_window_and_sum():
    signal = Signal.from_toml([
        {"kind": "cos", "amplitude": 1.0, "period": 20.0, "t_from": 10.0, "t_to": 60.0},
        {"kind": "constant", "value": 2.0},
    ])
    assert signal(9.999) == pytest.approx(2.0)
    assert signal(10.0) == pytest.approx(1.0)  # cos(π) = −1, the jump of iv-circle
    assert signal(60.0) == pytest.approx(2.0)
    assert signal.evaluate(5.0)[1] == 0.0


def test_square_wave():
    signal = Signal.from_toml({"kind": "square", "amplitude": 0.5, "period": 20.0})
    t = np.array([0.0, 5.0, 9.99, 10.01, 19.99, 20.01])
    np.testing.assert_allclose(signal(t), [0.5, 0.5, 0.5, -0.5, -0.5, 0.5])
    assert np.all(signal.evaluate(t)[1] == 0.0)


def test_array_and_scalar_forms():
    signal = Signal.from_toml(3.0)
    assert signal(1.0) == 3.0 and isinstance(signal(1.0), float)
    assert signal(np.zeros(4)).shape == (4,)


def test_frequency_and_period_mean_the_same():
    a = Signal.from_toml({"kind": "sin", "amplitude": 1.0, "frequency": 0.0955})
    b = Signal.from_toml({"kind": "sin", "amplitude": 1.0, "omega": 2 * math.pi * 0.0955})
    assert a(3.3) == pytest.approx(b(3.3))


@pytest.mark.parametrize(
    "table, message",
    [
        ({"kind": "triangle"}, "unknown signal kind"),
        ({"amplitude": 1.0}, "no 'kind'"),
        ({"kind": "sin", "amplitude": 1.0, "periode": 3.0}, "unknown key"),
        ({"kind": "sin", "period": 3.0, "omega": 2.0}, "only one of"),
        ({"kind": "sin", "period": -3.0}, "positive"),
        ({"kind": "constant", "value": 1.0, "t_from": 5.0, "t_to": 5.0}, "empty window"),
        ({"kind": "square", "amplitude": 1.0}, "positive rate"),
        ({"kind": "constant", "value": float("nan")}, "non-finite"),
    ],
)
def test_bad_terms_are_refused_with_a_reason(table, message):
    with pytest.raises(SignalError, match=message):
        Signal.from_toml(table)


def test_term_is_frozen_data():
    term = Term("constant", value=1.0)
    with pytest.raises(AttributeError):
        term.value = 2.0  # type: ignore[misc]
