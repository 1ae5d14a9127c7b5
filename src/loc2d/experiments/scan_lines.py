"""One simulated LMS200 scan of the built-in office → lines with covariances (the demo's second part).

Simulates a Sick LMS200 scan (180°, 0.5°, 8 m mm-mode; σd = 30 mm, σθ = 1.7 mrad as in Teslić §3)
from a corridor pose of the built-in office, extracts the segments (§2.2 split-and-merge) and fits
them with classic and orthogonal LSQ (covariances from the sensor model, eqs. 21–30). The figures
(scan, segments, 3σ bands: `loc2d.plot.scan.plot_scan`) are drawn by the caller from the result.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from loc2d._progress import Progress
from loc2d._result import Table
from loc2d._typing import FloatArray
from loc2d.features.config import ExtractionConfig
from loc2d.features.extract import ExtractedLines, extract_lines
from loc2d.features.linefit import FitMethod
from loc2d.maps.builtin import builtin_line_map
from loc2d.maps.linemap import LineMap
from loc2d.sensors.lrf import LaserScanner, Scan, simulate

#: Robot pose of the demo scan: the south corridor, looking east along it towards the end wall.
DEMO_POSE: tuple[float, float, float] = (20.5, 1.3, 0.25)
#: Bands are drawn this many times wider than 3σ so they show at the scale of the office.
BAND_SCALE = 10.0
_HEADERS = ("#", "r [m]", "psi [deg]", "sigma_r [mm]", "sigma_psi [deg]", "points")


@dataclass(frozen=True)
class ScanLinesConfig:
    """The demo scan: the seed of its noise and the robot pose (x [m], y [m], heading [rad])."""

    seed: int = 1
    pose: tuple[float, float, float] = DEMO_POSE


def _rows(lines: ExtractedLines) -> list[dict[str, Any]]:
    f = lines.fits
    rows = []
    for k in range(len(lines)):
        rows.append(
            {
                "r_m": float(f.r[k]),
                "psi_deg": math.degrees(float(f.psi[k])),
                "sigma_r_mm": 1e3 * float(f.sigma_r[k]),
                "sigma_psi_deg": math.degrees(float(f.sigma_psi[k])),
                "cov_r_psi": float(f.cov[k, 0, 1]),
                "points": int(lines.n_points[k]),
                "endpoints_sensor_m": lines.endpoints[k].tolist(),
            }
        )
    return rows


@dataclass(frozen=True, eq=False)
class ScanLinesResult:
    """The scan, the map and scanner it came from, and its lines per fit method."""

    config: ScanLinesConfig
    line_map: LineMap
    scanner: LaserScanner
    pose: FloatArray
    scan: Scan
    lines: dict[str, ExtractedLines]

    def summary(self) -> dict[str, Any]:
        """The JSON figures: the scanner, the returns and every line of each method."""
        sc = self.scanner
        return {
            "map": self.line_map.name,
            "seed": self.config.seed,
            "pose_robot_in_world": self.pose.tolist(),
            "scanner": {
                "model": "Sick LMS200",
                "fov_deg": math.degrees(sc.fov),
                "resolution_deg": math.degrees(sc.resolution),
                "n_beams": sc.n_beams,
                "max_range_m": sc.max_range,
                "sigma_d_m": sc.sigma_d,
                "sigma_theta_rad": sc.sigma_theta,
            },
            "n_returns": self.scan.n_returns,
            "methods": {
                m: {"covariance": ln.fits.covariance, "lines": _rows(ln)} for m, ln in self.lines.items()
            },
        }

    def tables(self) -> tuple[Table, ...]:
        """One table of lines per fit method."""
        out = []
        head = f"{self.scan.n_returns} of {self.scanner.n_beams} beams returned\n\n"
        for i, (method, ln) in enumerate(self.lines.items()):
            f = ln.fits
            rows = [
                (k, float(f.r[k]), math.degrees(float(f.psi[k])), 1e3 * float(f.sigma_r[k]),
                 math.degrees(float(f.sigma_psi[k])), int(ln.n_points[k]))
                for k in range(len(ln))
            ]  # fmt: skip
            title = f"{method} ({len(ln)} lines, covariance: {f.covariance})"
            out.append(Table.of((head if i == 0 else "") + title, _HEADERS, rows))
        return tuple(out)


def run(
    config: ScanLinesConfig | None = None,
    *,
    rng: np.random.Generator | int | None = None,
    progress: Progress | None = None,
) -> ScanLinesResult:
    """Simulate the scan of ``config`` (``rng``: an int replaces its seed) and extract its lines with
    cLSQ and oLSQ. ``progress`` is accepted for the common signature (the run takes milliseconds)."""
    cfg = config or ScanLinesConfig()
    if rng is not None:
        seed = int(rng) if isinstance(rng, int | np.integer) else int(rng.integers(2**31))
        cfg = replace(cfg, seed=seed)
    office = builtin_line_map("office")
    scanner = LaserScanner.lms200(sigma_d=0.03, sigma_theta=0.0017)
    pose = np.array(cfg.pose, dtype=np.float64)
    scan = simulate(scanner, office, pose, rng=cfg.seed)
    base = ExtractionConfig().with_sensor(scanner.sigma_d, scanner.sigma_theta, scanner.max_range)
    lines = {
        str(m): extract_lines(scan.ranges, scan.angles, config=replace(base, method=m)) for m in FitMethod
    }
    return ScanLinesResult(cfg, office, scanner, pose, scan, lines)
