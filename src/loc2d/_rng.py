"""Randomness enters loc2d only through an explicit ``rng`` argument."""

from __future__ import annotations

import numpy as np

RngLike = np.random.Generator | int | None


def as_generator(rng: RngLike) -> np.random.Generator:
    """Return a `numpy.random.Generator` for ``rng`` (a Generator, a seed, or None for fresh entropy)."""
    if isinstance(rng, np.random.Generator):
        return rng
    return np.random.default_rng(rng)
