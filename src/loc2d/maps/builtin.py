"""Built-in line maps: an office floor for the EKF, and the room of Teslić Table 3.

``office`` (26 m × 13 m)
    A ring corridor 2.5 m wide around a core of nine rooms (five south, four north of a spine
    wall). The building's outer corners are cut by 45° walls. Every room opens on the corridor
    through a door niche (1.5 m wide, 0.5 m deep, 0.9 m door gap in its back wall), so along any
    corridor stretch a scanner sees, besides the two parallel corridor walls, the perpendicular
    side of a niche within about 5 m, and the end walls near the corners. `office_waypoints` is a
    collision-free loop along the corridor's centre line.

``teslic_room``
    The three environment lines of Teslić Table 3 in the *sensor* frame (world = sensor frame),
    each a segment spanning exactly the table's beam angles (±0.5°): line 1 ``r = 2 m, ψ = 90°``
    (beams 60…95°), line 2 ``r = 50 m, ψ = 130°`` (80…115°), line 3 ``r = 10 m, ψ = 170°``
    (97…132°); 36 beams each at 1° resolution. The beam ranges overlap, so line 1 hides parts
    of the others: cast against one segment at a time (``map.segments[i:i + 1]``) to reproduce
    the paper's per-line experiments. With an LMS200 (mounting yaw −π/2) the robot pose that puts
    the sensor frame on the world frame is ``(0, 0, π/2)`` (`TESLIC_ROBOT_POSE`). The line
    parameters are in ``map.meta``.
"""

from __future__ import annotations

import functools
import itertools
import math

import numpy as np

from loc2d._typing import FloatArray
from loc2d.errors import InputError
from loc2d.maps.linemap import LineMap

#: Names accepted by `builtin_line_map`.
BUILTIN_LINE_MAPS: tuple[str, ...] = ("office", "teslic_room")

#: Robot pose that puts an LMS200's sensor frame on the ``teslic_room`` world frame.
TESLIC_ROBOT_POSE: tuple[float, float, float] = (0.0, 0.0, math.pi / 2)

#: Teslić Table 3: (r [m], ψ [deg], first beam [deg], last beam [deg]).
TESLIC_TABLE3: tuple[tuple[float, float, float, float], ...] = (
    (2.0, 90.0, 60.0, 95.0),
    (50.0, 130.0, 80.0, 115.0),
    (10.0, 170.0, 97.0, 132.0),
)

# ---- office geometry [m]
_W, _H = 26.0, 13.0  # building
_CORRIDOR = 2.5  # corridor width
_CHAMFER = 1.0  # 45° cut of the outer corners
_CORE = (_CORRIDOR, _CORRIDOR, _W - _CORRIDOR, _H - _CORRIDOR)  # xmin, ymin, xmax, ymax
_SPINE_Y = 6.5
_SOUTH_WALLS_X = (6.7, 10.9, 15.1, 19.3)  # partitions of the five south rooms
_NORTH_WALLS_X = (7.75, 13.0, 18.25)  # partitions of the four north rooms
_NICHE_WIDTH, _NICHE_DEPTH, _DOOR = 1.5, 0.5, 0.9


def _room_centres(lo: float, hi: float, walls: tuple[float, ...]) -> list[float]:
    edges = [lo, *walls, hi]
    return [(a + b) / 2 for a, b in itertools.pairwise(edges)]


def _wall_with_niches(
    p0: tuple[float, float], p1: tuple[float, float], inward: tuple[float, float], centres: list[float]
) -> list[list[list[float]]]:
    """Segments of the straight wall p0→p1 cut by door niches recessed along ``inward``.

    ``centres`` are niche centres as distances from p0 along the wall.
    """
    a, b = np.asarray(p0, dtype=float), np.asarray(p1, dtype=float)
    length = float(np.hypot(*(b - a)))
    u = (b - a) / length
    nrm = np.asarray(inward, dtype=float)

    def at(s: float, depth: float = 0.0) -> list[float]:
        q = a + s * u + depth * nrm
        return [round(float(q[0]), 6), round(float(q[1]), 6)]

    segs: list[list[list[float]]] = []
    s_prev = 0.0
    half, back = _NICHE_WIDTH / 2, (_NICHE_WIDTH - _DOOR) / 2
    for c in sorted(centres):
        s0, s1 = c - half, c + half
        segs.append([at(s_prev), at(s0)])  # wall up to the niche
        segs.append([at(s0), at(s0, _NICHE_DEPTH)])  # niche side
        segs.append([at(s0, _NICHE_DEPTH), at(s0 + back, _NICHE_DEPTH)])  # back wall, left of door
        segs.append([at(s1 - back, _NICHE_DEPTH), at(s1, _NICHE_DEPTH)])  # back wall, right of door
        segs.append([at(s1, _NICHE_DEPTH), at(s1)])  # niche side
        s_prev = s1
    segs.append([at(s_prev), at(length)])
    return segs


