"""NNBC — RBF-network backstepping: NNFOBC (``nnfobc``) with η1 = η2 = 0 (``controllers.md``).

So Q = ẏ_d + C e1, X = 0, and F, G are learned by the same networks, robust term and
adaptation laws (IV.14–IV.29). Only the gains differ; state and step are NNFOBC's.
"""

from __future__ import annotations

from typing import Any, Self

import numpy as np

from fcservice.control import bc, fobc, nnfobc
from fcservice.control.laws import GainError
from fcservice.control.nnfobc import State, initial_state, step
from fcservice.control.vehicle import NominalVehicle

__all__ = ["Gains", "State", "initial_state", "step"]


class Gains(nnfobc.Gains):
    """NNFOBC's gains with a fractional part whose η1 = η2 = 0."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if (self.fractional.eta1 != 0.0).any() or (self.fractional.eta2 != 0.0).any():
            raise GainError("NNBC has no fractional terms: eta1 and eta2 must be 0")

    @classmethod
    def backstepping(
        cls, c: np.ndarray, c_check: np.ndarray, vehicle: NominalVehicle | None = None, **overrides: Any
    ) -> Self:
        """NNBC gains from C and Č (η1 = η2 = 0) and NNFOBC's adaptation defaults for `vehicle`."""
        no_fractional = np.zeros(())  # η1 = η2 = 0 on every subsystem
        return cls.from_fractional(
            fobc.Gains(c=c, c_check=c_check, eta1=no_fractional, eta2=no_fractional), vehicle, **overrides
        )

    @classmethod
    def thesis(cls, vehicle: NominalVehicle | None = None) -> Gains:
        """Table IV.1 for NNBC verbatim: x, y C = 0.05, Č = 0.02; z 0.01, 0.09; φ, θ 0.07, 0.09;
        ψ 0.1, 0.09; the (2, 5, 1) network with b = 1 on raw inputs. The adaptation constants
        the thesis leaves out are NNFOBC's."""
        return cls.backstepping(
            c=np.array([0.05, 0.05, 0.01, 0.07, 0.07, 0.1]),
            c_check=np.array([0.02, 0.02, 0.09, 0.09, 0.09, 0.09]),
            vehicle=vehicle,
            input_scale=1.0,
            normalised_basis=False,
        )

    @classmethod
    def tuned(cls, vehicle: NominalVehicle | None = None) -> Gains:
        """Ours: BC's tuned C, Č (``bc.Gains.tuned``) with NNFOBC's tuned adaptation for `vehicle`."""
        bc_gains = bc.Gains.tuned()
        return cls.backstepping(c=bc_gains.c, c_check=bc_gains.c_check, vehicle=vehicle)
