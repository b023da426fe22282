"""The three-mass model walking a terrain footstep by footstep, on the plans it is given.

The demo's robot (``sim.plant`` adds how it differs from the corrector's model) and the
corrector's own rollouts of an offset rule (``model.walked``).

Each step k (stance on foothold k, the other foot swinging from k−1 to k+1) is
simulated with the same kernel as the corrector's batch, on a pattern planned
with the heights the robot's planner was given. Before a step starts the robot
re-anchors its plan on the real height of the stance foot (it knows where the
foot it stands on is — leg kinematics after touchdown); the relabelling shifts
the planned heights of the two footholds it stands on by Δ = z_real − z_planned
and z_FoR by −Δ cos φ, which leaves every mass where it is. The next foothold is
planned at the height received for it in the world frame, so each touchdown
meets an error z̃ = z_real − z_planned of its own, the quantity K(z̃) is about.

The pitch pivot follows the robot. The model's passive pitch φ turns the frame of
reference about its origin P, and the pattern's heights are measured from P's
ground point (dynamics.py). The paper's runs leave that point where the walk
started, a z̃ away from the ground at most; a walk over a terrain would leave it
at the height where it began, decimetres below the feet, and the same step would
then tip the robot differently on a platform than on the floor (the pitch
inertia about P, Σ m (x² + z²) + Θ, grows with the squared height). So at the
start of every step the plant moves P's height onto the stance foot's plan,
dR = plan_stance − pivot, keeping every mass where it is and how fast it moves
vertically. With c = cos φ, s = sin φ, a mass at pattern place (x, z_p) sits at
X = x c + z_p s, Z = pivot + z + (−x s + z_p c); lowering every pattern height
by dR and raising the pivot by dR keeps X if the pattern shifts by
dξ = dR s / c horizontally, and keeps Z if z_FoR grows by dR (1/c − 1):
    X' = (x + dξ) c + (z_p − dR) s = X,
    Z' = pivot + dR + z + dR (1/c − 1) − (x + dξ) s + (z_p − dR) c = Z.
The vertical velocities Ż = ż + (−ẋ s + ż_p c) − X φ̇ do not change; every
horizontal one changes by the same −dR φ̇ / c (the pivot moves at the prescribed
walking speed, so a turning frame carries the masses differently about it), which
no state of the model holds. ξ stays in the pattern from then on (a sum of
millimetres; the plates switch by time, not by x).

After a fall the robot is counted as fallen and restarts, standing correctly,
from the periodic state at the next step.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ground_height_corrector.model import dynamics as dyn
from ground_height_corrector.model import indicators as ind
from ground_height_corrector.model.params import GRAVITY
from ground_height_corrector.model.pattern import (Gait, _samples, body_x, build_pattern,
                                                   pattern_table)
from ground_height_corrector.model.robot_state import FEET, RobotState
from ground_height_corrector.model.scenario import integer_step_dt, periodic_state


def stepped_terrain(steps: np.ndarray, max_height: float) -> np.ndarray:
    """Foothold heights from the height steps between them: a walk saturated at ±max_height.

    A step that would leave the band stops at its edge, and the next one moves from
    there (the terrain leaves the edge again at once, rather than staying at it until
    the running sum comes back).
    """
    heights = np.empty(np.size(steps))
    level = 0.0
    for i, step in enumerate(steps):
        level = float(np.clip(level + step, -max_height, max_height))
        heights[i] = level
    return heights


@dataclasses.dataclass(frozen=True)
class StepRecord:
    """What one footstep did."""

    index: int              # step k (touchdown onto foothold k + 1 at its end)
    foothold: int           # k + 1
    planned: float          # height the planner used for foothold k + 1 [m]
    real: float             # real height of foothold k + 1 [m]
    phi_max: float
    phi_min: float
    abs_phi_max: float
    t_sat: float
    fell: bool
    fall_reason: str
    swing_height: float = math.nan   # apex of the swing onto foothold k + 1 [m]


@dataclasses.dataclass(frozen=True)
class BodyMotion:
    """The body mass in the world (x forward, z up) and the pitch: ``WalkingPlant.body_motion``.

    ``x``, ``z`` [m], ``x_rate``, ``z_rate`` [m/s], ``pitch`` [rad] (φ, forward positive),
    ``pitch_rate`` [rad/s], ``pattern_shift`` [m] (ξ, the re-pivoting's bookkeeping, which
    a sensor does not see and the corrector's state bridge does not know).
    """

    x: float
    z: float
    x_rate: float
    z_rate: float
    pitch: float
    pitch_rate: float
    pattern_shift: float


class WalkingPlant:
    """Walks ``real_heights`` (index j + 1 for foothold j >= −1) one footstep at a time."""

    def __init__(self, config, real_heights: np.ndarray, keep_trace_every: int = 0):
        self.config = config
        self.gait = Gait.from_config(config)
        self.dt = integer_step_dt(config.simulation.dt, self.gait.step_duration)
        self.samples = int(round(self.gait.step_duration / self.dt))
        self.prm = dyn.parameter_vector(config)
        r = config.robot
        self.masses = np.array([r.body_mass, r.foot_mass, r.foot_mass])
        self.real = np.asarray(real_heights, dtype=float)
        if np.any(self.real[:2] != self.real[0]):
            raise ValueError('the robot starts standing on two footholds of one height')
        flat = build_pattern(self.gait, r, self.dt, self.gait.step_duration + self.dt)
        self.periodic, _ = periodic_state(flat, self.prm, self.dt, self.samples,
                                          config.simulation.periodic_tolerance,
                                          config.simulation.periodic_max_iterations)
        self.state = self.periodic.copy()
        self.pivot = float(self.real[1])    # world height of P's ground point (module doc)
        self.pivot_shift = 0.0              # ξ: horizontal pattern shift of the re-pivoting
        self.planned = self.real.copy()     # footholds −1, 0: the robot stands where it is
        self.planned[2:] = np.nan
        self.step = 0
        self.falls = 0
        self.records: list[StepRecord] = []
        self.keep_trace_every = keep_trace_every
        self.trace_chunks: list[np.ndarray] = []
        self.last_indicators: dict[str, float] = {}    # raw indicators of the last step

    @property
    def next_foothold(self) -> int:
        """The foothold whose height the planner needs before the next step starts."""
        return self.step + 1

    def foothold_x(self, foothold: int) -> float:
        """World x of a foothold [m]."""
        return foothold * self.gait.step_length

    def contact_heights(self) -> tuple[tuple[int, float, float], ...]:
        """(foothold, planned, real) [m] of the two footholds the robot stands on now.

        Before step k these are footholds k − 1 (the foot about to swing) and k
        (the stance foot); ``planned`` is the height the pattern used for them,
        before the re-anchoring at the start of the step.
        """
        k = self.step
        return tuple((j, float(self.planned[j + 1]), float(self.real[j + 1]))
                     for j in (k - 1, k))

    def _anchor_delta(self) -> float:
        """Δ the next step re-anchors the plan by: real − planned height of the stance foothold."""
        k = self.step
        return self.real[k + 1] - self.planned[k + 1]

    def robot_state(self) -> RobotState:
        """Return the state the robot reports before the next step: phase 0, re-anchored plan.

        What ``walk`` starts from: z_FoR after the re-anchoring on the stance foot
        (which then stands at its planned height) and the pivot's move onto it (the
        frame the corrector's prediction starts from), and the rear foothold's real height
        relative to its re-anchored plan, and both footholds' plans in the world frame.
        Stance foot: foothold k's (even: left).
        """
        k = self.step
        delta = self._anchor_delta()
        (z, zd, ph, phd), _, _ = self._start_of_step(delta)
        rear_plan = float(self.planned[k] + delta)
        return RobotState(z, zd, ph, phd, 0.0, FEET[k % 2], 0.0,
                          float(self.real[k]) - rear_plan, float(self.real[k + 1]), rear_plan)

    def body_motion(self) -> 'BodyMotion':
        """Where the body mass is before the next step (phase 0), as a base sensor sees it.

        What an odometry at the body mass and an IMU on the upper body read at the state
        ``robot_state`` reports: after the re-anchoring and the pivot's move (which keep
        every mass where it is), with c = cos φ, s = sin φ, the body at pattern place
        (x_b + ξ, z_p), z_p = body_height (phase 0: no blend yet, ż_p = 0):
        X = (x_b + ξ) c + z_p s, Z = P + z + (−(x_b + ξ) s + z_p c),
        Ż = ż + (−ẋ_b s + ż_p c) − X φ̇, Ẋ = v + (ẋ_b c + ż_p s) + (−(x_b + ξ) s + z_p c) φ̇
        (module doc; ``x`` is the frame origin's travel k s plus X, for the record only).
        """
        k = self.step
        delta = self._anchor_delta()
        (z, zd, ph, phd), d_pivot, d_shift = self._start_of_step(delta)
        xb, xbd, _ = (float(v[0]) for v in body_x(self.gait, np.array([0.0]), GRAVITY))
        xb += self.pivot_shift + d_shift
        zp, zpd = self.gait.body_height, 0.0
        c, s = math.cos(ph), math.sin(ph)
        x_rel = xb * c + zp * s
        return BodyMotion(x=k * self.gait.step_length + x_rel,
                          z=self.pivot + d_pivot + z + (-xb * s + zp * c),
                          x_rate=self.gait.speed + (xbd * c + zpd * s) + (-xb * s + zp * c) * phd,
                          z_rate=zd + (-xbd * s + zpd * c) - x_rel * phd,
                          pitch=float(ph), pitch_rate=float(phd),
                          pattern_shift=float(self.pivot_shift + d_shift))

    def _start_of_step(self, delta: float) -> tuple[np.ndarray, float, float]:
        """(state, dR, dξ) after re-anchoring by ``delta`` and re-pivoting (module doc)."""
        state = self.state.copy()
        c, s = math.cos(state[2]), math.sin(state[2])
        state[0] -= delta * c                       # re-anchoring: the plan moves by Δ
        d_pivot = float(self.planned[self.step + 1] + delta) - self.pivot
        state[0] += d_pivot * (1.0 / c - 1.0)       # re-pivoting: Z kept
        return state, d_pivot, d_pivot * s / c      # dξ keeps X

    def walk(self, planned_next: float, swing_height: float | None = None) -> StepRecord:
        """Simulate step k with foothold k + 1 planned at ``planned_next`` [m].

        ``swing_height``: apex of this step's swing (onto foothold k + 1) [m]; None or
        NaN: the configured walking.swing_height.
        """
        k = self.step
        if k + 4 > self.real.size:
            raise IndexError('the terrain ends here')
        if not np.isfinite(planned_next):
            raise ValueError('planned height must be finite')
        # Re-anchor on the stance foot and move the pivot onto it (see the module docstring).
        delta = self._anchor_delta()
        self.state, d_pivot, d_shift = self._start_of_step(delta)
        self.planned[k] += delta
        self.planned[k + 1] += delta
        self.pivot += d_pivot
        self.pivot_shift += d_shift
        self.planned[k + 2] = planned_next
        heights = np.nan_to_num(self.planned[:k + 4], nan=planned_next) - self.pivot
        s = self.samples
        # One sample before the step too, to see a plate switch at its first sample.
        half = np.arange(2 * k * s - 2, 2 * (k + 1) * s + 1)
        gait = self.gait.with_swing(swing_height)
        bodies, plate = _samples(gait, self.dt, half, heights, GRAVITY)
        bodies[:, :, 0] += self.pivot_shift
        table = pattern_table(bodies[2:], self.masses, self.config.robot.body_pitch_inertia)
        ground = np.ascontiguousarray(self.real[plate[1:] + 1] - self.pivot)
        changed = np.ones_like(ground)
        arm = np.ascontiguousarray((plate[1:] != plate[:-1]).astype(np.float64))
        acc = dyn.new_accumulators(1)
        trace = np.empty((s, dyn.N_TRACE))
        rows = dyn.simulate_trace(table, ground, changed, arm, 0, s, self.dt, self.prm,
                                  self.state, acc, 0.0, trace)
        fell = bool(acc[dyn.A_FELL, 0])
        self.last_indicators = {name: float(v[0]) for name, v in
                                ind.raw_indicators(acc).items()}
        if self.keep_trace_every:
            chunk = trace[:rows:self.keep_trace_every].copy()
            chunk[:, dyn.TR_T] += k * self.gait.step_duration
            self.trace_chunks.append(chunk)
        record = StepRecord(k, k + 1, float(planned_next), float(self.real[k + 2]),
                            float(acc[dyn.A_PHI_MAX, 0]), float(acc[dyn.A_PHI_MIN, 0]),
                            float(max(acc[dyn.A_PHI_MAX, 0], -acc[dyn.A_PHI_MIN, 0])),
                            float(acc[dyn.A_TSAT, 0]), fell,
                            dyn.FALL_REASONS[int(acc[dyn.A_REASON, 0])], gait.swing_height)
        if fell:
            # Count the fall; stand the robot up correctly for the next step.
            self.falls += 1
            self.state = self.periodic.copy()
            self.planned[k + 1] = self.real[k + 1]
            self.planned[k + 2] = self.real[k + 2]
            self.pivot, self.pivot_shift = float(self.real[k + 2]), 0.0   # on the next stance
        self.records.append(record)
        self.step += 1
        return record
