"""The names the plant offers, without its physics: the dynamics models, the rigs and the
scenario catalogue. Light on purpose (no numpy, no numba): `fcplant --help` and the
parameter tables read them before any kernel is imported."""

from __future__ import annotations

from pathlib import Path

__all__ = ["CATALOGUE", "MODELS", "RIGS", "scenario_names"]

MODELS = ("newton-euler", "thesis")  # the keys of `plant.dynamics.MODELS`
RIGS = ("free", "gimbal")
CATALOGUE = Path(__file__).with_name("scenarios")


def scenario_names() -> list[str]:
    """The catalogue, sorted; a name's index here is its FC_SCENARIO / SIM_SCENARIO value."""
    return sorted(path.stem for path in CATALOGUE.glob("*.toml"))
