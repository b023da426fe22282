"""Scenarios: ground per footstep, the periodic initial state, single and batched runs.

The paper's experiment (Sec. IV): walk on flat ground in the periodic gait, and
from touchdown ``change_footstep`` on the real ground is ẑ higher (EC, z̃ > 0)
or lower (LC, z̃ < 0) than planned. Each foot has its own ground lane, so a
change never produces a lateral impact; the plate under a swinging foot switches
when the foot passes its apex (mid swing), and a foot found below the new plate
at that moment has stubbed its toe (a fall).

The kernel takes per-footstep planned heights (through the pattern) and per-foot
real heights, so the same code walks a whole terrain profile (``TerrainRun``).
"""

from __future__ import annotations

import dataclasses

import numba
import numpy as np

from ground_height_corrector.model import dynamics as dyn
from ground_height_corrector.model import indicators as ind
from ground_height_corrector.model import lanes
from ground_height_corrector.model.pattern import Gait, Pattern, build_pattern


def integer_step_dt(dt: float, step_duration: float) -> float:
    """Round dt so that one footstep is a whole number of samples.

    The gait is then sampled identically in every step (1.5 ms at T = 0.8 s becomes
    0.8/533 = 1.50094 ms), which makes the one-step map used for the periodic
    state exact and lines up events across runs.
    """
    return step_duration / max(1, round(step_duration / dt))


def ground_schedule(pattern: Pattern, real_heights: np.ndarray, change_footstep: int):
    """Per-sample ground arrays for the kernels.

    Returns (ground, changed, arm): ground[n, foot] the real height of the plate
    under the foot; changed[n, foot] 1 where that plate is foothold >= change_footstep
    (the plates a lane offset applies to and whose touchdowns are contact events);
    arm[n, foot] 1 at the sample where the foot's plate switches.
    """
    plate = pattern.plate
    heights = np.zeros(plate.max() + 2)
    real_heights = np.asarray(real_heights, dtype=float)
    heights[:min(real_heights.size, heights.size)] = real_heights[:heights.size]
    ground = heights[plate + 1]
    changed = (plate >= change_footstep).astype(np.float64)
    arm = np.zeros_like(changed)
    arm[1:] = (plate[1:] != plate[:-1]).astype(np.float64)
    return np.ascontiguousarray(ground), np.ascontiguousarray(changed), np.ascontiguousarray(arm)


@dataclasses.dataclass
class RunResult(ind.FallOutcome):
    """One traced run: time histories and its raw indicators."""

    trace: np.ndarray                 # (rows, dynamics.N_TRACE)
    indicators: dict[str, float]
    pattern: Pattern


