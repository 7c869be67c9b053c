"""The light name lists agree with the physics and the files they name."""

from plant import catalogue, dynamics, scenario


def test_the_model_names_are_the_dynamics_models():
    assert catalogue.MODELS == tuple(dynamics.MODELS)


def test_every_scenario_name_loads_on_the_rig_it_names():
    for name in catalogue.scenario_names():
        assert scenario.load_scenario(name).rig in catalogue.RIGS
