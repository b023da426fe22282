#!/bin/sh
# Falls of the multibody walking plant, the Python control loop (the tree before the
# compiled loop, exported with `git archive`) beside the compiled loop with the plate
# window, in one run: the hard MuJoCo setting (σ 10–30 mm), seeds 2000-2002 × 100 steps.
# Policies that mean the same in both trees: baseline, and the periodic eq. 5 answer
# (the old tree's `corrected`, this tree's `periodic`). The look-ahead cannot be paired:
# the old tree's committed runs used solver.plan_min_sigma, which this tree no longer has.
# Then the per-seed falls of both, and of the committed report
# doc/state_aware/report_mujoco_hard.json (baseline and corrected = periodic, same seeds).
#
#   OLD=84b213f doc/validation/falls_old_new.sh > doc/validation/falls_old_new.txt
set -e
cd "$(dirname "$0")/../.."
OLD=${OLD:-84b213f}
PY=${PY:-.venv/bin/python}
OUT=${OUT:-out/falls_old_new}
mkdir -p "$OUT/old_tree"
git archive "$OLD" | tar -x -C "$OUT/old_tree"
ARGS="evaluate --setting mujoco --sigma-range 0.01,0.03 --seed 2000:2003 --steps 100 --jobs 1 \
      --quiet"
echo "CPU: $(lscpu | grep 'Model name' | sed 's/.*: *//'), shared with other jobs"
echo "\$ ground-height-corrector $ARGS --policies baseline,corrected   (old tree $OLD)"
echo "\$ ground-height-corrector $ARGS --policies baseline,periodic    (this tree)"
start=$(date +%s)
PYTHONPATH="$OUT/old_tree" $PY -m ground_height_corrector.cli $ARGS --policies baseline,corrected \
    --json "$OUT/old.json" &
old_pid=$!
$PY -m ground_height_corrector.cli $ARGS --policies baseline,periodic --json "$OUT/new.json"
echo "new done after $(( $(date +%s) - start )) s"
wait $old_pid
echo "old done after $(( $(date +%s) - start )) s"
$PY - "$OUT/old.json" "$OUT/new.json" doc/state_aware/report_mujoco_hard.json <<'PYEOF'
import json
import sys

NEW_NAME = {'baseline': 'baseline', 'corrected': 'periodic'}   # old tree's name -> new


def runs(path, rename=None):
    out = {}
    for setting in json.load(open(path))['settings']:
        for r in setting['runs']:
            mode = r['mode'] if rename is None else rename.get(r['mode'], r['mode'])
            out[(mode, r['seed'])] = r
    return out


old, committed = runs(sys.argv[1], NEW_NAME), runs(sys.argv[3], NEW_NAME)
new = runs(sys.argv[2])
print('| policy | seed | falls old | falls new | committed | by reason old | by reason new '
      '| mean abs phi equal | seconds old / new |')
print('|---|---|---|---|---|---|---|---|---|')
same = True
for key in sorted(new):
    o, n = old[key], new[key]
    c = committed.get(key, {}).get('falls', '-')
    equal = (o['falls'], o['falls_by_reason']) == (n['falls'], n['falls_by_reason'])
    same &= equal and o['mean_abs_phi'] == n['mean_abs_phi']
    print(f"| {key[0]} | {key[1]} | {o['falls']} | {n['falls']} | {c} | {o['falls_by_reason']} "
          f"| {n['falls_by_reason']} | {o['mean_abs_phi'] == n['mean_abs_phi']} "
          f"| {o['seconds']:.0f} / {n['seconds']:.0f} |")
print('identical falls and mean |phi| on every run:', same)
PYEOF
