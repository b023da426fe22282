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

    @classmethod
    def from_config(cls, config) -> 'Gait':
        """Gait of a Config's walking and robot groups."""
        w = config.walking
        return cls(w.step_length, w.step_duration, w.swing_height, w.double_support_ratio,
                   config.robot.body_height)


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


def _feet(gait: Gait, t: np.ndarray, planned: np.ndarray, foot):
    """Kinematics of a foot relative to the FoR and its plate index.

    ``foot`` (0 or 1) may be an array broadcasting against ``t``.
    """
    T, tss = gait.step_duration, gait.t_ss
    s, v = gait.step_length, gait.speed
    # Latest foothold j of this foot whose swing has started: (j-1)T <= t, j = foot mod 2.
    j = np.floor(t / T + 1.0 + 1e-12).astype(np.int64)
    j -= (j - foot) % 2
    start = (j - 1) * T
    swinging = (t - start) < tss
    q = np.clip((t - start) / tss, 0.0, 1.0)
    qx, qx1, qx2 = quintic(q)
    bz, bz1, bz2 = bump(q)
    z_from, z_to = planned[np.maximum(j - 1, 0)], planned[j + 1]
    origin = v * t - 0.5 * v * tss
    x_abs = np.where(swinging, (j - 2) * s + 2.0 * s * qx, j * s)
    xd_abs = np.where(swinging, 2.0 * s * qx1 / tss, 0.0)
    xdd = np.where(swinging, 2.0 * s * qx2 / tss**2, 0.0)
    dz = z_to - z_from
    # Bump height h + |Δz|/2: at mid swing (over the plate edge) the foot is h above
    # the higher of the two footholds; on flat ground this is the plain h bump.
    h = gait.swing_height + 0.5 * np.abs(dz)
    z = np.where(swinging, z_from + dz * qx + h * bz, z_to)
    zd = np.where(swinging, (dz * qx1 + h * bz1) / tss, 0.0)
    zdd = np.where(swinging, (dz * qx2 + h * bz2) / tss**2, 0.0)
    plate = np.where(swinging & (q < 0.5), j - 2, j)
    return np.stack([x_abs - origin, z, xd_abs - v, zd, xdd, zdd], axis=-1), plate


def _body_z(gait: Gait, t: np.ndarray, planned: np.ndarray):
    """Body height over the stance foothold, blended over a step when it changes."""
    T = gait.step_duration
    k = np.floor(t / T + 1e-12).astype(np.int64)
    q, q1, q2 = quintic(np.clip(t / T - k, 0.0, 1.0))
    z0, z1 = planned[k + 1], planned[k + 2]
    return (gait.body_height + z0 + (z1 - z0) * q, (z1 - z0) * q1 / T, (z1 - z0) * q2 / T**2)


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
    bodies = np.empty((t.size, 3, 6))
    bx, bxd, bxdd = body_x(gait, t, gravity)
    bz, bzd, bzdd = _body_z(gait, t, heights)
    bodies[:, 0] = np.stack([bx, bz, bxd, bzd, bxdd, bzdd], axis=-1)
    # Both feet in one vectorised evaluation (row f of the (2, len(t)) arrays is foot f):
    # the same element-wise operations as one foot at a time, at half the call overhead.
    feet, plates = _feet(gait, np.broadcast_to(t, (2, t.size)), heights,
                         np.arange(2)[:, None])
    bodies[:, 1:] = feet.transpose(1, 0, 2)
    return bodies, plates.T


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
