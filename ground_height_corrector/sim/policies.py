"""Planning policies of the closed-loop evaluation: who decides each foothold's planned height.

A policy sees, before every footstep, a ``StepRequest``: the foothold it plans,
perception's (μ, σ) for it, the walking parameters, and a read-only view of the
plant (its state at the start of the step, the step index, the heights of the
footholds it stands on). It answers the height to plan with. After the step it
is shown the plant's ``StepRecord`` (``observe``), so that a policy that learns
from touchdowns (the real height of the foothold, the residual to μ) can.

Policies here: ``baseline`` (plan at μ), ``fixed`` (μ + a constant), ``periodic``
(eq. 5 on the flat-ground gait's cached K: the answer of a node fed no robot state and
no touchdowns), ``corrected`` (the node's configuration as configured — by default the
look-ahead from the plant's reported ``RobotState``, gated by its risk, planned with
the p of a ``SensorModel`` fed from every touchdown, as the node does when a robot
publishes its state and touchdowns), ``corrected_swing`` (the same, choosing the
swing apex too, with the recommended candidates if the configuration names none) and
``ceiling`` (``corrected`` with the look-ahead's model replaced by copies of the MuJoCo
plant itself, from its exact simulator state: an offline upper bound, MuJoCo only).
A ``PolicySpec`` describes one picklably, so evaluation workers build their own.
"""

from __future__ import annotations

import dataclasses
import math
import os
from typing import Any

import numpy as np

from ground_height_corrector.model.params import ConfigError, read_yaml, STATE_PREDICTIONS


class PlantView:
    """Read-only view of a walking plant for policies (no way to change what it walks)."""

    def __init__(self, plant):
        self._plant = plant

    @property
    def step(self) -> int:
        """Index k of the step about to be walked."""
        return self._plant.step

    @property
    def state(self) -> np.ndarray | None:
        """Return the three-mass state at the start of the step (a read-only copy).

        The state is z_FoR, φ_FoR and their rates; None for plants without one (the
        MuJoCo multibody).
        """
        state = getattr(self._plant, 'state', None)
        if state is None:
            return None
        view = np.array(state, dtype=float)
        view.setflags(write=False)
        return view

    def contact_heights(self) -> tuple[tuple[int, float, float], ...]:
        """(foothold, planned, real) [m] of the footholds in contact now."""
        return self._plant.contact_heights()

    def snapshot(self):
        """Return a copy of the plant's whole state (MuJoCo plant only; for the ceiling)."""
        if not hasattr(self._plant, 'snapshot'):
            raise ConfigError('policy ceiling walks copies of the MuJoCo plant: it needs '
                              '--setting mujoco (or --plant mujoco)')
        return self._plant.snapshot()

    def twin(self):
        """Return a new plant built alike, to walk copies of this one's state in."""
        self.snapshot()           # the same check
        return self._plant.twin()

    def robot_state(self):
        """Return the ``RobotState`` the plant reports before the step, or None (no state).

        The three-mass plant (``WalkingPlant.robot_state``) and the MuJoCo multibody
        (``MujocoWalkingPlant.robot_state``, from its trunk pitch and base height; None
        on the step after a fall) both report one.
        """
        report = getattr(self._plant, 'robot_state', None)
        return None if report is None else report()

    def body_motion(self):
        """Return the body's motion before the step (``WalkingPlant.body_motion``), or None."""
        motion = getattr(self._plant, 'body_motion', None)
        return None if motion is None else motion()


@dataclasses.dataclass(frozen=True)
class StepRequest:
    """What a policy knows before footstep ``plant.step``."""

    foothold: int          # the foothold to plan (touched down at the end of this step)
    mu: float              # perceived height [m]
    sigma: float           # claimed standard deviation [m]
    walking: Any           # WalkingParams the robot walks with
    plant: PlantView


class Policy:
    """Decides the planned height of each foothold; subclasses override ``plan``."""

    name = 'policy'

    def plan(self, request: StepRequest) -> float:
        """Height [m] to plan foothold ``request.foothold`` with."""
        raise NotImplementedError

    def predicted_fall_probability(self) -> float:
        """Return the model's fall probability for the last plan (NaN: no model)."""
        return math.nan

    def swing_height(self) -> float:
        """Swing apex [m] for the step of the last plan (NaN: the walking.swing_height)."""
        return math.nan

    def observe(self, record) -> None:
        """See what the last step did (a ``StepRecord``); learning policies override this."""


