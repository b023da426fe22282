"""The compiled multibody control loop against the Python loop it replaced.

The reference (``support.multibody_reference``) is the loop as it was: controller,
contact forces and sample rows in Python and numpy, on a model with one plate body
per foothold. The compiled loop repeats its arithmetic in the same order and the
sliding plate window keeps MuJoCo's contact order, so the walks must agree bit for
bit: the same trace, the same falls, the same final MuJoCo state.
"""

import numpy as np
import pytest

from ground_height_corrector.model.params import load_config

mujoco = pytest.importorskip('mujoco')

from support.multibody_reference import (  # noqa: E402
    PythonController, PythonLoopSimulation, build_plant)

from ground_height_corrector.validation import control_kernels as ck  # noqa: E402
from ground_height_corrector.validation import plant as plant_module  # noqa: E402
from ground_height_corrector.validation.controller import JointController  # noqa: E402
from ground_height_corrector.validation.multibody import (  # noqa: E402
    CompiledBiped, load_multibody_config, PLATE_LOOK_BEHIND, PLATE_SLOTS)


@pytest.fixture(scope='module')
def config():
    return load_config()


def _walk(config, simulation_class, real, planned, steps, plate_slots):
    """Walk ``steps`` footsteps with ``simulation_class`` driving the MuJoCo biped."""
    plant = build_plant(config, simulation_class, real, plate_slots)
    records = [plant.walk(float(planned[k])) for k in range(steps)]
    return plant, records


def test_compiled_loop_walks_the_python_loop_bit_for_bit(config):
    # Rough ground walked blind (plan flat): steps up and down of up to 3 cm, so that
    # the walk contains toe stubs or falls and the restarts after them.
    # Long enough (14 steps) for the plate window to move several times.
    rng = np.random.default_rng(11)
    steps = 14
    real = np.concatenate([[0.0, 0.0], np.cumsum(rng.choice([-0.03, 0.03], steps + 4))])
    planned = np.zeros(steps)
    ref, ref_records = _walk(config, PythonLoopSimulation, real, planned, steps, None)
    new, new_records = _walk(config, plant_module.Simulation, real, planned, steps,
                             PLATE_SLOTS)
    assert new.biped.plate_mocap.size == PLATE_SLOTS < ref.biped.plate_mocap.size
    assert ref.falls >= 2                                 # restarts are compared too
    assert [r.fell for r in new_records] == [r.fell for r in ref_records]
    assert [r.fall_reason for r in new_records] == [r.fall_reason for r in ref_records]
    assert new.falls == ref.falls
    np.testing.assert_array_equal(np.concatenate(new.trace_chunks),
                                  np.concatenate(ref.trace_chunks))
    np.testing.assert_array_equal(new.sim.data.qpos, ref.sim.data.qpos)
    np.testing.assert_array_equal(new.sim.data.qvel, ref.sim.data.qvel)


def test_compiled_controller_is_the_python_controller(config):
    mb = load_multibody_config(config)
    compiled = JointController.from_config(mb, config)
    python = PythonController(compiled)

    class Data:
        ctrl = np.zeros(8)

    rng = np.random.default_rng(0)
    for _ in range(2000):
        q, qd = rng.normal(size=6), rng.normal(size=6)
        support = rng.uniform(0.0, 1.0, 2) * rng.integers(0, 2, 2)
        phi, phid = rng.normal(0.0, 0.1), rng.normal(0.0, 1.0)
        forces = rng.normal(300.0, 300.0, 2) * rng.integers(0, 2, 2)
        shear = rng.normal(0.0, 30.0, 2)
        pitch, rate = rng.normal(0.0, 0.01, 2), rng.normal(0.0, 0.1, 2)
        ctrl = np.zeros(8)
        expected = python.apply(Data, q, qd, support, phi, phid, forces, shear, 7.5e-4,
                                pitch, rate)
        got = compiled.apply(ctrl, q, qd, support, phi, phid, forces, shear, 7.5e-4,
                             pitch, rate)
        assert got == expected
        np.testing.assert_array_equal(ctrl, Data.ctrl)
        np.testing.assert_array_equal(compiled.state[:2], python.loads)
        np.testing.assert_array_equal(compiled.state[2:], python.shears)


def test_stabiliser_pushes_a_forward_pitch_back(config):
    # φ > 0 is pitched forward (nose down); T_stab = -Kp φ - Kd φ̇ < 0. The stance ankle's
    # motor gets -share > 0: the foot presses its toe, the ground pushes back.
    mb = load_multibody_config(config)
    ctl = JointController.from_config(mb, config)
    ctl.reset((600.0, 0.0))
    ctrl = np.zeros(8)
    zeros = np.zeros(6)
    t_stab, _ = ctl.apply(ctrl, zeros, zeros, np.array([1.0, 0.0]), 0.01, 0.0,
                          np.array([600.0, 0.0]), np.zeros(2), 7.5e-4)
    assert t_stab == pytest.approx(-ctl.stabilizer.kp * 0.01)
    assert ctrl[6] == pytest.approx(-t_stab) and ctrl[6] > 0.0
    assert ctrl[2] == 0.0               # a loaded ankle: no servo weight
    assert ctrl[7] == 0.0 and ctrl[5] == 1.0   # the unloaded foot: servo only
    # Pitched backwards: the sign flips.
    ctl.reset((600.0, 0.0))
    t_back, _ = ctl.apply(ctrl, zeros, zeros, np.array([1.0, 0.0]), -0.01, 0.0,
                          np.array([600.0, 0.0]), np.zeros(2), 7.5e-4)
    assert t_back == pytest.approx(-t_stab) and ctrl[6] < 0.0


@pytest.mark.parametrize('n', [0, 1, 3, 7, 8, 9, 15, 16, 17, 40, 129, 300])
def test_contact_sums_are_numpys(n):
    rng = np.random.default_rng(n)
    for _ in range(50):
        a = rng.normal(size=n) * rng.choice([1e-3, 1.0, 1e3], size=n)
        assert ck.numpy_sum(a, n) == np.sum(a)


def test_plate_window_covers_the_feet_and_keeps_the_lanes(config):
    mb = load_multibody_config(config)
    biped = CompiledBiped.build(mb, config, 1e-4, 40)
    last = 40 - 1                                   # plates J = -2 .. 39
    for step in range(0, 40):
        first = biped.first_plate(step)
        assert first % 2 == 0                       # slot parity stays the lane
        window = range(first, first + PLATE_SLOTS)
        assert window[0] >= -2 and window[-1] <= last
        for j in range(step - PLATE_LOOK_BEHIND, step + 4):
            assert j in window or j < -2 or j > last
    # The moved plate sits where the model with every plate puts it, to the bit.
    full = CompiledBiped.build(mb, config, 1e-4, 40, plate_slots=None)
    full_data, data = mujoco.MjData(full.model), mujoco.MjData(biped.model)
    heights = np.linspace(0.0, 0.1, 42)
    full.place_plates(full_data, heights)
    biped.place_plates(data, heights, 20)
    np.testing.assert_array_equal(data.mocap_pos[biped.plate_mocap],
                                  full_data.mocap_pos[full.plate_mocap[22:22 + PLATE_SLOTS]])
