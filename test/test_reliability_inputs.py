"""Hostile input, property-based: every field of the three input messages, against one node.

Hypothesis draws short sequences of surface estimates (PoseWithCovarianceStamped:
stamp, frame id, position, orientation, all 36 covariance entries) and walking
parameters (Float64MultiArray: dims with labels, sizes and strides, data_offset,
data) with NaN, ±inf, huge, negative and subnormal values, empty, very long and
unicode frame ids, random or going-back stamps, wrong sizes and labels; and
touchdowns (PointStamped) for the last estimate or for nothing, with NaN/inf,
absurd or plausible heights, repeated (duplicates) and in bursts. They go
over DDS to one shared in-process node (the harness of ``support.inprocess``),
one message at a time. Invariants after every message:

- the outcome is the one an independent reading of the input contract predicts
  (``expected_estimate`` / ``expected_walking`` / ``expected_touchdown``): the
  ``rejected.<reason>`` or ``passthrough.<reason>`` counter of that reason goes up
  by one and no other; an accepted estimate is answered once;
- nothing non-finite is ever published, and a correction stays within the
  support of the distribution the sensor model gives (|z − (μ + b)| ≤ n c σ; b = 0,
  c = 1 until it has learned), and the model's b, c and their sd stay finite;
- every estimate is accounted for (answered, superseded or rejected), the sum of
  the ``rejected.*`` counters is ``rejected_total``, no callback error, no
  non-finite result, the worker alive; at the end the node still answers a
  valid estimate.

``make test`` runs a derandomised profile sized for about half a minute; the
stress profile (``make stress``) runs more examples with a random seed.
"""

import collections
import math
import os
import random
import time

from geometry_msgs.msg import PointStamped, PoseWithCovarianceStamped
from hypothesis import HealthCheck, given, note, seed, settings, strategies as st
import pytest
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from std_srvs.srv import Trigger

from ground_height_corrector.model import params
from ground_height_corrector.model.params import WALKING_FIELDS
from ground_height_corrector.ros import inputs
from ground_height_corrector.ros import parameters as rosparams
from ground_height_corrector import sensor_model
from ground_height_corrector.runtime import feedback
from support.figures import FIGURES, register_figures
from support.inprocess import call_service, graph
from support.messages import MU, assert_finite, estimate, walking

pytestmark = [pytest.mark.ros, pytest.mark.slow]

INT32 = (-2 ** 31, 2 ** 31 - 1)
UINT32_MAX = 2 ** 32 - 1
WAIT = 3.0                  # [s] for one message to be handled (a few ms when idle)
ANSWER_WAIT = 15.0          # [s] for an answer: a full solve on a loaded machine, or the deadline

# -- strategies ------------------------------------------------------------------------------
SPECIAL = [0.0, -0.0, math.nan, -math.nan, math.inf, -math.inf, 1e308, -1e308,
           1.7976931348623157e308, 5e-324, -5e-324, 2.2250738585072014e-308, 1e-300, -1.0, 1e30]
_CONFIG = params.load_config()
hostile_float = st.one_of(st.sampled_from(SPECIAL), st.floats(allow_nan=True, allow_infinity=True))
plausible = st.floats(-2.0, 2.0, allow_nan=False)
coordinate = st.one_of(plausible, plausible, plausible, hostile_float)
variance = st.one_of(
    st.floats(1e-8, _CONFIG.node.max_variance),                           # solvable
    st.floats(1e-8, _CONFIG.node.max_variance),
    st.floats(1e-12, 1e-8),                                 # tiny σ, includes < min_sigma²
    st.floats(0.01, 1e6), st.floats(-1e6, 0.0), hostile_float)
frame_id = st.one_of(
    st.just('map'), st.just('map'), st.just(''),
    st.text(min_size=1, max_size=40),                       # unicode, control characters
    st.sampled_from(['\x00', '\x00map', 'map\x00junk']),     # a ROS string ends at a NUL
    st.integers(1000, 100_000).map(lambda n: 'f' * n))      # very long
