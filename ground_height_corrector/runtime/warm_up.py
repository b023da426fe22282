"""The node's warm-up: every kernel its answers use compiled (or loaded) before it is ready.

The executor thread must never wait on a compilation, so the worker runs this before
the node subscribes: the periodic answer's kernels and the K curve of the configured
gait, and, where the node looks ahead from a robot state, the whole look-ahead batch
past the risk gate (its kernels and the lane pool start here, not in the worker's first
answer; warming the probe only was followed by an abort at exit in
doc/state_aware/node_speed.py).
"""

from __future__ import annotations

import dataclasses

from ground_height_corrector.model.params import STATE_PREDICTIONS


def warm_up(solver, config) -> None:
    """Compile or load the kernels, then cache K for the configured walking parameters."""
    solver.warm_up()
    sigma = config.node.warm_up_sigma
    walking = config.walking
    if sigma <= 0.0:
        return
    solver.solve(0.0, sigma, walking)
    if config.node.prediction in STATE_PREDICTIONS:
        state = solver.state_predictor(walking).orbit_state(0.0)
        solver.solve_from_state_plan(
            0.0, sigma, walking, dataclasses.replace(state, stance_plan=0.0, other_plan=0.0),
            gate=False)
