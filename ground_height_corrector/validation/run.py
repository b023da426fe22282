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
from ground_height_corrector.validation.controller import (JointController, joint_reference,
                                                           planned_support)
from ground_height_corrector.validation.multibody import CompiledBiped, load_multibody_config

# Columns of the per-sample input to the shared accumulator (defined by the core).
(S_T, S_DT, S_Z, S_ZD, S_PHI, S_PHID, S_F0, S_F1, S_TSTAB, S_SAT, S_L0, S_PEN0, S_PEN1,
 S_ARM0, S_ARM1) = (dyn.S_T, dyn.S_DT, dyn.S_Z, dyn.S_ZD, dyn.S_PHI, dyn.S_PHID, dyn.S_F0,
                    dyn.S_F1, dyn.S_TSTAB, dyn.S_SAT, dyn.S_L0, dyn.S_PEN0, dyn.S_PEN1,
                    dyn.S_ARM0, dyn.S_ARM1)
N_SAMPLE = dyn.N_SAMPLE

# Extra trace columns of the multibody model (after the dynamics.TR_* ones): horizontal
# offset of the trunk from its ideal place in the FoR, pitch of each sole to the world,
# largest hip/knee tracking error.
X_DRIFT, X_FOOT0_PITCH, X_FOOT1_PITCH, X_TRACK = range(dyn.N_TRACE, dyn.N_TRACE + 4)
N_MB_TRACE = dyn.N_TRACE + 4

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
        self.biped.set_plates(self.data, heights)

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
        self.mujoco.mj_forward(self.model, d)
        self.forces[:] = 0.0
        self.shear[:] = 0.0
        self.controller.reset()

    def contacts(self):
        """Ground force on each foot (vertical, horizontal) and side-face touches."""
        d = self.data
        forces = np.zeros(2)
        shear = np.zeros(2)
        stub = [False, False]
        if d.ncon == 0:
            return forces, shear, stub
        con = d.contact
        adr = con.efc_address
        frame = con.frame
        fn = d.efc_force[adr]                  # elliptic cones: first row = normal force
        ft1 = d.efc_force[adr + 1]
        ft2 = d.efc_force[adr + 2]
        # Force on geom2 in world coordinates (frame rows: normal, tangent 1, tangent 2).
        fx = fn * frame[:, 0] + ft1 * frame[:, 3] + ft2 * frame[:, 6]
        fz = fn * frame[:, 2] + ft1 * frame[:, 5] + ft2 * frame[:, 8]
        g1 = con.geom1
        g2 = con.geom2
        for i, sole in enumerate(self.biped.sole_geoms):
            on2 = g2 == sole
            on1 = g1 == sole
            forces[i] = float(np.sum(fz[on2]) - np.sum(fz[on1]))
            shear[i] = float(np.sum(fx[on2]) - np.sum(fx[on1]))
            side = (np.abs(frame[:, 2]) < STUB_NORMAL_Z) & (fn > STUB_FORCE) & (on1 | on2)
            stub[i] = bool(np.any(side))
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
        """
        mujoco = self.mujoco
        m, d = self.model, self.data
        ctl = self.controller
        biped = self.biped
        h = self.h
        v = self.gait.speed
        origin0 = -0.5 * v * self.gait.t_ss
        falls = self.config.falls
        trunk = biped.trunk_body
        mass = self.mb.total_mass
        half_height = 0.5 * self.mb.foot.height
        extra_steps = self.physics_substeps - 1
        jq, jd = biped.joint_qpos, biped.joint_dof
        time_origin = record_from if time_origin is None else time_origin
        self.record_from = record_from
        for n in range(n_start, n_stop):
            phi = float(d.qpos[2])
            phid = float(d.qvel[2])
            X, Z, Zd = float(d.qpos[0]), float(d.qpos[1]), float(d.qvel[1])
            qa = d.qpos[jq]
            va = d.qvel[jd]
            q_ref = self.q_ref[n]
            track = max(abs(qa[0] - q_ref[0]), abs(qa[1] - q_ref[1]),
                        abs(qa[3] - q_ref[3]), abs(qa[4] - q_ref[4]))
            # Foot pitch to the world: planar chain, the hinge angles add up.
            pitch = (phi + qa[0] + qa[1] + qa[2], phi + qa[3] + qa[4] + qa[5])
            rate = (phid + va[0] + va[1] + va[2], phid + va[3] + va[4] + va[5])
            t_stab, sat = ctl.apply(d, q_ref, self.qd_ref[n], self.support[n], phi, phid,
                                    self.forces, self.shear, h, pitch, rate)
            mujoco.mj_step(m, d)
            # Forces of the first physics step, i.e. of the state at t_n: the sample's, and
            # the controller's "force sensor" for the next update.
            forces, shear, stub = self.contacts()
            self.forces = forces
            self.shear = shear
            self.phi[n] = phi
            # Vertical offset of the FoR: trunk height minus the pattern body height in
            # a frame pitched by φ (the three-mass model's z).
            sp, cp = math.sin(phi), math.cos(phi)
            b = self.bodies[n, 0]
            a_b = b[0] * cp + b[1] * sp
            z = Z - (-b[0] * sp + b[1] * cp)
            zd = Zd - (-b[2] * sp + b[3] * cp - a_b * phid)
            tilt = abs(phi) > falls.phi_limit
            diverged = (abs(z) > falls.max_vertical_offset
                        or abs(phid) > falls.max_pitch_rate or not math.isfinite(z + phi))
            if n < record_from:
                if tilt or diverged or any(stub):
                    self.warmup_failure = (f'the multibody biped fell during the flat warm-up '
                                           f'at t = {n * h:.3f} s (phi = {phi:.3f} rad)')
                    self.fell = True
                    return False
                for _ in range(extra_steps):
                    mujoco.mj_step(m, d)
                continue
            mujoco.mj_subtreeVel(m, d)   # momenta of the state at t_n (forward of this step)
            com = d.subtree_com[trunk]
            vel = d.subtree_linvel[trunk]
            origin = origin0 + v * n * h
            # L about the ground point under the FoR origin, in the frame moving at v.
            l0 = (d.subtree_angmom[trunk, 1]
                  + mass * (com[2] * (vel[0] - v) - (com[0] - origin) * vel[2]))
            i = n - record_from
            t = (n - time_origin) * h
            s = self.samples[i]
            s[S_T] = t
            s[S_DT] = h
            s[S_Z] = z
            s[S_ZD] = zd
            s[S_PHI] = phi
            s[S_PHID] = phid
            s[S_F0], s[S_F1] = forces
            s[S_TSTAB] = t_stab
            s[S_SAT] = 1.0 if sat else 0.0
            s[S_L0] = l0
            # A side-face touch is handed to record() as an armed penetration: a toe stub.
            s[S_PEN0] = 1.0 if stub[0] else 0.0
            s[S_PEN1] = 1.0 if stub[1] else 0.0
            s[S_ARM0] = 1.0 if (self.arm[n, 0] or stub[0]) else 0.0
            s[S_ARM1] = 1.0 if (self.arm[n, 1] or stub[1]) else 0.0
            tr = self.trace[i]
            tr[dyn.TR_T] = t
            tr[dyn.TR_Z] = z
            tr[dyn.TR_ZD] = zd
            tr[dyn.TR_PHI] = phi
            tr[dyn.TR_PHID] = phid
            tr[dyn.TR_F0], tr[dyn.TR_F1] = forces
            tr[dyn.TR_T_STAB] = t_stab
            tr[dyn.TR_SAT] = s[S_SAT]
            tr[dyn.TR_L0] = l0
            for k, geom in enumerate(biped.sole_geoms):
                # Centre of the sole's underside (the pattern's foot point).
                xmat = d.geom_xmat[geom]
                tr[dyn.TR_FOOT0_Z + k] = d.geom_xpos[geom, 2] - half_height * xmat[8]
                tr[X_FOOT0_PITCH + k] = math.atan2(xmat[2], xmat[8])
                tr[dyn.TR_GROUND0 + k] = self.ground[n, k]
            tr[X_DRIFT] = X - (origin + a_b)
            tr[X_TRACK] = track
            self.rows = i + 1
            for _ in range(extra_steps):     # the rest of the control period
                mujoco.mj_step(m, d)
            if tilt or diverged or any(stub):
                self.fell = True
                return False
        return True
