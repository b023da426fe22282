"""Demo simulation pieces without ROS: mismatch, terrain, sensor, the walking plant."""

import numpy as np
import pytest

from ground_height_corrector.model.params import ConfigError, load_config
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
