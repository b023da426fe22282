"""The look-ahead answers today what it answered before its batch was made faster, bit for bit.

``test/data/look_ahead_answers.json`` was made by ``test/support/look_ahead_answers.py``
(its docstring has the command) on the code before the look-ahead's batch shared its
tables and prefixes between (δ, h) pairs. The same questions, in the same order (the
periodic cache they fill is part of the answer), get the same floats.
"""

import json
import pathlib

import pytest

from support import look_ahead_answers as fixture

pytestmark = pytest.mark.slow

DATA = pathlib.Path(__file__).parent / 'data' / 'look_ahead_answers.json'


@pytest.fixture(scope='module')
def stored():
    return json.loads(DATA.read_text(encoding='utf-8'))


def test_the_spread_covers_calm_and_risky_answers(stored):
    """The stored answers include look-aheads and gated (periodic) answers of both solvers."""
    assert [c for c in fixture.cases()] == stored['cases']
    for answers in stored['answers'].values():
        sources = {a['source'] for a in answers}
        assert 'state_plan' in sources and sources - {'state_plan'}
    swing = [a for a in stored['answers']['swing'] if a['source'] == 'state_plan']
    assert len({a['swing_height'] for a in swing}) >= 2


@pytest.mark.parametrize('name', ['plain', 'swing'])
def test_the_look_ahead_answers_bit_for_bit_as_before(stored, name):
    """z_exp, offset, swing apex, J and P_fall of every case: the same float as before."""
    solver = dict(fixture.solvers())[name]
    solver.warm_up()
    for i, case in enumerate(stored['cases']):
        assert fixture.answer(solver, case) == stored['answers'][name][i], (i, case)
