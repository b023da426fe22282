"""The report: machine and versions, targets met or missed, results.md and the plots."""

import math
import os
import platform
import subprocess
import time

import numba
import numpy as np

from ground_height_corrector.bench.common import (
    GRIDS, HORIZONS, ITEMS, TARGETS, TOL_CONTINUOUS, TOL_INDICATOR_ABS, TOL_INDICATOR_REL,
    TOL_ROUND_OFF)


def machine_info() -> dict:
    """CPU model, core count, OS and the versions the numbers depend on."""
    import llvmlite
    import scipy
    info = {'cpu': platform.processor() or platform.machine(), 'cores': os.cpu_count(),
            'os': platform.platform(), 'python': platform.python_version(),
            'numpy': np.__version__, 'numba': numba.__version__,
            'llvmlite': llvmlite.__version__, 'scipy': scipy.__version__,
            'numba_threads': numba.config.NUMBA_NUM_THREADS}
    try:
        lscpu = subprocess.run(['lscpu'], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                               text=True, timeout=10).stdout
        fields = dict(line.split(':', 1) for line in lscpu.splitlines() if ':' in line)
        fields = {k.strip(): v.strip() for k, v in fields.items()}
        info['cpu'] = fields.get('Model name', info['cpu'])
        info['cores'] = f"{fields.get('CPU(s)', info['cores'])} CPUs " \
                        f"({fields.get('Core(s) per socket', '?')} cores/socket, " \
                        f"{fields.get('Thread(s) per core', '?')} threads/core)"
        flags = fields.get('Flags', '').split()
        info['simd'] = ' '.join(f for f in ('avx2', 'fma', 'avx512f') if f in flags)
    except (OSError, subprocess.SubprocessError):
        pass
    try:
        with open('/etc/os-release', encoding='utf-8') as stream:
            release = dict(line.rstrip().split('=', 1) for line in stream if '=' in line)
        info['os'] = release.get('PRETTY_NAME', info['os']).strip('"')
    except OSError:
        pass
    try:
        info['threading_layer'] = numba.threading_layer()
    except ValueError:
        info['threading_layer'] = 'not yet initialised'
    return info


def code_revision() -> str:
    """Return the git revision of the package and which of its files differ from it."""
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))     # the package
    try:
        def git(*args):
            return subprocess.run(['git', *args], cwd=here, stdout=subprocess.PIPE,
                                  stderr=subprocess.DEVNULL, text=True, timeout=10).stdout
        head = git('rev-parse', '--short', 'HEAD').strip()
        changed = [line[3:] for line in git('status', '--porcelain', '--', '.').splitlines()]
    except (OSError, subprocess.SubprocessError):
        return 'n/a'
    if not head:
        return 'n/a'
    return head + (f" + uncommitted changes in {', '.join(changed)}" if changed else '')


def cpu_snapshot() -> tuple:
    """(wall, busy CPU seconds of the machine, steal seconds, CPU seconds of this process)."""
    wall = time.perf_counter()
    t = os.times()
    own = t.user + t.system + t.children_user + t.children_system
    try:
        with open('/proc/stat', encoding='ascii') as stream:
            v = [int(x) for x in stream.readline().split()[1:]]
        tick = os.sysconf('SC_CLK_TCK')
        # user nice system idle iowait irq softirq steal (guest time is inside user/nice)
        return wall, (v[0] + v[1] + v[2] + v[5] + v[6]) / tick, v[7] / tick, own
    except (OSError, ValueError, IndexError):
        return wall, math.nan, math.nan, own


def other_load(before, after) -> dict:
    """Average CPU cores used by other processes (and stolen by the host) in between."""
    wall = after[0] - before[0]
    others = (after[1] - before[1]) - (after[3] - before[3])
    return {'wall_s': wall, 'others': max(0.0, others) / wall,
            'steal': (after[2] - before[2]) / wall}


def _load() -> str:
    try:
        return ' / '.join(f'{v:.2f}' for v in os.getloadavg())
    except OSError:
        return 'n/a'


