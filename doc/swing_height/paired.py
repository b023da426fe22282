"""Paired comparison of two policies of an evaluate JSON summary, as evaluate compares to baseline.

The same seed bootstrap (``sim.stats.paired_bootstrap_totals``, its resamples and seed) on
the per-seed totals rebuilt from the summary's runs; against ``baseline`` it reproduces the
summary's own comparisons.

    python doc/swing_height/paired.py JSON SETTING BASE OTHER
    (e.g. doc/swing_height/report_state_plan_swing.json hard corrected_state_plan
    corrected_state_plan:state_plan_swing)

JSON may list several summaries separated by commas (disjoint seed sets, e.g. two
reporting sets, or the same seeds with different policies): their runs are pooled and the
seeds resampled together. A run (policy, seed) found in two files must be the same run
(runs are deterministic per policy and seed; floats may differ in the last digits where
an older version summed in another order); it is counted once.
"""

import argparse
import json
import math

from ground_height_corrector.sim import stats


def _outcome(run: dict) -> dict:
    """Return a run's outcome: no wall time, and falls by reason without zero counts.

    (Files written before a fall reason existed lack its zero.)
    """
    out = {k: v for k, v in run.items() if k != 'seconds'}
    out['falls_by_reason'] = {k: v for k, v in run['falls_by_reason'].items() if v}
    return out


def _same(a: dict, b: dict) -> bool:
    """Return whether two outcomes agree: equal counts, floats to 1e-9 (summation order)."""
    if a.keys() != b.keys():
        return False
    return all(math.isclose(a[k], b[k], rel_tol=1e-9, abs_tol=1e-12)
               if isinstance(a[k], float) and isinstance(b[k], float) else a[k] == b[k]
               for k in a)


def compare(path: str, setting: str, base: str, other: str) -> dict:
    """``paired_bootstrap_totals`` of ``other`` against ``base`` in ``setting`` of ``path``.

    ``path``: one summary, or several separated by commas whose runs are pooled (a
    policy's seed in two files must be the same run there, and counts once).
    """
    runs, seen = {}, {}
    for one in path.split(','):
        with open(one, encoding='utf-8') as stream:
            document = json.load(stream)
        (found,) = [s for s in document['settings'] if s['name'] == setting]
        for run in found['runs']:
            key = (run['mode'], run['seed'])
            if key in seen:
                if not _same(_outcome(seen[key][1]), _outcome(run)):
                    raise SystemExit(f'seed {run["seed"]} of {run["mode"]} differs between '
                                     f'{seen[key][0]} and {one}')
                continue
            seen[key] = (one, run)
            runs.setdefault(run['mode'], []).append(run)
    return stats.paired_bootstrap_totals(stats.totals_from_json_runs(runs[base]),
                                         stats.totals_from_json_runs(runs[other]))


def main(argv=None):
    """Print falls, mean max|φ| and toe stubs of OTHER against BASE with 95 % intervals."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    for name in ('json', 'setting', 'base', 'other'):
        parser.add_argument(name)
    args = parser.parse_args(argv)
    out = compare(args.json, args.setting, args.base, args.other)
    print(f'{args.setting}: {args.other} vs {args.base}')
    for key, label in (('falls_rel_pct', 'falls'), ('mean_abs_phi_rel_pct', 'mean max|phi|'),
                       ('toe_stub_rel_pct', 'toe stubs')):
        low, high = out[key + '_ci']
        print(f'  {label:14} {out[key]:+6.1f} % [{low:+.1f}, {high:+.1f}]')


if __name__ == '__main__':
    main()
