"""The ceiling beside the shipped policies on the MuJoCo plant, with every ceiling lane logged.

``ground-height-corrector evaluate`` with the same settings, seeds, steps and
policies gives the same summary (``evaluate.run_job`` is what each job runs here
too); this driver also keeps the ceiling's lane log (``validation.ceiling``), which
the agreement study (``agreement.py``) reads, and writes it as JSON lines. Seed
after seed, every policy of a seed before the next seed; each run is saved as it
ends (``--out``), and ``--summarize`` writes the evaluate summary of the seeds whose
every policy has finished: a study stopped by its time budget keeps its whole seeds.

The command lines of the committed runs are in doc/validation/ceiling.md.
"""

import argparse
import concurrent.futures
import glob
import json
import multiprocessing
import os
import pickle
import sys
import time

from ground_height_corrector.model.params import from_dict, load_config
from ground_height_corrector.sim import evaluate, stats
from ground_height_corrector.sim.policies import parse_policies

SETTINGS = {'hard': ['--setting', 'mujoco', '--sigma-range', '0.01,0.03'],
            'default': ['--setting', 'mujoco']}


def run_logged(job: evaluate.RunJob):
    """``evaluate.run_job`` that also returns the ceiling's lane rows (seed, setting added)."""
    start = time.perf_counter()
    config = from_dict(job.config)
    terrain, mu, sigma = evaluate.seed_world(job.setting, job.seed, job.steps)
    plant = evaluate.make_plant(job.setting.plant,
                                evaluate.plant_config(job.setting, config), terrain.heights)
    policy = job.policy.build(config, num_threads=job.solver_threads, seed=job.seed)
    predicted = evaluate.walk(plant, policy, mu, sigma, job.steps, config.walking)
    result = stats.RunResult.from_records(job.setting.name, job.policy.label, job.seed,
                                          plant.records, mu, predicted,
                                          time.perf_counter() - start)
    rows = []
    log = getattr(policy, 'log', None)
    if log is not None:
        falls = [r.fell for r in plant.records]
        for row in log.rows:
            row.update(seed=job.seed, setting=job.setting.name,
                       real=float(terrain.heights[row['step'] + 2]),
                       walked_fell=bool(falls[row['step']]))
            rows.append(row)
    return result, rows


def summarize(out: str, policies, setting, command: str) -> None:
    """Write the evaluate summary and the lane log of the seeds with every policy run."""
    runs = {}
    for path in glob.glob(os.path.join(out, 'run_*.pkl')):
        with open(path, 'rb') as f:
            result, rows = pickle.load(f)
        runs[(result.mode, result.seed)] = (result, rows)
    labels = [p.label for p in policies]
    seeds = sorted({seed for _, seed in runs
                    if all((label, seed) in runs for label in labels)})
    ordered = [runs[(label, seed)][0] for label in labels for seed in seeds]
    summary = stats.summarize_setting(setting.name, ordered, 'baseline', setting.describe(),
                                      setting.parameters())
    print(stats.format_setting(summary))
    wall = sum(r.seconds for r in ordered)
    evaluate.write_json(os.path.join(out, 'summary.json'), stats.summary_document(
        [summary], command, {'run_seconds': wall}))
    with open(os.path.join(out, 'lanes.jsonl'), 'w') as f:
        for label in labels:
            for seed in seeds:
                for row in runs[(label, seed)][1]:
                    f.write(json.dumps(row) + '\n')
    print(f'{len(seeds)} complete seeds {seeds}; {wall:.0f} s of runs')


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--setting', choices=sorted(SETTINGS), required=True)
    parser.add_argument('--seed', required=True)
    parser.add_argument('--steps', type=int, required=True)
    parser.add_argument('--policies', required=True)
    parser.add_argument('--jobs', type=int, default=2)
    parser.add_argument('--out', required=True, help='folder of the runs, summary and lanes')
    parser.add_argument('--summarize', action='store_true',
                        help='only summarize the runs already in --out')
    args = parser.parse_args()
    eval_parser = argparse.ArgumentParser()
    evaluate.add_setting_arguments(eval_parser, '0')
    setting = evaluate.settings_from_args(eval_parser.parse_args(SETTINGS[args.setting]))[0]
    config = load_config()
    policies = parse_policies(args.policies, 0.004, config)
    command = 'doc/validation/ceiling_study.py ' + ' '.join(sys.argv[1:])
    if args.summarize:
        summarize(args.out, policies, setting, command)
        return 0
    os.makedirs(args.out, exist_ok=True)
    seeds = evaluate.parse_seeds(args.seed)
    jobs = [evaluate.RunJob(setting, p, s, args.steps, config.as_dict(), solver_threads=1)
            for s in seeds for p in policies]
    start = time.perf_counter()
    context = multiprocessing.get_context('spawn')
    with concurrent.futures.ProcessPoolExecutor(args.jobs, mp_context=context,
                                                initializer=evaluate._worker_init) as pool:
        futures = {pool.submit(run_logged, job): job for job in jobs}
        for future in concurrent.futures.as_completed(futures):
            job = futures[future]
            result, rows = future.result()
            name = f'run_{job.policy.label.replace(":", "_")}_{job.seed}.pkl'
            with open(os.path.join(args.out, name), 'wb') as f:
                pickle.dump((result, rows), f)
            print(f'{time.perf_counter() - start:7.0f} s  {job.policy.label} {job.seed}: '
                  f'{int(result.fell.sum())} falls, {result.seconds:.0f} s', flush=True)
    summarize(args.out, policies, setting, command)
    return 0


if __name__ == '__main__':
    sys.exit(main())
