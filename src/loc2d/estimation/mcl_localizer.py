"""A stateful Monte-Carlo localizer: odometry and scans in, a pose with status out (AMCL's loop).

`MonteCarloLocalizer` holds the particles of `loc2d.estimation.mcl` and runs AMCL's cycle on each
scan: a filter update only after the odometry moved ``update_min_d`` / ``update_min_a`` since the
last one (the first scan always updates), then predict (Table 5.6), weight (Table 6.3), update the
recovery averages (Table 8.3), estimate the dominant cluster, and every ``resample_interval``-th
update resample to the KLD size (Fox 2003) with random injection. Between updates the pose is the
last estimate moved by the odometry since it (as AMCL's map → odom transform does).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from loc2d._rng import RngLike, as_generator
from loc2d._typing import ArrayLike, FloatArray
from loc2d.errors import InputError
from loc2d.estimation.mcl import (
    BeamModel,
    LikelihoodField,
    MclPose,
    ParticleSet,
    RecoveryState,
    mcl_estimate,
    mcl_init_gaussian,
    mcl_init_global,
    mcl_predict,
    mcl_resample,
    mcl_update,
    recovery_step,
)
from loc2d.estimation.mcl_config import MclConfig
from loc2d.geometry.poses import compose_poses, relative_pose

__all__ = ["MclEstimate", "MclStatus", "MonteCarloLocalizer"]


class MclStatus(StrEnum):
    """The integrity vocabulary's states that MCL reports (`loc2d.estimation.mcl_config.StatusConfig`)."""

    INITIALIZING = "initializing"
    TRACKING = "tracking"
    LOST = "lost"


@dataclass(frozen=True, eq=False)
class MclEstimate:
    """The pose at one scan.

    Attributes
    ----------
    stamp : float
    pose : ndarray, shape (3,)
        Robot in the map frame (the dominant cluster's mean, moved by odometry since the last update).
    cov : ndarray, shape (3, 3)
        The dominant cluster's covariance at the last update.
    status : MclStatus
    protection_m : float
        ``status.protection_sigmas`` × the largest position σ of ``cov`` [m].
    n_particles : int
    updated : bool
        Whether a filter update ran on this scan.
    injection : float
        The recovery's injection probability max(0, 1 − w_fast / w_slow) after the last update.
    n_beams : int
        Beams used by the last update.
    n_explained : int
        Of those, the beams whose end point lies within 2 σ_hit of a wall at the estimate.
    """

    stamp: float
    pose: FloatArray
    cov: FloatArray
    status: MclStatus
    protection_m: float
    n_particles: int
    updated: bool
    injection: float
    n_beams: int
    n_explained: int

    @property
    def sigma_xy(self) -> float:
        """sqrt of the largest eigenvalue of the position covariance [m]."""
        return float(math.sqrt(max(float(np.linalg.eigvalsh(self.cov[:2, :2])[-1]), 0.0)))


def _pose3(value: ArrayLike, what: str) -> FloatArray:
    p = np.asarray(value, dtype=np.float64).reshape(-1)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise InputError(f"{what} must be 3 finite numbers (x, y, heading), got {value!r}")
    return p


