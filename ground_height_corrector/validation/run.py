"""The ground-change scenario on the multibody biped, with the three-mass indicators.

Timeline. The biped first walks ``warmup_steps`` flat footsteps (not counted), so
the indicators do not see the start-up transient; then the three-mass scenario
runs unchanged: its t = 0 is the start of multibody step ``warmup_steps``, its
foothold j is multibody foothold J = j + warmup_steps (same foot, the warm-up is
even), touchdowns from foothold ``change_footstep`` on land on ground z̃ higher
(EC) or lower (LC) than planned, and the run lasts ``simulation.horizon``.

φ of the multibody model is the trunk pitch (rotation about +y of the floating
base, positive = forward, nose down). The trunk is the body that stays upright
in the three-mass model's FoR, and the joints reproduce the pattern's
configuration in the trunk frame, so with rigid servos the trunk pitch *is*
φ_FoR; with real servos it also contains the servo deflection (2 to 4 mrad
measured). It is what an IMU on the trunk measures and what the stabiliser feeds
back, as on Lola.

Indicators. Every control sample (state at t_n, contact forces and T_stab of the
physics step from t_n) is fed through the reduced model's own accumulator,
``dynamics.record``, so φ_max, φ_min, φ_con1/2, L0, t_sat, the CoP margin, the
contact events and the fall rules are the same code; ``indicators.raw_indicators``
names them. The inputs are defined as for the three-mass model:

* F_i: vertical ground force on foot i (sum over its contact points);
* z: vertical offset of the FoR, trunk CoM height minus its pattern height in a
  FoR pitched by φ; L0: angular momentum of the whole robot about the ground
  point under the FoR origin, in the frame moving with the walking speed;
* toe stub: in the reduced model a foot below the new plate at mid swing; here it
  is physical, a foot touching a plate's side face (contact normal more than 45°
  from vertical), and is handed to ``record`` as an armed penetration.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ground_height_corrector.model import dynamics as dyn
from ground_height_corrector.model import indicators as ind
from ground_height_corrector.model.params import GRAVITY, uncalibrated
from ground_height_corrector.model.pattern import Gait, build_pattern
from ground_height_corrector.model.scenario import integer_step_dt
from ground_height_corrector.validation import control_kernels as ck
from ground_height_corrector.validation.control_kernels import (N_MB_TRACE, X_DRIFT,  # noqa: F401
                                                                X_FOOT0_PITCH, X_FOOT1_PITCH,
                                                                X_TRACK)
from ground_height_corrector.validation.controller import (JointController, joint_reference,
                                                           planned_support)
from ground_height_corrector.validation.multibody import CompiledBiped, load_multibody_config

# Columns of the per-sample input to the shared accumulator (defined by the core).
(S_T, S_DT, S_Z, S_ZD, S_PHI, S_PHID, S_F0, S_F1, S_TSTAB, S_SAT, S_L0, S_PEN0, S_PEN1,
 S_ARM0, S_ARM1) = (dyn.S_T, dyn.S_DT, dyn.S_Z, dyn.S_ZD, dyn.S_PHI, dyn.S_PHID, dyn.S_F0,
                    dyn.S_F1, dyn.S_TSTAB, dyn.S_SAT, dyn.S_L0, dyn.S_PEN0, dyn.S_PEN1,
                    dyn.S_ARM0, dyn.S_ARM1)
N_SAMPLE = dyn.N_SAMPLE

# The extra trace columns of the multibody model (X_DRIFT, X_FOOT0_PITCH, X_FOOT1_PITCH,
# X_TRACK, N_MB_TRACE) are defined next to the kernels that fill them.

# A side-face contact (|n_z| below this) with more than STUB_FORCE is a toe stub.
STUB_NORMAL_Z = math.cos(math.radians(45.0))
STUB_FORCE = 1.0   # [N]


def accumulate(acc, samples, prm):
    """Feed ``samples`` (rows, N_SAMPLE) into accumulator column ``acc`` (N_ACC,), in place.

    ``dynamics.record_samples``: the kernels' own indicator update, so the
    multibody run and the three-mass model share every indicator definition.
    Returns the number of rows consumed (fewer after a fall).
    """
    return dyn.record_samples(acc, samples, prm)


def indicators_of(samples: np.ndarray, prm: np.ndarray, acc: np.ndarray | None = None):
    """Raw indicator dict (floats) of per-sample inputs, via the shared accumulator."""
    if acc is None:
        acc = dyn.new_accumulators(1)[:, 0].copy()
    accumulate(acc, np.ascontiguousarray(samples, dtype=np.float64), prm)
    raw = ind.raw_indicators(acc[:, None])
    return {k: float(v[0]) for k, v in raw.items()}, acc


@dataclasses.dataclass
class MultibodyRun(ind.FallOutcome):
    """One multibody run: trace (dynamics.TR_* columns + X_* extras) and raw indicators."""

    trace: np.ndarray
    indicators: dict[str, float]
    samples: np.ndarray
    warmup_phi: tuple[float, float]    # (min, max) of φ over the last warm-up step


class FlatGaitFailed(RuntimeError):
    """The multibody biped fell during the flat warm-up (before the scenario starts)."""


def plate_schedule(plate: np.ndarray, heights: np.ndarray, first_changed: int):
    """(ground, arm) per control sample from a pattern's plate indices.

    ground[n, foot]: real height of the plate under the foot; arm[n, foot]: the
    foot's plate switched at sample n onto a foothold >= ``first_changed`` (the
    three-mass contact-event and toe-stub semantics).
    """
    ground = heights[plate + 1]
    switched = np.zeros(plate.shape, dtype=bool)
    switched[1:] = plate[1:] != plate[:-1]
    return ground, switched & (plate >= first_changed)


class MultibodyScenario:
    """The three-mass model's ground-change experiment on the MuJoCo biped."""

    def __init__(self, config, mb=None):
        # The robot alone: the reduced model's calibration terms describe how that model
        # differs from a robot, not the robot, so they never reach the multibody.
        config = uncalibrated(config)
        self.config = config
        self.mb = load_multibody_config(config) if mb is None else mb
        self.gait = Gait.from_config(config)
        sim = config.simulation
        self.dt = integer_step_dt(sim.dt, self.gait.step_duration)   # reduced-model sample
        self.h = self.dt / self.mb.simulation.control_substeps        # control period
        self.steps_per_footstep = int(round(self.gait.step_duration / self.h))
        self.warmup = self.mb.simulation.warmup_steps
        self.n0 = self.warmup * self.steps_per_footstep               # scenario t = 0
        self.n_window = int(round(sim.horizon / self.h))
        self.n_total = self.n0 + self.n_window
        self.total_time = self.n_total * self.h
        self.change_foothold = self.warmup + sim.change_footstep      # multibody J
        self.n_footholds = int(math.ceil(self.total_time / self.gait.step_duration)) + 4
        self.biped = CompiledBiped.build(
            self.mb, config, self.h / self.mb.simulation.physics_substeps, self.n_footholds)
        self.prm = dyn.parameter_vector(config)
        self._flat = None

    def check_reach(self) -> None:
        """Plan the flat walk now: a ConfigError if the pattern is beyond the legs' reach."""
        if self._flat is None:
            self._flat = self._plan(None)

    def _plan(self, planned: np.ndarray | None):
        """Bodies at t = n h and their joint references, for multibody planned heights."""
        pattern = build_pattern(self.gait, self.config.robot, self.h, self.total_time,
                                planned)
        bodies = pattern.bodies[::2]
        return pattern, bodies, joint_reference(bodies, self.mb, self.h)

    def multibody_heights(self, heights) -> np.ndarray:
        """Per-foothold heights of the scenario (index j + 1) shifted by the warm-up.

        Scenario foothold j is multibody foothold J = j + warmup (index J + 1); the
        warm-up footholds get the height of the scenario's first entry (j = -1).
        """
        out = np.zeros(self.n_footholds + 2)
        if heights is not None:
            heights = np.asarray(heights, dtype=float)
            n = min(heights.size, out.size - self.warmup)
            out[:self.warmup] = heights[0]
            out[self.warmup:self.warmup + n] = heights[:n]
            out[self.warmup + n:] = heights[n - 1]
        return out

    def run(self, offset: float, planned: np.ndarray | None = None,
            real: np.ndarray | None = None) -> MultibodyRun:
        """Walk the scenario with the changed ground at ``offset`` = z̃ [m], fully traced.

        ``planned`` / ``real`` (optional) are per-foothold heights in the scenario's
        indexing (j + 1, as ``pattern.build_pattern`` takes them); by default the plan
        is flat and the real ground is ``offset`` from ``change_footstep`` on.
        """
        planned_mb = None if planned is None else self.multibody_heights(planned)
        if planned_mb is None:
            if self._flat is None:
                self._flat = self._plan(None)
            pattern, bodies, ref = self._flat
        else:
            pattern, bodies, ref = self._plan(planned_mb)
        if real is None:
            real_mb = np.zeros(self.n_footholds + 2) if planned_mb is None else planned_mb.copy()
            real_mb[self.change_foothold + 1:] += offset
        else:
            real_mb = self.multibody_heights(real)
        sim = Simulation(self.biped, self.config, self.h, self.n_total)
        ground, arm = plate_schedule(pattern.plate, real_mb, self.change_foothold)
        sim.set_reference(0, self.n_total, bodies, ref,
                          planned_support(np.arange(bodies.shape[0]) * self.h, self.gait),
                          ground, arm)
        sim.set_plates(real_mb)
        sim.start(bodies[0], ref.q[0], ref.qd[0])
        sim.advance(0, self.n_total, record_from=self.n0)
        if sim.warmup_failure is not None:
            raise FlatGaitFailed(sim.warmup_failure)
        samples = sim.samples[:sim.rows]
        raw, _ = indicators_of(samples, self.prm)
        return MultibodyRun(sim.trace[:sim.rows].copy(), raw, samples.copy(),
                            sim.phi_range(self.n0 - self.steps_per_footstep, self.n0))

    def batch(self, offsets, workers: int = 1) -> dict[str, np.ndarray]:
        """Raw indicators over ``offsets`` (arrays, like ``Scenario.batch``).

        ``workers`` > 1 runs them in that many processes (the MuJoCo loop is driven
        from Python, so threads would serialise on the GIL).
        """
        offsets = [float(o) for o in np.atleast_1d(offsets)]
        if workers > 1 and len(offsets) > 1:
            results = _parallel_runs(self.config, self.mb, offsets, workers)
        else:
            results = [self.run(o).indicators for o in offsets]
        return {k: np.array([r[k] for r in results]) for k in results[0]}


