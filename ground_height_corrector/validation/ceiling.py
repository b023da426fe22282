"""The look-ahead with the reduced model replaced by the multibody itself: an offline ceiling.

The shipped look-ahead (``solver.look_ahead``) walks each candidate offset δ of
``solver.plan_offsets`` (at each swing apex, with swing heights on) against the
error nodes e_q of ``solver.plan_nodes`` on the three-mass model, from the state the
robot reports. ``PlantLanes`` walks the same lanes on a copy of the MuJoCo plant,
started from the plant's exact simulator state (``MujocoWalkingPlant.snapshot``:
the whole ``MjData``, the controller's filter, the plan): the next foothold planned
at μ + δ, it and every later foothold of the horizon really at μ + e_q, through the
touchdown and ``solver.plan_further_steps`` more steps, as the model's lane does.
Each lane's K is the model's (``indicators.cost_and_falls`` on the same reference,
indicator and fall penalty), its accumulators started at the model's normal
walking (``StatePredictor.normal_acc``), so J(δ) and P_fall(δ) mean what they mean
in the shipped look-ahead; the risk gate, the tie rules and the swing choice are
``LookAhead``'s own code. A policy that knows the robot exactly and predicts it
exactly, but still does not know the ground: what no better reduced model can beat.

Every lane is logged with the reduced model's verdict on it (``LaneLog``): from the
reported state, and from states in which part of the report is replaced by the
model's own periodic gait — the agreement study (``doc/validation/agreement.py``)
reads this log.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ground_height_corrector.model import dynamics as dyn
from ground_height_corrector.model import indicators as ind
from ground_height_corrector.model.robot_state import RobotState
from ground_height_corrector.solver.look_ahead import LookAhead
from ground_height_corrector.validation.run import accumulate

# Model states of the agreement log: the report as it is, and with parts of it replaced
# by the periodic gait's (the model's own state at phase 0).
MODEL_VARIANTS = ('reported', 'orbit', 'orbit_z', 'orbit_phi')


def model_variant(state: RobotState, orbit: RobotState, variant: str) -> RobotState:
    """``state`` with the parts named by ``variant`` taken from the periodic ``orbit``.

    ``reported``: as is; ``orbit``: z, ż, φ, φ̇ all the orbit's; ``orbit_z``: z, ż the
    orbit's (φ, φ̇ reported); ``orbit_phi``: φ, φ̇ the orbit's (z, ż reported). Plans,
    contact heights and phase stay the report's.
    """
    take = {'reported': (), 'orbit': ('z', 'z_rate', 'phi', 'phi_rate'),
            'orbit_z': ('z', 'z_rate'), 'orbit_phi': ('phi', 'phi_rate')}[variant]
    return dataclasses.replace(state, **{name: getattr(orbit, name) for name in take})


@dataclasses.dataclass
class LaneLog:
    """One row per lane walked on the plant: the plant's outcome and the model's."""

    rows: list = dataclasses.field(default_factory=list)
    step: int = -1                   # the footstep being planned (set by ``begin``)


class PlantLanes:
    """The look-ahead's lanes walked on a copy of the multibody plant.

    Duck-types ``StatePredictor.expected_costs`` for ``CeilingLookAhead``. ``begin``
    takes the plant's snapshot before each footstep's answer; the copy (built once,
    alike) is restored from it before every lane, so the plant walked is never touched.
    """

    def __init__(self, model, log: LaneLog | None = None):
        self.model = model           # the StatePredictor the shipped look-ahead uses
        self.further_steps = model.further_steps
        self.log = log
        self.copy = None
        self.snap = None
        self.orbit = model.orbit_state(0.0)
        self.lanes_walked = 0

    def begin(self, view) -> None:
        """Snapshot the plant (a ``PlantView``) before its next footstep is planned."""
        if self.copy is None:
            self.copy = view.twin()
        self.snap = view.snapshot()
        if self.log is not None:
            self.log.step = view.step

    def walk_lane(self, planned: float, real: float, swing_height: float | None
                  ) -> tuple[dict, bool, str]:
        """(raw indicators, fell, reason) of one lane from the snapshot.

        Footholds k + 1 … k + 1 + further_steps really at ``real`` [m]; step k plans
        foothold k + 1 at ``planned`` with apex ``swing_height`` (None: the gait's), each
        later step plans its next foothold at ``planned`` with the gait's apex, as the
        model's lane keeps the plan of every changed foothold. The accumulators start
        at the model's normal walking; a lane ends at its first fall.
        """
        plant, snap = self.copy, self.snap
        plant.restore(snap)
        k = snap.step
        for j in range(self.further_steps + 1):
            plant.set_ground(k + 1 + j, real)
        acc = self.model.normal_acc[:, 0].copy()
        fell, reason = False, 'none'
        for j in range(self.further_steps + 1):
            record = plant.walk(planned, swing_height if j == 0 else None)
            accumulate(acc, np.ascontiguousarray(plant.step_samples()), plant.prm)
            if record.fell:
                fell, reason = True, record.fall_reason
                break
        self.lanes_walked += 1
        raw = {name: float(v[0]) for name, v in ind.raw_indicators(acc[:, None]).items()}
        if fell:
            raw['fell'] = 1.0
        return raw, fell, reason

    def expected_costs(self, state: RobotState, mu: float, candidates, nodes, weights,
                       indicator=None, parallel: bool = True, n_threads: int | None = None,
                       with_falls: bool = False, swing_heights=None):
        """J(δ) = Σ_q w_q K_q and P_fall(δ) = Σ_q w_q fell_q over plant lanes.

        The signature of ``StatePredictor.expected_costs`` (``parallel`` and
        ``n_threads`` are ignored: the lanes run one after the other). ``state`` is the
        reported state; the lanes start from the snapshot, ``state`` only feeds the log.
        """
        model = self.model
        nodes = np.asarray(nodes, dtype=np.float64)
        weights = np.asarray(weights, dtype=np.float64)
        indicator = model.config.indicator if indicator is None else indicator
        h0 = float(model.gait.swing_height)
        apexes = [h0] * len(candidates) if swing_heights is None else list(swing_heights)
        costs, falls = np.empty(len(candidates)), np.empty(len(candidates))
        for i, delta in enumerate(candidates):
            lanes = [self.walk_lane(mu + float(delta), mu + float(e),
                                    None if apexes[i] == h0 else float(apexes[i]))
                     for e in nodes]
            block = {name: np.array([lane[0][name] for lane in lanes])
                     for name in lanes[0][0]}
            k, fell = ind.cost_and_falls(block, model.reference, indicator, model.half_sole)
            costs[i] = float(np.dot(weights, k))
            falls[i] = float(np.dot(weights, fell))
            if self.log is not None:
                self._log(state, mu, float(delta), float(apexes[i]), nodes, weights, lanes, k)
        return (costs, falls) if with_falls else costs

    def _log(self, state, mu, delta, apex, nodes, weights, lanes, k) -> None:
        """Append the lanes of one candidate, with the model's verdicts on them."""
        model = self.model
        verdicts = {}
        for variant in MODEL_VARIANTS:
            start = model_variant(state, self.orbit, variant)
            raw = model.plan_batch(start, mu, [delta], nodes, parallel=False,
                                   swing_heights=[apex])[0]
            kv, fv = ind.cost_and_falls(raw, model.reference, model.config.indicator,
                                        model.half_sole)
            verdicts[variant] = (raw, kv, fv)
        for q, (raw, fell, reason) in enumerate(lanes):
            row = {'step': self.log.step, 'mu': mu, 'delta': delta, 'swing_height': apex,
                   'error': float(nodes[q]), 'weight': float(weights[q]),
                   'state': [state.z, state.z_rate, state.phi, state.phi_rate],
                   'plant_fell': bool(fell), 'plant_reason': reason,
                   'plant_abs_phi_max': raw['abs_phi_max'], 'plant_cost': float(k[q])}
            for variant, (mraw, kv, fv) in verdicts.items():
                code = int(mraw['fall_reason'][q])
                row[f'{variant}_fell'] = bool(fv[q])
                row[f'{variant}_reason'] = (dyn.FALL_REASONS[code] if fv[q]
                                            else 'none')
                row[f'{variant}_abs_phi_max'] = float(mraw['abs_phi_max'][q])
                row[f'{variant}_cost'] = float(kv[q])
            self.log.rows.append(row)


class CeilingLookAhead(LookAhead):
    """``LookAhead`` whose predictor is ``PlantLanes`` on the plant being walked."""

    def __init__(self, periodic, log: LaneLog | None = None):
        super().__init__(periodic)
        self.log = log
        self.lanes: PlantLanes | None = None

    def predictor(self, walking=None, further_steps: int | None = None) -> PlantLanes:
        """Return the plant lanes (over the shipped look-ahead's model predictor)."""
        if self.lanes is None:
            self.lanes = PlantLanes(super().predictor(walking, further_steps), self.log)
        return self.lanes


def install(solver, log: LaneLog | None = None) -> CeilingLookAhead:
    """Replace ``solver``'s look-ahead (a ``Solver``) by the ceiling's; return it."""
    solver.look_ahead = CeilingLookAhead(solver.periodic, log)
    return solver.look_ahead