def _f(value, digits=2):
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return 'n/a'
    return f'{value:.{digits}f}'


def _verdict(ok):
    return 'met' if ok else '**missed**'


def targets(results) -> list:
    """(target, measured, met) rows of the performance targets."""
    rows = []
    solve = results.get('2')
    if isinstance(solve, dict) and 'rows' in solve:
        for row in solve['rows']:
            if row['grid'] == 161 and row['threads'] == 2 and row['label'].startswith('grid'):
                med = row['full']['median']
                rows.append(('Full solve, 161 points, new walking parameters, 2 threads: '
                             'median <= 10 ms', f"{_f(med)} ms (p99 {_f(row['full']['p99'])} ms)",
                             med <= TARGETS['full_solve_ms']))
    node = results.get('4')
    if isinstance(node, dict) and 'combos' in node:
        period = node['period_ms']
        for combo in node['combos']:
            name = f"{combo['executor']}-threaded executor"
            if combo['mode'] == 'cached':
                inside = combo['node_latency_p50']
                rows.append((f'Cached path inside the node ({name}): median <= 1 ms',
                             f"{_f(inside, 3)} ms arrival->publish; "
                             f"{_f(combo['latency']['median'], 3)} ms incl. DDS both ways",
                             inside <= TARGETS['cached_ms']))
            else:
                p99 = combo['latency']['p99']
                rows.append((f'End to end, walking parameters changing ({name}): '
                             'p99 <= 2 % of T (16 ms)',
                             f"{_f(p99)} ms = {_f(100 * p99 / period)} % of T",
                             p99 <= TARGETS['e2e_p99_fraction'] * period))
    gait = results.get('6')
    if isinstance(gait, dict) and 'report' in gait:
        r = gait['report']
        rows.append(('New-gait full solve, 161 points, 2 threads: median <= 4 ms, <= 0.25 of '
                     'the straightforward numba reference',
                     f"{_f(r['solve']['median'])} ms, {_f(r['ratio'], 3)} of the reference; "
                     f"CPU {_f(r['cpu']['median'])} ms per solve",
                     r['solve']['median'] <= TARGETS['new_gait_ms']
                     and r['ratio'] <= TARGETS['new_gait_vs_reference']))
    varying = results.get('7')
    if isinstance(varying, dict) and 'variants' in varying:
        v = varying['variants']['table']
        rows.append(('Walking parameters varying every estimate, inside the table, end to end: '
                     'p99 <= 5 ms, CPU per estimate <= 2 ms',
                     f"p99 {_f(v['latency']['p99'])} ms, node CPU "
                     f"{_f(v['node_cpu_per_estimate_ms'])} ms, whole process with the probe "
                     f"{_f(v['cpu_per_estimate_ms'])} ms (without the table: p99 "
                     f"{_f(varying['variants']['exact']['latency']['p99'])} ms, node CPU "
                     f"{_f(varying['variants']['exact']['node_cpu_per_estimate_ms'])} ms)"
                     + _floor_text(varying['variants']),
                     v['latency']['p99'] <= TARGETS['varying_table_p99_ms']
                     and v['node_cpu_per_estimate_ms'] <= TARGETS['varying_table_cpu_ms']))
        z = varying.get('z_error') or {}
        if z.get('n'):
            rows.append(('Walking parameters varying every estimate, inside the table: z_exp '
                         'within 0.2 mm of the exact solve (the same estimates through the '
                         'node without the table)',
                         _z_error_text(z), z['max'] <= 2e-4))
    for item, module in _OWN_SECTIONS:
        if _ok(results.get(item)):
            rows += _section(module).targets(results[item])
    single = results.get('1')
    if isinstance(single, dict) and 'ratio_solve_ivp' in single:
        rows.append(('One run: >= 100x faster than solve_ivp',
                     f"{_f(single['ratio_solve_ivp'], 0)}x",
                     single['ratio_solve_ivp'] >= TARGETS['vs_solve_ivp']))
    batch = results.get('3')
    if isinstance(batch, dict) and 'ratio_numpy_vs_top' in batch:
        rows.append(('Batch: >= 20x faster than the NumPy-vectorised batch',
                     f"{_f(batch['ratio_numpy_vs_top'], 0)}x (2 threads), "
                     f"{_f(batch['ratio_numpy_vs_1thr'], 0)}x (1 thread)",
                     batch['ratio_numpy_vs_1thr'] >= TARGETS['vs_numpy_batch']))
    return rows


