"""Ideal walking pattern in the robot's frame of reference (FoR).

The three-mass model follows prescribed ("ideal") trajectories r_b, r_f0, r_f1
expressed in the FoR; the FoR itself moves relative to the world through the two
passive DOFs of ``dynamics.py``. This module produces those trajectories with
velocities and accelerations, sampled at half the integrator step (RK4 needs the
pattern at t, t + dt/2 and t + dt).

Timeline (step k occupies [kT, (k+1)T)):
    single support  [kT, kT + T_ss):  stance on foothold k, the other foot swings
                                      from foothold k-1 to foothold k+1;
    double support  [kT + T_ss, (k+1)T): ZMP moves linearly from foothold k to k+1.
Foothold j lies at world x = j s and belongs to foot (j mod 2). Touchdown number
j (j >= 1) lands on foothold j at t = (j-1)T + T_ss.

FoR horizontal origin: it moves with the mean walking speed v = s/T, offset so
that it sits under the mean ZMP (the stance foot at mid single support). A
constant-velocity frame is inertial, so the offset and the speed add no inertial
terms; a pivot at ground level keeps the horizontal motion of feet on the ground
second order in φ, i.e. the feet do not slide when the robot pitches.

Body horizontal motion: the periodic solution of the LIPM
    ẍ_b = ω² (x_b − p(t)),  ω² = g / body_height,
with the ZMP p at the stance foot in single support and moving linearly between
the feet in double support. On each linear piece of p, y = x_b − p solves
ÿ = ω² y, so y = A e^{ωτ} + B e^{−ωτ}; continuity of x_b, ẋ_b at both phase
boundaries plus periodicity give four linear equations for (A1, B1, A2, B2). The
gait is therefore periodic from t = 0; there is no start-up transient.

Swing foot: x by the quintic Q(q) = 10q³ − 15q⁴ + 6q⁵ between footholds, z by
z_start + Δz Q(q) + (h + |Δz|/2) 64 q³(1−q)³, Δz = z_end − z_start (apex h on
flat ground, h above the higher foothold at q = 1/2 when stepping up or down);
both have zero velocity and acceleration at lift-off and touchdown.
Body height: body_height above the stance foothold, blended with Q over one
step when the planned foothold height changes.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Callable

import numpy as np
from numba import njit

from ground_height_corrector.model.params import GRAVITY

# Columns of the pattern table (one row per half step). The kernel needs only
# these mass-weighted sums of the relative trajectories (see dynamics.py) and the
# kinematics of the two feet.
SX, SZ, SVX, SVZ, SAX, SAZ, INERTIA, SXV, SH, SL = range(10)
F0X, F0Z, F0VX, F0VZ, F1X, F1Z, F1VX, F1VZ = range(10, 18)
N_COLUMNS = 18


@dataclasses.dataclass(frozen=True)
class Gait:
    """Walking parameters of one pattern (fixed step timing, as in the paper)."""

    step_length: float
    step_duration: float
    swing_height: float
    double_support_ratio: float
    body_height: float

    @property
    def t_ss(self) -> float:
        """Single-support duration [s]."""
        return self.step_duration * (1.0 - self.double_support_ratio)

    @property
    def t_ds(self) -> float:
        """Double-support duration [s]."""
        return self.step_duration * self.double_support_ratio

    @property
    def speed(self) -> float:
        """Mean walking speed s/T [m/s]."""
        return self.step_length / self.step_duration

    def with_swing(self, swing_height: float | None) -> 'Gait':
        """Return the gait with one step's swing apex ``swing_height`` [m]; None, NaN: itself.

        The plants walk a recommended apex step by step with it (model and multibody).
        """
        if swing_height is None or not np.isfinite(swing_height):
            return self
        if not 0.0 < swing_height <= 0.5:
            raise ValueError('swing height must be in (0, 0.5] m')
        return dataclasses.replace(self, swing_height=float(swing_height))

    @classmethod
    def from_config(cls, config) -> 'Gait':
        """Gait of a Config's walking and robot groups."""
        w = config.walking
        return cls(w.step_length, w.step_duration, w.swing_height, w.double_support_ratio,
                   config.robot.body_height)


