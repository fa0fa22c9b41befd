"""The simulator: smooth trajectories, exact inverse strapdown, sensor error models."""

from gins.sim.scenarios import SCENARIOS
from gins.sim.simulate import simulate

__all__ = ["SCENARIOS", "simulate"]
