"""The Fig. 9 comparison: reduced three-mass model vs the multibody biped.

Both models walk the same scenario (flat, then from footstep ``change_footstep``
on the ground z_real higher or lower than planned) and report the same raw
indicators. Compared here:

* φ_max(z_real), φ_min(z_real): Pearson correlation over the z_real where neither
  model fell, and the slopes of the informative branches (φ_min on the EC side
  z_real >= 0, φ_max on the LC side z_real <= 0) by least squares, with the ratio
  multibody / reduced; plus the proportionality factor of a straight-line fit of
  the multibody values against the reduced ones.
* where each model loses balance on each side (the fallen grid point closest to
  z_real = 0 and the stable one next to it);
* z_exp,opt − μ (eq. 5) for a truncated Gaussian of each σ with K = abs_phi_max,
  from the reduced model's fine K curve, from the reduced model sampled on the
  multibody grid (to separate the effect of the coarse grid), and from the
  multibody model.

Beyond the multibody's simulated range K is the fall penalty; the grid is
extended outwards until a run falls on each side, so that this is measured
rather than assumed (``extended_to`` says how far that went).
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import os

import numpy as np

from ground_height_corrector.model import dynamics as dyn
from ground_height_corrector.model import indicators as ind
from ground_height_corrector.model.scenario import Scenario
from ground_height_corrector.optimize import TruncatedGaussian, optimal_height

RAW_FIELDS = ('phi_max', 'phi_min', 'abs_phi_max', 'phi_con1', 'phi_con2', 't_sat', 'fell',
              'fall_reason')


@dataclasses.dataclass
class Comparison:
    """Raw indicators of both models over z_real."""

    config: object
    z_mb: np.ndarray                 # multibody grid (sorted, incl. the extension)
    mb: dict                         # raw indicators over z_mb
    z_red: np.ndarray                # fine reduced-model grid
    red: dict                        # raw indicators over z_red
    red_at_mb: dict                  # reduced model on z_mb
    z_range: tuple                   # the requested (z_min, z_max)
    extended_to: tuple               # the multibody grid's actual ends


def cost_indicator(config):
    """Return the IndicatorParams of the paper's K = abs_phi_max, a fall costing 1.

    The configured scale is kept if abs_phi_max is the configured K; the fall
    penalty and the objective are the paper's whatever the shipped default is, so
    the model comparison stays the one the paper's eq. 5 makes.
    """
    paper = ind.PAPER_COST
    ip = dataclasses.replace(config.indicator, fall_penalty=paper['fall_penalty'],
                             objective=paper['objective'])
    if list(ip.names) == ['abs_phi_max']:
        return ip
    return dataclasses.replace(ip, names=('abs_phi_max',), weights=(1.0,),
                               scales=(config.falls.phi_limit,))


def grid(z_min: float, z_max: float, step: float) -> np.ndarray:
    """z_min .. z_max by ``step``, containing 0 when the range does."""
    n = int(math.floor((z_max - z_min) / step + 1e-9))
    points = z_min + step * np.arange(n + 1)
    if z_min < 0.0 < z_max and not np.any(np.isclose(points, 0.0, atol=1e-12)):
        points = np.sort(np.append(points, 0.0))
    return np.round(points, 12)


def _select(raw: dict, index) -> dict:
    return {k: np.asarray(v)[index] for k, v in raw.items()}


def _merge(a: dict, b: dict) -> dict:
    return {k: np.concatenate([np.atleast_1d(a[k]), np.atleast_1d(b[k])]) for k in a}


def run_comparison(config, multibody_scenario, z_min, z_max, z_step, workers=1,
                   reduced_step=0.0005, extend=True, max_extension=0.1, progress=None):
    """Simulate both models and return a Comparison.

    The multibody grid is z_min .. z_max by z_step; if ``extend`` and an end did not
    fall, points are added outwards by z_step (to at most ``max_extension`` beyond
    the end) until one does. The reduced model runs on a fine grid covering that and
    the widest K support needed for σ = 20 mm.
    """
    say = progress or (lambda text: None)
    z_mb = grid(z_min, z_max, z_step)
    say(f'multibody: {z_mb.size} runs at z_real = {z_mb[0]:+.3f} .. {z_mb[-1]:+.3f} m')
    mb = multibody_scenario.batch(z_mb, workers=workers)
    if extend:
        for side in (-1, 1):
            end = z_mb[0] if side < 0 else z_mb[-1]
            limit = end + side * max_extension
            while True:
                fell = mb['fell'][0] if side < 0 else mb['fell'][-1]
                edge = z_mb[0] if side < 0 else z_mb[-1]
                nxt = round(edge + side * z_step, 12)
                if fell or side * (nxt - limit) > 1e-12:
                    break
                say(f'multibody: extending to z_real = {nxt:+.3f} m (no fall yet at {edge:+.3f})')
                extra = multibody_scenario.batch([nxt], workers=1)
                if side < 0:
                    z_mb = np.concatenate([[nxt], z_mb])
                    mb = _merge(extra, mb)
                else:
                    z_mb = np.concatenate([z_mb, [nxt]])
                    mb = _merge(mb, extra)
    reduced = Scenario(config)
    lo = min(z_mb[0], -0.13)
    hi = max(z_mb[-1], 0.13)
    z_red = grid(lo, hi, reduced_step)
    say(f'reduced model: {z_red.size} runs at z_real = {lo:+.3f} .. {hi:+.3f} m')
    red = reduced.batch(z_red)
    red_at_mb = reduced.batch(z_mb)
    return Comparison(config, z_mb, mb, z_red, red, red_at_mb, (z_min, z_max),
                      (float(z_mb[0]), float(z_mb[-1])))


def _fit(x, y):
    """Slope of the least-squares line y = a x + b (nan for fewer than 2 points)."""
    if x.size < 2 or np.ptp(x) == 0.0:
        return math.nan
    return float(np.polyfit(x, y, 1)[0])


def _corr(x, y):
    if x.size < 3 or np.std(x) == 0.0 or np.std(y) == 0.0:
        return math.nan
    return float(np.corrcoef(x, y)[0, 1])


def balance_loss(z, fell):
    """Per side: (first fallen z closest to 0, last stable z next to it); None if none fell."""
    z = np.asarray(z)
    fell = np.asarray(fell) > 0
    out = {}
    for side, name in ((-1, 'lc'), (1, 'ec')):
        mask = (side * z) > 0
        order = np.argsort(np.abs(z[mask]))
        zs, fs = z[mask][order], fell[mask][order]
        if not fs.any():
            out[name] = None
            continue
        first = int(np.argmax(fs))
        stable = float(zs[first - 1]) if first > 0 else 0.0
        out[name] = (float(zs[first]), stable)
    return out


def agreement(cmp: Comparison, z_limit: float | None = None) -> dict:
    """Compute correlations, slopes and balance-loss points (see the module docstring).

    ``z_limit`` restricts the comparison to |z_real| <= z_limit (e.g. the range
    away from the balance limits, where a run is not decided by a hair).
    """
    z = cmp.z_mb
    mb, red = cmp.mb, cmp.red_at_mb
    lo, hi = cmp.z_range
    if z_limit is not None:
        lo, hi = max(lo, -z_limit), min(hi, z_limit)
    both = (mb['fell'] == 0) & (red['fell'] == 0) & (z >= lo - 1e-12) & (z <= hi + 1e-12)
    out = {'points_compared': int(both.sum())}
    for name in ('phi_max', 'phi_min'):
        out[f'corr_{name}'] = _corr(red[name][both], mb[name][both])
        out[f'proportionality_{name}'] = _fit(red[name][both], mb[name][both])
    for name, side in (('phi_min', z >= 0.0), ('phi_max', z <= 0.0)):
        sel = both & side
        s_red = _fit(z[sel], red[name][sel])
        s_mb = _fit(z[sel], mb[name][sel])
        branch = 'ec' if name == 'phi_min' else 'lc'
        out[f'slope_{branch}_{name}_reduced'] = s_red
        out[f'slope_{branch}_{name}_multibody'] = s_mb
        out[f'slope_ratio_{branch}_{name}'] = s_mb / s_red if s_red else math.nan
    for name in ('phi_max', 'phi_min'):
        s_red = _fit(z[both], red[name][both])
        s_mb = _fit(z[both], mb[name][both])
        out[f'slope_ratio_{name}_full_range'] = s_mb / s_red if s_red else math.nan
    out['balance_loss_reduced'] = balance_loss(cmp.z_red, cmp.red['fell'])
    out['balance_loss_reduced_on_mb_grid'] = balance_loss(z, red['fell'])
    out['balance_loss_multibody'] = balance_loss(z, mb['fell'])
    return out


def k_curve(config, raw, reference):
    """K = abs_phi_max / scale (fall penalty where the run fell)."""
    return ind.cost(raw, reference, cost_indicator(config), 0.5 * config.robot.sole_length)


def _on_uniform(z, k, z_grid, penalty):
    """K from sample points onto a uniform grid (linear; the fall penalty outside)."""
    return np.interp(z_grid, z, k, left=penalty, right=penalty)


def optimal_offsets(cmp: Comparison, sigmas, k_step=0.0005) -> dict:
    """z_exp,opt − μ per σ from both models (and the reduced model on the coarse grid)."""
    config = cmp.config
    penalty = cost_indicator(config).fall_penalty
    n_sigma = config.solver.n_sigma
    ref_red = _select(cmp.red, np.argmin(np.abs(cmp.z_red)))
    ref_red = {k: np.atleast_1d(v) for k, v in ref_red.items()}
    i0 = int(np.argmin(np.abs(cmp.z_mb)))
    ref_mb = {k: np.atleast_1d(v[i0]) for k, v in cmp.mb.items()}
    k_red = k_curve(config, cmp.red, ref_red)
    k_red_coarse = k_curve(config, cmp.red_at_mb, ref_red)
    k_mb = k_curve(config, cmp.mb, ref_mb)
    out = {}
    for sigma in sigmas:
        dist = TruncatedGaussian(float(sigma), n_sigma)
        width = dist.width
        zg = grid(-width, width, k_step)
        if not math.isclose(zg[-1], width):
            zg = np.append(zg, width)
            zg = np.linspace(-width, width, zg.size)
        row = {}
        for label, zs, ks in (('reduced', cmp.z_red, k_red),
                              ('reduced_on_mb_grid', cmp.z_mb, k_red_coarse),
                              ('multibody', cmp.z_mb, k_mb)):
            values = _on_uniform(zs, ks, zg, penalty)
            row[label] = float(optimal_height(0.0, dist, zg, values).offset)
        covered = cmp.z_mb[0] <= -width and cmp.z_mb[-1] >= width
        ends_fell = bool(cmp.mb['fell'][0]) and bool(cmp.mb['fell'][-1])
        row['multibody_support_simulated'] = bool(covered or ends_fell)
        out[float(sigma)] = row
    return out


def write_csv(cmp: Comparison, path: str) -> None:
    """validation.csv: z_real and both models' raw indicators on the multibody grid."""
    fields = ['z_real'] + [f'reduced_{f}' for f in RAW_FIELDS] + [f'multibody_{f}'
                                                                  for f in RAW_FIELDS]
    with open(path, 'w', newline='', encoding='utf-8') as stream:
        writer = csv.writer(stream)
        writer.writerow(fields)
        for i, z in enumerate(cmp.z_mb):
            row = [f'{z:.4f}']
            for raw in (cmp.red_at_mb, cmp.mb):
                for f in RAW_FIELDS:
                    value = raw[f][i]
                    if f == 'fall_reason':
                        row.append(dyn.FALL_REASONS[int(value)])
                    elif f == 'fell':
                        row.append(int(value))
                    else:
                        row.append(f'{value:.6g}')
            writer.writerow(row)


