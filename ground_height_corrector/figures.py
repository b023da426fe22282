"""Figures in the style of the paper (Figs. 3–9) and of eq. 5's J(ẑ). Needs matplotlib."""

from __future__ import annotations

import os

import numpy as np

from ground_height_corrector.model import dynamics as dyn
from ground_height_corrector.model.pattern import bodies_at


def _plt():
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


def _mask_falls(values, fell):
    out = np.array(values, dtype=float)
    out[np.asarray(fell) > 0] = np.nan
    return out


def world_points(scenario, trace_row):
    """World (x, z) of body, foot 0, foot 1 and the top of the trunk at one trace sample."""
    gait = scenario.gait
    t = trace_row[dyn.TR_T]
    bodies, _ = bodies_at(gait, t)
    z, ph = trace_row[dyn.TR_Z], trace_row[dyn.TR_PHI]
    c, s = np.cos(ph), np.sin(ph)
    origin = gait.speed * t - 0.5 * gait.speed * gait.t_ss
    pts = []
    for x, zr in bodies[:, :2]:
        pts.append((origin + x * c + zr * s, z - x * s + zr * c))
    bx, bz = bodies[0, 0], bodies[0, 1] + 0.45      # trunk drawn 0.45 m up the FoR vertical
    pts.append((origin + bx * c + bz * s, z - bx * s + bz * c))
    return np.array(pts)