next_stamp_delta = st.tuples(st.integers(0, 3), st.integers(0, 999_999_999))
absolute_stamp = st.tuples(st.integers(*INT32), st.integers(0, UINT32_MAX))


def _nominal_covariance():
    cov = [0.0] * 36
    for i, value in ((0, 4e-4), (7, 4e-4), (21, 1e-3), (28, 1e-3), (35, 1e-3)):
        cov[i] = value
    return cov


@st.composite
def covariances(draw):
    """36 entries: nominal, with a few replaced (covariance[14] is σ² on its own)."""
    kind = draw(st.sampled_from(['nominal', 'nominal', 'patched', 'random', 'zeros',
                                 'unknown']))
    if kind == 'random':
        cov = draw(st.lists(hostile_float, min_size=36, max_size=36))
    elif kind == 'zeros':
        cov = [0.0] * 36
    else:
        cov = _nominal_covariance()
        if kind == 'patched':
            for index, value in draw(st.lists(st.tuples(st.integers(0, 35), hostile_float),
                                              min_size=1, max_size=4)):
                cov[index] = value
        if kind == 'unknown':
            cov[0] = -1.0
    if kind != 'zeros' and draw(st.booleans()):
        cov[14] = draw(variance)
    return cov


FIELDS = ('stamp', 'frame_id', 'x', 'y', 'z', 'orientation', 'covariance', 'variance')


@st.composite
def estimates(draw, last_stamp):
    """Draw a PoseWithCovarianceStamped: valid, hostile in one field, or in any field.

    Stamps mostly move on from the last accepted one (equal is allowed), sometimes
    jump anywhere in the int32/uint32 range (backwards, or far ahead).
    """
    mode = draw(st.sampled_from(['valid', 'one_field', 'one_field', 'any']))
    hostile = set(FIELDS) if mode == 'any' else (
        {draw(st.sampled_from(FIELDS))} if mode == 'one_field' else set())

    def pick(field, nice, bad):
        return draw(bad if field in hostile else nice)

    if 'stamp' in hostile and draw(st.booleans()):
        sec, nanosec = draw(absolute_stamp)
    else:
        d_sec, nanosec = draw(next_stamp_delta)
        sec = min(INT32[1], last_stamp[0] + d_sec)
        if sec == last_stamp[0]:
            nanosec = min(UINT32_MAX, max(nanosec, last_stamp[1]))
    msg = PoseWithCovarianceStamped()
    msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
    msg.header.frame_id = pick('frame_id', st.sampled_from(['map', 'odom', 'base_footprint']),
                               frame_id)
    pose = msg.pose.pose
    pose.position.x = pick('x', plausible, coordinate)
    pose.position.y = pick('y', plausible, coordinate)
    pose.position.z = pick('z', st.floats(-1.0, 1.0), st.one_of(st.floats(-1.0, 1.0),
                                                                hostile_float))
    quaternion = pick('orientation', st.just((0.0, 0.0, 0.0, 1.0)),
                      st.tuples(coordinate, coordinate, coordinate, coordinate))
    pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w = quaternion
    cov = draw(covariances()) if 'covariance' in hostile else _nominal_covariance()
    if 'variance' in hostile:
        cov[14] = draw(variance)
    elif 'covariance' not in hostile:
        cov[14] = draw(st.floats(1e-8, _CONFIG.node.max_variance))
    msg.pose.covariance = [float(v) for v in cov]
    return msg


LABELS = st.one_of(st.sampled_from(WALKING_FIELDS), st.sampled_from(WALKING_FIELDS),
                   st.just(''), st.text(max_size=20),
                   st.sampled_from(WALKING_FIELDS).map(lambda label: label + '\x00junk'))
