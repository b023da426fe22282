"""The paper's reported behaviour (Sec. IV, V) reproduced by the default parameters."""

import numpy as np
import pytest

from ground_height_corrector.model.params import load_config
from ground_height_corrector.model.scenario import Scenario
from ground_height_corrector.solver import Solver

# The paper's own cost: K = max|φ| / 0.2, a fall costing 1, eq. 5 as written. Pinned here
# because the shipped default prices falls differently (doc/evaluation/README.md,
# "Choosing the cost").
PAPER_INDICATOR = {'objective': 'expected_cost', 'names': ['abs_phi_max'], 'weights': [1.0],
                   'scales': [0.2], 'fall_penalty': 1.0}
STEP_LENGTHS = (0.25, 0.3, 0.35, 0.4, 0.45)
Z_REAL = np.round(np.arange(-0.05, 0.0301, 0.0025), 4)


def paper_config():
    """Return the default robot and Table I, with the paper's indicator."""
    return load_config().replace(indicator=PAPER_INDICATOR)


@pytest.fixture(scope='module')
def sweeps():
    """Raw indicators over z_real for every step length of Table I."""
    config = paper_config()
    out = {}
    for s in STEP_LENGTHS:
        scenario = Scenario(config.replace(walking={'step_length': s}))
        out[s] = (scenario.reference, scenario.batch(Z_REAL))
    return out


def test_table_i_defaults():
    c = load_config()
    assert c.walking.step_duration == 0.8 and c.walking.swing_height == 0.03
    assert c.simulation.dt == 0.0015 and c.simulation.horizon == 4.8
    assert c.torque_limit == pytest.approx(80.0, abs=0.1)


def test_normal_walking_phi_range(sweeps):
    ref, _ = sweeps[0.35]
    # Paper: "during normal walking, it oscillates between −0.012 rad and +0.011 rad".
    assert ref['phi_min'][0] == pytest.approx(-0.012, abs=0.0015)
    assert ref['phi_max'][0] == pytest.approx(0.011, abs=0.0015)
    for s, (ref, _) in sweeps.items():
        assert -0.02 <= ref['phi_min'][0] < 0.0 < ref['phi_max'][0] <= 0.02, s


def test_no_saturation_in_normal_walking(sweeps):
    for s, (ref, _) in sweeps.items():
        assert ref['t_sat'][0] == 0.0, s
        assert ref['fell'][0] == 0.0, s


def test_early_contact_lowers_phi_min_and_late_contact_raises_phi_max(sweeps):
    ref, raw = sweeps[0.35]
    ok = raw['fell'] == 0
    ec = ok & (Z_REAL > 0.0)
    lc = ok & (Z_REAL < 0.0)
    assert np.all(raw['phi_min'][ec] < ref['phi_min'][0])
    assert np.all(np.diff(raw['phi_min'][ec]) < 0.0)           # more EC, more backward tilt
    assert np.all(np.abs(raw['phi_max'][ec] - ref['phi_max'][0]) <= 0.002)
    assert np.all(raw['phi_max'][lc] > ref['phi_max'][0])
    assert np.all(np.diff(raw['phi_max'][lc]) < 0.0)           # more LC, more forward tilt
    # φ_min stays put for small LC; for larger LC the following step is an EC (paper:
    # "the step after an LC event consists of an EC"), but φ_min moves far less than φ_max.
    small_lc = lc & (Z_REAL >= -0.01)
    assert np.all(np.abs(raw['phi_min'][small_lc] - ref['phi_min'][0]) <= 0.002)
    assert np.all(ref['phi_min'][0] - raw['phi_min'][lc] < raw['phi_max'][lc] - ref['phi_max'][0])


def test_balance_is_lost_before_the_ends_of_the_range(sweeps):
    for s, (_, raw) in sweeps.items():
        fell = raw['fell'] > 0
        assert fell[Z_REAL == -0.05][0], s
        assert fell[Z_REAL == 0.03][0], s
        assert not fell[np.abs(Z_REAL) <= 0.02].any(), s


def test_t_sat_is_zero_near_ideal_contact_and_grows_outside(sweeps):
    for s, (_, raw) in sweeps.items():
        ok = raw['fell'] == 0
        t_sat = raw['t_sat']
        assert np.all(t_sat[np.abs(Z_REAL) <= 0.0025] == 0.0), s
        for side in (Z_REAL > 0.0, Z_REAL < 0.0):
            grows = t_sat[side & ok & (np.abs(Z_REAL) <= 0.015)]
            assert grows.max() > 0.1, s
        ec = ok & (Z_REAL >= 0.005) & (Z_REAL <= 0.02)
        assert np.all(np.diff(t_sat[ec]) >= 0.0), s


def test_overestimation_for_max_abs_phi():
    """Sec. V: with K = max|φ|, z_exp,opt > μ (EC hurts more than LC)."""
    solver = Solver(paper_config())
    for sigma in (0.005, 0.01, 0.02):
        solution = solver.solve(0.10, sigma)
        assert solution.z_exp > 0.10 + 2e-4, sigma      # at least 0.2 mm above μ
        assert solution.optimum.cost < solution.optimum.cost_at_mu


def test_analyze_and_the_multibody_comparison_use_the_pinned_paper_cost():
    from ground_height_corrector.model.indicators import PAPER_COST
    from ground_height_corrector.validation.compare import cost_indicator
    assert {k: (list(v) if isinstance(v, tuple) else v) for k, v in PAPER_COST.items()} == (
        PAPER_INDICATOR)
    pinned = cost_indicator(load_config())
    assert (pinned.objective, pinned.fall_penalty) == ('expected_cost', 1.0)