class Scenario:
    """The paper's ground-change experiment for one robot and one gait.

    Construction builds the flat-ground pattern, finds the periodic state and
    simulates the flat prefix up to the first plate switch onto the changed
    ground once; ``batch`` then integrates only what differs between offsets.
    """

    def __init__(self, config, planned_heights: np.ndarray | None = None,
                 warm_start: np.ndarray | None = None):
        self.config = config
        sim = config.simulation
        self.gait = Gait.from_config(config)
        self.dt = integer_step_dt(sim.dt, self.gait.step_duration)
        self.prm = dyn.parameter_vector(config)
        self.pattern = build_pattern(self.gait, config.robot, self.dt, sim.horizon,
                                     planned_heights)
        self.n_steps = self.pattern.n_steps
        self.samples_per_step = int(round(self.gait.step_duration / self.dt))
        self.change_footstep = sim.change_footstep
        # Real ground = planned ground; offsets are added on the changed plates.
        self.ground, self.changed, self.arm = ground_schedule(
            self.pattern, self.pattern.planned, sim.change_footstep)
        orbit = PeriodicOrbit(self.pattern, self.prm, self.dt, self.samples_per_step)
        self.initial_state, self.periodic_residual = orbit.solve(
            sim.periodic_tolerance, sim.periodic_max_iterations, warm_start)
        self.periodic_iterations = orbit.iterations
        self.split = int(np.argmax(self.changed.any(axis=1)))   # first changed sample
        self.prefix_state, self.prefix_acc = self._flat_prefix(orbit)
        self._reference = None

    def _flat_prefix(self, orbit: 'PeriodicOrbit'):
        """State and accumulators at ``split``: the flat walk every lane shares.

        Its first step is the one-step map the Newton's last check already integrated
        (same kernel, same start, the same zero ground, no changed plate): reused when
        that holds, so the result is bit for bit that of integrating from t = 0.
        """
        samples = self.samples_per_step
        reusable = (orbit.last_state is not None and self.split > samples
                    and not self.ground[:samples + 1].any()
                    and not self.changed[:samples + 1].any())
        if reusable:
            state = orbit.last_state.reshape(4, 1).copy()
            acc, n0 = orbit.last_acc.reshape(dyn.N_ACC, 1).copy(), samples
        else:
            state = self.initial_state.reshape(4, 1).copy()
            acc, n0 = dyn.new_accumulators(1), 0
        dyn.simulate_lanes_serial(self.pattern.table, self.ground, self.changed, self.arm,
                                  n0, self.split, self.dt, self.prm, state, acc, np.zeros(1))
        return state[:, 0].copy(), acc[:, 0].copy()

    def batch(self, offsets: np.ndarray, parallel: bool = True) -> dict[str, np.ndarray]:
        """Raw indicators of runs with the changed ground at ``offsets`` (z̃) [m]."""
        offsets = np.ascontiguousarray(offsets, dtype=np.float64)
        n_lanes = offsets.size
        state = np.repeat(self.prefix_state[:, None], n_lanes, axis=1)
        acc = np.repeat(self.prefix_acc[:, None], n_lanes, axis=1)
        args = (self.pattern.table, self.ground, self.changed, self.arm, self.split,
                self.n_steps, self.dt, self.prm, state, acc, offsets)
        if parallel:
            lanes.pool().run(args, numba.get_num_threads())
        else:
            dyn.simulate_lanes_serial(*args)
        return ind.raw_indicators(acc)

    @property
    def reference(self) -> dict[str, np.ndarray]:
        """Raw indicators of the ideal-contact run (z̃ = 0), one lane."""
        if self._reference is None:
            self._reference = self.batch(np.zeros(1), parallel=False)
        return self._reference

    def cost(self, offsets: np.ndarray, parallel: bool = True):
        """(K(z̃), raw indicators) over ``offsets`` (see ``cost_and_falls``)."""
        k, _fell, raw = self.cost_and_falls(offsets, parallel)
        return k, raw

    def cost_and_falls(self, offsets: np.ndarray, parallel: bool = True):
        """(K(z̃), fall mask, raw indicators) over ``offsets`` with the configured indicator.

        The first call also runs the ideal-contact reference, as one more lane of
        the same batch (lanes are independent: bit for bit the run ``reference``
        makes on its own), in the middle, where the lanes walk the whole horizon
        anyway; the other lanes then wait for no separate serial run.
        """
        if self._reference is None:
            offsets = np.ascontiguousarray(offsets, dtype=np.float64)
            mid = offsets.size // 2
            both = self.batch(np.insert(offsets, mid, 0.0), parallel)
            self._reference = {name: v[mid:mid + 1].copy() for name, v in both.items()}
            raw = {name: np.delete(v, mid) for name, v in both.items()}
        else:
            raw = self.batch(offsets, parallel)
        k, fell = ind.cost_and_falls(raw, self.reference, self.config.indicator,
                                     self.prm[dyn.P_HALF_SOLE])
        return k, fell, raw

    def run(self, offset: float) -> RunResult:
        """One full run with every sample logged (figures, tests, validation)."""
        state = self.initial_state.copy()
        acc = dyn.new_accumulators(1)
        trace = np.empty((self.n_steps, dyn.N_TRACE))
        rows = dyn.simulate_trace(self.pattern.table, self.ground, self.changed, self.arm,
                                  0, self.n_steps, self.dt, self.prm, state, acc,
                                  float(offset), trace)
        raw = ind.raw_indicators(acc)
        return RunResult(trace[:rows], {k: float(v[0]) for k, v in raw.items()}, self.pattern)


