"""The multibody biped as a step-wise walking plant (the demo's ``--plant mujoco``).

Same interface as ``sim.plant.WalkingPlant``: construct with the real terrain
(index j + 1 for foothold j >= -1), then call ``walk(planned_next)`` once per
footstep with the height the planner uses for the next foothold; it returns a
``sim.plant.StepRecord`` with that step's indicators (computed by the shared
accumulator from the step's own samples, as in the three-mass plant).

As in the three-mass plant, before step k starts the robot re-anchors its plan on
the real height of the foot it stands on (Δ = z_real − z_planned added to the
planned heights of footholds k − 1 and k): this keeps the pattern's relative
geometry, hence every joint reference, continuous at the step boundary, and the
next foothold is planned relative to where the robot really stands.

The MuJoCo robot first walks ``warmup_steps`` flat steps at the height of the
first two footholds (not recorded). After a fall it is counted and put back on
its ideal configuration (planned = real, φ and φ̇ of the periodic gait) at the
start of the next step.

``robot_state`` reports what the corrector's state-aware predictions start from,
measured as a controller would: φ_FoR and its rate from the trunk's pitch, z_FoR
from the base height against the pattern's trunk (derivation at the method).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ground_height_corrector.model import dynamics as dyn
from ground_height_corrector.model.params import uncalibrated
from ground_height_corrector.model.pattern import Gait, bodies_at
from ground_height_corrector.model.robot_state import FEET, RobotState
from ground_height_corrector.model.scenario import integer_step_dt
from ground_height_corrector.model.walker import StepRecord
from ground_height_corrector.validation.controller import joint_reference, planned_support
from ground_height_corrector.validation.multibody import (CompiledBiped, load_multibody_config,
                                                          PLATE_SLOTS)
from ground_height_corrector.validation.run import FlatGaitFailed, Simulation, indicators_of


@dataclasses.dataclass
class PlantSnapshot:
    """Everything ``MujocoWalkingPlant.walk`` changes, copied: restoring it repeats the walk.

    The simulator's whole ``MjData`` (``mj_copyData``: positions, velocities, controls,
    the solver's warm start, the plate window's mocap poses), the controller's filter
    state, the contact forces it reads next, the plan and ground of every foothold and
    the plant's counters. The per-sample reference and sample arrays are not part of it:
    ``walk`` writes a step's rows before it reads them.
    """

    data: object
    controller: np.ndarray
    forces: np.ndarray
    shear: np.ndarray
    planned_mb: np.ndarray
    real_mb: np.ndarray
    plate_heights: np.ndarray
    first_plate: int | None
    step: int
    falls: int
    restart: bool
    sim_fell: bool
    rows: int
    reach_clipped: int
    records: int


class MujocoWalkingPlant:
    """Walks ``real_heights`` one footstep at a time on the MuJoCo biped."""

    def __init__(self, config, real_heights: np.ndarray, keep_trace_every: int = 0, mb=None,
                 plate_slots: int | None = PLATE_SLOTS):
        # plate_slots: plate bodies in the model (multibody.PLATE_SLOTS); None gives every
        # foothold its own, the slower model the window reproduces bit for bit.
        config = uncalibrated(config)    # the robot, without the reduced model's corrections
        self.config = config
        self.plate_slots = plate_slots
        self.mb = load_multibody_config(config) if mb is None else mb
        self.gait = Gait.from_config(config)
        dt = integer_step_dt(config.simulation.dt, self.gait.step_duration)
        self.h = dt / self.mb.simulation.control_substeps
        self.per_step = int(round(self.gait.step_duration / self.h))
        self.warmup = self.mb.simulation.warmup_steps
        self.real = np.asarray(real_heights, dtype=float)
        if self.real.size < 3 or np.any(self.real[:2] != self.real[0]):
            raise ValueError('the robot starts standing on two footholds of one height')
        w = self.warmup
        n_footholds = self.real.size + w + 2
        # Multibody foothold J = j + warmup; index J + 1 as in the pattern's heights.
        self.real_mb = np.full(n_footholds + 2, self.real[-1])
        self.real_mb[:w + 1] = self.real[0]
        self.real_mb[w:w + self.real.size] = self.real
        self.planned_mb = np.full_like(self.real_mb, np.nan)
        self.planned_mb[:w + 2] = self.real_mb[:w + 2]
        n_total = (w + self.real.size) * self.per_step
        self.biped = CompiledBiped.build(self.mb, config,
                                         self.h / self.mb.simulation.physics_substeps,
                                         n_footholds, plate_slots)
        self.sim = Simulation(self.biped, config, self.h, n_total)
        self.sim.set_plates(self.real_mb)
        self.prm = dyn.parameter_vector(config)
        self.step = 0
        self.falls = 0
        self.records: list[StepRecord] = []
        self.keep_trace_every = keep_trace_every
        self.trace_chunks: list[np.ndarray] = []
        self._restart = False
        self.reach_clipped = 0          # reference samples beyond the leg's reach
        self._walk_warmup()

    @property
    def next_foothold(self) -> int:
        """The foothold whose height the planner needs before the next step starts."""
        return self.step + 1

    def foothold_x(self, foothold: int) -> float:
        """World x of a foothold [m] (scenario numbering; the warm-up happens behind 0)."""
        return foothold * self.gait.step_length

    @property
    def state(self) -> None:
        """Return None: the multibody has many more DOFs than the three-mass state."""
        return None

    def robot_state(self) -> RobotState | None:
        """Return the three-mass state the robot reports before the next step, or None.

        Phase 0 of step k, on the plan re-anchored on the stance foot as ``walk`` will
        (stance_height 0; the rear foothold's real height against its re-anchored plan).
        φ, φ̇: the floating base's (trunk) pitch and rate, positive forward as in the
        model. z_FoR from the base height: ``Simulation.start`` puts the base at the FoR
        origin + R(φ)(x, z), (x, z) the pattern's trunk in the FoR on the world plan, so
            Z = z_FoR − x sin φ + z cos φ  ⇒  z_FoR = Z + x sin φ − z cos φ,
            Ż = ż_FoR − ẋ sin φ + ż cos φ − (x cos φ + z sin φ) φ̇
              ⇒  ż_FoR = Ż + ẋ sin φ − ż cos φ + (x cos φ + z sin φ) φ̇.
        The multibody pitches about the ground point under the FoR origin at world
        height 0; the prediction's frame pitches about the stance foothold's plan p, so
        the frame moves up by p keeping Z, as in the three-mass plant's re-pivoting:
        z_FoR += p (1 / cos φ − 1). At phase 0 the trunk's planned height does not
        depend on the next foothold (the quintic blend starts with zero rate). The step
        after a fall restarts from the ideal configuration, which is not measured: None
        (the corrector then gives the periodic answer).
        """
        if self._restart:
            return None
        k = self.step
        big_k = k + self.warmup
        heights = self.planned_mb.copy()
        self._reanchor(heights, big_k)
        stance_plan, rear_plan = float(heights[big_k + 1]), float(heights[big_k])
        bodies, _ = bodies_at(self.gait, np.array([big_k * self.per_step * self.h]),
                              np.nan_to_num(heights, nan=stance_plan))
        x, z, xd, zd = (float(v) for v in bodies[0, 0, :4])
        d = self.sim.data
        ph, phd = float(d.qpos[2]), float(d.qvel[2])
        s, c = math.sin(ph), math.cos(ph)
        z_for = float(d.qpos[1]) + x * s - z * c + stance_plan * (1.0 / c - 1.0)
        zd_for = float(d.qvel[1]) + xd * s - zd * c + (x * c + z * s) * phd
        return RobotState(z_for, zd_for, ph, phd, 0.0, FEET[k % 2], 0.0,
                          float(self.real_mb[big_k]) - rear_plan, stance_plan, rear_plan)

    def twin(self) -> 'MujocoWalkingPlant':
        """Return a new plant built alike (terrain, multibody, plates): a copy to restore into."""
        return MujocoWalkingPlant(self.config, self.real.copy(), self.keep_trace_every,
                                  self.mb, self.plate_slots)

    def snapshot(self) -> PlantSnapshot:
        """Return a copy of the plant's whole state between two footsteps."""
        sim = self.sim
        data = sim.mujoco.MjData(sim.model)
        sim.mujoco.mj_copyData(data, sim.model, sim.data)
        return PlantSnapshot(data, sim.controller.state.copy(), sim.forces.copy(),
                             sim.shear.copy(), self.planned_mb.copy(), self.real_mb.copy(),
                             sim.plate_heights.copy(), sim.first_plate, self.step, self.falls,
                             self._restart, sim.fell, sim.rows, self.reach_clipped,
                             len(self.records))

    def restore(self, snap: PlantSnapshot) -> None:
        """Put the plant in the state of ``snap`` (taken on this plant or one built alike).

        ``walk`` then continues bit for bit as the plant the snapshot was taken on did
        (tested); records and trace chunks of later steps are dropped.
        """
        sim = self.sim
        sim.mujoco.mj_copyData(sim.data, sim.model, snap.data)
        sim.controller.state[:] = snap.controller
        sim.forces[:] = snap.forces
        sim.shear[:] = snap.shear
        self.planned_mb[:] = snap.planned_mb
        self.real_mb[:] = snap.real_mb
        sim.plate_heights = snap.plate_heights.copy()
        sim.first_plate = snap.first_plate
        self.step, self.falls, self._restart = snap.step, snap.falls, snap.restart
        sim.fell, sim.rows, self.reach_clipped = snap.sim_fell, snap.rows, snap.reach_clipped
        del self.records[snap.records:]
        if self.keep_trace_every:
            del self.trace_chunks[snap.step:]

    def set_ground(self, foothold: int, height: float) -> None:
        """Move foothold ``foothold``'s real height [m] (and its plate, from the next step).

        For walking copies of the plant on another ground (the look-ahead's error nodes);
        the plate window is placed anew when the next step starts.
        """
        self.real_mb[foothold + self.warmup + 1] = height
        self.sim.plate_heights = self.real_mb.copy()
        self.sim.first_plate = None

    def step_samples(self) -> np.ndarray:
        """Sample rows (``run.N_SAMPLE`` columns) of the step walked last."""
        n0 = (self.step - 1 + self.warmup) * self.per_step
        return self.sim.samples[n0 - self.warmup * self.per_step:self.sim.rows]

    def _reanchor(self, plan: np.ndarray, big_k: int) -> None:
        """Re-anchor ``plan`` on the stance foot (multibody foothold K, index K + 1).

        Footholds K and K − 1 (indices K + 1, K) move by the stance foothold's real minus
        planned height, in place.
        """
        delta = self.real_mb[big_k + 1] - plan[big_k + 1]
        plan[big_k] += delta
        plan[big_k + 1] += delta

    def contact_heights(self) -> tuple[tuple[int, float, float], ...]:
        """(foothold, planned, real) [m] of the two footholds the robot stands on now."""
        k = self.step
        return tuple((j, float(self.planned_mb[j + self.warmup + 1]),
                      float(self.real_mb[j + self.warmup + 1])) for j in (k - 1, k))

    def _reference(self, step_mb: int, heights: np.ndarray, gait: Gait | None = None):
        """Write the references of multibody step ``step_mb`` (one sample before it too).

        ``gait``: this step's gait (its swing apex), default the plant's.
        """
        gait = self.gait if gait is None else gait
        n0 = step_mb * self.per_step
        n = np.arange(max(n0 - 1, 0), n0 + self.per_step + 1)
        bodies, plate = bodies_at(gait, n * self.h, heights)
        ref = joint_reference(bodies, self.mb, self.h, clip=True)
        self.reach_clipped += ref.clipped
        ground = self.real_mb[plate + 1]
        switched = np.zeros(plate.shape, dtype=bool)
        switched[1:] = plate[1:] != plate[:-1]
        skip = 1 if n0 > 0 else 0
        sl = slice(skip, None)

        class _Ref:
            q = ref.q[sl]
            qd = ref.qd[sl]
        self.sim.set_reference(n0, n0 + self.per_step + 1, bodies[sl], _Ref,
                               planned_support(n[sl] * self.h, self.gait), ground[sl],
                               switched[sl])
        return bodies[sl], _Ref

    def _walk_warmup(self):
        heights = self.real_mb.copy()
        for k in range(self.warmup):
            bodies, ref = self._reference(k, heights)
            if k == 0:
                self.sim.start(bodies[0], ref.q[0], ref.qd[0])
        n_rec = self.warmup * self.per_step
        self.sim.advance(0, n_rec, record_from=n_rec)
        if self.sim.warmup_failure is not None:
            raise FlatGaitFailed(self.sim.warmup_failure)
        d = self.sim.data
        self._periodic = (float(d.qpos[2]), float(d.qvel[2]))

    def walk(self, planned_next: float, swing_height: float | None = None) -> StepRecord:
        """Simulate step k with foothold k + 1 planned at ``planned_next`` [m].

        ``swing_height``: apex of this step's swing (onto foothold k + 1) [m], as the
        three-mass plant walks it; None or NaN: the gait's. Only this step's reference
        changes. The apex shapes the swing foot's path between lift-off and touchdown
        only (``pattern.bodies_at``: both ends on their footholds, at zero height above
        them), so the references of the steps before and after join it unchanged; the
        trunk's pattern does not depend on it.
        """
        k = self.step
        if k + 3 > self.real.size:
            raise IndexError('the terrain ends here')
        if not math.isfinite(planned_next):
            raise ValueError('planned height must be finite')
        gait = self.gait.with_swing(swing_height)
        big_k = k + self.warmup
        p = self.planned_mb
        self._reanchor(p, big_k)
        p[big_k + 2] = planned_next
        heights = np.nan_to_num(p, nan=planned_next)
        bodies, ref = self._reference(big_k, heights, gait)
        n0 = big_k * self.per_step
        if self._restart:
            phi, phid = self._periodic
            self.sim.start(bodies[0], ref.q[0], ref.qd[0], phi, phid, time_index=n0)
            self.sim.fell = False
            self._restart = False
        record_from = self.warmup * self.per_step
        self.sim.advance(n0, n0 + self.per_step, record_from=record_from)
        rows = slice(n0 - record_from, self.sim.rows)
        raw, _ = indicators_of(self.sim.samples[rows], self.prm)
        fell = bool(raw['fell']) or self.sim.fell
        if self.keep_trace_every:
            self.trace_chunks.append(self.sim.trace[rows][::self.keep_trace_every].copy())
        record = StepRecord(k, k + 1, float(planned_next), float(self.real[k + 2]),
                            raw['phi_max'], raw['phi_min'], raw['abs_phi_max'], raw['t_sat'],
                            fell, dyn.FALL_REASONS[int(raw['fall_reason'])]
                            if raw['fell'] else ('tilt' if fell else 'none'),
                            gait.swing_height)
        if fell:
            self.falls += 1
            p[big_k + 1] = self.real_mb[big_k + 1]
            p[big_k + 2] = self.real_mb[big_k + 2]
            self._restart = True
        self.records.append(record)
        self.step += 1
        return record
