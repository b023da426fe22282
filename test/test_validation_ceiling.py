"""The ceiling: copies of the MuJoCo plant's state, and the look-ahead walked on them.

A snapshot restored into the plant itself or into a plant built alike must continue
bit for bit as the plant did (falls included); the ceiling's lanes must be what a
copy walks from that snapshot on the node's ground, the answer the least-cost
candidate, and the plant being walked untouched by them.
"""

import dataclasses

import numpy as np
import pytest

from ground_height_corrector.model.params import load_config
from ground_height_corrector.model.robot_state import RobotState

pytest.importorskip('mujoco')

from ground_height_corrector.sim.evaluate import walk  # noqa: E402
from ground_height_corrector.sim.policies import (  # noqa: E402
    Ceiling, parse_policies, PlantView, StepRequest)
from ground_height_corrector.validation import ceiling  # noqa: E402
from ground_height_corrector.validation.plant import MujocoWalkingPlant  # noqa: E402


@pytest.fixture(scope='module')
def config():
    return load_config()


@pytest.fixture(scope='module')
def terrain():
    rng = np.random.default_rng(3)
    return np.concatenate([[0.0, 0.0], np.cumsum(rng.uniform(-0.03, 0.03, 10))])


def _trace(plant, last):
    return np.concatenate(plant.trace_chunks[-last:])


def test_snapshot_continues_bit_for_bit_in_a_twin_and_in_itself(config, terrain):
    plant = MujocoWalkingPlant(config, terrain, keep_trace_every=1)
    for k in range(2):
        plant.walk(float(terrain[k + 2]) + 0.02)      # 20 mm too high: the state is off
    snap = plant.snapshot()
    twin = plant.twin()
    twin.restore(snap)
    plans = [float(terrain[k + 2]) - 0.03 for k in range(2, 4)]
    expected = [plant.walk(p) for p in plans]
    assert [twin.walk(p) for p in plans] == expected
    assert np.array_equal(_trace(twin, 2), _trace(plant, 2), equal_nan=True)
    # A detour on another ground, then the snapshot again: the same continuation.
    twin.restore(snap)
    twin.set_ground(3, float(terrain[4]) + 0.05)
    twin.walk(0.0)
    twin.restore(snap)
    assert [twin.walk(p) for p in plans] == expected
    assert np.array_equal(_trace(twin, 2), _trace(plant, 2), equal_nan=True)
    assert np.array_equal(twin.sim.data.qpos, plant.sim.data.qpos)


def test_model_variant_takes_only_the_named_parts():
    state = RobotState(0.01, 0.02, 0.03, 0.04, 0.0, stance_plan=0.1, other_plan=0.2)
    orbit = RobotState(1.0, 2.0, 3.0, 4.0, 0.0)
    assert ceiling.model_variant(state, orbit, 'reported') == state
    z = ceiling.model_variant(state, orbit, 'orbit_z')
    assert (z.z, z.z_rate, z.phi, z.phi_rate, z.stance_plan) == (1.0, 2.0, 0.03, 0.04, 0.1)
    phi = ceiling.model_variant(state, orbit, 'orbit_phi')
    assert (phi.z, phi.z_rate, phi.phi, phi.phi_rate) == (0.01, 0.02, 3.0, 4.0)
    assert ceiling.model_variant(state, orbit, 'orbit') == dataclasses.replace(
        state, z=1.0, z_rate=2.0, phi=3.0, phi_rate=4.0)


def test_ceiling_picks_the_least_cost_lane_walked_on_a_copy(config, terrain):
    # Gate off, two candidates, two nodes: four lanes of two footsteps.
    config = config.replace(solver={'plan_offsets': [0.0, 0.024], 'plan_nodes': 2,
                                    'plan_min_risk': 0.0})
    spec = parse_policies('ceiling', 0.0, config)[0]
    policy = spec.build(config, num_threads=1, seed=1)
    assert isinstance(policy, Ceiling)
    plant = MujocoWalkingPlant(config, terrain)
    reference = plant.twin()
    calls = []
    lanes = policy.look_ahead.predictor(config.walking)
    original = lanes.expected_costs

    def spy(*args, **kwargs):
        out = original(*args, **kwargs)
        calls.append((args, kwargs, out))
        return out
    lanes.expected_costs = spy
    mu, sigma = float(terrain[2]) + 0.01, 0.02
    z = policy.plan(StepRequest(0, mu, sigma, config.walking, PlantView(plant)))
    assert len(calls) == 1 and len(policy.log.rows) == 4
    (state, mu_p, candidates, nodes, _weights), _, (costs, _falls) = calls[0]
    assert policy.last.source == 'state_plan'
    assert policy.last.offset == candidates[int(np.argmin(costs))]
    assert z == pytest.approx(mu_p + policy.last.offset)
    # Each lane: the copy from the snapshot, the changed footholds at μ + e.
    raw, fell, _reason = lanes.walk_lane(mu_p + candidates[1], mu_p + nodes[0], None)
    row = [r for r in policy.log.rows if r['delta'] == candidates[1]][0]
    assert row['plant_abs_phi_max'] == raw['abs_phi_max'] and row['plant_fell'] == fell
    copy = plant.twin()
    copy.restore(plant.snapshot())
    for j in (1, 2):
        copy.set_ground(j, mu_p + nodes[0])
    steps = [copy.walk(mu_p + candidates[1])]
    if not steps[0].fell:
        steps.append(copy.walk(mu_p + candidates[1]))
    assert any(r.fell for r in steps) == fell
    assert max(r.abs_phi_max for r in steps) <= raw['abs_phi_max']
    # The plant walked is untouched: it walks on as its twin that planned nothing.
    assert plant.walk(z) == reference.walk(z)
    assert isinstance(state, RobotState)


def test_ceiling_runs_in_the_evaluation_walk(config, terrain):
    config = config.replace(solver={'plan_offsets': [0.0, 0.012], 'plan_nodes': 2})
    spec = parse_policies('ceiling', 0.0, config)[0]
    policy = spec.build(config, num_threads=1, seed=1)
    plant = MujocoWalkingPlant(config, terrain)
    mu = terrain.copy()
    sigma = np.full(terrain.size, 0.02)
    walk(plant, policy, mu, sigma, 2, config.walking)
    assert len(plant.records) == 2
    assert policy.look_ahead.predictor().lanes_walked >= config.solver.plan_nodes


def test_ceiling_refuses_the_three_mass_plant(config, terrain):
    from ground_height_corrector.model.params import ConfigError
    from ground_height_corrector.sim.plant import WalkingPlant
    policy = parse_policies('ceiling', 0.0, config)[0].build(config, num_threads=1)
    plant = WalkingPlant(config, terrain)
    with pytest.raises(ConfigError, match='MuJoCo'):
        policy.plan(StepRequest(0, 0.0, 0.02, config.walking, PlantView(plant)))