def swing_rows(gait: Gait, dt: float, foothold: int, n_rows: int) -> tuple[int, int]:
    """Half-sample rows [first, stop) of the swing onto ``foothold``, rounded outwards.

    The swing lifts off at (foothold − 1) T and touches down t_ss later; only these
    rows of a pattern table (``n_rows`` rows at dt / 2) depend on that swing's apex,
    the body and the stance foot do not (``_vertical``).
    """
    start = (foothold - 1) * gait.step_duration
    half_dt = 0.5 * dt
    first = int(np.floor(start / half_dt))
    stop = int(np.ceil((start + gait.t_ss) / half_dt)) + 1
    return first, min(stop, n_rows)


def quintic(q):
    """Q(q) = 10q³ − 15q⁴ + 6q⁵ and its first two derivatives."""
    return (q**3 * (10.0 - 15.0 * q + 6.0 * q * q),
            30.0 * q * q * (1.0 - q) ** 2,
            60.0 * q * (1.0 - q) * (1.0 - 2.0 * q))


def bump(q):
    """B(q) = 64 q³(1−q)³ (B(1/2) = 1) and its first two derivatives."""
    return (64.0 * q**3 * (1.0 - q) ** 3,
            192.0 * q * q * (1.0 - q) ** 2 * (1.0 - 2.0 * q),
            384.0 * q * (1.0 - q) * (1.0 - 5.0 * q + 5.0 * q * q))


def lipm_coefficients(gait: Gait, gravity: float = GRAVITY) -> np.ndarray:
    """(A1, B1, A2, B2) of the periodic LIPM solution y = x_b − p per phase."""
    w = np.sqrt(gravity / gait.body_height)
    v = gait.speed
    p_dot_ss, p_dot_ds = -v, v * gait.t_ss / gait.t_ds
    e1, e2 = np.exp(w * gait.t_ss), np.exp(w * gait.t_ds)
    # Unknowns (A1, B1, A2, B2); rows: x and ẋ continuous at SS->DS and DS->next SS.
    lhs = np.array([
        [e1, 1.0 / e1, -1.0, -1.0],
        [w * e1, -w / e1, -w, w],
        [-1.0, -1.0, e2, 1.0 / e2],
        [-w, w, w * e2, -w / e2],
    ])
    rhs = np.array([0.0, p_dot_ds - p_dot_ss, 0.0, p_dot_ss - p_dot_ds])
    return np.linalg.solve(lhs, rhs)


def body_x(gait: Gait, t: np.ndarray, gravity: float = GRAVITY):
    """Body x, ẋ, ẍ relative to the FoR origin (periodic with period T)."""
    w = np.sqrt(gravity / gait.body_height)
    v = gait.speed
    a1, b1, a2, b2 = lipm_coefficients(gait, gravity)
    tau = np.mod(t, gait.step_duration)
    in_ss = tau < gait.t_ss
    # ZMP relative to the FoR origin: +vT_ss/2 -> -vT_ss/2 in SS, back in DS.
    half = 0.5 * v * gait.t_ss
    sigma = tau - gait.t_ss
    p = np.where(in_ss, half - v * tau, -half + v * gait.t_ss / gait.t_ds * sigma)
    p_dot = np.where(in_ss, -v, v * gait.t_ss / gait.t_ds)
    r = np.where(in_ss, tau, sigma)
    a = np.where(in_ss, a1, a2)
    b = np.where(in_ss, b1, b2)
    ep, em = np.exp(w * r), np.exp(-w * r)
    y = a * ep + b * em
    return p + y, p_dot + w * (a * ep - b * em), w * w * y


