"""The lane batch in plain NumPy: lanes as an array axis, the time loop in Python.

What one would write without numba, kept only as the benchmark's point of
comparison (``ground_height_corrector.bench``, item 3). It integrates the same
model (the closed-form 2×2 system of ``dynamics.py``) with the same fixed-step
RK4 on the same pattern samples and ground schedule, and records the same
indicators with the same rules as ``dynamics.record``, every per-lane branch
written as ``np.where``. Differences to the kernel: libm ``sin``/``cos`` instead
of the kernel's Taylor polynomials (both exact to round-off for |φ| <= 1 rad)
and NumPy's evaluation order, so indicators agree to round-off, not bit for bit.
As in the kernel, a lane that fell keeps its state, and the loop stops once
every lane fell.
"""

from __future__ import annotations

import numpy as np

from ground_height_corrector.model import dynamics as dyn
from ground_height_corrector.model import indicators as ind
from ground_height_corrector.model import pattern as pt


def _contact(z, zd, phd, s, c, fx, fz, fvx, fvz, ground, prm):
    a = fx * c + fz * s
    height = z - fx * s + fz * c
    rate = zd - fvx * s + fvz * c - a * phd
    pen = ground - height
    force = prm[dyn.P_K] * pen - prm[dyn.P_D] * rate
    force = np.where((pen > 0.0) & (force > 0.0), force, 0.0)
    return force, a, pen


def evaluate(z, zd, ph, phd, r, g0, g1, prm):
    """Accelerations and contact quantities of every lane at pattern row ``r``.

    Returns (z̈, φ̈, F0, F1, T_stab, saturated, L0, pen0, pen1), arrays over lanes.
    """
    s, c = np.sin(ph), np.cos(ph)
    a_sum = c * r[pt.SX] + s * r[pt.SZ]
    b_sum = -s * r[pt.SX] + c * r[pt.SZ]
    at_sum = c * r[pt.SVX] + s * r[pt.SVZ]
    f0, a0, pen0 = _contact(z, zd, phd, s, c, r[pt.F0X], r[pt.F0Z], r[pt.F0VX], r[pt.F0VZ],
                            g0, prm)
    f1, a1, pen1 = _contact(z, zd, phd, s, c, r[pt.F1X], r[pt.F1Z], r[pt.F1VX], r[pt.F1VZ],
                            g1, prm)
    f_sum = f0 + f1
    t_raw = -prm[dyn.P_KP] * ph - prm[dyn.P_KD] * phd
    if prm[dyn.P_FORCE_MODE] > 0.0:
        limit = prm[dyn.P_HALF_SOLE] * f_sum
    else:
        limit = np.where(f_sum > 0.0, prm[dyn.P_TLIM], 0.0)
    t_stab = np.minimum(np.maximum(t_raw, -limit), limit)
    saturated = np.where((f_sum > 0.0) & (np.abs(t_raw) > limit), 1.0, 0.0)
    mass, grav, inertia = prm[dyn.P_MASS], prm[dyn.P_G], r[pt.INERTIA]
    rz = (-mass * grav + f_sum - (-s * r[pt.SAX] + c * r[pt.SAZ])
          + 2.0 * phd * at_sum + b_sum * phd * phd)
    rp = grav * a_sum - f0 * a0 - f1 * a1 + t_stab - r[pt.SH] - 2.0 * phd * r[pt.SXV]
    inv_det = 1.0 / (mass * inertia - a_sum * a_sum)
    zdd = (inertia * rz + a_sum * rp) * inv_det
    phdd = (a_sum * rz + mass * rp) * inv_det
    l0 = z * (at_sum + phd * b_sum) + r[pt.SL] + phd * inertia - zd * a_sum
    return zdd, phdd, f0, f1, t_stab, saturated, l0, pen0, pen1


