"""Compare the default configuration's reproduction run with the earlier gated look-ahead report.

Run by run (setting, seed): the baseline with the baseline, the default without touchdown
feedback with ``corrected_state_plan`` of the earlier report (the first report's runs; the
second may hold more seeds). Prints how many runs have the
same falls (by reason) and the largest relative difference of each continuous figure; the
baseline's own differences show what the machine alone changes (the kernels vectorise
differently on CPUs with and without AVX-512).

    python doc/evaluation/default/compare_reproduction.py \
        doc/evaluation/default/reproduce_2000.json doc/state_aware/report_risk_gate_plain_2000.json
    python doc/evaluation/default/compare_reproduction.py \
        doc/evaluation/default/old_tree_2000.json doc/evaluation/default/reproduce_2000.json

The second compares with the earlier code itself (revision 84b213f, seeds 2000-2003, run
on the same machine as this tree's report):

    git worktree add ../at-84b213f 84b213f && cd ../at-84b213f && \
    ground-height-corrector evaluate --setting hard,default --seed 2000:2004 --steps 300 \
        --jobs 1 --quiet --json old_tree_2000.json \
        --policies baseline,corrected_state_plan=doc/state_aware/variants/c11_n5_risk.yaml
"""

import json
import sys

CONTINUOUS = ('mean_abs_phi', 'p95_abs_phi', 'mean_offset_m', 'mean_t_sat_s', 'predicted_falls')


def runs(path: str) -> dict:
    """Return the runs of an evaluate JSON keyed by (setting, baseline or not, seed)."""
    out = {}
    for setting in json.load(open(path))['settings']:
        for r in setting['runs']:
            out[(r['setting'], r['mode'] == 'baseline', r['seed'])] = r
    return out


def relative(a, b) -> float:
    """Return |a − b| / |b| (0 for two equal values, NaNs included)."""
    if a == b or (a != a and b != b):
        return 0.0
    return abs(a - b) / max(abs(b), 1e-300)


def main() -> int:
    """Print the comparison; exit code 1 if any run's falls differ."""
    new, old = runs(sys.argv[1]), runs(sys.argv[2])
    common = set(new) & set(old)          # the first report may hold a subset of the seeds
    if not common or set(new) - common:
        print('the first report holds runs the second does not')
        return 1
    old = {k: old[k] for k in common}
    same_falls = [k for k in new if (new[k]['falls'], new[k]['falls_by_reason'])
                  == (old[k]['falls'], old[k]['falls_by_reason'])]
    print(f'runs with identical falls and falls by reason: {len(same_falls)} of {len(new)}')
    for baseline in (True, False):
        label = 'baseline' if baseline else 'default without feedback vs corrected_state_plan'
        worst = {x: max(relative(new[k].get(x), old[k].get(x)) for k in new
                        if k[1] == baseline and old[k].get(x) is not None) for x in CONTINUOUS
                 if any(k[1] == baseline and old[k].get(x) is not None for k in new)}
        print(f'{label}: largest relative difference ' + ', '.join(
            f'{x} {v:.1e}' for x, v in worst.items()))
    return 0 if len(same_falls) == len(new) else 1


if __name__ == '__main__':
    sys.exit(main())
