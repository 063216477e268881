"""Simulated stereo observation nights with ground truth (the test bed of every stage).

``simulate_night`` writes a night into an archive in exactly the raw frame contract, with its
manifest, element sets, a local star catalog and the ground truth tables.
"""

from .night import SimulationResult, simulate_night
from .scenario import SCENARIOS, PassSpec, Scenario, get_scenario

__all__ = ["SCENARIOS", "PassSpec", "Scenario", "SimulationResult", "get_scenario",
           "simulate_night"]