class Baseline(Policy):
    """Trust perception: plan at μ."""

    name = 'baseline'

    def plan(self, request):
        """μ."""
        return request.mu


class FixedOffset(Policy):
    """Plan at μ + a constant, whatever σ is."""

    name = 'fixed'

    def __init__(self, offset: float):
        self.offset = float(offset)

    def plan(self, request):
        """μ + offset."""
        return request.mu + self.offset


class Periodic(Policy):
    """Eq. 5 on the periodic K (``Solver.solve``, its K-curve cache as in the node)."""

    name = 'periodic'

    def __init__(self, solver):
        self.solver = solver
        self.last = None

    def plan(self, request):
        """z_exp,opt for (μ, σ) and the request's walking parameters."""
        self.last = self.solver.solve(request.mu, request.sigma, request.walking)
        return self.last.z_exp

    def predicted_fall_probability(self):
        """P_fall at z_exp of the last answer."""
        return math.nan if self.last is None else self.last.fall_probability

    def swing_height(self):
        """Return the last answer's swing height (NaN: none recommended).

        Only a configuration with solver.swing_heights recommends one; the plant then
        walks the step onto the planned foothold with it (the nominal one when the
        answer has none: σ below min_sigma, a fallback).
        """
        return math.nan if self.last is None else self.last.swing_height


TOUCHDOWN_NOISE = 0.001     # [m] sd of the measured touchdown height (the demo robot's too)
FRAME = 'map'


class Corrected(Periodic):
    """The node's configuration, fed the plant's state and touchdowns as a robot feeds it.

    It predicts as the configured ``node.prediction`` does: ``auto`` and ``state_plan``
    look ahead from the plant's reported state (the periodic answer for a plant without
    one, the reason counted in ``rejections``), ``periodic`` from the periodic K. It
    plans with the learned sensor model's p (``sensor_model.mode``; ``off`` plans with
    the perceived μ, σ). Every estimate is recorded (keyed by its foothold, the stamp of
    the node's contract); after each step that did not fall the real foothold height
    + N(0, ``TOUCHDOWN_NOISE``) is the touchdown (a fallen robot reports none).
    """

    name = 'corrected'

    def __init__(self, solver, model, rng: np.random.Generator):
        super().__init__(solver)
        self.model = model
        self.rng = rng

    def plan(self, request):
        """z_exp for the model's (μ + b, c σ [, learned shape]) from the plant's state."""
        if not request.sigma > 0.0:
            return super().plan(request)
        self.model.record_estimate(FRAME, request.foothold, request.mu, request.sigma)
        p = self.model.corrected(request.mu, request.sigma, FRAME)
        solver, walking = self.solver, request.walking
        if solver.config.node.prediction in STATE_PREDICTIONS:
            # As the node's worker: the corrected (μ, σ) and p, from the robot's state.
            self.last = solver.solve_from_state_plan(p.mu, p.sigma, walking,
                                                     self.robot_state(request),
                                                     distribution=p.distribution)
        else:
            self.last = solver.solve(p.mu, p.sigma, walking, distribution=p.distribution)
        return self.last.z_exp

    def robot_state(self, request):
        """Return the state the prediction starts from: the one the plant reports."""
        return request.plant.robot_state()

    def observe(self, record):
        """Pair the touchdown on the foothold just walked with its estimate."""
        if not record.fell:
            measured = record.real + TOUCHDOWN_NOISE * self.rng.standard_normal()
            self.model.touchdown(FRAME, record.foothold, measured)
            self.touched(record, measured)

    def touched(self, record, measured: float) -> None:
        """Tell a subclass that a touchdown at ``measured`` [m] was reported."""

    @property
    def rejections(self):
        """Why states were not used (the look-ahead's reasons), counted."""
        return self.solver.state_rejections


