"""Landmark maps: M indistinguishable point landmarks with ellipsoidal position bounds, plus walls.

Hanebeck & Schmidt §2: the nominal landmark positions ``x̂_i = x̃_i + Δx_i`` carry unknown bias errors
confined to ellipses ``Δᵀ (C_i^LM)⁻¹ Δ ≤ 1`` (eq. (2)); partition walls (segments) occlude. The
landmarks are ordered so that, from any point of the free space, the unoccluded subset is met in map
order (cyclically) when scanning counter-clockwise — true for landmarks along the boundary of a simply
connected free space listed in counter-clockwise boundary order, which is how the built-in office is
laid out.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from loc2d._files import read_json, write_text
from loc2d._kernels.visibility import clear_lines
from loc2d._rng import RngLike, as_generator
from loc2d._typing import ArrayLike, BoolArray, FloatArray
from loc2d.errors import InputError, MapFormatError
from loc2d.geometry.lines import segment_lengths

MAP_FORMAT = "loc2d.landmarkmap/1"

#: Names accepted by `builtin_landmark_map`.
BUILTIN_LANDMARK_MAPS = ("hanebeck_office",)

def line_of_sight(
    origins: ArrayLike, targets: ArrayLike, walls: ArrayLike, *, margin: float = 0.0
) -> BoolArray:
    """Whether the straight segment from each origin to its target crosses no wall.

    With ``margin`` > 0 (m), a crossing within ``margin`` of a wall's end point does not count —
    a lenient test for uncertain end points (the sight line may pass the wall's end). A crossing
    at the target itself does not count either (a landmark on a wall's face stays visible); the
    test is `loc2d._kernels.visibility.blocked`.

    Parameters
    ----------
    origins : array_like, shape (..., 2)
    targets : array_like, shape (..., 2)
        Broadcast against ``origins``.
    walls : array_like, shape (W, 2, 2)

    Returns
    -------
    ndarray of bool, shape broadcast(...)
        True where no wall properly intersects the open segment (a touch at the target is allowed).
    """
    o = np.asarray(origins, dtype=np.float64)
    t = np.asarray(targets, dtype=np.float64)
    w = np.ascontiguousarray(np.asarray(walls, dtype=np.float64).reshape(-1, 2, 2))
    o, t = np.broadcast_arrays(o, t)
    shape = o.shape[:-1]
    if w.shape[0] == 0:
        return np.ones(shape, dtype=bool)
    flat_o = np.ascontiguousarray(o.reshape(-1, 2))
    flat_t = np.ascontiguousarray(t.reshape(-1, 2))
    return np.asarray(clear_lines(flat_o, flat_t, w, float(margin)).reshape(shape))


@dataclass(frozen=True, eq=False)
class LandmarkMap:
    """M point landmarks with position-error bounds and W occluding walls.

    Build with `LandmarkMap.from_arrays`, `load` or `builtin_landmark_map`.

    Attributes
    ----------
    positions : ndarray, shape (M, 2)
        Nominal landmark positions x̂_i^LM (world frame), in counter-clockwise visibility order.
    shape_bounds : ndarray, shape (M, 2, 2)
        SPD shape matrices C_i^LM of the position-error bounds, Hanebeck eq. (2).
    walls : ndarray, shape (W, 2, 2)
        Occluding wall segments (outer walls and partition walls).
    name : str
    meta : dict
    """

    positions: FloatArray
    shape_bounds: FloatArray
    walls: FloatArray
    name: str = "landmarks"
    meta: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_arrays(
        cls,
        positions: ArrayLike,
        *,
        shape_bounds: ArrayLike | None = None,
        bound_radius: float = 0.01,
        walls: ArrayLike | None = None,
        name: str = "landmarks",
        meta: dict[str, Any] | None = None,
    ) -> LandmarkMap:
        """Validate and build a map.

        Parameters
        ----------
        positions : array_like, shape (M, 2), M ≥ 1
        shape_bounds : array_like, shape (M, 2, 2) or (2, 2), optional
            C_i^LM; default a disc of radius ``bound_radius`` for every landmark.
        bound_radius : float
            Metres; used only when ``shape_bounds`` is None.
        walls : array_like, shape (W, 2, 2), optional
        """
        pos = np.array(positions, dtype=np.float64)
        if pos.size == 0:
            raise MapFormatError(f"landmark map {name!r}: needs at least one landmark")
        if pos.ndim != 2 or pos.shape[1] != 2:
            raise MapFormatError(f"landmark map {name!r}: positions must have shape (M, 2), got {pos.shape}")
        if not np.all(np.isfinite(pos)):
            raise MapFormatError(f"landmark map {name!r}: landmark positions must be finite")
        m = pos.shape[0]
        if shape_bounds is None:
            if not (np.isfinite(bound_radius) and bound_radius > 0):
                raise MapFormatError(f"landmark map {name!r}: bound_radius must be positive")
            cb = np.broadcast_to(np.eye(2) * bound_radius**2, (m, 2, 2)).copy()
        else:
            cb = np.array(shape_bounds, dtype=np.float64)
            if cb.shape == (2, 2):
                cb = np.broadcast_to(cb, (m, 2, 2)).copy()
            if cb.shape != (m, 2, 2):
                raise MapFormatError(
                    f"landmark map {name!r}: shape_bounds must have shape ({m}, 2, 2), got {cb.shape}"
                )
            if not np.all(np.isfinite(cb)):
                raise MapFormatError(f"landmark map {name!r}: shape_bounds must be finite")
            cb = 0.5 * (cb + np.swapaxes(cb, -1, -2))
            det = cb[:, 0, 0] * cb[:, 1, 1] - cb[:, 0, 1] ** 2
            bad = np.flatnonzero((cb[:, 0, 0] <= 0) | (det <= 0))
            if bad.size:
                raise MapFormatError(
                    f"landmark map {name!r}: shape_bounds[{int(bad[0])}] is not positive definite"
                )
        w = np.zeros((0, 2, 2)) if walls is None else np.array(walls, dtype=np.float64)
        if w.size == 0:
            w = np.zeros((0, 2, 2))
        if w.ndim != 3 or w.shape[1:] != (2, 2):
            raise MapFormatError(f"landmark map {name!r}: walls must have shape (W, 2, 2), got {w.shape}")
        if not np.all(np.isfinite(w)):
            raise MapFormatError(f"landmark map {name!r}: wall coordinates must be finite")
        if w.shape[0]:
            lengths = segment_lengths(w)
            if np.any(lengths <= 0):
                raise MapFormatError(
                    f"landmark map {name!r}: wall {int(np.flatnonzero(lengths <= 0)[0])} has zero length"
                )
        for arr in (pos, cb, w):
            arr.setflags(write=False)
        return cls(pos, cb, w, name, dict(meta or {}))

    def __len__(self) -> int:
        return int(self.positions.shape[0])

    @property
    def bound_radii(self) -> FloatArray:
        """Largest semi-axis of each landmark's bound ellipse, shape (M,), metres."""
        cb = self.shape_bounds
        tr = cb[:, 0, 0] + cb[:, 1, 1]
        det = cb[:, 0, 0] * cb[:, 1, 1] - cb[:, 0, 1] ** 2
        lam = 0.5 * tr + np.sqrt(np.maximum(0.25 * tr**2 - det, 0.0))
        return np.asarray(np.sqrt(lam))

    @property
    def bounds(self) -> FloatArray:
        """``[[xmin, ymin], [xmax, ymax]]`` over landmarks and wall end points."""
        pts = np.concatenate([self.positions, self.walls.reshape(-1, 2)])
        return np.stack([pts.min(axis=0), pts.max(axis=0)])

    def visible(
        self,
        points: ArrayLike,
        *,
        max_range: float = np.inf,
        min_range: float = 0.0,
        margin: float = 0.0,
    ) -> BoolArray:
        """Which landmarks are unoccluded and within range from each point.

        ``margin`` (m): sight lines that cross a wall within ``margin`` of its end still count as
        unoccluded (for uncertain points).

        Parameters
        ----------
        points : array_like, shape (..., 2)

        Returns
        -------
        ndarray of bool, shape (..., M)
        """
        p = np.asarray(points, dtype=np.float64)
        if p.ndim == 0 or p.shape[-1] != 2:
            raise InputError(f"points must have shape (..., 2), got {p.shape}")
        origins = p[..., None, :]
        d = np.linalg.norm(self.positions - origins, axis=-1)
        ok = (d <= max_range) & (d >= min_range)
        return np.asarray(ok & line_of_sight(origins, self.positions, self.walls, margin=margin))

    def perturbed(self, rng: RngLike = None, *, scale: float = 1.0) -> LandmarkMap:
        """A "true" map: each landmark moved uniformly within ``scale`` × its bound ellipse.

        The shape bounds and walls are kept, so the nominal map's bounds contain the true positions
        (for 0 ≤ scale ≤ 1). Use it as the ground truth of a simulation.
        """
        if not (np.isfinite(scale) and scale >= 0.0):
            raise InputError("perturbed: scale must be ≥ 0")
        g = as_generator(rng)
        m = len(self)
        rad = np.sqrt(g.uniform(0.0, 1.0, m)) * scale
        ang = g.uniform(-np.pi, np.pi, m)
        u = np.stack([rad * np.cos(ang), rad * np.sin(ang)], axis=-1)
        chol = np.linalg.cholesky(self.shape_bounds)
        pos = self.positions + np.einsum("mij,mj->mi", chol, u)
        return LandmarkMap.from_arrays(
            pos,
            shape_bounds=self.shape_bounds,
            walls=self.walls,
            name=f"{self.name} (perturbed)",
            meta=dict(self.meta),
        )

    # ------------------------------------------------------------------ I/O
    def to_dict(self) -> dict[str, Any]:
        return {
            "format": MAP_FORMAT,
            "name": self.name,
            "positions": self.positions.tolist(),
            "shape_bounds": self.shape_bounds.tolist(),
            "walls": self.walls.tolist(),
            "meta": self.meta,
        }

    @classmethod
    def from_dict(cls, data: Any, *, source: str = "<dict>") -> LandmarkMap:
        if not isinstance(data, dict):
            raise MapFormatError(f"{source}: a landmark map must be a JSON object")
        if data.get("format") != MAP_FORMAT:
            raise MapFormatError(
                f"{source}: field 'format' must be {MAP_FORMAT!r}, got {data.get('format')!r}"
            )
        arrays: dict[str, FloatArray | None] = {}
        for key in ("positions", "shape_bounds", "walls"):
            if key not in data or data[key] is None:
                if key == "positions":
                    raise MapFormatError(f"{source}: field 'positions' is missing")
                arrays[key] = None
                continue
            try:
                arrays[key] = np.asarray(data[key], dtype=np.float64)
            except (TypeError, ValueError) as exc:
                raise MapFormatError(f"{source}: field {key!r} is not numeric: {exc}") from None
        meta = data.get("meta") or {}
        if not isinstance(meta, dict):
            raise MapFormatError(f"{source}: field 'meta' must be an object")
        try:
            return cls.from_arrays(
                arrays["positions"],  # type: ignore[arg-type]
                shape_bounds=arrays["shape_bounds"],
                walls=arrays["walls"],
                name=str(data.get("name", Path(source).stem)),
                meta=meta,
            )
        except MapFormatError as exc:
            raise MapFormatError(f"{source}: {exc}") from None

    def save(self, path: str | Path) -> None:
        """Write the map as JSON (format ``loc2d.landmarkmap/1``), atomically."""
        write_text(path, json.dumps(self.to_dict(), indent=1))

    @classmethod
    def load(cls, path: str | Path) -> LandmarkMap:
        """Read a map written by `save`. Errors name the file and the field."""
        return cls.from_dict(read_json(path, "landmark map", MapFormatError), source=str(path))


# ---------------------------------------------------------------------------------------------------
# The built-in office (in the spirit of Hanebeck & Schmidt Fig. 4)

#: Office outline: 12 m × 6.5 m, three rooms side by side, separated by partition walls at x = 4 and
#: x = 8 that leave a 2.5 m opening (y ∈ [2, 4.5]). Every partition is attached to an outer wall, so
#: the free space is simply connected and the boundary order below is a valid visibility order.
_OFFICE_WALLS = (
    ((0.0, 0.0), (12.0, 0.0)),
    ((12.0, 0.0), (12.0, 6.5)),
    ((12.0, 6.5), (0.0, 6.5)),
    ((0.0, 6.5), (0.0, 0.0)),
    ((4.0, 0.0), (4.0, 2.0)),
    ((4.0, 4.5), (4.0, 6.5)),
    ((8.0, 0.0), (8.0, 2.0)),
    ((8.0, 4.5), (8.0, 6.5)),
)

#: 22 retro-reflective strips, 2 cm in front of the wall faces, in counter-clockwise order along the
#: free-space boundary (bottom wall eastwards, around the partition faces, up the right wall, top wall
#: westwards, down the left wall).
_OFFICE_LANDMARKS = (
    (2.00, 0.02),
    (3.98, 1.30),
    (4.02, 1.00),
    (5.30, 0.02),
    (6.70, 0.02),
    (7.98, 1.30),
    (8.02, 1.00),
    (10.00, 0.02),
    (11.98, 1.50),
    (11.98, 3.20),
    (11.98, 5.00),
    (10.00, 6.48),
    (8.02, 5.50),
    (7.98, 5.20),
    (6.70, 6.48),
    (5.30, 6.48),
    (4.02, 5.50),
    (3.98, 5.20),
    (2.00, 6.48),
    (0.02, 5.00),
    (0.02, 3.20),
    (0.02, 1.50),
)

#: A closed patrol through the three rooms: eastwards along the lower lane through both openings
#: (0.6 m above the partition ends), up the right room, back westwards along the upper lane (0.6 m
#: below the upper partition ends), down the left room. 35.4 m long, ≥ 0.6 m from every wall.
_OFFICE_COURSE = (
    (1.1, 1.1),
    (2.6, 1.1),
    (3.4, 2.6),
    (4.6, 2.6),
    (5.4, 1.1),
    (6.6, 1.1),
    (7.4, 2.6),
    (8.6, 2.6),
    (9.4, 1.1),
    (10.9, 1.1),
    (10.9, 5.4),
    (9.4, 5.4),
    (8.6, 3.9),
    (7.4, 3.9),
    (6.6, 5.4),
    (5.4, 5.4),
    (4.6, 3.9),
    (3.4, 3.9),
    (2.6, 5.4),
    (1.1, 5.4),
)


def builtin_landmark_map(name: str = "hanebeck_office", *, bound_radius: float = 0.01) -> LandmarkMap:
    """A built-in landmark map by name (see `BUILTIN_LANDMARK_MAPS`).

    ``"hanebeck_office"``: 22 landmarks on the walls and partition walls of a three-room office
    (12 m × 6.5 m), each with a disc bound of radius ``bound_radius`` (default ±1 cm).
    """
    if name not in BUILTIN_LANDMARK_MAPS:
        raise InputError(f"unknown built-in landmark map {name!r}; choose from {list(BUILTIN_LANDMARK_MAPS)}")
    return LandmarkMap.from_arrays(
        _OFFICE_LANDMARKS,
        bound_radius=bound_radius,
        walls=_OFFICE_WALLS,
        name=name,
        meta={"ordered": True, "description": "three-room office after Hanebeck & Schmidt Fig. 4"},
    )


def hanebeck_course() -> FloatArray:
    """Waypoints ``(K, 2)`` of the closed course through the built-in office (last joins first).

    Collision-free (≥ 0.6 m from every wall), 35.4 m long, with at least three unoccluded landmarks
    in view from every point of it.
    """
    return np.array(_OFFICE_COURSE, dtype=np.float64)
