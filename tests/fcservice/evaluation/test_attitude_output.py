"""Chapter IV in attitude output (the service's default: the vehicle's own attitude loop under
the position laws), where it differs from the torque output of the campaign.

Known and kept visible: after iv-ramp's 1 m step in x at t = 10 s (the circle starts at its
radius) NNBC and NNFOBC drive the vehicle into a lasting x–y oscillation with tilts of 0.7–1.4
rad, beyond the 35° tilt limit: the plant's PX4-like attitude loop lags the position laws'
tilt commands while II.29 clips them, and the networks adapt to the clipped loop (position
RMSE measured 0.62 and 1.73 m against 0.14 and 0.13 m in torque output, where the attitude laws
run here too). The service's divergence guard hands NNFOBC's flight to PID at ~37 s.
PID, BC, FOBC, AFNN-DBC, SOSMC and AFCN-CSOSMC stay within 0.31 m there.
"""

import pytest

from fcservice.evaluation.metrics import compute_metrics
from fcservice.evaluation.sim import simulate

pytestmark = pytest.mark.slow

OSCILLATING = pytest.mark.xfail(strict=True, reason="NN position laws oscillate behind the attitude loop "
                                "after iv-ramp's 1 m step (module docstring)")


@pytest.mark.parametrize("law, bound", [("bc", 0.5), pytest.param("nnbc", 0.5, marks=OSCILLATING),
                                        pytest.param("nnfobc", 0.5, marks=OSCILLATING)])
def test_iv_ramp_in_attitude_output_tracks_within_half_a_metre(law, bound):
    metrics = compute_metrics(simulate("iv-ramp", law, output="attitude"))
    assert not metrics["diverged"]
    assert metrics["rmse_position"] < bound
