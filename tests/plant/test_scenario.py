import math

import numpy as np
import pytest

from plant.scenario import ScenarioError, load_scenario, scenario_index, scenario_names

ALL = ["iii-sine-dist", "iii-sine-inertia", "iii-square", "iii-step",
       "iv-circle", "iv-eight", "iv-hover", "iv-ramp"]


def test_catalogue_holds_the_eight_thesis_cases():
    assert scenario_names() == ALL
    assert scenario_index("iv-eight") == ALL.index("iv-eight")


def test_iv_eight_is_exactly_the_spec():
    s = load_scenario("iv-eight")
    assert s.rig == "free" and s.duration == 60.0 and s.initial.position == (0.0, 0.0, 2.0)
    for t in (0.0, 9.9, 10.0, 23.4, 59.9, 60.0):
        inside = 10.0 <= t < 60.0
        assert s.reference("x", t)[0] == pytest.approx(math.cos(math.pi * t / 20) if inside else 0.0)
        assert s.reference("y", t)[0] == pytest.approx(-math.sin(2 * math.pi * t / 20) if inside else 0.0)
        assert s.reference("z", t)[0] == 4.0 and s.reference("yaw", t)[0] == 0.5
    assert s.thesis["nnfobc"]["rmse_position"] == 0.0164


def test_wind_of_iv_6_starts_after_30s_on_all_six_axes():
    s = load_scenario("iv-hover")
    assert np.all(s.accelerations(29.9) == 0.0)
    t = 31.7
    expected = 2.0 * math.sin(0.5 * t) * math.sin(1.3 * t) * math.sin(2.1 * t)
    np.testing.assert_allclose(s.accelerations(t), np.full(6, expected))


def test_parameter_changes_follow_their_times():
    s = load_scenario("iv-circle")
    inertia = s.multipliers(np.array([-1.0, 11.9, 14.5, 16.0])).inertia
    np.testing.assert_allclose(inertia, [[1, 1, 1], [1, 1, 1], [1.5, 1.5, 1], [1.5, 1.5, 1.5]])
    step = load_scenario("iii-step")
    assert step.multipliers(39.9).inertia[2] == 1.3
    np.testing.assert_allclose(step.multipliers(40.0).inertia, [1, 1, 1])
    np.testing.assert_allclose(step.accelerations(30.0), [0, 0, 0, 6, 6, 6])
    np.testing.assert_allclose(step.accelerations([-5.0, 30.0])[:, 3], [0, 6])


def test_ramp_and_chapter_three_references():
    assert load_scenario("iv-ramp").reference("z", 10.0)[:2] == pytest.approx((0.6, 0.05))
    sine = load_scenario("iii-sine-dist")
    assert sine.rig == "gimbal"
    assert sine.reference("roll", 1.0)[0] == pytest.approx(math.sin(2 * math.pi * 0.0955))
    assert sine.reference("x", 1.0) == (0.0, 0.0, 0.0)


def test_user_scenario_from_a_toml_file(tmp_path):
    path = tmp_path / "my-hop.toml"
    path.write_text(
        'title = "a hop"\nchapter = 4\nduration = 12.5\n'
        '[initial]\nposition = [0, 0, 1]\n'
        '[reference]\nz = { kind = "square", amplitude = 0.5, period = 8.0 }\n'
        '[[change]]\nwhat = "rotor_efficiency"\nrotor = 2\nfactor = 0.7\nt_from = 5.0\n'
    )
    s = load_scenario(path)
    assert s.name == "my-hop" and s.duration == 12.5
    np.testing.assert_allclose(s.multipliers(6.0).rotor_efficiency, [1, 0.7, 1, 1])
    assert s.multipliers(4.0).mass == 1.0
    assert load_scenario(str(path)) is s  # cached by path


@pytest.mark.parametrize(
    "body, message",
    [
        ('rig = "trapeze"\n', "rig must be"),
        ('duratoin = 3\n', "unknown key"),
        ('[reference]\nroll = 1.0\n', "not one of x, y, z, yaw"),
        ('[[change]]\nwhat = "colour"\nfactor = 2\n', "what"),
        ('[[change]]\nwhat = "mass"\nfactor = -1\n', "positive"),
        ('[[disturbance]]\naxes = ["w"]\nsignal = 1.0\n', "disturbance axes"),
        ('[initial]\nposition = [0, 0]\n', "three finite numbers"),
        ('[reference]\nx = { kind = "sin", amplitude = 1, omeg = 2 }\n', "unknown key"),
        ('this is = not toml [', "not valid TOML"),
        ('[reference]\nz = "two"\n', r"reference\.z must be a number, a table or a list of tables, not 'two'"),
        ('duration = "ten"\n[reference]\nz = 2.0\n', r"duration must be a finite number, not 'ten'"),
        ('[reference]\nx = { kind = "zigzag", amplitude = 1 }\n',
         r"reference\.x: unknown kind 'zigzag' \(kinds: constant, ramp, sin, cos, square, sine_product\)"),
        ('[reference]\nx = { kind = "sin", amplitude = "big" }\n', r"reference\.x: sin term"),
        ('title = "t"\nduration = 10.0\n', r"no \[reference\] table"),
        ('[reference]\nz = 2.0\n[[change]]\nwhat = "mass"\nfactor = "half"\n', r"change\[0\]\.factor must be"),
        ('[reference]\nz = 2.0\n[[disturbance]]\naxes = ["x"]\n', r"disturbance\[0\] has no signal"),
        ('chapter = "four"\n[reference]\nz = 2.0\n', "chapter must be a whole number"),
    ],
)
def test_bad_files_say_what_is_wrong(tmp_path, body, message):
    path = tmp_path / "bad.toml"
    path.write_text(body)
    with pytest.raises(ScenarioError, match=message) as info:
        load_scenario(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)


def test_unknown_name_lists_the_catalogue():
    with pytest.raises(ScenarioError, match="iv-eight"):
        load_scenario("iv-figure-nine")
    with pytest.raises(ScenarioError, match="does not exist"):
        load_scenario("/nonexistent/file.toml")
