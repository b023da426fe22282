"""Demo simulation pieces without ROS: mismatch, terrain, sensor, the walking plant."""

import math

import numpy as np
import pytest

from ground_height_corrector.model.params import ConfigError, GRAVITY, load_config
from ground_height_corrector.model.pattern import _samples
from ground_height_corrector.model.scenario import Scenario
from ground_height_corrector.sim.plant import Mismatch, WalkingPlant
from ground_height_corrector.sim.terrain import Sensor, Terrain


@pytest.fixture(scope='module')
def config():
    return load_config()


def test_mismatch_parsing_and_application(config):
    assert Mismatch.parse('none') == Mismatch(1.0, 1.0, 1.0)
    assert Mismatch.parse('default') == Mismatch()
    assert Mismatch.parse('mass=1.2') == Mismatch(1.2, 1.0, 1.0)
    plant = Mismatch.parse('mass=1.1,stiffness=2,dt=0.5').apply(config)
    assert plant.robot.body_mass == pytest.approx(55.0)
    assert plant.contact.stiffness == pytest.approx(2e5)
    assert plant.simulation.dt == pytest.approx(0.00075)
    for bad in ('mass', 'weight=2', 'mass=abc', 'dt=-1'):
        with pytest.raises(ConfigError):
            Mismatch.parse(bad)


def test_terrain_and_sensor_are_reproducible_and_bounded():
    a = Terrain.generate(200, seed=5)
    b = Terrain.generate(200, seed=5)
    np.testing.assert_array_equal(a.heights, b.heights)
    assert np.all(a.heights[:3] == 0.0)
    assert np.max(np.abs(np.diff(a.heights))) <= 0.03 + 1e-12
    assert np.max(np.abs(a.heights)) <= 0.12 + 1e-12
    assert not np.array_equal(a.heights, Terrain.generate(200, seed=6).heights)
    mu, sigma = Sensor((0.002, 0.015)).estimates(a, seed=5)
    mu2, sigma2 = Sensor((0.002, 0.015)).estimates(a, seed=5)
    np.testing.assert_array_equal(mu, mu2)
    assert sigma.min() >= 0.002 and sigma.max() <= 0.015
    z = (mu - a.heights) / sigma
    assert abs(np.mean(z)) < 0.3 and 0.8 < np.std(z) < 1.2
    biased, _ = Sensor((0.002, 0.015), bias=0.01).estimates(a, seed=5)
    np.testing.assert_allclose(biased - mu, 0.01)


def test_plant_on_flat_ground_walks_the_periodic_gait(config):
    plant = WalkingPlant(config, np.zeros(30))
    for _ in range(20):
        record = plant.walk(0.0)
        assert not record.fell
    ref = Scenario(config).reference
    assert min(r.phi_min for r in plant.records) == pytest.approx(ref['phi_min'][0], abs=1e-9)
    assert max(r.phi_max for r in plant.records) == pytest.approx(ref['phi_max'][0], abs=1e-9)


def test_plant_reproduces_the_scenario_for_one_early_contact(config):
    """Same kernel, same physics: an EC of 10 mm at foothold 3 gives the scenario's φ_min."""
    real = np.zeros(14)
    real[4:] = 0.01                         # foothold 3 onward (index j + 1)
    plant = WalkingPlant(config, real)
    plans = [0.0, 0.0, 0.0] + [0.01] * 8    # foothold 3 planned at 0: EC; later ones correct
    for z in plans:
        plant.walk(z)
    assert plant.records[2].phi_min == pytest.approx(
        Scenario(config).run(0.01).indicators['phi_min'], abs=1e-9)
    # Re-anchored on the real stance foot, the robot walks on normally afterwards.
    assert plant.records[-1].phi_min == pytest.approx(plant.records[0].phi_min, abs=2e-4)


def test_plant_walks_alike_on_a_platform_and_on_the_floor(config):
    """The same footsteps, shifted up or down as a whole, tip the robot the same way.

    The pitch pivot follows the stance foot (model/walker.py); with it left at the
    height where the walk began, a 10 cm platform changed max|φ| by over 2e-3 rad.
    """
    rng = np.random.default_rng(5)
    steps = np.r_[0.0, 0.0, 0.0, rng.uniform(-0.03, 0.03, 40)]
    heights = np.cumsum(steps)
    errors = rng.normal(0.0, 0.022, 36)
    runs = []
    for lift in (0.0, 0.1, -0.1):
        plant = WalkingPlant(config, heights + lift)
        for e in errors:
            plant.walk(float(plant.real[plant.step + 2] + e))
        runs.append(plant.records)
    assert sum(r.fell for r in runs[0]) >= 1
    for other in runs[1:]:
        assert [r.fell for r in other] == [r.fell for r in runs[0]]
        np.testing.assert_allclose([r.abs_phi_max for r in other],
                                   [r.abs_phi_max for r in runs[0]], atol=1e-9)


def _world(plant, state, pivot, shift, heights, sample):
    """World X, Z and Ż of the three masses at ``sample`` of the pattern of ``heights``."""
    bodies, _ = _samples(plant.gait, plant.dt, np.array([2 * sample]), heights - pivot, GRAVITY)
    x, z = bodies[0, :, 0] + shift, bodies[0, :, 1]
    xd, zd = bodies[0, :, 2], bodies[0, :, 3]
    c, s = math.cos(state[2]), math.sin(state[2])
    big_x = x * c + z * s
    return np.r_[big_x, pivot + state[0] - x * s + z * c, state[1] - xd * s + zd * c
                 - big_x * state[3]]


def test_moving_the_pivot_onto_the_stance_foot_keeps_every_mass_in_place(config):
    """Positions and vertical velocities before and after the re-pivoting agree (signs too)."""
    heights = np.r_[0.0, 0.0, 0.04, 0.08, 0.05, 0.05, 0.05, 0.05]
    plant = WalkingPlant(config, heights)
    plant.walk(0.04)
    plant.walk(0.08)                         # planned right: the re-anchoring moves nothing
    plant.state[2:] = (0.08, -0.6)           # a tilted, turning robot
    old = plant.state.copy()
    state, d_pivot, d_shift = plant._start_of_step(plant._anchor_delta())
    assert d_pivot == pytest.approx(0.04)    # the stance foot stands 4 cm above the old pivot
    assert d_shift > 0 and state[0] > old[0]
    plan = np.nan_to_num(plant.planned[:plant.step + 4], nan=0.05)
    sample = plant.step * plant.samples
    before = _world(plant, old, plant.pivot, plant.pivot_shift, plan, sample)
    after = _world(plant, state, plant.pivot + d_pivot, plant.pivot_shift + d_shift, plan,
                   sample)
    np.testing.assert_allclose(after, before, atol=1e-12)


def test_plant_counts_a_fall_and_stands_up_again(config):
    real = np.zeros(12)
    real[4:] = 0.05                         # a 5 cm step up, planned flat: toe stub
    plant = WalkingPlant(config, real)
    for z in (0.0, 0.0, 0.0, 0.05, 0.05, 0.05):
        plant.walk(z)
    assert plant.falls == 1 and plant.records[2].fell
    assert plant.records[2].fall_reason == 'toe_stub'
    assert not any(r.fell for r in plant.records[3:])
    with pytest.raises(ValueError):
        plant.walk(float('nan'))