def step_map(pattern, prm, dt, samples, states: np.ndarray, acc=None) -> np.ndarray:
    """Flat-ground one-step map S: state at t = 0 -> state at t = T, for many states.

    ``acc`` (N_ACC, lanes), if given, receives the lanes' accumulators.
    """
    lanes = states.shape[1]
    out = np.ascontiguousarray(states, dtype=np.float64).copy()
    acc = dyn.new_accumulators(lanes) if acc is None else acc
    zeros = np.zeros((samples + 1, 2))
    dyn.simulate_lanes_serial(pattern.table, zeros, zeros, zeros, 0, samples, dt, prm, out,
                              acc, np.zeros(lanes))
    out[:, acc[dyn.A_FELL] > 0] = np.nan
    return out


# Per-coordinate scales (z, ż, φ, φ̇) of the finite differences and the residual norm.
_SCALE = np.array([1e-3, 1e-2, 1e-3, 1e-2])
_EPS = 1e-6


class PeriodicOrbit:
    """Newton's method for the fixed point y* = S(y*) of the one-step map.

    The pattern is periodic with the step period (feet swap, the sagittal dynamics
    do not see which foot is which), so y* is the state on the periodic orbit at
    the start of a step. The Jacobian comes from four perturbed lanes integrated
    together with the nominal one (one chunk: as cheap as the nominal lane alone).
    Cold start: resting on one spring, upright (4 maps at Table I). Warm start: the
    periodic state of a nearby gait (typically 2 maps); a warm start that does not
    converge falls back to the cold start, so it can cost time but never the answer.
    After ``solve``, ``last_state``/``last_acc`` hold lane 0 of the final (converged)
    map, S(y*) and its accumulators, for the caller to continue from.
    """

    def __init__(self, pattern, prm, dt, samples):
        self.pattern, self.prm, self.dt, self.samples = pattern, prm, dt, samples
        self.iterations = 0
        self.last_state = self.last_acc = None

    def cold_start(self) -> np.ndarray:
        """Resting on one contact spring, upright and still."""
        return np.array([-self.prm[dyn.P_MASS] * self.prm[dyn.P_G] / self.prm[dyn.P_K],
                         0.0, 0.0, 0.0])

    def solve(self, tolerance=1e-9, max_iterations=12, warm_start=None):
        """Return (y*, residual |S(y*) − y*| scaled); warm_start: a guess, or None."""
        if warm_start is not None:
            try:
                y, residual = self._newton(np.array(warm_start, dtype=float), tolerance,
                                           max_iterations)
                if residual < tolerance:
                    return y, residual
            except RuntimeError:
                pass
        return self._newton(self.cold_start(), tolerance, max_iterations)

    def _newton(self, y, tolerance, max_iterations):
        residual = np.inf
        self.iterations = 0
        self.last_state = self.last_acc = None
        for _ in range(max_iterations):
            self.iterations += 1
            probes = np.repeat(y[:, None], 5, axis=1)
            probes[np.arange(4), np.arange(1, 5)] += _EPS * _SCALE
            acc = dyn.new_accumulators(5)
            mapped = step_map(self.pattern, self.prm, self.dt, self.samples, probes, acc)
            f0 = mapped[:, 0] - y
            residual = float(np.max(np.abs(f0) / _SCALE))
            if not np.isfinite(residual):
                raise RuntimeError('the flat-ground gait falls: no periodic state '
                                   '(check the walking and stabiliser parameters)')
            if residual < tolerance:
                self.last_state, self.last_acc = mapped[:, 0].copy(), acc[:, 0].copy()
                break
            jac = (mapped[:, 1:] - mapped[:, :1]) / (_EPS * _SCALE)[None, :] - np.eye(4)
            y = y - np.linalg.solve(jac, f0)
        return y, residual


def periodic_state(pattern, prm, dt, samples, tolerance=1e-9, max_iterations=12,
                   warm_start=None):
    """Find the fixed point y* = S(y*) of the one-step map (see ``PeriodicOrbit``).

    Returns (y*, residual |S(y*) − y*|), the residual scaled per coordinate.
    """
    return PeriodicOrbit(pattern, prm, dt, samples).solve(tolerance, max_iterations,
                                                          warm_start)