@dataclasses.dataclass(frozen=True)
class Pattern:
    """Sampled ideal trajectories for one run, plus the per-foot ground schedule.

    table:    (2 n_steps + 1, N_COLUMNS) at t = i dt / 2, columns as above.
    plate:    (n_steps + 1, 2) foothold index under each foot at t = n dt (the plate
              switches at mid-swing, where the foot passes over the edge at its apex).
    bodies:   (2 n_steps + 1, 3, 6) x, z, ẋ, ż, ẍ, z̈ of body, foot 0, foot 1 (for plots,
              the reference implementation and the multibody validation; made on
              first use, the kernels need only the table).
    """

    gait: Gait
    dt: float
    table: np.ndarray
    plate: np.ndarray
    planned: np.ndarray          # planned height per foothold, index j + 1 (j >= -1)
    make_bodies: Callable[[], np.ndarray] = dataclasses.field(repr=False, compare=False)

    @functools.cached_property
    def bodies(self) -> np.ndarray:
        """Relative trajectories of the three masses (see the class docstring)."""
        return self.make_bodies()

    @property
    def n_steps(self) -> int:
        """Number of integrator steps covered."""
        return self.plate.shape[0] - 1

    def touchdown_time(self, foothold: int) -> float:
        """Planned touchdown time on ``foothold`` (j >= 1) [s]."""
        return (foothold - 1) * self.gait.step_duration + self.gait.t_ss

    def switch_time(self, foothold: int) -> float:
        """Time the ground under the foot swinging to ``foothold`` becomes that plate [s]."""
        return (foothold - 1) * self.gait.step_duration + 0.5 * self.gait.t_ss

    def switch_sample(self, foothold: int) -> int:
        """First integrator sample n at which the foot's plate is ``foothold``."""
        foot = foothold % 2
        hits = np.nonzero(self.plate[:, foot] == foothold)[0]
        if hits.size == 0:
            raise ValueError(f'foothold {foothold} is not reached within the pattern')
        return int(hits[0])


@dataclasses.dataclass(frozen=True)
class _Timing:
    """What the trajectories at times t owe to the clock alone, not to the footholds' heights.

    The horizontal motion and the swing/blend profiles do not depend on the planned heights;
    the heights enter only the vertical motion, through ``_vertical``. A look-ahead that
    tries several plans over the same times keeps one ``_Timing`` (``PlanSampler``).
    Every field has the times along its last axis (feet: (2, len(t)), row f = foot f).
    """

    body_x: tuple            # body x, ẋ, ẍ
    body_k: np.ndarray       # step k holding t (the body blends from foothold k to k + 1)
    body_q: tuple            # Q, Q', Q'' of the blend
    foot_j: np.ndarray       # latest foothold j of each foot whose swing has started
    swinging: np.ndarray
    foot_q: tuple            # Q, Q', Q'' of the swing (x and Δz)
    foot_b: tuple            # B, B', B'' of the swing (apex bump)
    foot_x: tuple            # foot x, ẋ, ẍ relative to the FoR
    plate: np.ndarray        # (2, len(t)) foothold index under each foot

    def since(self, start: int) -> '_Timing':
        """Return the same for the times from index ``start`` on (elementwise: bit for bit)."""
        def cut(v):
            return tuple(a[..., start:] for a in v) if isinstance(v, tuple) else v[..., start:]
        return _Timing(**{f.name: cut(getattr(self, f.name)) for f in dataclasses.fields(self)})


def _timing(gait: Gait, t: np.ndarray, gravity: float) -> _Timing:
    """Return the height-free part of the trajectories at the times ``t`` (1-D)."""
    T, tss = gait.step_duration, gait.t_ss
    s, v = gait.step_length, gait.speed
    k = np.floor(t / T + 1e-12).astype(np.int64)
    body_q = quintic(np.clip(t / T - k, 0.0, 1.0))
    # Both feet in one vectorised evaluation (row f of the (2, len(t)) arrays is foot f).
    tf = np.broadcast_to(t, (2, t.size))
    foot = np.arange(2)[:, None]
    # Latest foothold j of this foot whose swing has started: (j-1)T <= t, j = foot mod 2.
    j = np.floor(tf / T + 1.0 + 1e-12).astype(np.int64)
    j -= (j - foot) % 2
    start = (j - 1) * T
    swinging = (tf - start) < tss
    q = np.clip((tf - start) / tss, 0.0, 1.0)
    qx, qx1, qx2 = quintic(q)
    origin = v * tf - 0.5 * v * tss
    x_abs = np.where(swinging, (j - 2) * s + 2.0 * s * qx, j * s)
    xd_abs = np.where(swinging, 2.0 * s * qx1 / tss, 0.0)
    xdd = np.where(swinging, 2.0 * s * qx2 / tss**2, 0.0)
    plate = np.where(swinging & (q < 0.5), j - 2, j)
    return _Timing(body_x(gait, t, gravity), k, body_q, j, swinging, (qx, qx1, qx2), bump(q),
                   (x_abs - origin, xd_abs - v, xdd), plate)