class CorrectedBridge(Corrected):
    """``corrected`` with the state built as ``node.robot_state_source: odometry_imu`` does.

    Instead of the plant's report, the state comes from the plant's odometry and IMU
    (``sim/sensors.py``), the footholds the policy answered and the touchdowns it
    reported (``state_bridge.FootholdTracker``), through ``state_bridge.robot_state_from``
    with the node's checks (``node.*`` with ``BRIDGE_ROBOT``: the plant re-anchors its
    plan at each touchdown, and its odometry is the model's body, so no contact
    compression is subtracted). The step timer runs on the walk's own clock:
    step k starts at k T, its touchdown at k T + T_ss. A state the bridge refuses gives
    the periodic answer, its reason counted in ``bridge_rejections``. Pairs with
    ``corrected`` on the same seeds: the same touchdown noise, the same sensor model.
    """

    name = 'corrected_bridge'

    def __init__(self, solver, model, rng: np.random.Generator):
        super().__init__(solver, model, rng)
        from ground_height_corrector.ros import state_bridge, state_source
        self._bridge = state_bridge
        self.tracker = state_bridge.FootholdTracker()
        self.checks = dataclasses.replace(state_source.bridge_config(solver.config.node),
                                          odometry_frame=FRAME, contact_compression=0.0)
        self.bridge_rejections: dict[str, int] = {}
        self.states: list = []          # (bridge state, reported state) per step

    def plan(self, request):
        """Return z_exp from the bridge's state; remember it for the foothold."""
        z = super().plan(request)
        self.tracker.planned(FRAME, request.foothold, z)
        return z

    def robot_state(self, request):
        """Return the bridge's state from the plant's odometry and IMU (None: refused)."""
        from ground_height_corrector.model.pattern import Gait
        from ground_height_corrector.sim.sensors import odometry_imu
        motion = request.plant.body_motion()
        if motion is None:
            return None
        w = request.walking
        gait = Gait(w.step_length, w.step_duration, w.swing_height, w.double_support_ratio,
                    self.solver.config.robot.body_height)
        now = request.plant.step * gait.step_duration
        odom, imu = odometry_imu(motion, now, FRAME)
        feet = self.tracker.footholds(reanchor=self.solver.config.node.reanchor_plan)
        state = self._bridge.robot_state_from(odom, imu, gait, feet, now, self.checks)
        if isinstance(state, self._bridge.Rejection):
            reasons = self.bridge_rejections
            reasons[state.reason] = reasons.get(state.reason, 0) + 1
            state = None
        self.states.append((state, request.plant.robot_state()))
        return state

    def touched(self, record, measured):
        """Restart the step timer at the touchdown: T_ss into step ``record.index``."""
        w = self.solver.config.walking
        time = (record.index + 1.0 - w.double_support_ratio) * w.step_duration
        self.tracker.touchdown(FRAME, record.foothold, measured, time, w.step_duration)


# How the demo robot's controller and odometry are (node.*), for the state bridge.
BRIDGE_ROBOT = {'robot_state_source': 'odometry_imu', 'reanchor_plan': True,
                'subtract_compression': False}


class Ceiling(Corrected):
    """``corrected`` whose look-ahead walks copies of the MuJoCo plant, not the model.

    Offline only: it needs the plant's exact simulator state (``PlantView.snapshot``),
    which no robot publishes (``validation/ceiling.py``). ``lanes`` logs every lane.
    """

    name = 'ceiling'

    def __init__(self, solver, model, rng: np.random.Generator, log=None):
        super().__init__(solver, model, rng)
        from ground_height_corrector.validation import ceiling
        self.log = ceiling.LaneLog() if log is None else log
        self.look_ahead = ceiling.install(solver, self.log)

    def plan(self, request):
        """``Corrected.plan`` with the plant's state snapshotted for the lanes first."""
        if request.sigma > 0.0:
            self.look_ahead.predictor(request.walking).begin(request.plant)
        return super().plan(request)


KINDS = ('baseline', 'fixed', 'periodic', 'corrected', 'corrected_swing', 'corrected_bridge',
         'ceiling')

# Candidates of corrected_swing when the configuration names none (solver.swing_heights).
DEFAULT_SWING_HEIGHTS = (0.03, 0.04, 0.05, 0.06)


