"""Results of the MRCLAM runs (`loc2d.experiments.mrclam`): per estimator, per robot, per run."""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

import numpy as np

from loc2d._result import Table
from loc2d._typing import FloatArray, IntArray
from loc2d.estimation.bearing_integrity import IntegrityTrace, status_names
from loc2d.experiments.mrclam_integrity import integrity_scores

__all__ = ["STATUS_HEADER", "TABLE_HEADERS", "EstimatorResult", "MrclamResult", "RobotResult"]

#: The columns of a tracker's ``status.csv`` (one row per trajectory row).
STATUS_HEADER = (
    "stamp", "status", "x", "y", "heading", "sigma_xy_m", "sigma_heading_deg", "protection_m", "matched",
    "explained",
)  # fmt: skip

TABLE_HEADERS = (
    "robot",
    "estimator",
    "events",
    "pos median [m]",
    "pos p90 [m]",
    "head median [deg]",
    "bearings used",
    "robot bearings used",
    "assoc agree",
    "group agree",
    "inside",
    "reseeds",
    "tracking",
)


@dataclass(frozen=True, eq=False)
class EstimatorResult:
    """One estimator's run over one robot's bearing events (after initialisation).

    ``poses`` (K, 3) the robot's estimated pose after each event at ``stamps`` (K,); ``association``
    the landmark index each bearing was fused with (−1: not used) and ``truth`` the barcode's landmark
    (−1: another robot); ``group`` maps landmark indices to the groups of landmarks closer than
    ``MrclamConfig.cluster_radius`` (scored as the coarser agreement); ``inside`` 1/0 whether the Vicon
    pose lies inside the bounding set / the bank's ellipsoid (NaN: not defined). ``covs`` (the bank) and
    ``set_shapes`` (the set-membership tracker, the set of the camera's pose) keep the uncertainty after
    each event where the estimator has one (None otherwise).
    """

    name: str
    stamps: FloatArray
    poses: FloatArray
    position_error: FloatArray
    heading_error: FloatArray
    association: IntArray
    truth: IntArray
    group: IntArray
    inside: FloatArray
    n_reinit: int
    seconds: float
    camera_offset: tuple[float, float] | None = None  # the smoother's camera position in the robot frame
    calibration: dict[str, float] | None = None  # the self-calibrating EKF's estimates at the last event
    covs: FloatArray | None = None  # (K, 3, 3) the EKF bank's covariance after each event
    set_shapes: FloatArray | None = None  # (K, 3, 3) the set-membership bounding set's shape matrix
    integrity: IntegrityTrace | None = None  # the trackers' status and protection radius per event

    def frame_rows(self) -> IntArray:
        """Indices (F,) of the events after which a camera frame ends (its last bearing)."""
        if self.stamps.size == 0:
            return np.zeros(0, dtype=np.intp)
        return np.flatnonzero(np.r_[np.diff(self.stamps) > 0, True])

    def trajectory(self) -> tuple[FloatArray, FloatArray]:
        """Stamps (F,) strictly increasing and poses (F, 3): the estimate after the last bearing of each
        frame (the rows a trajectory file holds)."""
        last = self.frame_rows()
        return self.stamps[last], self.poses[last]

    def status_rows(self) -> list[tuple[float, str, float, float, float, float, float, float, int, float]]:
        """One row per trajectory row (`trajectory`): stamp, status, x, y, heading [rad], position σ
        [m] (the set: its largest position semi-axis), heading σ [deg], protection radius [m], the
        frame's bearings fused / associated and their share of the frame's bearings (`STATUS_HEADER`);
        empty without an integrity trace."""
        tr = self.integrity
        if tr is None:
            return []
        last = self.frame_rows()
        first = np.r_[0, last[:-1] + 1] if last.size else last
        used = np.r_[0, np.cumsum(tr.used)]
        names = status_names(tr.status[last])
        out = []
        for i, (a, b) in enumerate(zip(first, last, strict=True)):
            n_used = int(used[b + 1] - used[a])
            p = self.poses[b]
            out.append((float(self.stamps[b]), names[i], float(p[0]), float(p[1]), float(p[2]),
                        float(tr.sigma_xy[b]), float(np.degrees(tr.sigma_heading[b])),
                        float(tr.protection[b]), n_used, n_used / int(b - a + 1)))  # fmt: skip
        return out

    def file_stem(self) -> str:
        """The estimator's name as a file name part: "EKF bank [barcodes]" → "ekf_bank_barcodes"."""
        return re.sub(r"[^a-z0-9]+", "_", self.name.lower()).strip("_")

    def summary(self) -> dict[str, Any]:
        used = self.association >= 0
        a, tr = self.association[used], self.truth[used]
        agree = float(np.mean(a == tr)) if a.size else float("nan")
        gt = np.where(tr >= 0, self.group[np.maximum(tr, 0)], -1)
        agree_g = float(np.mean(self.group[a] == gt)) if a.size else float("nan")
        pe = self.position_error
        ins = self.inside[np.isfinite(self.inside)]
        nan = float("nan")
        return {
            "estimator": self.name,
            "n_events": int(pe.size),
            "position_median_m": float(np.median(pe)) if pe.size else nan,
            "position_p90_m": float(np.percentile(pe, 90)) if pe.size else nan,
            "heading_median_deg": float(np.degrees(np.median(np.abs(self.heading_error))))
            if pe.size
            else nan,
            "bearings_used": int(np.count_nonzero(used)),
            "robot_bearings_used": int(np.count_nonzero(tr < 0)),
            "association_agreement": agree,
            "group_agreement": agree_g,
            "inside_fraction": float(np.mean(ins)) if ins.size else nan,
            "n_reinit": self.n_reinit,
            "seconds": self.seconds,
            **({} if self.camera_offset is None else {"camera_offset_m": list(self.camera_offset)}),
            **({} if self.calibration is None else {"calibration": dict(self.calibration)}),
            **({} if self.integrity is None else {"integrity": self.integrity_scores()}),
        }

    def integrity_scores(self) -> dict[str, Any]:
        """`loc2d.experiments.mrclam_integrity.integrity_scores` over the trajectory rows."""
        if self.integrity is None:
            return {}
        return integrity_scores(self.stamps, self.position_error, self.integrity, self.frame_rows(),
                                heading_error=self.heading_error)  # fmt: skip


