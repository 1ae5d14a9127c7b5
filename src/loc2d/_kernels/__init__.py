"""Compiled helpers shared by loc2d's kernels (private package; public names inside).

Modules here hold numba-jitted scalar and small-array routines that several algorithms use: the
``jit`` decorator with on-disk caching (`loc2d._kernels.core`), the angle wrap, and (added beside
their first users) small-matrix and visibility helpers. Per-algorithm kernels live in private
``_kernel`` modules beside their thin typed front ends; only helpers used by two or more algorithms
belong in this package.
"""
