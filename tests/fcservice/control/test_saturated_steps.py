"""The sliding-mode laws' anti-windup on chapter III's saturating steps (1 rad on φ, θ, ψ at
once), flown on the gimbal rig of ``fcservice sim`` (plant, mixer, 20 ms motor lag) for 25 s:
the steps, then the 6 rad/s² disturbance and I +30 % at 20 s.

History, measured: without anti-windup SOSMC diverged after 3.0 s (rotors saturated 93 % of
the time) and AFCN-CSOSMC, learning π̂ and k̂2 while U was clipped, after 3.5 s (98 %); both on
iii-square at 21.7 s, when the square wave and the disturbance start together. With the
anti-windup but the limit taken as a box on U (Euler coordinates), iii-step still diverged after
the disturbance onset (SOSMC 29 s, AFCN-CSOSMC 24.9 s). With the limit on the body torque the
rotors can give (``fcservice.control.torque``, the cascade's second step with bounds), measured
over these 25 s: rotation RMSE SOSMC 0.31 / 0.54 rad, AFCN-CSOSMC 0.29 / 0.54 rad (iii-step /
iii-square; PID 0.50 on iii-square); over the full 60 s 0.23 / 0.54 and 0.20 / 0.54 rad.
"""

import pytest

from fcservice.evaluation.metrics import compute_metrics
from fcservice.evaluation.sim import simulate


@pytest.mark.parametrize("law", ["sosmc", "afcn_csosmc"])
@pytest.mark.parametrize("scenario, rmse_bound", [("iii-step", 0.45), ("iii-square", 0.7)])
def test_tuned_preset_survives_the_saturating_chapter_iii_steps(law, scenario, rmse_bound):
    metrics = compute_metrics(simulate(scenario, law, "tuned", "torque", duration=25.0))
    assert not metrics["diverged"]
    assert metrics["rmse_rotation"] < rmse_bound