SIZES = st.one_of(st.just(1), st.just(1), st.just(0), st.integers(0, UINT32_MAX))
VALID_RANGES = {'step_length': (0.2, 0.5), 'step_duration': (0.5, 1.2),
                'swing_height': (0.01, 0.08), 'double_support_ratio': (0.1, 0.3)}
walking_value = st.one_of(st.floats(0.0, 1.5), hostile_float, st.floats(-10.0, 10.0))


@st.composite
def walking_messages(draw):
    """Draw a Float64MultiArray of walking parameters: well-formed or broken anywhere."""
    msg = Float64MultiArray()
    form = draw(st.integers(0, 3))
    if form < 2:                                # well-formed: plausible or hostile values
        names = ['step_length', 'step_duration', 'swing_height']
        if draw(st.booleans()):
            names.append('double_support_ratio')
        names = draw(st.permutations(names))
        if form == 0:
            values = [round(draw(st.floats(*VALID_RANGES[n])), 3) for n in names]
        else:
            values = [draw(st.one_of(st.floats(*VALID_RANGES[n]), walking_value))
                      for n in names]
        return walking(labels=names, data=values)
    n_dims = draw(st.one_of(st.integers(0, 6), st.integers(0, 6), st.integers(7, 300)))
    msg.layout.dim = [MultiArrayDimension(label=draw(LABELS), size=draw(SIZES),
                                          stride=draw(SIZES)) for _ in range(n_dims)]
    n_data = draw(st.one_of(st.just(n_dims), st.just(n_dims), st.integers(0, 300)))
    msg.data = [float(draw(walking_value)) for _ in range(n_data)]
    msg.layout.data_offset = draw(st.one_of(st.just(0), st.just(0), st.just(0),
                                            st.integers(0, UINT32_MAX)))
    return msg


# -- oracle: the input contract, read independently of ros/inputs.py -------------------------
def expected_estimate(msg, *, last_stamp_ns, max_variance, min_sigma, unknown='reject',
                      backwards_before=0, reset_after=0):
    """Predict ('reject' | 'passthrough' | 'solve', reason or None, σ) for an estimate.

    The order of the checks is part of the contract (``inputs.check_estimate``): the
    first problem found is the one counted. A ROS string ends at its first NUL on the
    way through the middleware, so the node sees the frame id up to there.
    """
    stamp = msg.header.stamp.sec * 10 ** 9 + msg.header.stamp.nanosec
    pose = msg.pose.pose
    cov = list(msg.pose.covariance)
    finite = math.isfinite
    if msg.header.frame_id.split('\x00', 1)[0] == '':
        return 'reject', 'empty_frame_id', None
    if msg.header.stamp.nanosec >= 10 ** 9:
        return 'reject', 'invalid_stamp', None
    if last_stamp_ns is not None and stamp < last_stamp_ns and not (
            reset_after and backwards_before + 1 >= reset_after):
        return 'reject', 'stamp_backwards', None      # else: a clock reset, accepted
    if not finite(pose.position.z):
        return 'reject', 'non_finite_height', None
    if not all(map(finite, (pose.position.x, pose.position.y, pose.orientation.x,
                            pose.orientation.y, pose.orientation.z, pose.orientation.w))):
        return 'reject', 'non_finite_pose', None
    if not finite(cov[14]):
        return 'reject', 'non_finite_variance', None
    if not all(map(finite, cov)):
        return 'reject', 'non_finite_covariance', None
    if cov[0] == -1.0:
        if unknown == 'passthrough':
            return 'passthrough', 'unknown_covariance', 0.0
        return 'reject', 'unknown_covariance', None
    if all(v == 0.0 for v in cov):
        return 'passthrough', 'covariance_all_zero', 0.0
    if cov[14] < 0.0:
        return 'reject', 'negative_variance', None
    if cov[14] > max_variance:
        return 'reject', 'variance_too_large', None
    if cov[14] == 0.0:
        return 'passthrough', 'zero_variance', 0.0
    sigma = math.sqrt(cov[14])
    return 'solve', None, sigma          # σ < min_sigma: answered with μ (|z − μ| = 0)


