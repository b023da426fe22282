r"""Where the reduced model is wrong: its look-ahead lanes beside the multibody's, lane by lane.

Reads the ceiling's lane logs (``ceiling_study.py --lanes``): for every state the
MuJoCo plant reported before a footstep and every candidate plan and error node
the ceiling walked on a copy of the plant, the three-mass look-ahead's verdict on
the same lane (``validation/ceiling.py``), from the reported state and from states
with part of the report replaced by the model's periodic gait:

* ``reported``: the state as the plant reports it (``MujocoWalkingPlant.robot_state``);
* ``orbit``: z, ż, φ, φ̇ all the model's own periodic state (no state information);
* ``orbit_z``: z, ż the orbit's, φ, φ̇ reported; ``orbit_phi``: the other way round.

A disagreement that one of the other starts removes is the state mapping's (the
multibody's state read into the model is what misleads it); one that none removes
is the dynamics' (from no plausible start does the model walk as the plant does).
Writes markdown tables.

    .venv/bin/python doc/validation/agreement.py \\
        hard=doc/validation/ceiling_hard_lanes.jsonl.gz \\
        default=doc/validation/ceiling_default_lanes.jsonl.gz > doc/validation/agreement.md
"""

import argparse
import collections
import gzip
import json
import sys

import numpy as np

VARIANTS = ('reported', 'orbit', 'orbit_z', 'orbit_phi')


def read(named):
    """All lane rows of the given ``NAME=PATH`` JSON-lines files, ``setting`` set to NAME."""
    rows = []
    for item in named:
        name, _, path = item.rpartition('=')
        with (gzip.open(path, 'rt') if path.endswith('.gz') else open(path)) as f:
            for line in f:
                if line.strip():
                    row = json.loads(line)
                    row['setting'] = name or row['setting']
                    rows.append(row)
    return rows


def agreement_table(rows, group) -> list[str]:
    """Per group: lanes, plant falls, and per model start agreement, misses, false alarms."""
    out = ['| ' + group + ' | lanes | plant falls | ' + ' | '.join(
        f'{v}: agree / missed / false alarm' for v in VARIANTS) + ' | max\\|φ\\| model − plant '
        '(both stand, reported): mean / largest \\|·\\| [rad] | expected falls model / plant |',
        '|---|---|---|' + '---|' * len(VARIANTS) + '---|---|']
    groups = collections.defaultdict(list)
    for r in rows:
        groups[r[group]].append(r)
    for name in sorted(groups) + ['all']:
        g = rows if name == 'all' else groups[name]
        plant = np.array([r['plant_fell'] for r in g])
        cells = []
        for v in VARIANTS:
            model = np.array([r[f'{v}_fell'] for r in g])
            cells.append(f'{np.mean(model == plant) * 100:.1f} % / {int(np.sum(plant & ~model))}'
                         f' / {int(np.sum(model & ~plant))}')
        both = [r['reported_abs_phi_max'] - r['plant_abs_phi_max'] for r in g
                if not r['plant_fell'] and not r['reported_fell']]
        d = np.array(both) if both else np.array([np.nan])
        w = np.array([r['weight'] for r in g])
        model_p = float(np.sum(w * np.array([r['reported_fell'] for r in g])))
        plant_p = float(np.sum(w * plant))
        out.append(f'| {name} | {len(g)} | {int(plant.sum())} | ' + ' | '.join(cells)
                   + f' | {np.nanmean(d):+.4f} / {np.nanmax(np.abs(d)):.4f} '
                   f'| {model_p:.1f} / {plant_p:.1f} |')
    return out