def _parallel_runs(config, mb, offsets, workers):
    import concurrent.futures
    import multiprocessing
    ctx = multiprocessing.get_context('spawn')   # no fork after numba/OpenMP threads exist
    # The frozen parameter classes are made at run time and do not pickle: send dicts.
    with concurrent.futures.ProcessPoolExecutor(
            max_workers=min(workers, len(offsets)), mp_context=ctx,
            initializer=_worker_init, initargs=(config.as_dict(), mb.as_dict())) as pool:
        return list(pool.map(_worker_run, offsets))


_WORKER: dict = {}


def _worker_init(config_values, mb_values):
    from ground_height_corrector.model.params import from_dict
    from ground_height_corrector.validation.multibody import from_dict as mb_from_dict
    config = from_dict(config_values)
    _WORKER['scenario'] = MultibodyScenario(config, mb_from_dict(mb_values, config))


def _worker_run(offset):
    return _WORKER['scenario'].run(offset).indicators


class Simulation:
    """One walk of the biped: MjData, the per-sample references and the control loop.

    The references (pattern bodies, joint angles/rates, planned support, plate
    schedule) live in arrays over control samples n = 0 .. n_total; a scenario fills
    them at once, the step-wise plant one footstep ahead.
    """

    def __init__(self, biped: CompiledBiped, config, h: float, n_total: int):
        import mujoco
        self.mujoco = mujoco
        self.biped = biped
        self.config = config
        self.mb = biped.mb
        self.gait = Gait.from_config(config)
        self.h = h
        self.model = biped.model
        self.data = mujoco.MjData(self.model)
        self.controller = JointController.from_config(self.mb, config)
        self.physics_substeps = self.mb.simulation.physics_substeps
        n = n_total + 1
        self.bodies = np.zeros((n, 3, 6))
        self.q_ref = np.zeros((n, 6))
        self.qd_ref = np.zeros((n, 6))
        self.support = np.zeros((n, 2))
        self.ground = np.zeros((n, 2))
        self.arm = np.zeros((n, 2), dtype=bool)
        self.samples = np.zeros((n, N_SAMPLE))
        self.trace = np.zeros((n, N_MB_TRACE))
        self.phi = np.full(n, np.nan)
        self.rows = 0
        self.record_from = 0
        self.forces = np.zeros(2)
        self.shear = np.zeros(2)
        self.warmup_failure = None
        self.fell = False
        # Ground plates: the real heights and the window of them the model holds now.
        self.per_step = int(round(self.gait.step_duration / h))
        self.plate_heights = np.zeros(0)
        self.first_plate = None

    def set_reference(self, n0, n1, bodies, ref, support, ground, arm):
        """Set the references of samples n0 .. n1 - 1 (sources indexed from 0 or from n0)."""
        off = 0 if bodies.shape[0] >= n1 else -n0
        sl = slice(n0, n1)
        src = slice(n0 + off, n1 + off)
        self.bodies[sl] = bodies[src]
        self.q_ref[sl] = ref.q[src]
        self.qd_ref[sl] = ref.qd[src]
        self.support[sl] = support[src]
        self.ground[sl] = ground[src]
        self.arm[sl] = arm[src]

    def set_plates(self, heights) -> None:
        """Plate tops at ``heights`` (multibody index J + 1)."""
        self.plate_heights = np.array(heights, dtype=float)
        self.first_plate = None
        self.place_plates(0)

    def place_plates(self, n: int) -> int:
        """Move the plate window to control sample ``n``'s step; return the next step's n."""
        step = n // self.per_step
        first = self.biped.first_plate(step)
        if first != self.first_plate:
            self.biped.place_plates(self.data, self.plate_heights, first)
            self.first_plate = first
        return (step + 1) * self.per_step

    def start(self, body, q, qd, phi=0.0, phid=0.0, time_index=0):
        """Put the robot on the ideal configuration of sample ``time_index``.

        Trunk at its pattern place (pitched by φ about the ground point under the
        FoR origin, like the three-mass model), joints at their IK angles and rates,
        the lower sole on the ground; both soles' springs carry half the weight (t = 0
        of the pattern is the end of a double support). The rest settles in the
        warm-up.
        """
        d, v = self.data, self.gait.speed
        origin = -0.5 * v * self.gait.t_ss + v * time_index * self.h
        s, c = math.sin(phi), math.cos(phi)
        x, z = body[0, 0], body[0, 1]
        squeeze = 0.5 * self.mb.total_mass * GRAVITY / self.mb.contact.sole_stiffness
        # z_FoR that puts the sole with the least clearance on its plate.
        z_for = min(self.ground[time_index, i] - (-body[1 + i, 0] * s + body[1 + i, 1] * c)
                    for i in (0, 1)) - squeeze
        d.qpos[:] = 0.0
        d.qvel[:] = 0.0
        d.qpos[0] = origin + x * c + z * s
        d.qpos[1] = z_for - x * s + z * c
        d.qpos[2] = phi
        d.qpos[self.biped.joint_qpos] = q
        d.qpos[self.biped.spring_qpos] = squeeze
        d.qvel[0] = v + body[0, 2] * c + body[0, 3] * s + (-x * s + z * c) * phid
        d.qvel[1] = -body[0, 2] * s + body[0, 3] * c - (x * c + z * s) * phid
        d.qvel[2] = phid
        d.qvel[self.biped.joint_dof] = qd
        self.place_plates(time_index)
        self.mujoco.mj_forward(self.model, d)
        self.forces[:] = 0.0
        self.shear[:] = 0.0
        self.controller.reset()

    def contacts(self):
        """Ground force on each foot (vertical, horizontal) and side-face touches."""
        forces, shear, stub = np.zeros(2), np.zeros(2), np.zeros(2, dtype=np.bool_)
        d = self.data
        con = d.contact
        ck.foot_contacts(d.ncon, con.geom1, con.geom2, con.frame, con.efc_address,
                         d.efc_force, self.biped.sole_geoms[0], self.biped.sole_geoms[1],
                         STUB_NORMAL_Z, STUB_FORCE, forces, shear, stub)
        return forces, shear, stub

    def phi_range(self, n0: int, n1: int) -> tuple[float, float]:
        """(min, max) of φ over control samples n0 .. n1 - 1."""
        seg = self.phi[max(n0, 0):n1]
        seg = seg[np.isfinite(seg)]
        return (float(seg.min()), float(seg.max())) if seg.size else (math.nan, math.nan)

    def advance(self, n_start: int, n_stop: int, record_from: int = 0,
                time_origin: int | None = None) -> bool:
        """Run control samples n_start .. n_stop - 1; False once the robot fell.

        Samples n >= ``record_from`` are logged (``samples``, ``trace``, row
        n - record_from, time (n - time_origin) h with time_origin = record_from by
        default); a fall before ``record_from`` is a failed warm-up.

        Per control period: the controller (compiled), one physics step (its contact
        forces are the sample's and the controller's force sensor for the next
        period), the sample row (compiled), then the rest of the period's physics
        steps in one ``mj_step`` call.
        """
        mj_step, mj_subtree_vel = self.mujoco.mj_step, self.mujoco.mj_subtreeVel
        m, d = self.model, self.data
        ctl = self.controller
        biped = self.biped
        sole0, sole1 = biped.sole_geoms
        h = self.h
        v = self.gait.speed
        origin0 = -0.5 * v * self.gait.t_ss
        falls = self.config.falls
        phi_limit, max_z, max_rate = (falls.phi_limit, falls.max_vertical_offset,
                                      falls.max_pitch_rate)
        trunk = biped.trunk_body
        mass = self.mb.total_mass
        half_height = 0.5 * self.mb.foot.height
        extra_steps = self.physics_substeps - 1
        jq, jd = biped.joint_qpos, biped.joint_dof
        time_origin = record_from if time_origin is None else time_origin
        self.record_from = record_from
        # Views of MjData's fixed buffer stay valid for its lifetime: fetch them once
        # (not the contact and efc arrays, which live in the arena and move with ncon).
        qpos, qvel, ctrl = d.qpos, d.qvel, d.ctrl
        angmom, com, linvel = d.subtree_angmom, d.subtree_com, d.subtree_linvel
        xpos, xmat = d.geom_xpos, d.geom_xmat
        pitch, rate = np.zeros(2), np.zeros(2)
        foot_z, foot_pitch = np.zeros(2), np.zeros(2)
        forces, shear = self.forces, self.shear
        stub = np.zeros(2, dtype=np.bool_)
        next_plates = n_start
        for n in range(n_start, n_stop):
            if n >= next_plates:
                next_plates = self.place_plates(n)
            phi = float(qpos[2])
            phid = float(qvel[2])
            X, Z, Zd = float(qpos[0]), float(qpos[1]), float(qvel[1])
            q_ref = self.q_ref[n]
            track = ck.joint_feedback(phi, phid, qpos, qvel, jq, jd, q_ref, pitch, rate)
            t_stab, sat = ctl.apply(ctrl, q_ref, self.qd_ref[n], self.support[n], phi, phid,
                                    forces, shear, h, pitch, rate)
            mj_step(m, d)
            # Forces of the first physics step, i.e. of the state at t_n: the sample's, and
            # the controller's "force sensor" for the next update.
            con = d.contact
            ck.foot_contacts(d.ncon, con.geom1, con.geom2, con.frame, con.efc_address,
                             d.efc_force, sole0, sole1, STUB_NORMAL_Z, STUB_FORCE, forces,
                             shear, stub)
            self.phi[n] = phi
            z, zd, a_b = ck.for_offset(Z, Zd, phi, phid, self.bodies[n, 0])
            tilt = abs(phi) > phi_limit
            diverged = abs(z) > max_z or abs(phid) > max_rate or not math.isfinite(z + phi)
            stubbed = bool(stub[0] or stub[1])
            if n < record_from:
                if tilt or diverged or stubbed:
                    self.warmup_failure = (f'the multibody biped fell during the flat warm-up '
                                           f'at t = {n * h:.3f} s (phi = {phi:.3f} rad)')
                    self.fell = True
                    return False
                if extra_steps:
                    mj_step(m, d, extra_steps)
                continue
            mj_subtree_vel(m, d)   # momenta of the state at t_n (forward of this step)
            origin = origin0 + v * n * h
            l0 = ck.momentum_about_origin(angmom, com, linvel, trunk, mass, origin, v)
            ck.sole_pose(xpos, xmat, sole0, sole1, half_height, foot_z, foot_pitch)
            i = n - record_from
            ck.record_sample(self.samples[i], self.trace[i], (n - time_origin) * h, h, z, zd,
                             phi, phid, forces, t_stab, sat, l0, stub, self.arm[n],
                             self.ground[n], foot_z, foot_pitch, X - (origin + a_b), track)
            self.rows = i + 1
            if extra_steps:                 # the rest of the control period
                mj_step(m, d, extra_steps)
            if tilt or diverged or stubbed:
                self.fell = True
                return False
        return True