def expected_walking(msg, config):
    """Predict ('reject', reason) | ('apply', updates) | ('unchanged', None)."""
    dims, data = list(msg.layout.dim), list(msg.data)
    if len(dims) != len(data) or msg.layout.data_offset != 0 or any(d.size > 1 for d in dims):
        return 'reject', 'walking_wrong_size'
    labels = [d.label.split('\x00', 1)[0] for d in dims]     # as the node receives them
    if any(label not in WALKING_FIELDS for label in labels):
        return 'reject', 'walking_unknown_label'
    if len(set(labels)) != len(labels):
        return 'reject', 'walking_duplicate_label'
    if any(name not in labels for name in ('step_length', 'step_duration', 'swing_height')):
        return 'reject', 'walking_missing_label'
    current = {f: getattr(config.walking, f) for f in WALKING_FIELDS}
    updates = [(f'walking.{name}', value) for name, value in zip(labels, data)
               if not value == current[name]]
    if not updates:
        return 'unchanged', None
    try:
        rosparams.validate_update(config, updates)   # the one validation, schema + consistency
    except params.ConfigError:
        return 'reject', 'walking_out_of_range'
    return 'apply', updates


# -- the shared node -------------------------------------------------------------------------
REASON_KEYS = ([f'rejected.{r}' for r in inputs.REJECT_REASONS + inputs.WALKING_REASONS
                + ('parameter_update',)]
               + [f'passthrough.{r}' for r in inputs.PASSTHROUGH_REASONS])
ESTIMATE_REJECTS = [f'rejected.{r}' for r in inputs.REJECT_REASONS]


# Touchdowns: the residual to the estimate's μ (plausible, absurd, or hostile).
PAIRING_MAX_AGE = _CONFIG.sensor_model.pairing_max_age
residual = st.one_of(st.floats(-0.03, 0.03), st.floats(-0.03, 0.03), st.floats(-1.0, 1.0),
                     hostile_float)


@st.composite
def touchdowns(draw):
    """(kind, message fields): for the session's last estimate, or matching nothing."""
    kind = draw(st.sampled_from(['last', 'last', 'last', 'other']))
    if kind == 'last':
        return 'last', draw(residual), None, None
    return 'other', draw(hostile_float), draw(frame_id), draw(absolute_stamp)


def expected_touchdown(frame, stamp, z, pairable, max_residual):
    """Predict the touchdown counter that moves: ``rejected.<reason>`` or a touchdowns_* key.

    ``pairable``: the μ of the estimate (frame, stamp) if the node recorded it and no
    touchdown used it yet, 'used' if one did, None if it recorded none.
    """
    if frame.split('\x00', 1)[0] == '':
        return 'rejected.touchdown_empty_frame_id'
    if stamp[1] >= 10 ** 9:
        return 'rejected.touchdown_invalid_stamp'
    if not math.isfinite(z):
        return 'rejected.touchdown_non_finite'
    if pairable is None:
        return 'touchdowns_unpaired'
    if pairable == 'used':
        return 'rejected.touchdown_duplicate'
    if not abs(z - pairable) <= max_residual:
        return 'rejected.touchdown_absurd'
    return 'touchdowns_paired'


TOUCHDOWN_KEYS = ['touchdowns_paired', 'touchdowns_unpaired'] + [
    f'rejected.{r}' for r in feedback.REJECTED]