class MonteCarloLocalizer:
    """AMCL's cycle over a stream of odometry poses and scans.

    Parameters
    ----------
    field : LikelihoodField
    config : MclConfig, optional (AMCL's defaults)
    rng : numpy Generator, int or None
        All random draws (initialisation, motion noise, resampling, injection).
    initial_pose : array_like, shape (3,), optional
        A pose prior's mean (robot in the map); None: uniform global start with ``config.n_global``.
    initial_cov : array_like, shape (3, 3), optional
        The prior's covariance (default diag(0.5 m, 0.5 m, 15°)², AMCL's initial_cov defaults).
    mounting_pose : array_like, shape (3,)
        The laser in the robot frame.
    max_range : float, optional
        z_max [m] of the scans; a scan may give its own, else the first scan's largest finite range
        rounded up to a metre is taken.
    """

    def __init__(
        self,
        field: LikelihoodField,
        config: MclConfig | None = None,
        *,
        rng: RngLike = None,
        initial_pose: ArrayLike | None = None,
        initial_cov: ArrayLike | None = None,
        mounting_pose: ArrayLike = (0.0, 0.0, 0.0),
        max_range: float | None = None,
    ) -> None:
        self.field = field
        self.config = config or MclConfig()
        self.rng = as_generator(rng)
        self.mounting_pose = _pose3(mounting_pose, "mounting_pose")
        self._prior: tuple[FloatArray, FloatArray] | None = None
        if initial_pose is not None:
            cov = np.diag([0.5**2, 0.5**2, math.radians(15.0) ** 2]) if initial_cov is None else initial_cov
            self._prior = (_pose3(initial_pose, "initial_pose"), np.asarray(cov, dtype=np.float64))
            mcl_init_gaussian(self._prior[0], self._prior[1], 1, 0)  # validate now, not at the first scan
        self._max_range = max_range
        self._models: dict[float, BeamModel] = {}
        self._particles: ParticleSet | None = None
        self._recovery = RecoveryState()
        self._odo: FloatArray | None = None
        self._odo_at_update = np.zeros(3)
        self._pose_at_update = np.zeros(3)
        self._last: MclPose | None = None
        self._status = MclStatus.INITIALIZING
        self._n_updates = 0
        self._n_beams = 0
        self._n_explained = 0

    @property
    def particles(self) -> ParticleSet | None:
        """The current particle set (None before the first scan)."""
        return self._particles

    @property
    def recovery(self) -> RecoveryState:
        return self._recovery

    @property
    def status(self) -> MclStatus:
        """The status after the last filter update (``initializing`` before the first)."""
        return self._status

    def add_odometry(self, stamp: float, pose: ArrayLike) -> None:
        """The odometry pose (3,) (its own frame) at ``stamp``; the next scan uses the latest one."""
        self._odo = _pose3(pose, "odometry pose")

    def _model(self, max_range: float | None, ranges: FloatArray) -> BeamModel:
        z = max_range if max_range is not None else self._max_range
        if z is None:
            fin = ranges[np.isfinite(ranges)]
            z = float(math.ceil(fin.max())) + 1.0 if fin.size else 1.0
            self._max_range = z
        z = float(z)
        model = self._models.get(z)
        if model is None:
            model = BeamModel.create(self.field, self.config.laser, z, self.mounting_pose)
            self._models[z] = model
        return model

    def _moved(self, odo: FloatArray) -> bool:
        d = relative_pose(self._odo_at_update, odo)
        cfg = self.config
        return bool(math.hypot(d[0], d[1]) >= cfg.update_min_d or abs(d[2]) >= cfg.update_min_a)

    def add_scan(
        self, stamp: float, ranges: ArrayLike, angles: ArrayLike, *, max_range: float | None = None
    ) -> MclEstimate:
        """Process one scan (``ranges``, ``angles`` (n,), the sensor frame; ``inf`` = no return)."""
        r = np.asarray(ranges, dtype=np.float64).reshape(-1)
        a = np.asarray(angles, dtype=np.float64).reshape(-1)
        if r.size == 0 or r.shape != a.shape or not np.all(np.isfinite(a)):
            raise InputError(f"scan at {stamp}: no beams, or {r.size} ranges for {a.size} angles (finite)")
        model = self._model(max_range, r)
        odo = self._odo if self._odo is not None else np.zeros(3)
        if self._particles is None:
            self._particles = self._initial_particles()
            self._odo_at_update = odo.copy()
            updated = True
        elif self._moved(odo):
            self._particles = mcl_predict(
                self._particles, self._odo_at_update, odo, self.config.motion, self.rng
            )
            self._odo_at_update = odo.copy()
            updated = True
        else:
            updated = False
        last = self._filter_update(self._particles, model, r, a) if updated else self._last
        if last is None:  # pragma: no cover - the first scan always updates
            raise RuntimeError("MonteCarloLocalizer: no filter update yet")
        pose = compose_poses(self._pose_at_update, relative_pose(self._odo_at_update, odo))
        cov = last.cov
        sigma = math.sqrt(max(float(np.linalg.eigvalsh(cov[:2, :2])[-1]), 0.0))
        return MclEstimate(
            float(stamp),
            pose,
            cov,
            self._status,
            self.config.status.protection_sigmas * sigma,
            len(self._particles),
            updated,
            self._recovery.injection_probability,
            self._n_beams,
            self._n_explained,
        )

    def _initial_particles(self) -> ParticleSet:
        if self._prior is None:
            return mcl_init_global(self.field, self.config.n_global, self.rng)
        return mcl_init_gaussian(self._prior[0], self._prior[1], self.config.kld.n_max, self.rng)

    def _filter_update(
        self, particles: ParticleSet, model: BeamModel, ranges: FloatArray, angles: ArrayLike
    ) -> MclPose:
        cfg = self.config
        upd = mcl_update(particles, model, ranges, angles)
        self._n_beams = upd.n_beams
        self._recovery = recovery_step(self._recovery, upd.log_w_avg, cfg.recovery)
        self._n_updates += 1
        est = mcl_estimate(upd.particles, cfg.kld)
        _, self._n_explained = model.explained(est.mean, ranges, angles, 2.0 * cfg.laser.sigma_hit)
        self._last = est
        self._pose_at_update = est.mean
        self._status = self._status_of(est, upd.n_beams)
        parts = upd.particles
        if self._n_updates % cfg.resample_interval == 0:
            cap = cfg.kld.n_max if self._status is MclStatus.TRACKING else cfg.n_global
            inject = self._recovery.injection_probability if cfg.recovery.enabled else 0.0
            parts = mcl_resample(
                parts, cfg.kld, self.rng, n_cap=cap, inject_probability=inject, field=self.field
            )
        self._particles = parts
        return est

    def _status_of(self, est: MclPose, n_beams: int) -> MclStatus:
        st = self.config.status
        if n_beams == 0:
            return self._status
        if self._recovery.injection_probability > st.lost_injection:
            return MclStatus.LOST
        sxy = math.sqrt(max(float(np.linalg.eigvalsh(est.cov[:2, :2])[-1]), 0.0))
        sth = math.sqrt(max(float(est.cov[2, 2]), 0.0))
        if est.weight >= st.cluster_weight and sxy <= st.sigma_xy and sth <= st.sigma_heading:
            return MclStatus.TRACKING
        return MclStatus.INITIALIZING
