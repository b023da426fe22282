"""Bench item 10 (markers on vs off): it runs, every marker reaches the probe, the report."""

import json
import math

import numpy as np
import pytest

from ground_height_corrector.bench import markers as marker_bench
from ground_height_corrector.bench.run import main

pytestmark = [pytest.mark.ros]


def test_item_10_measures_both_variants_and_reports_the_target(tmp_path):
    assert main(['--quick', '--items', '10', '--estimates', '8', '--out', str(tmp_path)]) == 0
    result = json.loads((tmp_path / 'results.json').read_text())['results']['10']
    assert set(result['variants']) == {'markers_on', 'markers_off'}
    # Every estimate of the markers_on blocks was drawn and reached the subscriber.
    assert result['received'] == result['sent'] > 0
    for value in (result['on_ms'], result['off_ms'], result['build_ms']):
        assert math.isfinite(value) and value > 0.0
    assert len(result['block_costs_ms']) == result['blocks'] == 2        # quick
    assert result['cost_ms'] == pytest.approx(float(np.median(result['block_costs_ms'])))
    text = (tmp_path / 'results.md').read_text()
    assert '## Item 10: RViz markers on vs off' in text
    ((name, measured, met),) = marker_bench.targets(result)
    assert 'markers on minus off' in name and met == (result['cost_ms'] <= 0.2)