def _vertical(gait: Gait, timing: _Timing, planned: np.ndarray):
    """(body z, ż, z̈), (feet z, ż, z̈) of the planned heights ``planned[j + 1]``."""
    T, tss = gait.step_duration, gait.t_ss
    # Body height over the stance foothold, blended over a step when it changes.
    q, q1, q2 = timing.body_q
    z0, z1 = planned[timing.body_k + 1], planned[timing.body_k + 2]
    body = (gait.body_height + z0 + (z1 - z0) * q, (z1 - z0) * q1 / T, (z1 - z0) * q2 / T**2)
    j, swinging = timing.foot_j, timing.swinging
    qx, qx1, qx2 = timing.foot_q
    bz, bz1, bz2 = timing.foot_b
    z_from, z_to = planned[np.maximum(j - 1, 0)], planned[j + 1]
    dz = z_to - z_from
    # Bump height h + |Δz|/2: at mid swing (over the plate edge) the foot is h above
    # the higher of the two footholds; on flat ground this is the plain h bump.
    h = gait.swing_height + 0.5 * np.abs(dz)
    z = np.where(swinging, z_from + dz * qx + h * bz, z_to)
    zd = np.where(swinging, (dz * qx1 + h * bz1) / tss, 0.0)
    zdd = np.where(swinging, (dz * qx2 + h * bz2) / tss**2, 0.0)
    return body, (z, zd, zdd)


def _assemble(gait: Gait, timing: _Timing, planned: np.ndarray):
    """Bodies (len(t), 3, 6) and plates (len(t), 2) of one plan over ``timing``'s times."""
    n = timing.body_k.size
    bodies = np.empty((n, 3, 6))
    (bx, bxd, bxdd), (fx, fxd, fxdd) = timing.body_x, timing.foot_x
    (bz, bzd, bzdd), (fz, fzd, fzdd) = _vertical(gait, timing, planned)
    # Column by column: the same values as stacking, without its strided temporaries.
    for col, v in enumerate((bx, bz, bxd, bzd, bxdd, bzdd)):
        bodies[:, 0, col] = v
    for col, v in enumerate((fx, fz, fxd, fzd, fxdd, fzdd)):
        bodies[:, 1:, col] = v.T
    return bodies, timing.plate.T