def reason_table(rows) -> list[str]:
    """Lanes the plant fell on, by its fall reason: how many each model start predicted."""
    out = ['| plant fall reason | lanes fallen | ' + ' | '.join(
        f'predicted ({v})' for v in VARIANTS) + ' | model reason when predicted (reported) |',
        '|---|---|' + '---|' * len(VARIANTS) + '---|']
    by = collections.defaultdict(list)
    for r in rows:
        if r['plant_fell']:
            by[r['plant_reason']].append(r)
    for reason in sorted(by, key=lambda k: -len(by[k])):
        g = by[reason]
        model_reasons = collections.Counter(r['reported_reason'] for r in g if r['reported_fell'])
        out.append(f'| {reason} | {len(g)} | ' + ' | '.join(
            str(sum(r[f'{v}_fell'] for r in g)) for v in VARIANTS)
            + f' | {dict(model_reasons) or "-"} |')
    alarms = [r for r in rows if r['reported_fell'] and not r['plant_fell']]
    out.append('')
    out.append('False alarms (the model from the reported state falls, the plant stands), by '
               'the model\'s reason: '
               + (', '.join(f'{k} {n}' for k, n in collections.Counter(
                   r['reported_reason'] for r in alarms).most_common()) or 'none') + '.')
    return out


def split_table(rows) -> list[str]:
    """Disagreements of the reported start: removed by another start (state) or by none."""
    out = ['| setting | disagreements (reported) | removed by orbit | by orbit_z | by orbit_phi '
           '| by any (state mapping) | by none (dynamics) | of those, plant fell (missed) |',
           '|---|---|---|---|---|---|---|---|']
    groups = collections.defaultdict(list)
    for r in rows:
        groups[r['setting']].append(r)
    for name in sorted(groups) + ['all']:
        g = rows if name == 'all' else groups[name]
        wrong = [r for r in g if r['reported_fell'] != r['plant_fell']]
        fixed = {v: sum(r[f'{v}_fell'] == r['plant_fell'] for r in wrong)
                 for v in VARIANTS[1:]}
        anyv = sum(any(r[f'{v}_fell'] == r['plant_fell'] for v in VARIANTS[1:]) for r in wrong)
        none = [r for r in wrong if not any(r[f'{v}_fell'] == r['plant_fell']
                                            for v in VARIANTS[1:])]
        out.append(f'| {name} | {len(wrong)} | {fixed["orbit"]} | {fixed["orbit_z"]} '
                   f'| {fixed["orbit_phi"]} | {anyv} | {len(none)} '
                   f'| {sum(r["plant_fell"] for r in none)} |')
    return out


def missed_table(rows) -> list[str]:
    """Plant falls the reported start missed, by the plant's reason: state mapping or dynamics."""
    out = ['| setting | plant fall reason | missed (reported) | seen from another start (state '
           'mapping) | seen from none (dynamics) |', '|---|---|---|---|---|']
    groups = collections.defaultdict(list)
    for r in rows:
        if r['plant_fell'] and not r['reported_fell']:
            groups[(r['setting'], r['plant_reason'])].append(r)
    for key in sorted(groups):
        g = groups[key]
        seen = sum(any(r[f'{v}_fell'] for v in VARIANTS[1:]) for r in g)
        out.append(f'| {key[0]} | {key[1]} | {len(g)} | {seen} | {len(g) - seen} |')
    return out


def doomed_table(rows) -> list[str]:
    """States from which the plant falls on every lane walked, and whether the model sees them.

    A state the plant cannot walk out of whatever the plan and the ground is lost
    before the plan matters; a model that stands there misses the state itself.
    """
    steps = collections.defaultdict(list)
    for r in rows:
        steps[(r['setting'], r['seed'], r['step'])].append(r)
    out = ['| setting | states with lanes | plant falls on every lane | of those, the model '
           '(reported) falls on every lane / on some / on none | plant falls on some lanes '
           '| missed lanes in all-fall states / in the others |', '|---|---|---|---|---|---|']
    by = collections.defaultdict(list)
    for key, g in steps.items():
        by[key[0]].append(g)
    for name in sorted(by):
        gs = by[name]
        doomed = [g for g in gs if all(r['plant_fell'] for r in g)]
        model_all = sum(all(r['reported_fell'] for r in g) for g in doomed)
        model_none = sum(not any(r['reported_fell'] for r in g) for g in doomed)
        partial = [g for g in gs if any(r['plant_fell'] for r in g) and g not in doomed]
        missed_doomed = sum(not r['reported_fell'] for g in doomed for r in g)
        missed_other = sum(r['plant_fell'] and not r['reported_fell'] for g in partial
                           for r in g)
        out.append(f'| {name} | {len(gs)} | {len(doomed)} | {model_all} / '
                   f'{len(doomed) - model_all - model_none} / {model_none} | {len(partial)} '
                   f'| {missed_doomed} / {missed_other} |')
    return out


