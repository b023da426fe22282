"""The robot_state input without ROS: the message check, and which answer a state gets.

The message is read by its fields (a stand-in with ``layout.dim``, ``layout.data_offset``
and ``data``); the dispatcher runs over the fake solver of ``test_runtime`` with
``prediction`` 'auto' and 'state_plan'. The same rules through real topics:
``test_node_robot_state.py``.
"""

import dataclasses
import math
from types import SimpleNamespace

from hypothesis import given, settings, strategies as st
import pytest

from ground_height_corrector.model import robot_state
from ground_height_corrector.model.robot_state import RobotState
from ground_height_corrector.ros import inputs
from ground_height_corrector.runtime.log import Log
from ground_height_corrector.solver import Solution
from test_runtime import CONFIG, OFFSET, WALK, FakeSolver, Harness, curve

STATE = RobotState(-0.006, 0.01, 0.02, -0.1, 0.1, 'right', 0.0, 0.004, 0.05, 0.03)


def message(pairs, data_offset=0, sizes=None):
    """Make a labelled Float64MultiArray stand-in: one dim (label, size) per value."""
    sizes = sizes or [1] * len(pairs)
    dims = [SimpleNamespace(label=label, size=size) for (label, _), size in zip(pairs, sizes)]
    return SimpleNamespace(layout=SimpleNamespace(dim=dims, data_offset=data_offset),
                           data=[value for _, value in pairs])


def test_a_state_survives_the_message_and_its_stamp_moves_to_the_steady_clock():
    pairs = inputs.state_fields(STATE, stamp=50.0)
    parsed = inputs.parse_robot_state(message(pairs), arrival=7.0, ros_now=50.03)
    # Measured 30 ms before it arrived: the age check sees it 30 ms older than the arrival.
    assert parsed.stamp == pytest.approx(7.0 - 0.03, abs=1e-12)
    assert dataclasses.replace(parsed, stamp=None) == STATE
    # Without a stamp the arrival is the measuring time; without plans, none.
    bare = RobotState(0.0, 0.0, 0.0, 0.0, 0.2)
    parsed = inputs.parse_robot_state(message(inputs.state_fields(bare)), 3.0, 99.0)
    assert parsed == dataclasses.replace(bare, stamp=3.0)
    assert parsed.stance_foot == 'left' and parsed.stance_plan is None


def test_only_the_five_state_values_are_required():
    pairs = [('phase', 0.3), ('z', -0.006), ('phi', 0.01), ('z_rate', 0.0), ('phi_rate', 0.2)]
    parsed = inputs.parse_robot_state(message(pairs), 1.0, 1.0)
    assert (parsed.z, parsed.phi, parsed.phi_rate, parsed.phase) == (-0.006, 0.01, 0.2, 0.3)
    assert (parsed.stance_height, parsed.other_height, parsed.stance_foot) == (0.0, 0.0, 'left')


@pytest.mark.parametrize('pairs, reason, kwargs', [
    ([('z', 0.0), ('z_rate', 0.0), ('phi', 0.0), ('phi_rate', 0.0)],
     'robot_state_missing_label', {}),
    ([('z', 0.0), ('z_rate', 0.0), ('phi', 0.0), ('phi_rate', 0.0), ('phase', 0.1),
      ('pitch', 0.0)], 'robot_state_unknown_label', {}),
    ([('z', 0.0), ('z', 0.0), ('z_rate', 0.0), ('phi', 0.0), ('phi_rate', 0.0),
      ('phase', 0.1)], 'robot_state_duplicate_label', {}),
    ([('z', 0.0), ('z_rate', 0.0), ('phi', 0.0), ('phi_rate', 0.0), ('phase', 0.1)],
     'robot_state_wrong_size', {'data_offset': 1}),
    ([('z', 0.0), ('z_rate', 0.0), ('phi', 0.0), ('phi_rate', 0.0), ('phase', 0.1)],
     'robot_state_wrong_size', {'sizes': [1, 1, 2, 1, 1]}),
    ([('z', 0.0), ('z_rate', 0.0), ('phi', 0.0), ('phi_rate', 0.0), ('phase', 0.1),
      ('stance_foot', 0.5)], 'robot_state_stance_foot', {}),
    ([('z', 0.0), ('z_rate', 0.0), ('phi', 0.0), ('phi_rate', 0.0), ('phase', 0.1),
      ('stance_foot', math.nan)], 'robot_state_stance_foot', {}),
])
def test_an_unreadable_state_message_has_its_reason(pairs, reason, kwargs):
    checked = inputs.parse_robot_state(message(pairs, **kwargs), 1.0, 1.0)
    assert isinstance(checked, inputs.Rejection) and checked.reason == reason
    assert f'rejected.{reason}' in inputs.COUNTERS


