"""The calibration figure: model curves against the reference, and their residuals."""

from __future__ import annotations

import numpy as np

from ground_height_corrector.calibrate.model import SIGMAS
from ground_height_corrector.calibrate.reference import Reference


def plot(path, reference: Reference, before_curves, after_curves, result, after) -> None:
    """Curves against the reference, the residuals, fitted values and eq.-5 offsets."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    n = len(reference.branches)
    fig, axes = plt.subplots(2, n, figsize=(max(7.5, 4.6 * n), 6.6), dpi=130, squeeze=False,
                             gridspec_kw={'height_ratios': [3, 1.4]})
    for col, (s, b) in enumerate(reference.branches.items()):
        ax, axr = axes[0, col], axes[1, col]
        lo, hi = b.z[0] - 0.005, b.z[-1] + 0.005
        for curves, style, label in ((before_curves, '--', 'uncalibrated'),
                                     (after_curves, '-', 'calibrated')):
            m = curves[s]
            sel = (m.z_fine >= lo) & (m.z_fine <= hi)
            stand = m.fine['fell'][sel] == 0
            for name, colour in (('phi_max', 'tab:red'), ('phi_min', 'tab:blue')):
                ax.plot(m.z_fine[sel] * 1000, np.where(stand, m.fine[name][sel], np.nan), style,
                        color=colour, lw=1.3, label=f'{name} {label}')
        ok = ~b.fell
        ax.plot(b.z[ok] * 1000, b.phi_max[ok], 'o', color='tab:red', ms=4, label='reference')
        ax.plot(b.z[ok] * 1000, b.phi_min[ok], 'o', color='tab:blue', ms=4)
        ax.plot(b.z[b.fell] * 1000, np.zeros(b.fell.sum()), 'x', color='k', ms=6,
                label='reference fell')
        for name in ('lc', 'ec'):
            if b.cliffs()[name] is not None:
                ax.axvline(b.cliffs()[name] * 1000, color='k', lw=0.6, ls=':')
        offs = after[s]['offsets']
        ax.set_title(f's = {s:g} m; z_exp,opt − μ [mm] ref / cal:\n' + ', '.join(
            f'σ {sig * 1000:g}: {offs[sig]["multibody"] * 1000:+.2f} / '
            f'{offs[sig]["reduced"] * 1000:+.2f}' for sig in SIGMAS), fontsize=8)
        ax.set_ylabel('φ [rad]')
        ax.grid(True, lw=0.3)
        if col == 0:
            ax.legend(fontsize=6, loc='lower left')
        for curves, marker, label in ((before_curves, 's', 'uncalibrated'),
                                      (after_curves, 'o', 'calibrated')):
            m = curves[s]
            both = ok & (m.at_ref['fell'] == 0)
            for name, colour in (('phi_max', 'tab:red'), ('phi_min', 'tab:blue')):
                axr.plot(b.z[both] * 1000,
                         (m.at_ref[name][both] - getattr(b, name)[both]) * 1000, marker,
                         color=colour, ms=3.5, mfc='none' if label == 'uncalibrated' else colour,
                         label=f'{name} {label}')
        axr.axhline(0.0, color='0.5', lw=0.5)
        axr.set_xlabel('z_real [mm]  (EC > 0, LC < 0)')
        axr.set_ylabel('model − ref [mrad]')
        axr.grid(True, lw=0.3)
        if col == 0:
            axr.legend(fontsize=6, ncol=2)
    fig.suptitle('Calibrated three-mass model vs reference\n' + ', '.join(
        f'{k} = {result.values[k]:.4g}' for k in result.terms), fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