class PlanSampler:
    """Pattern tables of many plans over the same half-sample rows, sharing the timing.

    ``table(heights, start)`` equals ``pattern_table`` of ``_samples(gait, dt,
    arange(start, n_half), heights)`` (the naive reference; to rounding, tested): the
    clock-dependent part (LIPM body, swing profiles) is computed once, and one fused
    kernel (``plan_rows``) evaluates the vertical motion and the mass-weighted sums
    row by row, without the temporaries of the array version.
    """

    def __init__(self, gait: Gait, dt: float, n_half: int, masses: np.ndarray,
                 inertia: float, gravity: float = GRAVITY, first: int = 0):
        # Row i of this sampler is half-sample row first + i of the gait (t = (first + i) dt/2).
        self.gait, self.inertia = gait, float(inertia)
        self.masses = np.ascontiguousarray(masses, dtype=np.float64)
        timing = _timing(gait, (first + np.arange(n_half)) * (0.5 * dt), gravity)
        self.plate = timing.plate.T
        self._body = np.ascontiguousarray(np.stack([*timing.body_x, *timing.body_q], axis=1))
        self._body_k = np.ascontiguousarray(timing.body_k)
        self._feet = np.ascontiguousarray(
            np.stack([*timing.foot_q, *timing.foot_b, *timing.foot_x], axis=-1))
        self._foot_j = np.ascontiguousarray(timing.foot_j)
        self._swinging = np.ascontiguousarray(timing.swinging)
        # Highest height index a row reads: body k + 1 (next foothold), foot j + 1.
        self._need = max(int(self._body_k.max()) + 2, int(self._foot_j.max()) + 1)
        g = gait
        self._gait = np.array([self.masses[0], self.masses[1], self.masses[2], self.inertia,
                               g.swing_height, g.body_height, g.step_duration,
                               g.step_duration**2, g.t_ss, g.t_ss**2])

    @property
    def n_half(self) -> int:
        """Number of half-sample rows covered."""
        return self._body_k.size

    def table(self, heights: np.ndarray, start: int = 0) -> np.ndarray:
        """Pattern table rows ``start`` … n_half − 1 of the plan ``heights[j + 1]``."""
        out = np.empty((self.n_half, N_COLUMNS))
        self.fill(out, heights, start)
        return out[start:]

    def fill(self, out: np.ndarray, heights: np.ndarray, start: int = 0,
             stop: int | None = None, swing_height: float | None = None) -> None:
        """Write rows ``start`` … stop − 1 (default: to the end) of the plan's table to ``out``.

        ``out`` has n_half rows; the rows outside start … stop − 1 are left as they are.
        ``swing_height``: the apex of every swing in these rows instead of the gait's
        (the swing's timing does not depend on it, only its vertical profile's scale).
        """
        heights = np.ascontiguousarray(heights, dtype=np.float64)
        stop = self.n_half if stop is None else int(stop)
        self.check(start, stop, heights.shape[-1])
        if (out.shape != (self.n_half, N_COLUMNS) or out.dtype != np.float64
                or not out.flags.c_contiguous):   # another layout: a new compile, in the worker
            raise ValueError(f'out must be C-contiguous float64 of shape '
                             f'({self.n_half}, {N_COLUMNS})')
        body, body_k, feet, foot_j, swinging, gait = self.kernel_arrays()
        if swing_height is not None:
            gait = gait.copy()
            gait[GAIT_SWING_HEIGHT] = float(swing_height)
        plan_rows(out, start, stop, body, body_k, feet, foot_j, swinging, heights, gait)

    def check(self, start: int, stop: int, n_heights: int) -> None:
        """Refuse rows ``start`` … stop − 1 it does not cover, or too few plan heights."""
        if not 0 <= start < stop <= self.n_half or n_heights <= self._need:
            raise ValueError(f'start {start}, stop {stop} outside [0, {self.n_half}] or fewer '
                             f'than {self._need + 1} heights')

    def kernel_arrays(self) -> tuple:
        """``plan_rows``' arguments after ``stop`` except the heights (for fused kernels)."""
        return self._body, self._body_k, self._feet, self._foot_j, self._swinging, self._gait


# Index of the swing apex h in plan_rows' ``gait`` vector (its layout: see plan_rows).
GAIT_SWING_HEIGHT = 4