class Session:
    """One node for every example; tracks what the node must have seen so far."""

    def __init__(self, g):
        self.g = g
        self.last_stamp = (10, 0)
        self.last_stamp_ns = None
        self.backwards_run = 0          # stamp_backwards rejections in a row
        self.tally = collections.Counter()
        self.examples = 0
        self.messages = 0
        self.resends = 0
        self.max_frame = 0
        self.profile = ''
        self.t0 = None
        self.failed = False
        self.last_estimate = None       # (frame as the node sees it, stamp) recorded last
        # A replica of what the sensor model keeps to pair with (sensor_model.py: the
        # last ESTIMATES_PER_FRAME per frame, MAX_FRAMES frames, least recently used
        # dropped): frame -> {stamp: [μ, used by a touchdown, time recorded]}.
        self.book = collections.OrderedDict()
        self.bursts = 0
        self.start = self.counts()

    def counts(self):
        return self.g.node.stats.snapshot()

    def next_stamp(self):
        """Return a stamp the node accepts (not before the last accepted one); note it."""
        sec, nanosec = self.last_stamp
        stamp = (sec + 1, 0) if sec < INT32[1] else (sec, min(999_999_999, nanosec + 1))
        self.last_stamp = stamp
        self.backwards_run = 0
        self.last_stamp_ns = stamp[0] * 10 ** 9 + stamp[1]
        return stamp

    def answer(self, timeout=ANSWER_WAIT, **kwargs):
        """Send a valid estimate (next stamp, unique x); return its correction."""
        self.marker = getattr(self, 'marker', 0) + 1
        x = 1e4 + self.marker                     # the stamp alone may repeat (at int32 max)
        msg = estimate(stamp=self.next_stamp(), x=x, **kwargs)
        stamp = (msg.header.stamp.sec, msg.header.stamp.nanosec)
        probe = self.g.probe

        def found():
            return next((m for _, m in probe.outputs if m.pose.pose.position.x == x
                         and (m.header.stamp.sec, m.header.stamp.nanosec) == stamp), None)
        self.g.send(msg)
        return probe.wait_for(found, timeout)

    def wait_counts(self, predicate, timeout):
        end = time.monotonic() + timeout
        while True:
            counts = self.counts()
            if predicate(counts):
                return counts
            if time.monotonic() > end:
                return None
            time.sleep(0.001)

    def publish_handled(self, publish, key, before):
        """Publish, wait until the node has handled it (its ``key`` counter moved)."""
        for attempt in range(3):           # best effort: a rare lost sample is sent again
            publish()
            counts = self.wait_counts(lambda c: c.get(key, 0) > before[key], WAIT)
            if counts is not None:
                return counts
            self.resends += 1
        raise AssertionError(f'{key} did not move: the node did not handle the message')

    def send_estimate(self, msg):
        g = self.g
        config = g.node.config
        before = self.counts()
        frame = msg.header.frame_id.split('\x00', 1)[0]      # as the node receives it
        outcome, reason, sigma = expected_estimate(
            msg, last_stamp_ns=self.last_stamp_ns, max_variance=config.node.max_variance,
            min_sigma=config.solver.min_sigma, unknown=config.node.unknown_covariance,
            backwards_before=self.backwards_run, reset_after=config.node.stamp_reset_after)
        n_out = len(g.probe.outputs)
        self.publish_handled(lambda: g.probe.estimates.publish(msg), 'estimates', before)
        self.messages += 1
        self.max_frame = max(self.max_frame, len(msg.header.frame_id))
        if outcome == 'reject':
            self.backwards_run += reason == 'stamp_backwards'
            key = f'rejected.{reason}'
            after = self.wait_counts(lambda c: c.get(key, 0) > before.get(key, 0), WAIT)
            assert after is not None, (f'expected {key}', self.delta(before, self.counts()),
                                       msg)
        else:
            after = self.wait_counts(lambda c: c['published'] > before['published'],
                                     ANSWER_WAIT)
            assert after is not None, (f'expected an answer ({outcome}, {reason})',
                                       self.delta(before, self.counts()), msg)
            self.backwards_run = 0
            stamp = msg.header.stamp
            self.last_stamp = (stamp.sec, stamp.nanosec)
            self.last_stamp_ns = stamp.sec * 10 ** 9 + stamp.nanosec
            # Its own answer: same stamp and x (a resent copy may be answered as well, and
            # that second answer can arrive after the next estimate was sent).
            key = (stamp.sec, stamp.nanosec, msg.pose.pose.position.x)
            out = g.probe.wait_for(lambda: next(
                (m for _, m in reversed(g.probe.outputs[n_out:])
                 if (m.header.stamp.sec, m.header.stamp.nanosec,
                     m.pose.pose.position.x) == key), None), WAIT)
            assert_finite(out)
            z, mu = out.pose.pose.position.z, msg.pose.pose.position.z
            if outcome == 'passthrough':
                assert z == mu, (z, mu)
            else:
                n_sigma = config.solver.n_sigma
                b, c = g.node.feedback.model.bias_scale(frame)
                # Doubles: μ + b and then + δ each round to the grid of |μ| (0.03 m at 1e14 m).
                rounding = 4 * math.ulp(abs(mu) + 1.0)
                assert abs(z - (mu + b)) <= n_sigma * c * sigma + 1e-9 + rounding, (
                    z, mu, b, c, sigma)
                self.record(frame, (stamp.sec, stamp.nanosec), mu)
            key = f'passthrough.{reason}' if outcome == 'passthrough' else None
        delta = self.delta(before, after)
        expected = {key: 1} if key else {}
        assert delta == expected, (outcome, reason, delta, msg)
        self.tally[key or 'solved'] += 1
        self.check_invariants()

    def send_walking(self, msg):
        g = self.g
        before = self.counts()
        outcome, detail = expected_walking(msg, g.node.config)
        after = self.publish_handled(lambda: g.probe.walking.publish(msg), 'walking_messages',
                                     before)
        self.messages += 1
        delta = self.delta(before, after)
        if outcome == 'reject':
            assert delta == {f'rejected.{detail}': 1}, (detail, delta, msg)
            self.tally[f'rejected.{detail}'] += 1
        else:
            assert delta == {}, (outcome, delta, msg)
            assert after['walking_updates'] == before['walking_updates'] + (
                outcome == 'apply'), (outcome, msg)
            if outcome == 'apply':
                walking_now = g.node.config.walking
                for name, value in detail:
                    assert getattr(walking_now, name.split('.', 1)[1]) == value
            self.tally[f'walking_{outcome}'] += 1
        self.check_invariants()

    def send_touchdown(self, drawn, burst=1):
        """One touchdown (``burst`` copies at once: the first counts, the rest duplicates)."""
        kind, value, frame, stamp = drawn
        if kind == 'last' and self.last_estimate is None:
            kind, frame, stamp = 'other', 'map', (1, 0)
        if kind == 'last':
            frame, stamp = self.last_estimate
            z = self.book[frame][stamp][0] + value
        else:
            z = value
        key = (frame.split('\x00', 1)[0], stamp)
        entry = self.book.get(key[0], {}).get(stamp)
        pairable = None if entry is None else 'used' if entry[1] else entry[0]
        if entry is not None and time.monotonic() - entry[2] > 0.8 * PAIRING_MAX_AGE:
            pairable = 'unknown'          # late by now, or about to be
        msg = PointStamped()
        msg.header.frame_id = frame
        msg.header.stamp.sec, msg.header.stamp.nanosec = stamp
        msg.point.z = z
        g = self.g
        before = self.counts()
        expected = None if pairable == 'unknown' else expected_touchdown(
            frame, stamp, z, pairable, g.node.config.sensor_model.max_residual)
        if pairable == 'unknown':
            after = self.publish_handled(lambda: g.probe.touchdowns.publish(msg), 'touchdowns',
                                         before)
            delta = self.delta(before, after, TOUCHDOWN_KEYS)
            assert sum(delta.values()) == 1, (delta, msg)
            entry[1] = True
            self.check_invariants()
            return
        if burst == 1:
            after = self.publish_handled(lambda: g.probe.touchdowns.publish(msg), 'touchdowns',
                                         before)
            delta = self.delta(before, after, TOUCHDOWN_KEYS)
            assert delta == {expected: 1}, (expected, delta, msg)
        else:
            self.bursts += 1
            for _ in range(burst):           # at about 1 kHz
                g.probe.touchdowns.publish(msg)
                time.sleep(0.001)
            # Best effort may drop some of a burst; every one handled is counted once.
            time.sleep(0.05)
            after = self.wait_counts(lambda c: c['touchdowns'] - before['touchdowns'] >= burst,
                                     WAIT) or self.counts()
            handled = after['touchdowns'] - before['touchdowns']
            delta = self.delta(before, after, TOUCHDOWN_KEYS)
            assert 1 <= handled <= burst and sum(delta.values()) == handled, (delta, msg)
            if expected == 'touchdowns_paired' or expected == 'rejected.touchdown_absurd':
                assert delta.get(expected) == 1 and delta.get(
                    'rejected.touchdown_duplicate', 0) == handled - 1, (expected, delta, msg)
            else:
                assert delta == {expected: handled}, (expected, delta, msg)
        if expected in ('touchdowns_paired', 'rejected.touchdown_absurd'):
            entry[1] = True
        self.messages += 1
        self.tally[expected] += 1
        values = g.node.feedback.values()
        assert all(values[k] is None or math.isfinite(values[k]) for k in (
            'sensor_model_bias_m', 'sensor_model_scale', 'sensor_model_bias_sd_m',
            'sensor_model_scale_sd')), values
        self.check_invariants()

    def record(self, frame, stamp, mu):
        """Mirror SensorModel.record_estimate of a solvable estimate (see ``book``)."""
        pending = self.book.pop(frame, None)
        if pending is None:
            pending = collections.OrderedDict()
            if len(self.book) >= sensor_model.MAX_FRAMES:
                self.book.popitem(last=False)
        self.book[frame] = pending
        old = pending.get(stamp)
        if old is not None and old[1]:
            return                        # refused: a touchdown used that stamp already
        pending[stamp] = [mu, False, time.monotonic()]
        pending.move_to_end(stamp)
        while len(pending) > sensor_model.ESTIMATES_PER_FRAME:
            pending.popitem(last=False)
        self.last_estimate = (frame, stamp)

    @staticmethod
    def delta(before, after, keys=None):
        return {k: after.get(k, 0) - before.get(k, 0) for k in (keys or REASON_KEYS)
                if after.get(k, 0) != before.get(k, 0)}

    def check_invariants(self):
        d = self.g.diag()
        assert d['rejected_total'] == sum(v for k, v in d.items() if k.startswith('rejected.'))
        assert d['callback_errors'] == 0 and d['non_finite_results'] == 0, d
        assert d['worker_alive'] and d['worker_faults'] == 0, d
        counts = self.counts()
        rejected = sum(counts[k] for k in ESTIMATE_REJECTS)     # every answer was awaited
        assert counts['estimates'] == counts['published'] + counts['superseded'] + rejected