# Items whose module renders its own targets and section: (item, bench module).
_OWN_SECTIONS = (('8', 'swing'), ('9', 'look_ahead'))


def _section(name):
    import importlib
    return importlib.import_module(f'ground_height_corrector.bench.{name}')


def render_markdown(results, info, command, elapsed, opts) -> str:
    """Render the results.md text."""
    out = ['# Benchmarks', '',
           'Produced by `python -m ground_height_corrector.bench` in one process and one run; '
           'compared variants are interleaved repetition by repetition, so ratios are measured '
           'under the same machine load. Times are wall-clock (`time.perf_counter`).', '',
           '## Command', '', '```', command, '```', '',
           ('Run by `make bench`, which runs exactly this with the project venv\'s Python. '
            if info.get('via_make') else '') + f"ROS: {info.get('ros')}.", '',
           f"Run {info['date']}, {elapsed:.0f} s in total"
           + (' (`--quick`: fewer repetitions)' if opts.quick else '') + '.', '',
           '## Machine and versions', '',
           '| | |', '|---|---|',
           f"| CPU | {info.get('cpu')} ({info.get('simd', '')}) |",
           f"| cores | {info.get('cores')} |",
           f"| OS | {info.get('os')} |",
           f"| code | git {info.get('code')} |",
           f"| Python | {info['python']} |",
           f"| NumPy / SciPy | {info['numpy']} / {info['scipy']} |",
           f"| numba / llvmlite | {info['numba']} / {info['llvmlite']} "
           f"(threading layer {info.get('threading_layer')}, "
           f"{info['numba_threads']} threads max) |",
           f"| load average (1 / 5 / 15 min) at the start | {info.get('load_start')} |", '']
    loads = info.get('loads') or {}
    if loads:
        out += ['The machine is shared. CPU used by other processes while each item ran '
                '(from /proc/stat, minus this process and its children), and CPU time the '
                'hypervisor stole, in cores on average (of 2):', '',
                '| item | duration [s] | other processes [cores] | steal [cores] |',
                '|---|---|---|---|']
        out += [f"| {item} | {_f(v['wall_s'], 0)} | {_f(v['others'])} | {_f(v['steal'])} |"
                for item, v in sorted(loads.items())]
        out.append('')
    rows = targets(results)
    if rows:
        out += ['## Targets', '', '| target | measured | |', '|---|---|---|']
        out += [f'| {name} | {measured} | {_verdict(ok)} |' for name, measured, ok in rows]
        out.append('')
    for item in ITEMS:
        value = results.get(item)
        if isinstance(value, dict) and 'error' in value:
            out += [f'## Item {item}: failed', '', '```', value['error'], '```', '']
    out += _md_single(results.get('1'))
    out += _md_solve(results.get('2'))
    out += _md_batch(results.get('3'))
    out += _md_node(results.get('4'))
    out += _md_start(results.get('5'))
    out += _md_new_gait(results.get('6'))
    out += _md_varying(results.get('7'))
    for item, module in _OWN_SECTIONS:
        if _ok(results.get(item)):
            out += _section(module).markdown(results[item])
    return '\n'.join(out) + '\n'


def _ok(value):
    return _present(value) and 'error' not in value


def _present(value):
    return isinstance(value, dict)