@dataclass(frozen=True, eq=False)
class RobotResult:
    """One robot: its bearing count, how many are to other robots, when the trackers started (seconds
    after the first bearing), each estimator's result and the Vicon track (N, 3) for figures."""

    robot: int
    n_bearings: int
    n_false_bearings: int
    init_time: float
    estimators: tuple[EstimatorResult, ...]
    groundtruth: FloatArray

    def summary(self) -> dict[str, Any]:
        return {
            "robot": self.robot,
            "n_bearings": self.n_bearings,
            "n_false_bearings": self.n_false_bearings,
            "init_after_s": self.init_time,
            "estimators": [e.summary() for e in self.estimators],
        }


@dataclass(frozen=True, eq=False)
class MrclamResult:
    """A run over some robots of an MRCLAM dataset; ``landmarks`` (M, 2) the map; with
    ``estimated_camera_offset`` the table notes give the smoother's self-calibrated camera offsets."""

    dataset: str
    robots: tuple[RobotResult, ...]
    landmarks: FloatArray
    estimated_camera_offset: bool = False

    def summary(self) -> dict[str, Any]:
        return {"dataset": self.dataset, "results": [r.summary() for r in self.robots]}

    def tables(self) -> tuple[Table, ...]:
        rows: list[tuple[Any, ...]] = []
        notes: list[str] = []
        for r in self.robots:
            for e in r.estimators:
                s = e.summary()
                rows.append(
                    (
                        r.robot,
                        s["estimator"],
                        s["n_events"],
                        s["position_median_m"],
                        s["position_p90_m"],
                        s["heading_median_deg"],
                        s["bearings_used"],
                        s["robot_bearings_used"],
                        s["association_agreement"],
                        s["group_agreement"],
                        s["inside_fraction"],
                        s["n_reinit"],
                        s["integrity"]["status_share"]["tracking"] if "integrity" in s else float("nan"),
                    )
                )
                if self.estimated_camera_offset and e.camera_offset is not None:
                    x, y = e.camera_offset
                    notes.append(
                        f"robot {r.robot}: {e.name} camera offset in the robot frame ({x:+.3f}, {y:+.3f}) m"
                    )
                if e.calibration is not None:
                    notes.append(f"robot {r.robot}: {e.name} {calibration_note(e.calibration)}")
        return (Table.of("", TABLE_HEADERS, rows, notes),)


def calibration_note(c: dict[str, float]) -> str:
    """One line of a self-calibration (the keys of
    `loc2d.estimation.camera_calibration.CalibratedTrack.calibration`)."""
    return (
        f"self-calibration: camera ({c['camera_x_m']:+.3f}, {c['camera_y_m']:+.3f}) m, "
        f"yaw {c['camera_yaw_deg']:+.2f}°, latency {1e3 * c['latency_s']:.0f} ms, "
        f"turn gain {c['turn_gain']:.3f}, speed scale {c['speed_scale']:.3f}"
    )