@dataclasses.dataclass(frozen=True)
class PolicySpec:
    """A policy by value: kind, label, its constant (fixed) or corrector overrides."""

    kind: str
    label: str
    offset: float = 0.0
    overrides: tuple = ()       # ((group, ((name, value), ...)), ...) merged over the config
    source: str = ''            # the variant file the overrides came from

    def corrector_config(self, config):
        """Return the corrector's Config: ``config`` with this spec's overrides."""
        groups = {group: dict(values) for group, values in self.overrides}
        return config.replace(**groups) if groups else config

    def with_overrides(self, group: str, **values) -> PolicySpec:
        """Return this spec with ``values`` merged into its overrides of ``group``."""
        groups = {g: dict(v) for g, v in self.overrides}
        groups.setdefault(group, {}).update(values)
        return dataclasses.replace(self, overrides=_frozen_groups(groups))

    def build(self, config, num_threads: int | None = None, seed: int = 0) -> Policy:
        """Make the policy (a fresh Solver and model per run: runs stay independent).

        ``seed`` draws the touchdown noise of ``corrected``.
        """
        if self.kind == 'baseline':
            return Baseline()
        if self.kind == 'fixed':
            return FixedOffset(self.offset)
        from ground_height_corrector.solver import Solver
        corrector = self.corrector_config(config)
        if self.kind == 'corrected_swing' and not corrector.solver.swing_heights:
            corrector = corrector.replace(solver={'swing_heights': DEFAULT_SWING_HEIGHTS})
        solver = Solver(corrector, num_threads=num_threads)
        if self.kind == 'periodic':
            return Periodic(solver)
        from ground_height_corrector.sensor_model import SensorModel
        kind = Corrected
        if self.kind == 'corrected_bridge':     # the demo robot: re-anchors, odometry = body
            kind, solver = CorrectedBridge, Solver(corrector.replace(node=BRIDGE_ROBOT),
                                                   num_threads=num_threads)
        elif self.kind == 'ceiling':
            kind = Ceiling
        return kind(solver, SensorModel.from_config(corrector, clock=lambda: 0.0),
                    np.random.default_rng([seed, 2]))


def _frozen_groups(groups: dict) -> tuple:
    return tuple((g, tuple((k, tuple(v) if isinstance(v, list) else v)
                           for k, v in sorted(values.items())))
                 for g, values in sorted(groups.items()))


def parse_policies(text: str, fixed_offset: float, config=None) -> list[PolicySpec]:
    """``baseline,corrected,fixed`` with ``fixed=M`` [m] and ``corrected=FILE`` variants.

    ``corrected=FILE`` is a corrector whose configuration is FILE (a params file,
    usually only an ``indicator`` group) merged over the evaluation's; its label is
    ``corrected:<file stem>`` (``periodic=FILE`` and ``corrected_swing=FILE`` likewise).
    ``fixed`` alone uses ``fixed_offset``. ``config``, when given, validates each
    variant now rather than in a worker.
    """
    specs = []
    for item in (x.strip() for x in text.split(',')):
        if not item:
            continue
        kind, sep, value = item.partition('=')
        kind = kind.strip()
        if kind not in KINDS:
            raise ConfigError(f'--policies: unknown policy {kind!r} (choose from '
                              f'{", ".join(KINDS)})')
        if kind == 'baseline':
            if sep:
                raise ConfigError('--policies: baseline takes no value')
            specs.append(PolicySpec('baseline', 'baseline'))
        elif kind == 'fixed':
            offset = fixed_offset
            if sep:
                try:
                    offset = float(value)
                except ValueError:
                    raise ConfigError(f'--policies: {item!r}: not an offset in m') from None
            if not (math.isfinite(offset) and abs(offset) <= 0.1):
                raise ConfigError(f'--policies: fixed offset {offset} must be within ±0.1 m')
            specs.append(PolicySpec('fixed', 'fixed' if not sep else f'fixed{offset * 1e3:+g}mm',
                                    offset))
        elif not sep:
            specs.append(PolicySpec(kind, kind))
        else:
            # kind=FILE: that corrector with FILE merged over the configuration.
            path = value.strip()
            groups = read_yaml(path)
            stem = os.path.splitext(os.path.basename(path))[0]
            spec = PolicySpec(kind, f'{kind}:{stem}', overrides=_frozen_groups(groups),
                              source=path)
            if config is not None:
                spec.corrector_config(config)
            specs.append(spec)
    labels = [s.label for s in specs]
    if not specs:
        raise ConfigError('--policies: name at least one policy')
    if len(set(labels)) != len(labels):
        raise ConfigError(f'--policies: a policy is named twice ({", ".join(labels)})')
    return specs
