"""Print the walked-offsets closed-loop tables from the JSON summaries beside this script.

Usage: .venv/bin/python doc/walked/make_table.py

Each cell: falls against the baseline (relative, 95 % paired bootstrap interval over
seeds) and the relative change of mean max|φ| (interval too). The tables in
doc/walked/README.md and the README are these lines.
"""

import json
import os

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
# (file, setting name in it, row label)
REPORT_ROWS = (
    ('report.json', 'hard', 'hard (default mismatch)'),
    ('report_flat.json', 'hard*', 'hard, flat terrain'),
    ('report_calibrated.json', 'hard*', 'hard, plant = model'),
    ('report.json', 'default', 'default (default mismatch)'),
    ('report_calibrated.json', 'default*', 'default, plant = model'),
    ('report_other.json', 'mismatch', 'mismatch preset (masses ×1.25, stiffness ×0.6)'),
    ('report_other.json', 'noise2', 'noise2 (real noise 2 × σ)'),
    ('report_mujoco.json', 'mujoco', 'MuJoCo biped (10 seeds × 100 steps)'),
)
POLICIES = ('corrected', 'corrected_walked', 'fixed+20mm')
FEEDBACK_ROWS = (('bias+5', 'bias +5 mm'), ('bias-5', 'bias −5 mm'), ('noise2', 'noise ×2'))


def _pct(value, ci):
    return f'{value:+.1f} % [{ci[0]:+.1f}, {ci[1]:+.1f}]'.replace('-', '−')


def cell(comparison) -> str:
    """Return falls and mean max|φ| change of one comparison against the baseline."""
    if comparison is None:
        return '—'
    return (f"{_pct(comparison['falls_rel_pct'], comparison['falls_rel_pct_ci'])}; "
            f"φ {_pct(comparison['mean_abs_phi_rel_pct'], comparison['mean_abs_phi_rel_pct_ci'])}")


def setting(name: str, file: str) -> dict:
    """Return the named setting of a summary file."""
    with open(os.path.join(HERE, file)) as f:
        settings = json.load(f)['settings']
    return next(s for s in settings if s['name'] == name)


def comparisons(s: dict) -> dict:
    """Return a setting's comparisons by policy (labels with a file name shortened)."""
    return {c['mode'].split(':')[0]: c for c in s['comparisons']}


def falls(s: dict, policy: str) -> int:
    """Return the falls of one policy over all runs of a setting."""
    return int(sum(r['falls'] for r in s['runs'] if r['mode'].split(':')[0] == policy))


def packaged_offsets() -> None:
    """Print the packaged offsets (mm) and P_fall per 1,000 steps at them / at 0."""
    from ground_height_corrector.model.params import load_config
    from ground_height_corrector.model.walked import load, packaged_path
    config = load_config()
    table = load(packaged_path(), config)
    picked = (2, 5, 8, 10, 12.6, 15.9, 20, 25.2, 31.8, 40)
    shown = [s for s in table.sigmas if round(s * 1e3, 1) in picked]
    answers = [table.answer(s, config.indicator.objective, config.indicator.fall_penalty)
               for s in shown]
    print('| σ mm | ' + ' | '.join(f'{s * 1e3:g}' for s in np.round(shown, 4)) + ' |')
    print('|---|' + '---|' * len(shown))
    print('| offset | ' + ' | '.join(f"{a['offset'] * 1e3:+.1f}" for a in answers) + ' |')
    print('| P_fall | ' + ' | '.join(
        f"{a['fall_probability'] * 1e3:.1f} / {a['fall_probability_at_mu'] * 1e3:.1f}"
        for a in answers) + ' |')
    print()


def main() -> None:
    packaged_offsets()
    print('| setting | baseline falls | periodic (shipped) | walked | fixed +20 mm |')
    print('|---|---|---|---|---|')
    for file, name, label in REPORT_ROWS:
        s = setting(name, file)
        c = comparisons(s)
        print(f"| {label} | {falls(s, 'baseline')} | "
              + ' | '.join(cell(c.get(p)) for p in POLICIES) + ' |')
    print()
    for file, title in (('tuning.json', 'tuning'),
                        ('tuning_calibrated.json', 'tuning, plant = model')):
        for s in json.load(open(os.path.join(HERE, file)))['settings']:
            c = comparisons(s)
            print(f"{title} {s['name']}: " + '; '.join(
                f'{p} {cell(c[p])}' for p in POLICIES if p in c))
    print()
    print('| setting | baseline falls | walked, no feedback | walked with feedback |')
    print('|---|---|---|---|')
    for name, label in FEEDBACK_ROWS:
        s = setting(name, 'report_feedback.json')
        c = comparisons(s)
        print(f"| {label} | {falls(s, 'baseline')} | {cell(c['corrected_walked'])} "
              f"(falls {falls(s, 'corrected_walked')}) | {cell(c['corrected_feedback'])} "
              f"(falls {falls(s, 'corrected_feedback')}) |")


if __name__ == '__main__':
    main()