def _office_segments() -> list[list[list[float]]]:
    c = _CHAMFER
    segs: list[list[list[float]]] = [
        [[c, 0.0], [_W - c, 0.0]],
        [[_W - c, 0.0], [_W, c]],
        [[_W, c], [_W, _H - c]],
        [[_W, _H - c], [_W - c, _H]],
        [[_W - c, _H], [c, _H]],
        [[c, _H], [0.0, _H - c]],
        [[0.0, _H - c], [0.0, c]],
        [[0.0, c], [c, 0.0]],
    ]
    x0, y0, x1, y1 = _CORE
    south = [x - x0 for x in _room_centres(x0, x1, _SOUTH_WALLS_X)]
    north = [x - x0 for x in _room_centres(x0, x1, _NORTH_WALLS_X)]
    side = [(y0 + _SPINE_Y) / 2 - y0, (_SPINE_Y + y1) / 2 - y0]  # one niche per row on each end
    segs += _wall_with_niches((x0, y0), (x1, y0), (0.0, 1.0), south)
    segs += _wall_with_niches((x0, y1), (x1, y1), (0.0, -1.0), north)
    segs += _wall_with_niches((x0, y0), (x0, y1), (1.0, 0.0), side)
    segs += _wall_with_niches((x1, y0), (x1, y1), (-1.0, 0.0), side)
    segs.append([[x0, _SPINE_Y], [x1, _SPINE_Y]])
    segs += [[[x, y0], [x, _SPINE_Y]] for x in _SOUTH_WALLS_X]
    segs += [[[x, _SPINE_Y], [x, y1]] for x in _NORTH_WALLS_X]
    return segs


def _teslic_segments() -> list[list[list[float]]]:
    segs = []
    for r, psi_deg, first_deg, last_deg in TESLIC_TABLE3:
        psi = math.radians(psi_deg)
        ends = []
        for theta_deg in (first_deg - 0.5, last_deg + 0.5):
            th = math.radians(theta_deg)
            d = r / math.cos(th - psi)
            ends.append([d * math.cos(th), d * math.sin(th)])
        segs.append(ends)
    return segs


@functools.cache
def builtin_line_map(name: str) -> LineMap:
    """A built-in line map by name (see `BUILTIN_LINE_MAPS` and the module notes).

    Raises `InputError` for an unknown name.
    """
    if name == "office":
        return LineMap.from_segments(
            _office_segments(),
            name="office",
            meta={
                "description": "26 m x 13 m office floor: ring corridor (2.5 m) around 9 rooms "
                "with door niches; 45-degree cut outer corners",
                "size_m": [_W, _H],
            },
        )
    if name == "teslic_room":
        return LineMap.from_segments(
            _teslic_segments(),
            name="teslic_room",
            meta={
                "description": "Teslic 2010 Table 3 lines in the sensor frame",
                "r": [row[0] for row in TESLIC_TABLE3],
                "psi_deg": [row[1] for row in TESLIC_TABLE3],
                "beam_deg": [[row[2], row[3]] for row in TESLIC_TABLE3],
                "robot_pose_for_lms200": list(TESLIC_ROBOT_POSE),
            },
        )
    raise InputError(f"unknown built-in line map {name!r} (choose from {', '.join(BUILTIN_LINE_MAPS)})")


def office_waypoints() -> FloatArray:
    """A collision-free waypoint loop along the centre line of the office's ring corridor.

    Returns
    -------
    ndarray, shape (K, 2)
        Waypoints in the world frame, counter-clockwise; the loop closes from the last waypoint
        back to the first (the first is not repeated). Every leg keeps ≥ 1 m from all walls.
    """
    h = _CORRIDOR / 2
    pts = np.array(
        [
            [h, h],
            [_W / 2, h],
            [_W - h, h],
            [_W - h, _H / 2],
            [_W - h, _H - h],
            [_W / 2, _H - h],
            [h, _H - h],
            [h, _H / 2],
        ]
    )
    return pts
