"""Markdown tables of evaluation summaries (the --json files next to this script).

    python doc/evaluation/make_tables.py doc/evaluation/tuning_cost.json [...]

One table per file: rows = policy, columns = setting; each cell falls per 1,000
steps and mean max|φ| of the policy, and for non-baseline policies the paired
relative differences with their 95 % intervals.
"""

import json
import math
import sys


def _pct(value, interval):
    if value is None or not math.isfinite(value):
        return 'n/a'
    return f'{value:+.1f} % [{interval[0]:+.1f}, {interval[1]:+.1f}]'


def table(document):
    """Markdown: policy × setting."""
    settings = document['settings']
    modes = list(dict.fromkeys(m for s in settings for m in s['policies']))
    head = '| policy | ' + ' | '.join(
        f'{s["name"]}: falls/1000 (Δ falls) | mean max\\|φ\\| rad (Δ)' for s in settings) + ' |'
    lines = [head, '|---|' + '---|---|' * len(settings)]
    for mode in modes:
        cells = []
        for s in settings:
            p = s['policies'].get(mode)
            if p is None:
                cells += ['', '']
                continue
            c = next((c for c in s['comparisons'] if c['mode'] == mode), None)
            falls = f'{p["falls_per_1000"]:.1f}'
            phi = f'{p["mean_abs_phi"]:.4f}'
            if c is not None:
                falls += f' ({_pct(c["falls_rel_pct"], c["falls_rel_pct_ci"])})'
                phi += f' ({_pct(c["mean_abs_phi_rel_pct"], c["mean_abs_phi_rel_pct_ci"])})'
            cells += [falls, phi]
        lines.append(f'| {mode} | ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines)


def by_setting(documents, labels):
    """Markdown: one row per setting, the baseline's figures and each policy's differences.

    The differences are paired (falls, mean max|φ|), with their intervals.
    ``labels``: mode -> column name.
    """
    head = '| setting | steps | baseline falls/1000, mean max\\|φ\\| | ' + ' | '.join(
        f'{name}: falls | {name}: mean max\\|φ\\|' for name in labels.values()) + ' |'
    lines = [head, '|---|---|---|' + '---|---|' * len(labels)]
    for document in documents:
        for s in document['settings']:
            base = s['policies']['baseline']
            cells = [s['name'], f'{len(s["seeds"])} × {s["steps_per_run"]}',
                     f'{base["falls_per_1000"]:.1f}, {base["mean_abs_phi"]:.4f}']
            for mode in labels:
                c = next((c for c in s['comparisons'] if c['mode'] == mode), None)
                if c is None:
                    cells += ['—', '—']
                    continue
                p = s['policies'][mode]
                falls = _pct(c['falls_rel_pct'], c['falls_rel_pct_ci'])
                cells += [f'{p["falls_per_1000"]:.1f} ({falls})',
                          _pct(c['mean_abs_phi_rel_pct'], c['mean_abs_phi_rel_pct_ci'])]
            lines.append('| ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines)


def reasons(document):
    """Markdown: falls by reason per setting and policy."""
    lines = ['| setting | policy | steps | falls | tilt | toe_stub | diverged | offset mm |',
             '|---|---|---|---|---|---|---|---|']
    for s in document['settings']:
        for mode, p in s['policies'].items():
            r = p['falls_by_reason']
            lines.append(f'| {s["name"]} | {mode} | {p["steps"]} | {p["falls"]} | '
                         f'{r["tilt"]} | {r["toe_stub"]} | {r["diverged"]} | '
                         f'{1e3 * p["mean_offset_m"]:+.2f} |')
    return '\n'.join(lines)


def search(document):
    """Markdown: the fixed-offset search."""
    lines = []
    for found in document.get('search', []):
        tried = ', '.join(f'{c["offset_m"] * 1e3:+g} mm {c["falls"]}'
                          for c in found['candidates'])
        lines.append(f'{found["setting"]}: best {found["best_offset_m"] * 1e3:+g} mm; {tried}')
    return '\n'.join(lines)


if __name__ == '__main__':
    for path in sys.argv[1:]:
        with open(path, encoding='utf-8') as stream:
            doc = json.load(stream)
        print(f'### {path}\n\n`{doc["command"]}`\n')
        print(table(doc) + '\n')
        print(reasons(doc) + '\n')
        found = search(doc)
        if found:
            print(found + '\n')