@pytest.fixture(scope='module')
def session(request):
    register_figures(request.config)
    with graph(overrides={'node.warn_rate_limit': 5.0}) as g:
        s = Session(g)
        yield s
        # The node still answers a valid estimate, with the default walking parameters.
        g.set_walking(step_length=0.35, step_duration=0.8, swing_height=0.03,
                      double_support_ratio=0.2)
        assert_finite(s.answer())
        # The hostile touchdowns may have taught the sensor model any bias in bounds (that
        # is its job); forgotten, the answer is the model's correction above μ again.
        assert call_service(g, Trigger, '/ground_height_corrector/reset_sensor_model',
                            Trigger.Request()).success
        out = s.answer()
        assert out.pose.pose.position.z > MU
        for _, msg in g.probe.outputs:
            assert_finite(msg)
        if not s.examples:
            return
        end = s.counts()
        rejected = {k.split('.', 1)[1]: end[k] - s.start.get(k, 0) for k in REASON_KEYS
                    if end[k] - s.start.get(k, 0)}
        FIGURES.record(
            f'hostile input (hypothesis, {s.profile})', not s.failed,
            examples=s.examples, messages=s.messages,
            estimates=end['estimates'] - s.start['estimates'],
            walking_messages=end['walking_messages'] - s.start['walking_messages'],
            answered=end['published'] - s.start['published'],
            rejected_and_passthrough_by_reason='; '.join(
                f'{k} {v}' for k, v in sorted(rejected.items())),
            walking='; '.join(f'{k} {v}' for k, v in sorted(s.tally.items())
                              if k.startswith('walking_')),
            touchdowns='; '.join(f'{k} {v}' for k, v in sorted(s.tally.items())
                                 if 'touchdown' in k) + f'; bursts of 8: {s.bursts}',
            non_finite_published=0, longest_frame_id=s.max_frame, resent=s.resends,
            seconds=round(time.monotonic() - s.t0, 1))


