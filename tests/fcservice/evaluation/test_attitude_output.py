"""iv-ramp in attitude output (the service's default: the vehicle's own attitude loop under the
position laws), which the torque-output campaign does not fly.

A regression test: with NNFOBC's former x, y learning rate of Ĝ (γ_G = 0.5) NNBC and NNFOBC
grew an x–y oscillation here after the 1 m step at t = 10 s, with 50–80° tilts (position RMSE
0.62 and 1.73 m; torque output 0.14 and 0.13 m): Ĝ learnt the attitude loop's lag and the
+50 % inertia as a smaller input gain. The service's divergence guard handed NNFOBC's flight
to PID at ~37 s. With γ_G = 0.05 on x, y both fly it within 0.15 m (``nnfobc.Gains.tuned``).
"""

import pytest

from fcservice.control.laws import LAWS
from fcservice.evaluation.metrics import compute_metrics
from fcservice.evaluation.sim import simulate

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("law", LAWS)
def test_every_tuned_law_flies_iv_ramp_in_attitude_output_within_half_a_metre(law):
    metrics = compute_metrics(simulate("iv-ramp", law, output="attitude"))
    assert not metrics["diverged"]
    assert metrics["rmse_position"] < 0.5
