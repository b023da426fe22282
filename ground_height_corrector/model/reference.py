"""The same three-mass model in plain NumPy/Python, written independently of the kernels.

The kernels use the closed-form 2×2 system in the pattern sums (dynamics.py).
This module instead projects Newton's law of every mass onto the Jacobian of the
passive DOFs, mass by mass (the virtual-work form of the same Lagrange
equations):

    Σ_i J_iᵀ m_i (J_i q̈ + γ_i) + Θ φ̈ e_φ = Σ_i J_iᵀ F_i + T_stab e_φ,

    q = (z, φ),  J_i = ∂(X_i, Z_i)/∂q = [[0, b_i], [1, −a_i]],
    γ_i = (ẍ_i c + z̈_i s + 2 φ̇ b_t,i − a_i φ̇²,  −ẍ_i s + z̈_i c − 2 φ̇ a_t,i − b_i φ̇²),

with F_i the weight plus, for the feet, the contact force. Agreement with the
kernels to round-off therefore checks the algebra of the closed form. It uses
libm sin/cos, NumPy arrays per mass and a Python time loop — what one would
write without numba — and serves as the right-hand side for scipy's
``solve_ivp`` (continuous time, pattern evaluated analytically).

Indicators are recorded with the kernels' own ``record`` run as plain Python,
so both share one definition.
"""

from __future__ import annotations

import numpy as np

from ground_height_corrector.model import dynamics as dyn
from ground_height_corrector.model.pattern import bodies_at