def contact_history(scenario, offset, path, title):
    """Figs. 3/4: stick figure at three instants, contact forces, φ and T_stab over time."""
    plt = _plt()
    run = scenario.run(offset)
    tr = run.trace
    t = tr[:, dyn.TR_T]
    t_change = scenario.pattern.touchdown_time(scenario.change_footstep)
    instants = [t_change - 0.3, t_change + 0.05, t_change + 0.6]
    fig, (ax0, ax1, ax2) = plt.subplots(3, 1, figsize=(8, 9), height_ratios=[1.3, 1, 0.8])
    for label, ti, color in zip('abc', instants, ('0.6', '0.3', '0.0')):
        i = min(int(round(ti / scenario.dt)), len(tr) - 1)
        p = world_points(scenario, tr[i])
        for foot in (1, 2):
            ax0.plot([p[0, 0], p[foot, 0]], [p[0, 1], p[foot, 1]], color=color, lw=1.5)
        ax0.plot([p[0, 0], p[3, 0]], [p[0, 1], p[3, 1]], color=color, lw=3)
        ax0.annotate(label, p[3], textcoords='offset points', xytext=(4, 4))
    ax0.axhline(0.0, color='k', lw=0.5)
    ax0.set_aspect('equal')
    ax0.set_ylabel('z [m]')
    ax0.set_title(f'{title}: z_real = {offset * 1000:+.0f} mm from touchdown '
                  f'{scenario.change_footstep}')
    ax1.plot(t, tr[:, dyn.TR_F0], color='tab:blue', label='F foot 0')
    ax1.plot(t, tr[:, dyn.TR_F1], color='tab:red', label='F foot 1')
    ax1.plot(t, tr[:, dyn.TR_F0] + tr[:, dyn.TR_F1], 'k--', lw=1, label='sum')
    ax1.set_ylabel('contact force [N]')
    axp = ax1.twinx()
    axp.plot(t, tr[:, dyn.TR_PHI], color='c', label='φ_FoR')
    axp.set_ylabel('φ_FoR [rad]', color='c')
    for ti in instants:
        ax1.axvline(ti, color='0.7', lw=0.8)
    ax1.legend(loc='upper left', fontsize=8)
    ax2.plot(t, tr[:, dyn.TR_T_STAB], color='tab:purple')
    lim = scenario.config.torque_limit
    ax2.axhline(lim, color='0.5', ls=':')
    ax2.axhline(-lim, color='0.5', ls=':')
    ax2.set_ylabel('T_stab [N m]')
    ax2.set_xlabel('t [s]')
    if run.fell:
        ax1.set_title(f'fell: {run.fall_reason} at t = {run.indicators["fall_time"]:.2f} s')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def angular_momentum_history(scenario, offsets, path):
    """Fig. 5: L0(t) for several z_real; ideal contact in green."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for off in offsets:
        run = scenario.run(off)
        tr = run.trace
        color = 'tab:green' if off == 0 else ('tab:red' if off > 0 else 'tab:blue')
        ax.plot(tr[:, dyn.TR_T], tr[:, dyn.TR_L0], color=color, lw=1.6 if off == 0 else 0.7,
                alpha=1.0 if off == 0 else 0.6)
    ax.set_xlabel('t [s]')
    ax.set_ylabel('L0 [kg m²/s]')
    ax.set_title(f'Angular momentum, s = {scenario.gait.step_length} m '
                 '(green: ideal contact, red: EC, blue: LC)')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def per_step_length(study, names, path, ylabel, title, styles=None):
    """Figs. 6/7/9: indicators over z_real, one line per step length (falls omitted)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 4.8))
    cmap = plt.get_cmap('viridis')
    for k, s in enumerate(study.step_lengths):
        raw = study.raw[s]
        color = cmap(k / max(1, len(study.step_lengths) - 1))
        for j, name in enumerate(names):
            style = (styles or ['-', '--'])[j % 2]
            ax.plot(study.z_real, _mask_falls(raw[name], raw['fell']), style, color=color,
                    label=f'{name}, s = {s:.2f}')
    ax.axvline(0.0, color='k', lw=0.5)
    ax.set_xlabel('z_real [m]')
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def phi_extrema(study, path):
    """Fig. 9 style: φ_max (red) and φ_min (blue) over z_real per step length."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 4.8))
    n = len(study.step_lengths)
    for k, s in enumerate(study.step_lengths):
        raw = study.raw[s]
        alpha = 0.35 + 0.65 * (k + 1) / n
        ax.plot(study.z_real, _mask_falls(raw['phi_max'], raw['fell']), color='tab:red',
                alpha=alpha, label=f'φ_max s = {s:.2f}')
        ax.plot(study.z_real, _mask_falls(raw['phi_min'], raw['fell']), color='tab:blue',
                alpha=alpha, label=f'φ_min s = {s:.2f}')
    ax.axvline(0.0, color='k', lw=0.5)
    ax.set_xlabel('z_real [m]')
    ax.set_ylabel('φ_FoR [rad]')
    ax.set_title('φ_max and φ_min over z_real (falls omitted)')
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def indicator_comparison(study, s, path):
    """Fig. 8: the usable indicators at one step length, each scaled to its largest value."""
    plt = _plt()
    raw, ref = study.raw[s], study.reference[s]
    curves = {
        'φ_max − φ_max(0)': raw['phi_max'] - ref['phi_max'][0],
        'φ_min(0) − φ_min': ref['phi_min'][0] - raw['phi_min'],
        'max|φ|': raw['abs_phi_max'],
        '|φ_con2|': np.abs(raw['phi_con2']),
        'L0_min(0) − L0_min': ref['L0_min'][0] - raw['L0_min'],
        't_sat': raw['t_sat'],
    }
    fig, ax = plt.subplots(figsize=(8, 4.8))
    for name, values in curves.items():
        v = _mask_falls(values, raw['fell'])
        scale = np.nanmax(np.abs(v)) or 1.0
        ax.plot(study.z_real, v / scale, label=name)
    ax.axvline(0.0, color='k', lw=0.5)
    ax.set_xlabel('z_real − z_exp [m]')
    ax.set_ylabel('indicator / its maximum')
    ax.set_title(f'Stability indicators, s = {s} m (each scaled to its maximum; falls omitted)')
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def expected_cost(solutions, path, label):
    """J(ẑ) (eq. 5) for several σ, optimum marked, over the offset ẑ − μ."""
    plt = _plt()
    fig, (ax0, ax1) = plt.subplots(2, 1, figsize=(8, 7))
    curve = solutions[-1].curve
    ax0.plot(curve.z * 1000, curve.k, 'k.-', ms=2)
    ax0.set_xlabel('z̃ = z_real − z_exp [mm]')
    ax0.set_ylabel(f'K ({label})')
    ax0.set_title('Stability cost K(z̃) (falls at the fall penalty)')
    for sol in solutions:
        opt = sol.optimum
        line, = ax1.plot(opt.deltas * 1000, opt.costs, label=f'σ = {sol.sigma * 1000:.0f} mm')
        ax1.plot(sol.offset * 1000, opt.cost, 'o', color=line.get_color())
    ax1.axvline(0.0, color='k', lw=0.5)
    ax1.set_xlabel('ẑ − μ [mm]')
    ax1.set_ylabel('J(ẑ)')
    ax1.set_title('Expected cost; dots: z_exp,opt (right of 0 = overestimate)')
    ax1.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def all_figures(study, solver, out_dir, s_detail=0.35, sigmas=(0.005, 0.01, 0.02)):
    """Write every analysis figure into ``out_dir``; returns the file names."""
    os.makedirs(out_dir, exist_ok=True)
    s_detail = min(study.step_lengths, key=lambda s: abs(s - s_detail))
    scenario = study.scenarios[s_detail]
    files = {
        'fig3_early_contact.png': lambda p: contact_history(scenario, 0.015, p, 'Early contact'),
        'fig4_late_contact.png': lambda p: contact_history(scenario, -0.02, p, 'Late contact'),
        'fig5_angular_momentum.png': lambda p: angular_momentum_history(
            scenario, (-0.03, -0.02, -0.01, 0.0, 0.01, 0.02), p),
        'fig6_L0_min_max.png': lambda p: per_step_length(
            study, ('L0_max', 'L0_min'), p, 'L0 [kg m²/s]', 'L0_max (solid), L0_min (dashed)'),
        'fig7_t_sat.png': lambda p: per_step_length(
            study, ('t_sat',), p, 't_sat [s]', 'Time T_stab is saturated'),
        'fig8_indicators.png': lambda p: indicator_comparison(study, s_detail, p),
        'fig9_phi_extrema.png': lambda p: phi_extrema(study, p),
    }
    walking = dict(step_length=s_detail, step_duration=scenario.gait.step_duration,
                   swing_height=scenario.gait.swing_height,
                   double_support_ratio=scenario.gait.double_support_ratio)
    solutions = [solver.solve(0.0, sigma, walking) for sigma in sigmas]
    files['eq5_expected_cost.png'] = lambda p: expected_cost(solutions, p,
                                                             solver.indicator_label())
    for name, draw in files.items():
        draw(os.path.join(out_dir, name))
    return list(files), solutions
