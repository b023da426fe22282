"""The demo's walking robot: the three-mass model (``model.walker``) with a ``Mismatch``.

The plant is the corrector's model walking the terrain footstep by footstep on the plans
it is given (see ``model/walker.py``), with masses, contact stiffness and integrator step
that differ from the model's by a ``Mismatch``.
"""

from __future__ import annotations

import dataclasses

from ground_height_corrector.model.params import ConfigError
# The plant walks like the model (model/walker.py); here: how it differs from the model.
from ground_height_corrector.model.walker import StepRecord, WalkingPlant  # noqa: F401


@dataclasses.dataclass(frozen=True)
class Mismatch:
    """How the plant differs from the corrector's internal model."""

    mass: float = 1.1          # × body and foot masses (and the body pitch inertia)
    stiffness: float = 1.5     # × contact stiffness
    dt: float = 0.5            # × integrator time step

    @classmethod
    def parse(cls, text: str) -> 'Mismatch':
        """'none', 'default' or 'mass=1.1,stiffness=1.5,dt=0.5' (any subset)."""
        text = text.strip().lower()
        if text == 'none':
            return cls(1.0, 1.0, 1.0)
        if text in ('', 'default'):
            return cls()
        values = {}
        for item in text.split(','):
            key, sep, value = item.partition('=')
            if not sep or key.strip() not in ('mass', 'stiffness', 'dt'):
                raise ConfigError(f'--mismatch: cannot read {item!r} (use mass=,stiffness=,dt=)')
            try:
                values[key.strip()] = float(value)
            except ValueError:
                raise ConfigError(f'--mismatch: {item!r} is not a number') from None
            if not values[key.strip()] > 0:
                raise ConfigError(f'--mismatch: {item!r} must be positive')
        return dataclasses.replace(cls(1.0, 1.0, 1.0), **values)

    def apply(self, config):
        """Return the plant's Config: the corrector's one with this mismatch."""
        r = config.robot
        return config.replace(
            robot={'body_mass': r.body_mass * self.mass, 'foot_mass': r.foot_mass * self.mass,
                   'body_pitch_inertia': r.body_pitch_inertia * self.mass},
            contact={'stiffness': config.contact.stiffness * self.stiffness},
            simulation={'dt': config.simulation.dt * self.dt})

    def describe(self) -> str:
        """Short human-readable form."""
        if (self.mass, self.stiffness, self.dt) == (1.0, 1.0, 1.0):
            return 'none (plant = internal model)'
        return f'masses ×{self.mass:g}, contact stiffness ×{self.stiffness:g}, dt ×{self.dt:g}'
