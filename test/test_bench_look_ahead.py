"""The look-ahead bench item: selected by name, its floor arithmetic, its headline keys."""

import math

import numpy as np
import pytest

from ground_height_corrector.bench import look_ahead
from ground_height_corrector.bench.common import ITEM_NAMES, ITEMS
from ground_height_corrector.bench.run import build_parser
from ground_height_corrector.model.params import load_config
from ground_height_corrector.solver import Solver

KEYS = ('look_ahead_swing_p50_ms', 'look_ahead_swing_cpu_ms', 'lane_floor_ms', 'floor_ratio',
        'node_e2e_p99_ms', 'node_cpu_per_estimate_ms')


def test_the_item_is_selected_by_name_and_writes_json():
    """--only look_ahead is item 9, a bench item like the others; --json takes a file."""
    assert ITEM_NAMES['look_ahead'] in ITEMS
    opts = build_parser().parse_args(['--only', 'look_ahead', '--json', 'x.json'])
    assert opts.only == 'look_ahead' and opts.json == 'x.json'


def test_lanes_count_from_the_state_to_the_horizon_or_their_fall():
    """Lane-seconds: lanes × (end − n0) dt nominally; to the fall where a lane fell."""
    solver = Solver(load_config(), num_threads=1)
    predictor = solver.state_predictor()
    state = predictor.orbit_state(0.0)
    n0 = predictor.phase_sample(0.0)
    end = predictor.end[predictor.changed_foothold(n0)]
    assert look_ahead.lane_seconds(solver, state, 220) == pytest.approx(
        220 * (end - n0) * predictor.dt)
    falls = np.array([math.nan, 0.5, 2.0])
    assert look_ahead.simulated_seconds(falls, 0.1, 1.6) == pytest.approx(1.5 + 0.4 + 1.5)


def test_the_headline_has_every_key_of_the_risky_swing_answer_and_the_node():
    """The --json keys come from the risky swing answer, its floor and the risky node run."""
    v = {'median': 4.0, 'p99': 6.0, 'cpu_median': 7.0}
    node = {'latency': {'median': 5.0, 'p99': 9.0}, 'node_cpu_per_estimate_ms': 8.0}
    r = {name: dict(v) for name in ('plain_calm', 'plain_risky', 'swing_calm', 'swing_risky')}
    r.update(lane_floor_ms=2.0, floor_ratio=2.0, lane_floor_cpu_ms=3.0, floor_ratio_cpu=7 / 3,
             lane_floor_to_fall_ms=3.0, floor_ratio_to_fall=4 / 3, lane_floor_cpu_1thread_ms=3.0,
             floor_ratio_cpu_1thread=2.0,
             node={'variants': {'risky': node, 'calm': node}})
    headline = look_ahead.headline(r)
    assert all(headline[k] is not None for k in KEYS)
    assert (headline['look_ahead_swing_p50_ms'], headline['node_e2e_p99_ms'],
            headline['node_cpu_per_estimate_ms']) == (4.0, 9.0, 8.0)
