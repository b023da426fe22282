"""Helpers of the model tests: static patterns and their energy bookkeeping."""

import numpy as np

from ground_height_corrector.model import dynamics as dyn
from ground_height_corrector.model.pattern import pattern_table


def static_table(config, n_steps, body=(0.0, 0.9), feet=((-0.15, 0.0), (0.15, 0.0))):
    """Make a pattern table in which nothing moves relative to the FoR."""
    bodies = np.zeros((2 * n_steps + 1, 3, 6))
    bodies[:, 0, 0:2] = body
    for i, foot in enumerate(feet):
        bodies[:, 1 + i, 0:2] = foot
    r = config.robot
    masses = np.array([r.body_mass, r.foot_mass, r.foot_mass])
    return pattern_table(bodies, masses, r.body_pitch_inertia), bodies


def flat_schedule(n_steps, ground=0.0):
    """Ground arrays of a run with both feet on one unchanged plate."""
    g = np.full((n_steps + 1, 2), float(ground))
    zeros = np.zeros((n_steps + 1, 2))
    return g, zeros, zeros.copy()


def run_static(config, state, n_steps, dt, body=(0.0, 0.9), feet=((-0.15, 0.0), (0.15, 0.0)),
               ground=0.0):
    """Trace of a run on a static pattern; returns (trace, acc, bodies)."""
    table, bodies = static_table(config, n_steps, body, feet)
    g, changed, arm = flat_schedule(n_steps, ground)
    st = np.array(state, dtype=float)
    acc = dyn.new_accumulators(1)
    trace = np.empty((n_steps, dyn.N_TRACE))
    rows = dyn.simulate_trace(table, g, changed, arm, 0, n_steps, dt, dyn.parameter_vector(config),
                              st, acc, 0.0, trace)
    return trace[:rows], acc, bodies


def static_energy(config, trace, bodies, ground=0.0):
    """Kinetic + gravitational + spring energy along a static-pattern trace."""
    r = config.robot
    masses = np.array([r.body_mass, r.foot_mass, r.foot_mass])
    x = bodies[0, :, 0]
    zr = bodies[0, :, 1]
    z = trace[:, dyn.TR_Z][:, None]
    zd = trace[:, dyn.TR_ZD][:, None]
    ph = trace[:, dyn.TR_PHI][:, None]
    phd = trace[:, dyn.TR_PHID][:, None]
    a = x * np.cos(ph) + zr * np.sin(ph)
    b = -x * np.sin(ph) + zr * np.cos(ph)
    kinetic = 0.5 * np.sum(masses * ((b * phd) ** 2 + (zd - a * phd) ** 2), axis=1)
    kinetic += 0.5 * r.body_pitch_inertia * phd[:, 0] ** 2
    gravity = np.sum(masses * 9.81 * (z + b), axis=1)
    pen = np.maximum(0.0, ground - (z + b)[:, 1:])
    spring = 0.5 * config.contact.stiffness * np.sum(pen ** 2, axis=1)
    return kinetic + gravity + spring
