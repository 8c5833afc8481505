"""Simulation state and batched rollouts."""

from dexterity.sim.state import Snapshot, read_state, write_state

__all__ = ["Snapshot", "read_state", "write_state"]