def test_a_state_with_more_labels_than_values_is_the_wrong_size():
    msg = message([('z', 0.0)] * 2)
    msg.data = [0.0]
    assert inputs.parse_robot_state(msg, 1.0, 1.0).reason == 'robot_state_wrong_size'


def test_values_are_judged_when_used_not_when_read():
    """A non-finite or tilted state is kept (it is the newest); the estimate falls back."""
    pairs = inputs.state_fields(dataclasses.replace(STATE, phi=math.nan))
    parsed = inputs.parse_robot_state(message(pairs), 1.0, 1.0)
    assert isinstance(parsed, RobotState) and math.isnan(parsed.phi)
    assert robot_state.validate(parsed, WALK.step_duration, CONFIG.falls, 0.15) == 'non_finite'


def test_every_validate_reason_has_a_fallback_counter():
    assert all(f'state_fallback.{r}' in inputs.COUNTERS for r in robot_state.REASONS)


# -- which answer ----------------------------------------------------------------------------
# STATE has stance_plan and other_plan (what the look-ahead walks); this one has none.
UNPLANNED = dataclasses.replace(STATE, stance_plan=None, other_plan=None)


class StateSolver(FakeSolver):
    """The fake solver with the look-ahead entries: its answers are μ + 5 mm ('state_plan')."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.from_state = []

    def validate_state(self, state, walking=None, now=None, max_age=None):
        reason = robot_state.validate(state, WALK.step_duration, CONFIG.falls, 0.15, now,
                                      max_age)
        if reason is None and state.stance_plan is None:
            return 'no_plan'
        return reason

    def solve_from_state_plan(self, mu, sigma, walking, state, distribution=None):
        self.from_state.append((mu, state))
        self.started.release()
        assert self.release.acquire(timeout=5.0)
        return Solution(mu, sigma, mu + 0.005, 0.005, 'state_plan', 5, 0.5, curve(0.1))


def submit(h, mu, state):
    arrival = h.clock()
    return h.dispatcher.submit(None, mu, 0.01, WALK, arrival, arrival + h.deadline,
                               robot_state=state)


def fallbacks(h):
    return {k: v for k, v in h.stats.snapshot().items() if k.startswith('state_fallback.') and v}


@pytest.mark.parametrize('prediction', ['auto', 'state_plan'])
def test_a_valid_state_is_looked_ahead_by_the_worker_even_when_the_periodic_curve_is_cached(
        prediction, harness):
    h = harness(solver=StateSolver(cached=[WALK]), prediction=prediction, state_max_age=0.1)
    state = dataclasses.replace(STATE, stamp=h.clock() - 0.05)
    submit(h, 0.1, state)
    assert h.solver.started.acquire(timeout=5.0)
    assert h.emitted == []                       # the cached periodic curve was not used
    h.solver.release.release()
    assert h.wait_emitted(1) == [(0.1, pytest.approx(0.105), 'state_plan')]
    assert h.solver.from_state == [(0.1, state)] and h.solver.solves == []
    assert fallbacks(h) == {} and h.stats.snapshot().get('state_absent', 0) == 0
    assert h.warnings == []


@pytest.mark.parametrize('state, reason', [
    (dataclasses.replace(STATE, stamp=100.0 - 0.2), 'stale'),
    (dataclasses.replace(STATE, stamp=100.0 + 0.2), 'future_stamp'),
    (dataclasses.replace(STATE, phi=0.3), 'tilt'),
    (dataclasses.replace(STATE, z_rate=math.inf), 'non_finite'),
    (dataclasses.replace(STATE, phase=0.8), 'phase_out_of_range'),
    (dataclasses.replace(UNPLANNED, stance_plan=0.1), 'plan_incomplete'),
    (UNPLANNED, 'no_plan'),                      # valid, but no plan to look ahead on
])
@pytest.mark.parametrize('prediction', ['auto', 'state_plan'])
def test_an_unusable_state_gets_the_periodic_answer_counted_and_warned(
        prediction, state, reason, harness):
    h = harness(solver=StateSolver(cached=[WALK]), prediction=prediction, state_max_age=0.1)
    submit(h, 0.1, state)
    assert h.emitted == [(0.1, 0.1 + OFFSET, 'cache')]     # at once, from the periodic curve
    assert h.solver.from_state == []
    assert fallbacks(h) == {f'state_fallback.{reason}': 1}
    assert h.stats.snapshot().get('state_absent', 0) == 0
    assert len(h.warnings) == 1 and 'periodic gait' in h.warnings[0], h.warnings


def test_a_missing_state_is_warned_under_state_plan(harness):
    h = harness(solver=StateSolver(cached=[WALK]), prediction='state_plan', state_max_age=0.1)
    submit(h, 0.1, None)
    assert h.emitted == [(0.1, 0.1 + OFFSET, 'cache')]
    assert fallbacks(h) == {'state_fallback.missing': 1}
    assert h.stats.snapshot().get('state_absent', 0) == 0
    assert len(h.warnings) == 1 and 'no robot_state received yet' in h.warnings[0]


def test_auto_answers_a_robot_without_states_periodically_counted_but_not_warned(harness):
    h = harness(solver=StateSolver(cached=[WALK]), prediction='auto', state_max_age=0.1)
    for i in range(3):
        submit(h, 0.1 + 0.01 * i, None)
    assert h.emitted == [(pytest.approx(mu), pytest.approx(mu + OFFSET), 'cache')
                         for mu in (0.1, 0.11, 0.12)]
    assert h.solver.from_state == [] and h.solver.started.acquire(timeout=0.0) is False
    assert h.stats.snapshot()['state_absent'] == 3
    assert fallbacks(h) == {} and h.warnings == []
    # Once the robot publishes a valid state, auto looks ahead from it.
    submit(h, 0.2, dataclasses.replace(STATE, stamp=h.clock()))
    assert h.solver.started.acquire(timeout=5.0)
    h.solver.release.release()
    assert h.wait_emitted(4)[-1] == (0.2, pytest.approx(0.205), 'state_plan')


def test_auto_a_state_gone_stale_or_tilted_falls_back_with_one_warning_per_period(harness):
    h = harness(solver=StateSolver(cached=[WALK]), prediction='auto', state_max_age=0.1)
    # node.warn_rate_limit 10 s: one warning per reason per 10 s
    h.dispatcher.log = Log(warning=h.warnings.append, period=lambda: 10.0, count=h.stats.add,
                           clock=h.clock)
    state = dataclasses.replace(STATE, stamp=h.clock())
    submit(h, 0.1, state)                                   # fresh: looked ahead
    assert h.solver.started.acquire(timeout=5.0)
    h.solver.release.release()
    assert h.wait_emitted(1) == [(0.1, pytest.approx(0.105), 'state_plan')]
    h.clock.now += 0.5                                      # no newer state: stale now
    for i in range(3):
        submit(h, 0.2, state)
        h.clock.now += 1.0
    assert h.emitted[1:] == [(0.2, 0.2 + OFFSET, 'cache')] * 3
    assert fallbacks(h) == {'state_fallback.stale': 3}
    assert [w for w in h.warnings if 'older than' in w] == h.warnings and len(h.warnings) == 1
    tilted = dataclasses.replace(state, phi=CONFIG.falls.phi_limit + 0.01, stamp=h.clock())
    for i in range(3):
        submit(h, 0.3, tilted)
    assert h.emitted[4:] == [(0.3, 0.3 + OFFSET, 'cache')] * 3
    assert fallbacks(h) == {'state_fallback.stale': 3, 'state_fallback.tilt': 3}
    assert len(h.warnings) == 2 and 'falls.phi_limit' in h.warnings[1]     # one per reason
    h.clock.now += 10.0                                     # a period later: warned again
    submit(h, 0.3, dataclasses.replace(tilted, stamp=h.clock()))
    assert len(h.warnings) == 3 and '(2 more since the last report)' in h.warnings[2]
    assert h.solver.from_state == [(0.1, state)] and h.stats.snapshot().get('state_absent', 0) == 0


def test_periodic_prediction_ignores_a_state(harness):
    h = harness(solver=StateSolver(cached=[WALK]))
    submit(h, 0.1, dataclasses.replace(STATE, stamp=h.clock()))
    submit(h, 0.2, None)
    assert h.emitted == [(0.1, 0.1 + OFFSET, 'cache'), (0.2, 0.2 + OFFSET, 'cache')]
    assert h.solver.from_state == [] and h.warnings == []
    assert fallbacks(h) == {} and h.stats.snapshot().get('state_absent', 0) == 0


def test_a_state_deadline_miss_gets_the_periodic_fallback(harness):
    h = harness(solver=StateSolver(cached=[WALK]), prediction='auto', state_max_age=0.1)
    submit(h, 0.1, dataclasses.replace(STATE, stamp=h.clock()))
    assert h.solver.started.acquire(timeout=5.0)
    h.clock.now += 0.5
    h.dispatcher.answer_overdue()
    assert h.emitted == [(0.1, 0.1 + OFFSET, 'fallback_cache')]
    h.solver.release.release()


@pytest.mark.parametrize('prediction', ['oracle', 'state', 'ensemble', 'walked'])
def test_the_dispatcher_refuses_an_unknown_prediction(prediction):
    with pytest.raises(ValueError):
        Harness(StateSolver(), prediction=prediction)


LABELS = st.sampled_from(inputs.STATE_LABELS + ('', 'pitch', 'z ', 'Z'))
NUMBERS = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                    st.sampled_from([0.0, 1.0, -0.0, 1e308, -1e308, 5e-324]))


@settings(max_examples=300, deadline=None, derandomize=True)
@given(pairs=st.lists(st.tuples(LABELS, NUMBERS), max_size=14),
       extra_values=st.integers(-1, 1), arrival=NUMBERS, ros_now=NUMBERS)
def test_any_state_message_gets_a_state_or_a_reason_and_any_state_a_verdict(
        pairs, extra_values, arrival, ros_now):
    msg = message(pairs)
    if extra_values > 0:
        msg.data = msg.data + [0.0]
    elif extra_values < 0 and msg.data:
        msg.data = msg.data[:-1]
    checked = inputs.parse_robot_state(msg, arrival, ros_now)
    if isinstance(checked, inputs.Rejection):
        assert f'rejected.{checked.reason}' in inputs.COUNTERS and checked.message
        return
    assert isinstance(checked, RobotState)
    reason = robot_state.validate(checked, WALK.step_duration, CONFIG.falls, 0.15,
                                  now=arrival, max_age=0.1)
    assert reason is None or reason in robot_state.REASONS