def _run(session, data, profile, reproduce=None):
    session.examples += 1
    session.profile = profile
    if session.t0 is None:
        session.t0 = time.monotonic()
    try:
        for _ in range(data.draw(st.integers(1, 4), label='messages')):
            kind = data.draw(st.integers(0, 5), label='kind')
            if kind == 0:
                session.send_walking(data.draw(walking_messages(), label='walking'))
            elif kind == 1:
                burst = data.draw(st.sampled_from([1, 1, 1, 1, 8]), label='burst')
                session.send_touchdown(data.draw(touchdowns(), label='touchdown'), burst)
            else:
                session.send_estimate(data.draw(estimates(session.last_stamp),
                                                label='estimate'))
    except AssertionError:
        session.failed = True
        if reproduce:
            note(f'reproduce this run with: {reproduce}')
        raise


COMMON = dict(deadline=None, database=None, print_blob=True,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                     HealthCheck.large_base_example])


@settings(max_examples=1500, derandomize=True, **COMMON)
@given(data=st.data())
def test_hostile_inputs(session, data):
    _run(session, data, 'make test: 1500 examples, derandomised')


# The stress profile draws from a random seed, shown in the figures and on a failure;
# GHC_HYPOTHESIS_SEED=<seed> make stress repeats that run.
SEED_ENV = 'GHC_HYPOTHESIS_SEED'
STRESS_SEED = int(os.environ.get(SEED_ENV) or random.SystemRandom().randrange(2 ** 32))