def _md_single(r):
    if not _ok(r):
        return []
    k = r['kernel']
    return [
        '## 1. One 4.8 s simulation', '',
        f"One traced run at z̃ = {r['offset']} m (EC, no fall): {r['steps']} RK4 steps of "
        f"{1e3 * r['dt']:.5f} ms, every sample logged.", '',
        '| implementation | runs | median [ms] | p99 [ms] | × kernel | agreement with the '
        'kernel |', '|---|---|---|---|---|---|',
        f"| numba kernel (`Scenario.run`) | {k['n']} | {_f(k['median'], 3)} | "
        f"{_f(k['p99'], 3)} | 1 | — |",
        f"| NumPy/Python reference (`ReferenceModel.simulate`, same RK4, same samples) | "
        f"{r['reference']['n']} | {_f(r['reference']['median'], 0)} | "
        f"{_f(r['reference']['p99'], 0)} | {_f(r['ratio_reference'], 0)} | max |Δz|, |Δφ| = "
        f"{r['reference_max_dev']:.1e} (tolerance {TOL_ROUND_OFF:g}); indicators "
        f"{'equal' if r['reference_indicators']['ok'] else '**differ**'} to "
        f"{r['reference_indicators']['max_rel']:.1e} rel. |",
        f"| `solve_ivp` RK45, rtol 1e-6 (atol default 1e-6), continuous-time NumPy rhs | "
        f"{r['solve_ivp']['n']} | {_f(r['solve_ivp']['median'], 0)} | "
        f"{_f(r['solve_ivp']['p99'], 0)} | {_f(r['ratio_solve_ivp'], 0)} | max |Δz|, |Δφ| = "
        f"{r['solve_ivp_max_dev']:.1e} (tolerance {TOL_CONTINUOUS:g}: RK4's own error at the "
        f"Table-I step); φ extrema {r['solve_ivp_phi_extrema_dev']:.1e} rad |", '',
        f"Checks: reference {_verdict(r['ok_reference'])}, solve_ivp "
        f"{_verdict(r['ok_solve_ivp'])}. solve_ivp took {r['solve_ivp_steps']} output samples "
        f"and {r['solve_ivp_nfev']} right-hand-side calls of {_f(r['rhs_call_us'], 0)} µs each "
        f"(≈ {_f(100 * r['solve_ivp_rhs_share'], 0)} % of its time): its cost is mostly the "
        'NumPy model evaluation, the same as the reference\'s.', '']


