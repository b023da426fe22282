"""The README says what the code does: generated tables current, quickstart commands real."""

import os
import re

from ground_height_corrector.docs import block
from ground_height_corrector.ros.parameters import markdown_table

ROOT = os.path.join(os.path.dirname(__file__), '..')


def _read(name):
    with open(os.path.join(ROOT, name), encoding='utf-8') as stream:
        return stream.read()


def test_parameter_table_is_generated_from_the_schema():
    assert block(_read('README.md'), 'params-table') == markdown_table().rstrip('\n'), (
        'README parameter table is stale: run python -m ground_height_corrector.docs')


def test_quickstart_is_two_make_targets_and_ci_runs_the_test_one():
    readme = _read('README.md')
    quick = readme.split('## Quickstart', 1)[1].split('```sh', 1)[1].split('```', 1)[0]
    commands = [line.split('#')[0].strip() for line in quick.strip().splitlines()]
    assert commands == ['make demo', 'make test']
    makefile = _read('Makefile')
    for target in ('demo', 'test'):
        assert re.search(rf'^{target}:', makefile, re.M), target
    assert re.search(r'^\s*(exec\s+)?make test\b', _read('.ci/run'), re.M)


def test_no_placeholders_left():
    readme = _read('README.md')
    for marker in ('DEMO_TABLE', 'PARAMS_TABLE', 'DIAG_KEYS', 'FIGURES', 'BENCHMARKS',
                   'RELIABILITY', 'VALIDATION'):
        assert marker not in readme, marker


def test_json_key_table_is_generated_from_the_statistics():
    from ground_height_corrector.sim.stats import json_keys_table
    assert block(_read('README.md'), 'json-keys') == json_keys_table().rstrip('\n'), (
        'README JSON key table is stale: run python -m ground_height_corrector.docs')