class ReferenceModel:
    """Per-mass NumPy evaluation of the equations of motion."""

    def __init__(self, config):
        r = config.robot
        self.masses = np.array([r.body_mass, r.foot_mass, r.foot_mass])
        self.inertia = r.body_pitch_inertia
        self.prm = dyn.parameter_vector(config)

    def accelerations(self, q, qd, bodies, ground):
        """(z̈, φ̈, F0, F1, T_stab, saturated, L0, penetration(2), height(2)) at one instant.

        ``bodies`` is (3, 6): x, z, ẋ, ż, ẍ, z̈ of body, foot 0, foot 1 in the FoR;
        ``ground`` the real ground height under each foot.
        """
        p = self.prm
        z, ph = q
        zd, phd = qd
        c, s = np.cos(ph), np.sin(ph)
        x, zr, xd, zrd, xdd, zrdd = bodies.T
        a = x * c + zr * s
        b = -x * s + zr * c
        a_t = xd * c + zrd * s
        b_t = -xd * s + zrd * c
        # Jacobians (2 world coordinates × 2 DOFs) and velocity-product accelerations.
        jac = np.zeros((3, 2, 2))
        jac[:, 0, 1] = b
        jac[:, 1, 0] = 1.0
        jac[:, 1, 1] = -a
        gamma = np.stack([xdd * c + zrdd * s + 2 * phd * b_t - a * phd**2,
                          -xdd * s + zrdd * c - 2 * phd * a_t - b * phd**2], axis=-1)
        # Vertical contact force of each foot: unilateral spring-damper.
        height = z + b[1:]
        rate = zd + b_t[1:] - a[1:] * phd
        pen = ground - height
        force = np.where(pen > 0.0, np.maximum(0.0, p[dyn.P_K] * pen - p[dyn.P_D] * rate), 0.0)
        f_sum = force.sum()
        t_raw = -p[dyn.P_KP] * ph - p[dyn.P_KD] * phd
        if p[dyn.P_FORCE_MODE] > 0:
            limit = p[dyn.P_HALF_SOLE] * f_sum
        else:
            limit = p[dyn.P_TLIM] if f_sum > 0.0 else 0.0
        t_stab = float(np.clip(t_raw, -limit, limit))
        saturated = 1.0 if (f_sum > 0.0 and abs(t_raw) > limit) else 0.0
        world_force = np.zeros((3, 2))
        world_force[:, 1] = -self.masses * p[dyn.P_G]
        world_force[1:, 1] += force
        mass_matrix = np.einsum('i,ikj,ikl->jl', self.masses, jac, jac)
        mass_matrix[1, 1] += self.inertia
        rhs = (np.einsum('ikj,ik->j', jac, world_force)
               - np.einsum('i,ikj,ik->j', self.masses, jac, gamma))
        rhs[1] += t_stab
        qdd = np.linalg.solve(mass_matrix, rhs)
        # Angular momentum about the ground point under the FoR origin (co-moving frame).
        vx = a_t + b * phd
        vz = zd + b_t - a * phd
        l0 = float(np.sum(self.masses * ((z + b) * vx - a * vz)) + self.inertia * phd)
        return (qdd[0], qdd[1], force[0], force[1], t_stab, saturated, l0, pen[0], pen[1],
                height[0], height[1])

    # -- fixed-step integration on the sampled pattern (same grid as the kernels) --------
    def simulate(self, pattern, ground, changed, arm, state, offset=0.0, n0=0, n1=None):
        """RK4 over samples n0..n1 like ``dynamics.simulate_trace``; returns (trace, acc)."""
        n1 = pattern.n_steps if n1 is None else n1
        dt = pattern.dt
        bodies = pattern.bodies
        y = np.array(state, dtype=float)
        buf = np.zeros(dyn.B_ROWS * dyn.CHUNK)
        acc = dyn.new_accumulators(1)
        for r in range(dyn.N_ACC):
            buf[(dyn.B_ACC + r) * dyn.CHUNK] = acc[r, 0]
        p = tuple(self.prm)
        trace = np.empty((n1 - n0, dyn.N_TRACE))
        rows = n1 - n0
        for n in range(n0, n1):
            g = ground[n] + changed[n] * offset

            def f(yy, row):
                out = self.accelerations(yy[[0, 2]], yy[[1, 3]], bodies[row], g)
                return np.array([yy[1], out[0], yy[3], out[1]]), out
            k1, out = f(y, 2 * n)
            k2, _ = f(y + 0.5 * dt * k1, 2 * n + 1)
            k3, _ = f(y + 0.5 * dt * k2, 2 * n + 1)
            k4, _ = f(y + dt * k3, 2 * n + 2)
            i = n - n0
            trace[i] = _trace_row(n * dt, y, out, g)
            keep = dyn.record.py_func(buf, 0, n * dt, dt, y[0], y[1], y[2], y[3], out,
                                      bool(arm[n, 0] * changed[n, 0] > 0),
                                      bool(arm[n, 1] * changed[n, 1] > 0), p)
            if not keep:
                rows = i + 1
                break
            y = y + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        for r in range(dyn.N_ACC):
            acc[r, 0] = buf[(dyn.B_ACC + r) * dyn.CHUNK]
        return trace[:rows], acc

    # -- continuous time, for scipy.integrate.solve_ivp ----------------------------------
    def rhs(self, gait, real_heights, change_footstep, offset=0.0, planned=None):
        """f(t, y) for solve_ivp: pattern evaluated analytically, ground by plate."""
        heights = np.zeros(64)
        real_heights = np.asarray(real_heights, dtype=float)
        heights[:real_heights.size] = real_heights

        def f(t, y):
            bodies, plate = bodies_at(gait, t, planned)
            ground = heights[plate + 1] + np.where(plate >= change_footstep, offset, 0.0)
            out = self.accelerations(y[[0, 2]], y[[1, 3]], bodies, ground)
            return np.array([y[1], out[0], y[3], out[1]])
        return f


def _trace_row(t, y, out, ground):
    row = np.empty(dyn.N_TRACE)
    row[dyn.TR_T] = t
    row[dyn.TR_Z], row[dyn.TR_ZD], row[dyn.TR_PHI], row[dyn.TR_PHID] = y
    row[dyn.TR_F0], row[dyn.TR_F1], row[dyn.TR_T_STAB], row[dyn.TR_SAT] = out[2], out[3], out[4], \
        out[5]
    row[dyn.TR_L0] = out[6]
    row[dyn.TR_FOOT0_Z], row[dyn.TR_FOOT1_Z] = out[9], out[10]
    row[dyn.TR_GROUND0], row[dyn.TR_GROUND1] = ground
    return row