def _md_solve(r):
    if not _ok(r):
        return []
    out = ['## 2. Full solve per footstep (`Solver.solve`, walking parameters not seen before)',
           '',
           f"σ = {r['sigma']} m, so K(z̃) on ±0.06 m; each repetition uses a new step length "
           f"(0.30–0.40 m), i.e. a full Scenario (pattern, periodic-state Newton, shared "
           f"prefix) + the grid batch + the ideal-contact run + eq. 5. {r['reps']} "
           'repetitions, all variants interleaved. "Cached" = the same walking parameters '
           'again (one eq.-5 optimisation). µs per lane-step = median / (grid points × RK4 '
           'steps after the shared prefix); "needed" counts only steps before a lane falls.',
           '', '| variant | median [ms] | p99 [ms] | max [ms] | cached median [ms] | cached '
           'p99 [ms] | µs / lane-step | µs / needed lane-step |',
           '|---|---|---|---|---|---|---|---|']
    for row in r['rows']:
        f, c = row['full'], row['cached']
        out.append(f"| {row['label']} | {_f(f['median'])} | {_f(f['p99'])} | {_f(f['max'])} | "
                   f"{_f(c['median'], 3)} | {_f(c['p99'], 3)} | {_f(row['us_per_lane_step'], 4)}"
                   f" | {_f(row['us_per_needed_lane_step'], 4)} |")
    out.append('')
    by = {(row['grid'], row['threads'], row['horizon']): row for row in r['rows']}
    horizon0 = next(row['horizon'] for row in r['rows'] if row['label'].startswith('grid'))
    out += ['Growth with the grid (median, relative to 41 points) and thread speed-up:', '',
            '| grid | lane-steps | 1 thread | 2 threads | speed-up 2 vs 1 thread |',
            '|---|---|---|---|---|']
    for grid in GRIDS:
        one, two = by.get((grid, 1, horizon0)), by.get((grid, 2, horizon0))
        base1, base2 = by.get((GRIDS[0], 1, horizon0)), by.get((GRIDS[0], 2, horizon0))
        if one is None:
            continue
        growth = one['full']['median'] / base1['full']['median']
        cells = [f"{_f(one['full']['median'])} ms ({_f(growth)}×)"]
        if two is not None:
            cells.append(f"{_f(two['full']['median'])} ms "
                         f"({_f(two['full']['median'] / base2['full']['median'])}×)")
            cells.append(_f(one['full']['median'] / two['full']['median']))
        else:
            cells += ['n/a', 'n/a']
        out.append(f"| {grid} | {one['lane_steps']} | " + ' | '.join(cells) + ' |')
    out += ['', 'Growth with the horizon (161 points):', '',
            '| horizon [s] | lane-steps | 1 thread [ms] | 2 threads [ms] |', '|---|---|---|---|']
    for horizon in HORIZONS:
        one, two = by.get((161, 1, horizon)), by.get((161, 2, horizon))
        if one is None:
            continue
        out.append(f"| {horizon} | {one['lane_steps']} | {_f(one['full']['median'])} | "
                   f"{_f(two['full']['median']) if two else 'n/a'} |")
    if r['breakdown']:
        b = r['breakdown']
        names = [('config', 'Config.replace (validation)'), ('pattern', 'pattern (build_pattern)'),
                 ('periodic_state', 'periodic state (Newton)'),
                 ('prefix', 'shared flat prefix (1 lane)'),
                 ('scenario_other', 'rest of Scenario()'),
                 ('batch', f"batch, 161 lanes, {r['breakdown_threads']} threads"),
                 ('reference_run', 'ideal-contact run (1 lane)'), ('cost', 'K from indicators'),
                 ('optimise', 'eq.-5 optimisation')]
        total = sum(b[name]['median'] for name, _ in names)
        out += ['', 'Where a 161-point solve goes (each part timed on its own, same '
                'repetitions; medians need not add up to the median of the whole):', '',
                '| part | median [ms] | p99 [ms] | share |', '|---|---|---|---|']
        for name, title in names:
            out.append(f"| {title} | {_f(b[name]['median'], 3)} | {_f(b[name]['p99'], 3)} | "
                       f"{_f(100 * b[name]['median'] / total, 0)} % |")
        out.append(f'| sum of medians | {_f(total, 3)} | | |')
    out += ['', '![scaling](scaling.png)', '']
    return out


def _md_batch(r):
    if not _ok(r):
        return []
    out = ['## 3. The batch alone: NumPy-vectorised vs the kernel', '',
           f"{r['lanes']} lanes (z̃ on ±0.06 m), {r['steps']} RK4 steps each after the shared "
           f"prefix ({r['falls']} lanes fall on the way). The NumPy version "
           '(`model/vectorized.py`) has the lanes as an array axis and the time loop in Python, '
           'the same model, integrator, samples and indicator rules.', '',
           '| implementation | runs | median [ms] | p99 [ms] | × numba batch (all threads) |',
           '|---|---|---|---|---|']
    for row in r['rows']:
        t = row['time']
        out.append(f"| {row['label']} | {t['n']} | {_f(t['median'])} | {_f(t['p99'])} | "
                   f"{_f(row['ratio'])} |")
    out += ['', 'Agreement with the numba batch (raw indicators, tolerance '
            f'{TOL_INDICATOR_REL:g} relative + {TOL_INDICATOR_ABS:g}; falls must match '
            'exactly):', '', '| variant | same falls | max abs diff | max rel diff | |',
            '|---|---|---|---|---|']
    for label, check in r['checks'].items():
        out.append(f"| {label} | {check['same_falls']} | {check['max_abs']:.1e} | "
                   f"{check['max_rel']:.1e} | {_verdict(check['ok'])} |")
    out += ['', f"K(z̃) of the NumPy batch differs from the kernel's by at most "
            f"{r['k_max_dev']:.1e}.", '']
    return out


