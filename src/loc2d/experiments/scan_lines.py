"""One simulated LMS200 scan of the built-in office → lines with covariances (the demo's second part).

Simulates a Sick LMS200 scan (180°, 0.5°, 8 m mm-mode; σd = 30 mm, σθ = 1.7 mrad as in Teslić §3)
from a corridor pose of the built-in office, extracts the segments (§2.2 split-and-merge) and fits
them with classic and orthogonal LSQ (covariances from the sensor model, eqs. 21–30); optionally
writes one PNG per method (scan, segments, 3σ bands).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from loc2d.features.extract import ExtractedLines, extract_lines
from loc2d.features.segmentation import SegmentationConfig
from loc2d.geometry.poses import compose_poses
from loc2d.maps.builtin import builtin_line_map
from loc2d.sensors.lrf import LaserScanner, simulate

#: Robot pose of the demo scan: the south corridor, looking east along it towards the end wall.
DEMO_POSE: tuple[float, float, float] = (20.5, 1.3, 0.25)
#: Bands are drawn this many times wider than 3σ so they show at the scale of the office.
BAND_SCALE = 10.0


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


def run_scan_lines(seed: int, out_dir: str | Path | None) -> dict[str, Any]:
    """The demo's figures as a dict; writes the PNGs into ``out_dir`` when given."""
    office = builtin_line_map("office")
    scanner = LaserScanner.lms200(sigma_d=0.03, sigma_theta=0.0017)
    pose = np.array(DEMO_POSE)
    scan = simulate(scanner, office, pose, rng=seed)
    config = SegmentationConfig(max_range=scanner.max_range)
    result: dict[str, Any] = {
        "map": office.name,
        "seed": seed,
        "pose_robot_in_world": pose.tolist(),
        "scanner": {
            "model": "Sick LMS200",
            "fov_deg": math.degrees(scanner.fov),
            "resolution_deg": math.degrees(scanner.resolution),
            "n_beams": scanner.n_beams,
            "max_range_m": scanner.max_range,
            "sigma_d_m": scanner.sigma_d,
            "sigma_theta_rad": scanner.sigma_theta,
        },
        "n_returns": scan.n_returns,
        "methods": {},
        "figures": [],
    }
    for method in ("clsq", "olsq"):
        lines = extract_lines(
            scan.ranges,
            scan.angles,
            method=method,
            sigma_d=scanner.sigma_d,
            sigma_theta=scanner.sigma_theta,
            config=config,
        )
        result["methods"][method] = {"covariance": lines.fits.covariance, "lines": _rows(lines)}
        if out_dir is not None:
            from loc2d.plot.scan import plot_scan

            path = Path(out_dir) / f"demo_scan_{method}.png"
            plot_scan(
                path,
                scan.ranges,
                scan.angles,
                lines,
                pose_sensor_in_world=compose_poses(pose, scanner.mounting_pose),
                map_segments=office.segments,
                title=f"LMS200 scan in the office, {method} fits (seed {seed})",
                band_scale=BAND_SCALE,
            )
            result["figures"].append(str(path))
    return result