@njit(nogil=True, cache=True, error_model='numpy')
def plan_rows(out, start, stop, body, body_k, feet, foot_j, swinging, heights, gait):
    """Fill rows ``start``…``stop`` − 1 of ``out``: ``_vertical`` and ``pattern_table`` fused.

    The same formulas as the array versions, per row: body z blended with Q between
    footholds k and k + 1; a swinging foot at z_from + Δz Q + (h + |Δz|/2) B. ``gait``:
    masses (body, foot, foot), pitch inertia, h, body height, T, T², t_ss, t_ss².
    """
    m0, m1, m2, inertia = gait[0], gait[1], gait[2], gait[3]
    swing_height, body_height = gait[4], gait[5]
    T, T2, tss, tss2 = gait[6], gait[7], gait[8], gait[9]
    masses = gait[:3]
    x = np.empty(3)
    z = np.empty(3)
    xd = np.empty(3)
    zd = np.empty(3)
    xdd = np.empty(3)
    zdd = np.empty(3)
    for i in range(start, stop):
        k = body_k[i]
        z0 = heights[k + 1]
        d = heights[k + 2] - z0
        x[0], xd[0], xdd[0] = body[i, 0], body[i, 1], body[i, 2]
        z[0] = body_height + z0 + d * body[i, 3]
        zd[0] = d * body[i, 4] / T
        zdd[0] = d * body[i, 5] / T2
        for f in range(2):
            j = foot_j[f, i]
            row = feet[f, i]
            x[1 + f], xd[1 + f], xdd[1 + f] = row[6], row[7], row[8]
            z_from = heights[max(j - 1, 0)]
            z_to = heights[j + 1]
            if swinging[f, i]:
                dz = z_to - z_from
                h = swing_height + 0.5 * abs(dz)
                z[1 + f] = z_from + dz * row[0] + h * row[3]
                zd[1 + f] = (dz * row[1] + h * row[4]) / tss
                zdd[1 + f] = (dz * row[2] + h * row[5]) / tss2
            else:
                z[1 + f], zd[1 + f], zdd[1 + f] = z_to, 0.0, 0.0
        r = i
        out[r, SX] = m0 * x[0] + m1 * x[1] + m2 * x[2]
        out[r, SZ] = m0 * z[0] + m1 * z[1] + m2 * z[2]
        out[r, SVX] = m0 * xd[0] + m1 * xd[1] + m2 * xd[2]
        out[r, SVZ] = m0 * zd[0] + m1 * zd[1] + m2 * zd[2]
        out[r, SAX] = m0 * xdd[0] + m1 * xdd[1] + m2 * xdd[2]
        out[r, SAZ] = m0 * zdd[0] + m1 * zdd[1] + m2 * zdd[2]
        s_in = 0.0
        s_xv = 0.0
        s_h = 0.0
        s_l = 0.0
        for b in range(3):
            m = masses[b]
            s_in += m * (x[b] * x[b] + z[b] * z[b])
            s_xv += m * (x[b] * xd[b] + z[b] * zd[b])
            s_h += m * (z[b] * xdd[b] - x[b] * zdd[b])
            s_l += m * (z[b] * xd[b] - x[b] * zd[b])
        out[r, INERTIA] = s_in + inertia
        out[r, SXV] = s_xv
        out[r, SH] = s_h
        out[r, SL] = s_l
        for f in range(2):
            col = F0X if f == 0 else F1X
            out[r, col] = x[1 + f]
            out[r, col + 1] = z[1 + f]
            out[r, col + 2] = xd[1 + f]
            out[r, col + 3] = zd[1 + f]


def bodies_at(gait: Gait, t, planned: np.ndarray | None = None, gravity: float = GRAVITY):
    """Trajectories of the three masses at arbitrary times ``t`` (any shape).

    Returns (bodies, plate): bodies[..., mass, 6] with mass 0 = body, 1/2 = feet and
    columns x, z, ẋ, ż, ẍ, z̈; plate[..., foot] the foothold under each foot. Used
    where the sampled table is not enough (continuous-time reference integration).
    """
    t = np.asarray(t, dtype=float)
    n_footholds = int(np.ceil(np.max(t, initial=0.0) / gait.step_duration)) + 5
    heights = np.zeros(n_footholds + 1)
    if planned is not None:
        planned = np.asarray(planned, dtype=float)
        heights[:min(planned.size, heights.size)] = planned[:heights.size]
    bodies, plate = _at_times(gait, t.reshape(-1), heights, gravity)
    return bodies.reshape(t.shape + (3, 6)), plate.reshape(t.shape + (2,))