def _jsonable(value):
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def write_json(data: dict, path: str) -> None:
    """Write the agreement figures as JSON (nan -> null)."""
    with open(path, 'w', encoding='utf-8') as stream:
        json.dump(_jsonable(data), stream, indent=2, sort_keys=True)
        stream.write('\n')


def plot(cmp: Comparison, path: str, title: str = '') -> None:
    """Fig. 9 style: reduced model as lines, multibody as dots; φ_max red, φ_min blue."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    lo, hi = cmp.z_range
    lo, hi = min(lo, cmp.extended_to[0]), max(hi, cmp.extended_to[1])
    fig, ax = plt.subplots(figsize=(6.4, 4.2), dpi=150)
    sel = (cmp.z_red >= lo - 1e-12) & (cmp.z_red <= hi + 1e-12)
    z_red = cmp.z_red[sel]
    stand = cmp.red['fell'][sel] == 0
    for name, colour, label in (('phi_max', 'tab:red', r'$\varphi_{max}$'),
                                ('phi_min', 'tab:blue', r'$\varphi_{min}$')):
        values = np.where(stand, cmp.red[name][sel], np.nan)
        ax.plot(z_red, values, '-', color=colour, lw=1.6, label=f'{label} three-mass model')
        ok = cmp.mb['fell'] == 0
        ax.plot(cmp.z_mb[ok], cmp.mb[name][ok], 'o', color=colour, ms=5,
                label=f'{label} multibody (MuJoCo)')
    fell_mb = cmp.mb['fell'] > 0
    if fell_mb.any():
        ax.plot(cmp.z_mb[fell_mb], np.zeros(fell_mb.sum()), 'x', color='k', ms=7,
                label='multibody fell')
    fell_red = cmp.red['fell'][sel] > 0
    if fell_red.any():
        ax.fill_between(z_red, 0, 1, where=fell_red, transform=ax.get_xaxis_transform(),
                        color='0.85', lw=0, label='three-mass model fell')
    ax.axhline(0.0, color='0.5', lw=0.5)
    ax.set_xlim(lo - 0.002, hi + 0.002)
    ax.set_xlabel(r'$z_{real}$ [m]  (EC > 0, LC < 0)')
    ax.set_ylabel(r'$\varphi$ [rad]')
    ax.set_title(title or 'Validation of the three-mass model (cf. paper Fig. 9)', fontsize=10)
    ax.legend(fontsize=7, loc='best')
    ax.grid(True, lw=0.3)
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
