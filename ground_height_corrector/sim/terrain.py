"""Seeded terrain (one height per foothold) and a simulated height sensor (no ROS)."""

from __future__ import annotations

import dataclasses

import numpy as np

from ground_height_corrector.model.walker import stepped_terrain


@dataclasses.dataclass(frozen=True)
class Terrain:
    """Real foothold heights, index j + 1 for foothold j >= −1."""

    heights: np.ndarray

    @classmethod
    def generate(cls, n_footholds: int, seed: int, max_step: float = 0.03,
                 max_height: float = 0.12, flat_start: int = 3) -> 'Terrain':
        """Random steps of up to ±max_step between footholds, bounded to ±max_height.

        The first ``flat_start`` footholds (from −1) are at 0 so the robot starts in
        its periodic gait on flat ground.
        """
        rng = np.random.default_rng([seed, 0])
        steps = rng.uniform(-max_step, max_step, n_footholds + 1)
        steps[:flat_start] = 0.0
        return cls(stepped_terrain(steps, max_height))


@dataclasses.dataclass(frozen=True)
class Sensor:
    """Per-foothold estimates μ_j = h_j + bias + N(0, (scale σ_j)²), claiming σ_j.

    ``scale`` != 1 is a mis-calibrated sensor (its real error is larger or smaller
    than the σ it reports); ``bias`` a systematic offset [m].
    """

    sigma_range: tuple = (0.002, 0.015)
    bias: float = 0.0
    scale: float = 1.0

    def estimates(self, terrain: Terrain, seed: int) -> tuple[np.ndarray, np.ndarray]:
        """(μ, σ) for every foothold, reproducible from ``seed``."""
        rng = np.random.default_rng([seed, 1])
        n = terrain.heights.size
        lo, hi = self.sigma_range
        sigma = rng.uniform(lo, hi, n)
        mu = terrain.heights + self.bias + rng.standard_normal(n) * sigma * self.scale
        return mu, sigma