def _md_node(r):
    if not _ok(r):
        return []
    period = r['period_ms']
    out = ['## 4. The node end to end', '',
           'One process, its own rclpy Context, DDS on loopback: a probe node publishes a '
           'surface estimate (σ = 0.01 m) and waits for the `corrected_surface` with the same '
           f"stamp (closed loop, {_f(r['gap_ms'], 0)} ms pause between estimates), "
           f"{r['estimates']} measured estimates per row after a few unmeasured ones. "
           '"changing": new walking parameters (step length) are published and applied '
           'before every estimate, so every estimate needs a full solve; "cached": '
           'unchanged walking parameters. The node (as `main` builds it, in a namespace of '
           'the run\'s own; its INFO log of each walking update, which precedes the '
           'estimate, silenced) runs in its own executor, the probe in another. Latency = '
           'probe publish -> probe callback (DDS both ways included), split at the start of '
           'the node\'s estimate callback into "to callback" (DDS delivery + executor '
           'dispatch) and "callback -> received" (validation, solve, publish, DDS back); '
           '"inside" = the node\'s own arrival -> publish (its diagnostics, first unmeasured '
           'estimates included); "node solve_ms" = the computation of each answer (a '
           'worker answer: the whole worker solve, Scenario included); CPU per estimate = '
           'CPU time of the whole process (node, worker, DDS, probe) per measured estimate.',
           '',
           '| executor | walking | p50 [ms] | p99 [ms] | max [ms] | p99 / T | to callback p50 / '
           'p99 / max [ms] | callback -> received p50 / p99 / max [ms] | inside p50 / p99 [ms] '
           '| node solve_ms p50 [ms] | CPU per estimate [ms] | answers |',
           '|---|---|---|---|---|---|---|---|---|---|---|---|']
    for c in r['combos']:
        lat = c['latency']
        answers = ', '.join(f'{k} {v}' for k, v in sorted(c['counters'].items())
                            if k.startswith(('answers.', 'fallback', 'deadline')))
        lost = f"; **{c['lost']} lost**" if c['lost'] else ''
        out.append(f"| {c['executor']} | {c['mode']} | {_f(lat['median'], 3)} | "
                   f"{_f(lat['p99'], 3)} | {_f(lat['max'], 3)} | "
                   f"{_f(100 * lat['p99'] / period)} % | {_split(c.get('to_callback'))} | "
                   f"{_split(c.get('from_callback'))} | {_f(c['node_latency_p50'], 3)} / "
                   f"{_f(c['node_latency_p99'], 3)} | {_f(c['node_solve_p50'], 3)} | "
                   f"{_f(c.get('cpu_per_estimate_ms'))} | {answers}{lost} |")
    out += ['', f'Step period T = {period:.0f} ms.', '', '![latency](latency.png)', '']
    return out


def _split(s):
    if not s or not s.get('n'):
        return 'n/a'
    return f"{_f(s['median'], 2)} / {_f(s['p99'], 2)} / {_f(s['max'], 1)}"


def _md_start(r):
    if not _ok(r):
        return []
    cold, warm = r['cold'], r['warm']
    out = ['## 5. Cold start', '',
           'A fresh interpreter imports the package and runs `Solver.warm_up()` (compiles or '
           'loads every kernel the solver and the node use), then one full solve; '
           '`NUMBA_CACHE_DIR` points at an empty temporary directory (cold), then at the same '
           'directory again (warm cache).', '',
           '| numba cache | runs | import [s] | JIT / cache load [s] | first solve [ms] | whole '
           'process [s] |', '|---|---|---|---|---|---|']
    for name, values, n in (('empty', cold, r['cold_n']), ('warm', warm, r['warm_n'])):
        if values:
            out.append(f"| {name} | {n} | {_f(values['import'])} | {_f(values['jit'])} | "
                       f"{_f(1e3 * values['first_solve'], 1)} | {_f(values['process'])} |")
    if cold and warm:
        out += ['', f"A warm cache starts {_f(cold['process'] / warm['process'], 0)}× faster."]
    out.append('')
    return out