EDGES_MM = (-np.inf, -30.0, -20.0, -10.0, 0.0, 10.0, 20.0, 30.0, np.inf)


def offset_table(rows) -> list[str]:
    """By z̃ = e − δ (ground minus plan at the changed foothold): falls, misses, false alarms.

    Negative z̃ is a late contact (the ground lower than planned), positive an early one.
    """
    out = ['| z̃ = e − δ [mm] | lanes | plant falls (tilt / toe stub) | model falls (reported) '
           '| missed (tilt / toe stub) | false alarms |', '|---|---|---|---|---|---|']
    z = np.array([1e3 * (r['error'] - r['delta']) for r in rows])
    for lo, hi in zip(EDGES_MM[:-1], EDGES_MM[1:]):
        g = [r for r, v in zip(rows, z) if lo <= v < hi]
        if not g:
            continue
        tilt = sum(r['plant_fell'] and r['plant_reason'] == 'tilt' for r in g)
        stub = sum(r['plant_fell'] and r['plant_reason'] == 'toe_stub' for r in g)
        plant = sum(r['plant_fell'] for r in g)
        missed = [r['plant_reason'] for r in g if r['plant_fell'] and not r['reported_fell']]
        out.append(f'| {lo:+.0f} … {hi:+.0f} | {len(g)} | {plant} ({tilt} / {stub}) '
                   f'| {sum(r["reported_fell"] for r in g)} '
                   f'| {len(missed)} ({missed.count("tilt")} / {missed.count("toe_stub")}) '
                   f'| {sum(r["reported_fell"] and not r["plant_fell"] for r in g)} |')
    return out


def walked_table(rows) -> list[str]:
    """Per walked step the ceiling planned: its lanes' P_fall at δ = 0 beside what happened."""
    steps = collections.defaultdict(list)
    for r in rows:
        if r['delta'] == 0.0:
            steps[(r['setting'], r['seed'], r['step'])].append(r)
    out = ['| setting | steps with lanes | P_fall(δ = 0) model / plant, summed | walked falls '
           '| walked falls on steps where the plant lanes (δ = 0) saw none |',
           '|---|---|---|---|---|']
    by = collections.defaultdict(list)
    for key, g in steps.items():
        by[key[0]].append(g)
    for name in sorted(by):
        gs = by[name]
        # δ = 0 is walked once per step: the gate's probe, spliced into the batch.
        model = sum(sum(r['weight'] * r['reported_fell'] for r in g) for g in gs)
        plant = sum(sum(r['weight'] * r['plant_fell'] for r in g) for g in gs)
        walked = sum(g[0]['walked_fell'] for g in gs)
        unseen = sum(g[0]['walked_fell'] and not any(r['plant_fell'] for r in g) for g in gs)
        out.append(f'| {name} | {len(gs)} | {model:.1f} / {plant:.1f} | {walked} | {unseen} |')
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('lanes', nargs='+', metavar='NAME=PATH',
                        help='JSON-lines lane logs of ceiling_study.py, named by setting')
    args = parser.parse_args()
    rows = read(args.lanes)
    print('# Agreement of the reduced model\'s look-ahead lanes with the multibody\'s\n')
    print(f'{len(rows)} lanes, {", ".join(args.lanes)} (written by '
          'doc/validation/agreement.py).\n')
    print('## Fall / no-fall agreement by setting\n')
    print('\n'.join(agreement_table(rows, 'setting')))
    print('\n## Lanes the plant fell on, by fall reason\n')
    print('\n'.join(reason_table(rows)))
    print('\n## State mapping or dynamics\n')
    print('\n'.join(split_table(rows)))
    print('\nThe missed falls alone, by the plant\'s fall reason:\n')
    print('\n'.join(missed_table(rows)))
    print('\n## States the plant cannot walk out of\n')
    print('\n'.join(doomed_table(rows)))
    print('\n## By the ground\'s offset from the plan\n')
    print('\n'.join(offset_table(rows)))
    print('\n## The walked steps\n')
    print('\n'.join(walked_table(rows)))
    return 0


if __name__ == '__main__':
    sys.exit(main())
