"""Synthetic buildings and survey walks with ground truth, for demos and tests.

``simulate_walk`` returns everything in memory; ``simulate_session`` writes it as a session folder.
The model and its parameters are described in ``docs/simulator.md``.
"""

from h4lo.simulate.session_writer import simulate_session, write_session
from h4lo.simulate.simulated import SimulatedWalk, simulate_motion, simulate_walk

__all__ = ["SimulatedWalk", "simulate_motion", "simulate_session", "simulate_walk", "write_session"]