@pytest.mark.stress
@seed(STRESS_SEED)
@settings(max_examples=10000, **COMMON)
@given(data=st.data())
def test_hostile_inputs_stress(session, data):
    _run(session, data, f'stress: 10000 examples, random seed {STRESS_SEED}',
         reproduce=f'{SEED_ENV}={STRESS_SEED} make stress')


# -- regressions and known gaps, on the same node ------------------------------------------
def test_warning_then_error_through_the_rate_limited_warners(session):
    """A WARN, then an ERROR, then a WARN: each warner has its own rclpy logger object.

    rclpy remembers the severity of a call site per logger object and raises
    ValueError when it changes; with one logger object for both warners the first
    worker fault after any warning raised in the fault path and killed the worker.
    """
    log = session.g.node.log
    assert log.warn('regression.warn', 'reliability suite: a warning')
    assert log.error('regression.error', 'reliability suite: an error (expected)')
    assert log.warn('regression.warn.2', 'reliability suite: a warning again')


def test_large_sigma_is_corrected(session):
    g = session.g
    before = g.diag()
    out = session.answer(variance=0.05 ** 2)
    after = g.diag()
    assert after['worker_faults'] == before['worker_faults']
    assert after['callback_errors'] == before['callback_errors']
    assert out.pose.pose.position.z != MU