def _md_new_gait(r):
    if not _ok(r):
        return []
    from ground_height_corrector.bench.new_gait import render
    return ['## 6. A new gait part by part', '',
            '`Solver.solve` for walking parameters not seen before (step length 0.30–0.40 m, '
            'a new one each repetition), in a worker process of its own whose part timers '
            'wrap the named functions; "rest (Python)" is the whole solve minus the named '
            'parts. CPU time is the process\'s (both threads). The straightforward numba '
            'reference is the same solve with the batch one lane at a time (no cross-lane '
            'SIMD) and every lane from t = 0 (no shared prefix).', '',
            render({'this tree': r['report']}, r['threads'], r['reps']).rstrip('\n'), '']


VARYING_LABELS = {'table': 'with table', 'exact': 'without table',
                  'floor': 'rclpy floor (the same contract, no corrector)'}


def _md_varying(r):
    if not _ok(r):
        return []
    t = r['table']
    nodes = ' × '.join(str(n) for n in t['nodes'])
    ranges = ', '.join(f'{name} {lo:g}–{hi:g}' for name, (lo, hi) in
                       zip(('s', 'T', 'h'), t['range']))
    built = (f", built in {_f(t['build_s'], 1)} s on all cores" if t.get('build_s') else '')
    out = ['## 7. Walking parameters varying every estimate, with and without the K table', '',
           'The robot\'s common case: before every estimate the probe publishes walking '
           'parameters a small random step away from the previous ones (steps of 3 mm in s, '
           '5 ms in T, 0.5 mm in h, reflected at the table\'s bounds), σ = 0.01 m, single-'
           f"threaded executor, {_f(r['gap_ms'], 0)} ms pause between estimates. The node "
           f"without a table and with `solver.table_file` ({nodes} gaits over {ranges}"
           f"{built}) run in {r['blocks']} alternating blocks each, a fresh node per block, "
           'the same gaits for both. Latency = probe publish -> probe callback (DDS both '
           'ways). CPU per estimate, over the measured estimates, each with its walking-'
           'parameter update: node = every thread of the process but the probe\'s two (its '
           'publishing and waiting thread and its executor), so the node\'s executor, worker '
           'and helper, and the DDS threads, which serve both ends (an upper bound); process '
           '= the probe included. With the table it includes any exact refinement the free '
           'worker runs for the cache. The rclpy floor, in the same alternation: a bare '
           'lifecycle node with the corrector\'s parameters, subscriptions, publishers, '
           'services and timers that mirrors each walking message into its parameters and '
           'answers each estimate at once with the same two messages '
           '(`bench/rclpy_floor.py`): what any rclpy node with this contract costs.', '',
           '| node | estimates | p50 [ms] | p99 [ms] | max [ms] | node CPU per estimate [ms] | '
           'process CPU per estimate [ms] | node solve_ms p50 | answers |',
           '|---|---|---|---|---|---|---|---|---|']
    for name, v in r['variants'].items():
        lat = v['latency']
        answers = ', '.join(f'{k} {n}' for k, n in sorted(v['counters'].items())
                            if k.startswith(('answers.', 'fallback', 'deadline', 'table_',
                                             'simulations')))
        lost = f"; **{v['lost']} lost**" if v['lost'] else ''
        out.append(f"| {VARYING_LABELS.get(name, name)} | {lat['n']} | "
                   f"{_f(lat['median'], 3)} | {_f(lat['p99'], 3)} | {_f(lat['max'], 2)} | "
                   f"{_f(v['node_cpu_per_estimate_ms'])} | {_f(v['cpu_per_estimate_ms'])} | "
                   f"{_f(v['node_solve_p50'], 3)} | {answers}{lost} |")
    z = r.get('z_error') or {}
    if z.get('n'):
        out += ['', 'z_exp of the table answers against the exact answers to the same '
                f'estimates (no table): {_z_error_text(z)}.']
    out.append('')
    return out


