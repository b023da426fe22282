"""The default configuration's closed-loop table from the evaluate summaries of run.sh.

One row per configuration a controller can run (what it publishes decides which), one
column per setting: falls against planning at μ with the paired 95 % interval, and the
change of mean max|φ|; then the falls by reason. Printed as markdown.

    python doc/evaluation/default/make_table.py doc/evaluation/default/report_7000.json \
        doc/evaluation/default/report_7000_flat.json > doc/evaluation/default/table.md
"""

import json
import sys

ROWS = (('periodic', 'surface estimates and walking parameters (periodic answer)'),
        ('corrected', '+ robot state and touchdowns (the default)'),
        ('corrected_swing', '+ a swing planner that walks the recommended apex'))
LABELS = {'flat': 'flat ground, noise only', 'hard': 'hard (σ 10–30 mm)',
          'default': 'default (σ 2–15 mm)', 'bias+5': 'sensor 5 mm high',
          'bias-5': 'sensor 5 mm low', 'noise2': 'noise twice the σ claimed'}
ORDER = ('hard', 'flat', 'default', 'bias+5', 'bias-5', 'noise2')


def settings(paths) -> dict:
    """Return the settings of all summaries by name (the flat run is named 'flat')."""
    out = {}
    for path in paths:
        for setting in json.load(open(path))['settings']:
            name = setting['name']
            if setting['parameters'].get('max_step') == 0.0:
                name = 'flat'
            out[name] = setting
    return out


def cell(setting, mode) -> str:
    """Return 'falls % [ci], φ %' of ``mode`` against the baseline in one setting."""
    c = next(c for c in setting['comparisons'] if c['mode'] == mode)
    lo, hi = c['falls_rel_pct_ci']
    phi = c['mean_abs_phi_rel_pct']
    return f"{c['falls_rel_pct']:+.1f} % [{lo:+.1f}, {hi:+.1f}], φ {phi:+.1f} %"


def main() -> None:
    """Print the table and the falls by reason."""
    found = settings(sys.argv[1:])
    names = [n for n in ORDER if n in found]
    print('| configuration | ' + ' | '.join(LABELS[n] for n in names) + ' |')
    print('|---|' + '---|' * len(names))
    print('| baseline falls (plan at μ) | ' + ' | '.join(
        str(found[n]['policies']['baseline']['falls']) for n in names) + ' |')
    for mode, label in ROWS:
        print(f'| {label} | ' + ' | '.join(cell(found[n], mode) for n in names) + ' |')
    first = found[names[0]]
    print(f"\n{len(first['seeds'])} seeds ({first['seeds'][0]}–{first['seeds'][-1]}) × "
          f"{first['steps_per_run']} steps per setting; falls against the baseline, paired "
          '95 % bootstrap intervals over the seeds; φ: mean max|φ| against the baseline.\n')
    print('| setting | ' + ' | '.join(['baseline'] + [m for m, _ in ROWS]) + ' |')
    print('|---|' + '---|' * (1 + len(ROWS)))
    for n in names:
        pol = found[n]['policies']
        print(f'| {LABELS[n]} falls by reason | ' + ' | '.join(
            ', '.join(f'{r} {k}' for r, k in pol[m]['falls_by_reason'].items() if k) or '–'
            for m in ('baseline',) + tuple(m for m, _ in ROWS)) + ' |')


if __name__ == '__main__':
    main()
