"""The ceiling table (markdown) from ``ceiling_study.py`` summaries: falls, by reason, paired CIs.

One table per summary file, in the order given:

    .venv/bin/python doc/validation/ceiling_table.py SUMMARY.json [SUMMARY.json ...]
"""

import json
import sys

NAMES = {'baseline': 'baseline (plan at μ)', 'periodic': 'periodic (eq. 5)',
         'corrected': 'look-ahead (shipped corrected)',
         'corrected_swing': 'look-ahead + swing (corrected_swing)',
         'ceiling:ceiling_offsets': 'ceiling (look-ahead on the plant)'}


def table(path: str) -> list[str]:
    """Rows of one setting's summary."""
    doc = json.load(open(path))
    s = doc['settings'][0]
    comparisons = {c['mode']: c for c in s['comparisons']}
    out = [f'**{s["description"]}**; seeds {s["seeds"][0]}–{s["seeds"][-1]} '
           f'({len(s["seeds"])}) × {s["steps_per_run"]} steps', '',
           '| policy | falls | tilt / toe stub / diverged | falls vs baseline [%] (95 % CI) '
           '| mean max\\|φ\\| [rad] | mean offset [mm] |', '|---|---|---|---|---|---|']
    for mode, p in s['policies'].items():
        r = p['falls_by_reason']
        c = comparisons.get(mode)
        rel = ('—' if c is None else f'{c["falls_rel_pct"]:+.1f} '
               f'[{c["falls_rel_pct_ci"][0]:+.1f}, {c["falls_rel_pct_ci"][1]:+.1f}]')
        out.append(f'| {NAMES.get(mode, mode)} | {p["falls"]} | {r.get("tilt", 0)} / '
                   f'{r.get("toe_stub", 0)} / {r.get("diverged", 0)} | {rel} '
                   f'| {p["mean_abs_phi"]:.4f} | {1e3 * p["mean_offset_m"]:+.2f} |')
    return out


def main() -> int:
    for path in sys.argv[1:]:
        print('\n'.join(table(path)))
        print()
    return 0


if __name__ == '__main__':
    sys.exit(main())