def _floor_text(variants) -> str:
    """Item 7's node CPU against the rclpy floor measured beside it, if it was."""
    floor = variants.get('floor')
    if not floor:
        return ''
    table, base = variants['table'], floor['node_cpu_per_estimate_ms']
    return (f"; the rclpy floor (the same topics, services, parameters and messages, no "
            f"corrector) {_f(base)} ms, p99 {_f(floor['latency']['p99'])} ms: the table "
            f"answer adds {_f(table['node_cpu_per_estimate_ms'] - base)} ms")


def _z_error_text(z) -> str:
    """Item 7's z_exp error summary (``bench_varying``'s ``z_error``), in mm."""
    return (f"max {_f(1e3 * z['max'], 3)} mm, p95 {_f(1e3 * z['p95'], 3)} mm, median "
            f"{_f(1e3 * z['median'], 3)} mm; {_f(100 * z['within'], 1)} % of {z['n']} "
            'within 0.2 mm')


def plot(results, out_dir) -> list:
    """Write scaling.png and latency.png; return the file names written."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    written = []
    solve = results.get('2')
    if _ok(solve):
        rows = solve['rows']
        horizon0 = next(row['horizon'] for row in rows if row['label'].startswith('grid'))
        fig, axes = plt.subplots(1, 3, figsize=(14, 4.2))
        for threads, marker in ((1, 'o'), (2, 's')):
            sel = [row for row in rows if row['threads'] == threads
                   and row['horizon'] == horizon0 and row['label'].startswith('grid')]
            if not sel:
                continue
            grid = [row['grid'] for row in sel]
            axes[0].errorbar(grid, [row['full']['median'] for row in sel],
                             yerr=[[0] * len(sel), [row['full']['p99'] - row['full']['median']
                                                    for row in sel]],
                             marker=marker, capsize=3, label=f'{threads} thread(s), median, p99')
            axes[2].plot(grid, [row['us_per_lane_step'] for row in sel], marker=marker,
                         label=f'{threads} thread(s)')
            hsel = sorted((row for row in rows if row['threads'] == threads
                           and row['grid'] == 161), key=lambda row: row['horizon'])
            axes[1].errorbar([row['horizon'] for row in hsel],
                             [row['full']['median'] for row in hsel],
                             yerr=[[0] * len(hsel), [row['full']['p99'] - row['full']['median']
                                                     for row in hsel]],
                             marker=marker, capsize=3, label=f'{threads} thread(s)')
        axes[0].axhline(TARGETS['full_solve_ms'], color='k', ls=':', lw=1,
                        label='target at 161 points')
        axes[0].set(xlabel='K grid points', ylabel='full solve [ms]', xticks=list(GRIDS),
                    title='Full solve vs grid size (horizon 4.8 s)')
        axes[1].set(xlabel='horizon [s]', ylabel='full solve [ms]',
                    title='Full solve vs horizon (161 points)')
        axes[2].set(xlabel='K grid points', ylabel='µs per lane-step', xticks=list(GRIDS),
                    title='Full solve per simulated lane-step')
        for ax in axes:
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
            ax.set_ylim(bottom=0)
        fig.tight_layout()
        fig.savefig(os.path.join(out_dir, 'scaling.png'), dpi=110)
        plt.close(fig)
        written.append('scaling.png')
    node = results.get('4')
    if _ok(node):
        fig, ax = plt.subplots(figsize=(7, 4.2))
        for combo in node['combos']:
            values = np.sort(combo['latencies_ms'])
            if values.size:
                ax.step(values, np.arange(1, values.size + 1) / values.size, where='post',
                        label=f"{combo['executor']}-threaded, {combo['mode']}")
        ax.axvline(TARGETS['e2e_p99_fraction'] * node['period_ms'], color='k', ls=':', lw=1,
                   label='2 % of T')
        ax.set(xscale='log', xlabel='estimate -> corrected_surface [ms]',
               ylabel='fraction of estimates', title='Node end-to-end latency (CDF)')
        ax.grid(alpha=0.3, which='both')
        ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(os.path.join(out_dir, 'latency.png'), dpi=110)
        plt.close(fig)
        written.append('latency.png')
    return written