def _record(acc, t, dt, z, zd, ph, phd, k1, arm0, arm1, prm):
    """``dynamics.record`` for all lanes at once; returns the lanes that go on."""
    active = acc[dyn.A_FELL] == 0.0
    f0, f1, t_stab, sat, l0, pen0, pen1 = k1[2], k1[3], k1[4], k1[5], k1[6], k1[7], k1[8]
    finite = np.isfinite(z) & np.isfinite(zd) & np.isfinite(ph) & np.isfinite(phd)
    diverged = ~finite | (np.abs(z) > prm[dyn.P_ZMAX]) | (np.abs(phd) > prm[dyn.P_PHDMAX])
    stub = (arm0 & (pen0 > 0.0)) | (arm1 & (pen1 > 0.0))
    tilt = np.abs(ph) > prm[dyn.P_PHI_LIM]
    t_raw = -prm[dyn.P_KP] * ph - prm[dyn.P_KD] * phd
    unmet = np.where(sat > 0.0, np.abs(t_raw) - np.abs(t_stab), 0.0)
    rolled = acc[dyn.A_UNMET] > prm[dyn.P_ROLL_OVER]
    reason = np.where(diverged, dyn.FALL_DIVERGED,
                      np.where(stub, dyn.FALL_TOE_STUB,
                               np.where(rolled, dyn.FALL_ROLL_OVER,
                                        np.where(tilt, dyn.FALL_TILT, dyn.FALL_NONE))))
    falls = active & (reason != dyn.FALL_NONE)
    keep = active & (reason == dyn.FALL_NONE)
    acc[dyn.A_FELL] = np.where(falls, 1.0, acc[dyn.A_FELL])
    acc[dyn.A_REASON] = np.where(falls, reason, acc[dyn.A_REASON])
    acc[dyn.A_FALL_TIME] = np.where(falls, t, acc[dyn.A_FALL_TIME])
    for row, value, upper in ((dyn.A_PHI_MAX, ph, True), (dyn.A_PHI_MIN, ph, False),
                              (dyn.A_L0_MAX, l0, True), (dyn.A_L0_MIN, l0, False),
                              (dyn.A_T_MAX, t_stab, True), (dyn.A_T_MIN, t_stab, False)):
        better = value > acc[row] if upper else value < acc[row]
        acc[row] = np.where(keep & better, value, acc[row])
    acc[dyn.A_TSAT] += np.where(keep, sat * dt, 0.0)
    acc[dyn.A_UNMET] += np.where(keep, unmet * dt, 0.0)
    f_sum = f0 + f1
    margin = prm[dyn.P_HALF_SOLE] - np.abs(t_stab) / np.where(f_sum > 1e-300, f_sum, 1e-300)
    lower = keep & (f_sum > 0.0) & (margin < acc[dyn.A_COP_MIN])
    acc[dyn.A_COP_MIN] = np.where(lower, margin, acc[dyn.A_COP_MIN])
    armed0 = (acc[dyn.A_ARMED0] > 0.0) | arm0
    armed1 = (acc[dyn.A_ARMED1] > 0.0) | arm1
    fire0 = keep & armed0 & (f0 > 0.0)
    fire1 = keep & armed1 & (f1 > 0.0)
    fired = fire0.astype(float) + fire1.astype(float)
    events = acc[dyn.A_EVENTS]
    first = (events == 0.0) & (fired >= 1.0)
    second = ((events == 1.0) & (fired >= 1.0)) | ((events == 0.0) & (fired >= 2.0))
    acc[dyn.A_CON1] = np.where(first, ph, acc[dyn.A_CON1])
    acc[dyn.A_CON2] = np.where(second, ph, acc[dyn.A_CON2])
    acc[dyn.A_EVENTS] = events + fired
    acc[dyn.A_ARMED0] = np.where(keep, (armed0 & ~fire0).astype(float), acc[dyn.A_ARMED0])
    acc[dyn.A_ARMED1] = np.where(keep, (armed1 & ~fire1).astype(float), acc[dyn.A_ARMED1])
    return keep


def simulate_lanes(table, ground, changed, arm, n0, n1, dt, prm, state, acc, offsets):
    """Integrate every lane from n0 to n1 in place, like ``dynamics.simulate_lanes_serial``."""
    offsets = np.asarray(offsets, dtype=float)
    z, zd, ph, phd = (state[i].copy() for i in range(4))
    h = 0.5 * dt
    for n in range(n0, n1):
        r0, r1, r2 = table[2 * n], table[2 * n + 1], table[2 * n + 2]
        g0 = ground[n, 0] + changed[n, 0] * offsets
        g1 = ground[n, 1] + changed[n, 1] * offsets
        k1 = evaluate(z, zd, ph, phd, r0, g0, g1, prm)
        zd2 = zd + h * k1[0]
        phd2 = phd + h * k1[1]
        k2 = evaluate(z + h * zd, zd2, ph + h * phd, phd2, r1, g0, g1, prm)
        zd3 = zd + h * k2[0]
        phd3 = phd + h * k2[1]
        k3 = evaluate(z + h * zd2, zd3, ph + h * phd2, phd3, r1, g0, g1, prm)
        zd4 = zd + dt * k3[0]
        phd4 = phd + dt * k3[1]
        k4 = evaluate(z + dt * zd3, zd4, ph + dt * phd3, phd4, r2, g0, g1, prm)
        keep = _record(acc, n * dt, dt, z, zd, ph, phd, k1,
                       bool(arm[n, 0] * changed[n, 0] > 0.0),
                       bool(arm[n, 1] * changed[n, 1] > 0.0), prm)
        z = np.where(keep, z + dt / 6.0 * (zd + 2.0 * zd2 + 2.0 * zd3 + zd4), z)
        ph = np.where(keep, ph + dt / 6.0 * (phd + 2.0 * phd2 + 2.0 * phd3 + phd4), ph)
        zd = np.where(keep, zd + dt / 6.0 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]), zd)
        phd = np.where(keep, phd + dt / 6.0 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]), phd)
        if not keep.any():
            break
    state[0], state[1], state[2], state[3] = z, zd, ph, phd


def batch(scenario, offsets) -> dict[str, np.ndarray]:
    """Raw indicators over ``offsets`` from the shared flat prefix, like ``Scenario.batch``."""
    offsets = np.asarray(offsets, dtype=float)
    state = np.repeat(scenario.prefix_state[:, None], offsets.size, axis=1)
    acc = np.repeat(scenario.prefix_acc[:, None], offsets.size, axis=1)
    simulate_lanes(scenario.pattern.table, scenario.ground, scenario.changed, scenario.arm,
                   scenario.split, scenario.n_steps, scenario.dt, scenario.prm, state, acc,
                   offsets)
    return ind.raw_indicators(acc)
