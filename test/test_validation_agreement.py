"""The agreement tables of doc/validation/agreement.py on lanes whose answers are known."""

import importlib.util
import os

import pytest

HERE = os.path.dirname(os.path.abspath(__file__))


@pytest.fixture(scope='module')
def agreement():
    path = os.path.join(HERE, '..', 'doc', 'validation', 'agreement.py')
    spec = importlib.util.spec_from_file_location('agreement', path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _row(plant, reported, orbit=None, orbit_z=None, orbit_phi=None, reason='tilt'):
    row = {'setting': 's', 'seed': 1, 'step': 0, 'delta': 0.0, 'weight': 0.2,
           'walked_fell': False, 'plant_fell': plant, 'plant_reason': reason if plant else 'none',
           'plant_abs_phi_max': 0.1}
    for name, fell in (('reported', reported), ('orbit', orbit), ('orbit_z', orbit_z),
                       ('orbit_phi', orbit_phi)):
        fell = reported if fell is None else fell
        row[f'{name}_fell'] = fell
        row[f'{name}_reason'] = 'tilt' if fell else 'none'
        row[f'{name}_abs_phi_max'] = 0.12
    return row


def test_disagreements_split_into_state_and_dynamics(agreement):
    rows = [_row(True, False, orbit=True),          # missed; the orbit start sees it: state
            _row(True, False, reason='toe_stub'),   # missed from every start: dynamics
            _row(False, True, orbit_phi=False),     # false alarm; removed by orbit_phi
            _row(False, False)]                     # agreed
    table = agreement.split_table(rows)
    assert table[2] == '| s | 3 | 1 | 0 | 1 | 2 | 1 | 1 |'
    agree = agreement.agreement_table(rows, 'setting')[2]
    assert agree.startswith('| s | 4 | 2 | 25.0 % / 2 / 1 | 50.0 % / 1 / 1 |')
    reasons = agreement.reason_table(rows)
    assert reasons[2].startswith('| tilt | 1 | 0 | 1 | 0 | 0 |')
    assert reasons[3].startswith('| toe_stub | 1 | 0 | 0 | 0 | 0 |')
