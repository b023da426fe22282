"""Value checks shared by every entry point: the node's input messages and the command line.

A check returns None or a :class:`Rejection` (a reason key and a message); the node
counts the reason as ``rejected.<reason>`` and logs the message, the command line
prints it as one ``error:`` line (:func:`require` raises it as a ConfigError). The
node's messages name the message field, the command line's name the flag.
"""

from __future__ import annotations

import dataclasses
import math

from ground_height_corrector.model.params import ConfigError

# [m] Heights a person types on the command line are checked against this: beyond it
# float64 rounds a micrometre correction away (the spacing of doubles near 1e9 m is
# 1.2e-7 m). The node takes any finite height: a frame's origin is the publisher's choice.
TYPED_HEIGHT_LIMIT = 1e9
MAX_GRID_POINTS = 100_001       # z values of one study: more would exhaust the memory


@dataclasses.dataclass(frozen=True)
class Rejection:
    """Why an input was not used: a counter key and a message for the log."""

    reason: str
    message: str


def require(*problems: Rejection | None) -> None:
    """Raise the first problem as a ConfigError (the command line's one error line)."""
    for problem in problems:
        if problem is not None:
            raise ConfigError(problem.message)


def height(mu: float, what: str = 'surface estimate height (position.z)',
           limit: float = math.inf) -> Rejection | None:
    """Check a perceived height μ [m]: finite (and within ±``limit``)."""
    if not math.isfinite(mu):
        return Rejection('non_finite_height', f'{what} is {mu}')
    if abs(mu) > limit:
        return Rejection('height_out_of_range',
                         f'{what} = {mu:g} m is beyond ±{limit:g} m, where float64 rounding '
                         'swallows the correction')
    return None


def finite_variance(variance: float, what: str = 'surface estimate variance (covariance[14])'
                    ) -> Rejection | None:
    """σ² must be a number (checked before the rest of the covariance)."""
    if not math.isfinite(variance):
        return Rejection('non_finite_variance', f'{what} is {variance}')
    return None


def variance(value: float, max_variance: float, what: str = 'surface estimate variance',
             field: str = ' (covariance[14])') -> Rejection | None:
    """Check a finite σ² [m²]: not negative, not above ``node.max_variance``."""
    if value < 0.0:
        return Rejection('negative_variance', f'{what}{field} is negative: {value}')
    if value > max_variance:
        return Rejection('variance_too_large',
                         f'{what} {value:g} m^2 (σ = {math.sqrt(value):.3g} m) exceeds '
                         f'node.max_variance = {max_variance:g} m^2')
    return None


def sigma(value: float, max_variance: float, what: str = '--sigma') -> Rejection | None:
    """Check a typed standard deviation σ [m]: finite, >= 0, σ² as the node accepts it."""
    problem = finite_variance(value, what)
    if problem is None and value < 0.0:
        return Rejection('negative_variance', f'{what} = {value:g} m must be >= 0')
    if problem is None and value > math.sqrt(max_variance):    # σ = √max passes, rounded
        return variance(value * value, max_variance, f'{what} = {value:g} m: variance', '')
    return problem


def numbers(text: str, what: str, kind: type = float) -> tuple:
    """Parse '0.25,0.3' -> (0.25, 0.3): finite numbers of ``kind`` (float or int), one or more."""
    values = []
    for item in (part.strip() for part in str(text).split(',')):
        if not item:
            continue
        try:
            value = kind(item)
        except ValueError:
            noun = 'an integer' if kind is int else 'a number'
            raise ConfigError(f'{what}: {item!r} is not {noun}') from None
        if kind is float and not math.isfinite(value):
            raise ConfigError(f'{what}: {item!r} is not a finite number')
        values.append(value)
    if not values:
        raise ConfigError(f'{what}: expected comma-separated values, got {text!r}')
    return tuple(values)


def grid(z_min: float, z_max: float, z_step: float, what: str = '--z') -> int:
    """Check a study grid z_min ... z_max in steps of z_step [m]; return its point count."""
    for name, value in (('min', z_min), ('max', z_max), ('step', z_step)):
        if not math.isfinite(value):
            raise ConfigError(f'{what}-{name} must be finite, got {value}')
    if not z_step > 0.0:
        raise ConfigError(f'{what}-step = {z_step:g} m must be > 0')
    if z_max < z_min:
        raise ConfigError(f'{what}-min = {z_min:g} m is above {what}-max = {z_max:g} m')
    points = int(math.floor((z_max - z_min) / z_step + 1e-9)) + 1
    if points > MAX_GRID_POINTS:
        raise ConfigError(f'{what}-min ... {what}-max in steps of {z_step:g} m are {points} '
                          f'points; at most {MAX_GRID_POINTS}')
    return points