def build_pattern(gait: Gait, robot, dt: float, horizon: float,
                  planned: np.ndarray | None = None, gravity: float = GRAVITY) -> Pattern:
    """Sample the ideal trajectories for ``horizon`` seconds.

    ``planned[j + 1]`` is the planned (expected) height of foothold j, j = -1, 0, 1, ...;
    missing entries are taken as 0 (flat ground). The table covers
    n_steps = round(horizon / dt) integrator steps.
    """
    n_steps = int(round(horizon / dt))
    n_footholds = int(np.ceil(horizon / gait.step_duration)) + 4
    heights = np.zeros(n_footholds + 1)
    if planned is not None:
        planned = np.asarray(planned, dtype=float)
        heights[:min(planned.size, heights.size)] = planned[:heights.size]
    masses = np.array([robot.body_mass, robot.foot_mass, robot.foot_mass])
    per_step = gait.step_duration / dt
    n_half = 2 * n_steps + 1
    if np.all(heights == heights[0]) and abs(per_step - round(per_step)) < 1e-9:
        # Flat ground: sample one step, repeat it with the feet exchanged every step.
        # Exact, because a step is a whole number of samples and on flat ground step
        # k+1 is step k with the roles of the feet swapped (foothold indices + 1).
        per_step = int(round(per_step))
        one_bodies, one_plate = _samples(gait, dt, np.arange(2 * per_step), heights, gravity)
        one_table = pattern_table(one_bodies, masses, robot.body_pitch_inertia)
        table, plate = _tile_steps(one_table, one_plate, n_half, n_steps + 1)

        def make_bodies():
            rows = np.arange(n_half) % (2 * per_step)
            odd_rows = (np.arange(n_half) // (2 * per_step)) % 2 == 1
            bodies = one_bodies[rows]
            bodies[odd_rows, 1:] = bodies[odd_rows, 2:0:-1]
            return bodies
        return Pattern(gait, dt, table, plate, heights, make_bodies)
    bodies, plate = _samples(gait, dt, np.arange(n_half), heights, gravity)
    return Pattern(gait, dt, pattern_table(bodies, masses, robot.body_pitch_inertia), plate,
                   heights, lambda: bodies)


def _tile_steps(one_table, one_plate, n_rows, n_plates):
    """Repeat one step's table and plates, feet exchanged every other step.

    Pure copies (a two-step block repeated by ``np.resize``), so the result is the
    same array, bit for bit, as indexing row by row, at a fifth of the cost.
    """
    period = one_table.shape[0]
    two = np.empty((2 * period, one_table.shape[1]))
    two[:period] = one_table
    two[period:] = one_table
    two[period:, F0X:F0X + 4] = one_table[:, F1X:F1X + 4]
    two[period:, F1X:F1X + 4] = one_table[:, F0X:F0X + 4]
    table = np.resize(two, (n_rows, one_table.shape[1]))
    # Plates: step k is step 0 with the feet exchanged for odd k, footholds + k.
    per_step = one_plate.shape[0]
    plate = np.resize(np.concatenate([one_plate, one_plate[:, ::-1] + 1]), (n_plates, 2))
    plate += 2 * (np.arange(n_plates) // (2 * per_step))[:, None]
    return table, plate


def _at_times(gait, t, heights, gravity):
    """Bodies (len(t), 3, 6) and plates (len(t), 2) at the times ``t`` (1-D)."""
    return _assemble(gait, _timing(gait, t, gravity), heights)


def _samples(gait, dt, half_index, heights, gravity):
    """Bodies at t = i dt/2 for the given half-sample indices, plates at the even ones."""
    bodies, plate = _at_times(gait, half_index * (0.5 * dt), heights, gravity)
    return bodies, plate[::2]


def pattern_table(bodies: np.ndarray, masses: np.ndarray, inertia: float) -> np.ndarray:
    """Mass-weighted sums used by the equations of motion (see dynamics.py)."""
    x, z, xd, zd, xdd, zdd = (bodies[:, :, i] for i in range(6))
    table = np.empty((bodies.shape[0], N_COLUMNS))
    table[:, SX] = x @ masses
    table[:, SZ] = z @ masses
    table[:, SVX] = xd @ masses
    table[:, SVZ] = zd @ masses
    table[:, SAX] = xdd @ masses
    table[:, SAZ] = zdd @ masses
    table[:, INERTIA] = (x * x + z * z) @ masses + inertia
    table[:, SXV] = (x * xd + z * zd) @ masses
    table[:, SH] = (z * xdd - x * zdd) @ masses
    table[:, SL] = (z * xd - x * zd) @ masses
    for foot, col in ((0, F0X), (1, F1X)):
        table[:, col:col + 4] = bodies[:, 1 + foot, 0:4]
    return table
