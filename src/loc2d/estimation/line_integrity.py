"""Integrity status and protection radius of the line-map EKF (`loc2d.estimation.line_ekf`), per scan.

The monitor only observes: it takes each scan's `Correction` (matches, NIS, prior and posterior),
the `LineEkfModel` (map, mounting pose, scanner noise) and the scan, and returns an
`IntegrityReport`: a status ``tracking | degraded | lost`` (``initializing`` and ``ambiguous``
belong to a global start, `IntegrityStatus` holds the whole vocabulary), the reasons, and a
protection radius. Three tests, each with a stated false-alarm probability under its noise model:

(a) **Windowed NIS.** The innovations of a consistent EKF are white and Gaussian, so the sum of the
    last W scans' NIS (each ``νᵀ S⁻¹ ν`` with ``2·n_matched`` dof) is χ² with the summed dof D; the
    test fails when it exceeds ``χ²_D(1 − α_nis)`` (false alarms at rate α_nis per scan). A built
    map's line error is in every innovation of that line and does not change from scan to scan:
    the window's terms are then correlated, and the bound is the scaled χ² of `nis_window_bound`
    (share ``nis_map_share`` of the variance is the map's). Lines the
    EKF's own χ²₂ gate dropped do not enter (at the gate's 0.999 this truncation is negligible).
(b) **Explained beams.** The map is ray cast from the posterior mean (every ``beam_stride``-th
    beam; the result of `loc2d.sensors.lrf.cast_ranges`, nearest wall first). A returned beam is
    explained when ``|measured − cast| ≤ k_b · σ`` with the first-order spread of the residual at
    a correct pose (`loc2d.estimation._line_integrity_kernel.beam_gate2`):
    ``σ² = σd² + (σ_map² + a² σψ² + nᵀ P_xy n) / cos² φ + cast² tan² φ (P_θθ + σθ²)``, φ the
    incidence angle on the wall hit (normal n; |cos φ| floored at `MIN_INCIDENCE_COS`), a the hit
    point's distance from the segment's middle (σψ, the map's orientation error, turns a segment
    about it). A wall offset δ moves the hit by δ / cos φ along the beam, so a gate without φ
    rejects most beams that graze a wall near the robot at a correct pose. No-return beams (``inf``)
    carry no evidence and are not counted; a return where the map has none is unexplained. Noise
    model: at a correct pose a scan's beams are explained with probability π, which varies from
    place to place (clutter, people, glass and gaps in the map hide or open whole sectors): π has
    mean ``explained_prob`` and the beams of one scan are correlated by ``explained_rho``
    (π ~ Beta, the count beta-binomial; ρ = 0: independent beams, binomial). The test fails when the
    explained count is below the ``α_explained`` quantile of that null (`explained_min`).
(c) **Geometry.** The position information the matched lines add, ``Σ Hᵢᵀ Rᵢ⁻¹ Hᵢ`` (H of Teslić
    eq. (6), `loc2d.estimation.line_matching.map_lines_in_sensor`), equals ``P⁺⁻¹ − P⁻⁻¹`` of the
    EKF update; marginalised over heading and summed over the window it must have its smallest
    eigenvalue ≥ ``1 / geometry_sigma_m²``. When the largest passes and the smallest fails, the lines
    are (nearly) parallel: a corridor, whose along-track direction (the eigenvector of the smallest
    eigenvalue, world frame) is reported as unobserved on every scan; when both fail too few lines
    matched. A corridor alone is no failure: it is ``degraded`` once the protection radius, which
    grows along the unobserved direction, passes the alert limit.

Status: ``lost`` when the position σ exceeds ``lost_sigma_m`` or a failure of (a), (b) or "no lines"
has lasted ``lost_after_s``; else ``degraded`` on any failure or a protection radius above
``alert_limit_m`` (the reason names the unobserved direction when there is one), and for
``recover_after_s`` after the last one; else ``tracking``.

**Protection radius** (a bound on ``‖x̂_xy − x_xy‖`` that holds with probability ``1 − risk``):
with the posterior position covariance ``P`` (2×2), the window's NIS ratio ``q = NIS_W / D`` scales
it when ``q > 1`` (the residuals say the covariance is optimistic by q: ``P' = max(q, 1)·P``), the
map's own line uncertainty is common to every scan and never averages out, so it is added whole
(``P'' = P' + σ_map² I``, σ_map from the config or the filter's ``sigma_map_r``). For a Gaussian error
``e ~ N(0, P'')``, ``‖e‖² ≤ λmax · eᵀ P''⁻¹ e`` and ``eᵀ P''⁻¹ e ~ χ²₂``, so
``P(‖e‖ > k·σmax) ≤ P(χ²₂ > k²) = exp(−k²/2)``: ``k = sqrt(−2 ln risk)`` (the Rayleigh quantile,
3.72 for 10⁻³). Odometry errors that the proportional noise model treats as independent per
increment (a wheel scale error) add up linearly: a bias the filter does not know. Its bound b grows
by ``drift_per_m`` per metre moved, and each EKF update passes ``x⁺ − x = (I − K H)(x⁻ − x) + K v``
of it on, ``I − K H = P⁺ P⁻⁻¹``, so ``b ← ‖(P⁺ P⁻⁻¹)_xy‖₂ · b`` — along a corridor the lines leave
it whole, where every direction is observed it decays. A scan that fails (a) or (b) does not shrink
it (its matches may be wrong: a repeated feature one spacing off). The radius is ``k·σmax(P'') + b``
(a bound on a Gaussian plus a bounded bias).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum
from typing import NamedTuple

import numpy as np

from loc2d._typing import ArrayLike, FloatArray
from loc2d.errors import InputError
from loc2d.estimation._line_integrity_kernel import (
    N_OUT,
    N_RING,
    STATUS_NON_FINITE,
    STATUS_UNEVEN_BEAMS,
    StepFigures,
    figures,
    integrity_kernel,
    pack_params,
)
from loc2d.estimation.line_ekf import LineEkfModel
from loc2d.estimation.line_integrity_stats import (
    explained_min,
    line_information,
    nis_window_bound,
    protection_k,
)
from loc2d.estimation.line_matching import Correction

__all__ = [
    "IntegrityConfig",
    "IntegrityMonitor",
    "IntegrityReport",
    "IntegrityState",
    "IntegrityStatus",
    "LineMonitor",
    "explained_min",
    "integrity_step",
    "line_information",
    "nis_window_bound",
    "protection_k",
]

CORRIDOR_REASON = "corridor: along-track unobserved"


class IntegrityStatus(StrEnum):
    """The integrity vocabulary shared by every estimator."""

    INITIALIZING = "initializing"
    TRACKING = "tracking"
    DEGRADED = "degraded"
    LOST = "lost"
    AMBIGUOUS = "ambiguous"


def _prob(value: float, key: str) -> None:
    if not (isinstance(value, int | float) and 0.0 < value < 1.0):
        raise InputError(f"integrity.{key} must be in (0, 1), got {value!r}")


def _nonneg(value: float, key: str, *, positive: bool = False) -> None:
    ok = isinstance(value, int | float) and math.isfinite(value) and (value > 0 if positive else value >= 0)
    if not ok:
        raise InputError(
            f"integrity.{key} must be a finite number {'> 0' if positive else '>= 0'}, got {value!r}"
        )


@dataclass(frozen=True)
class IntegrityConfig:
    """Settings of the integrity monitor (JSON keys ``integrity.<name>``; see the module notes).

    Attributes
    ----------
    window : int
        W, the scans summed by the NIS and geometry tests.
    nis_false_alarm : float
        α of the windowed-NIS test (per scan).
    nis_map_share : float
        f, the share of each line innovation's variance that is the map line's own error: common to
        every scan of the window that sees the line, so the window's terms are correlated
        (`nis_window_bound`); 0: independent scans (χ²_D).
    explained_gate_sigma : float
        k_b of the per-beam gate.
    explained_prob : float
        The noise model of the beam test: share of returned beams explained at a correct pose.
    explained_false_alarm : float
        α of the beam test (under the binomial model).
    beam_stride : int
        Cast every n-th beam (1: all).
    beams_every : int
        Run the beam test on every n-th scan (the ray cast is the monitor's main cost); the scans
        between reuse its verdict.
    geometry_sigma_m : float
        The window's lines must constrain every position direction to this σ [m].
    integrity_risk : float
        Probability that the error exceeds the protection radius while tracking.
    drift_per_m : float
        Dead-reckoning bias per metre travelled along an unobserved direction [m/m].
    explained_rho : float
        ρ of the beam test's noise model: the correlation between two beams' being explained in one
        scan (a person, glass, a gap in the map hide or open a sector, and how complete the map is
        varies from place to place); 0: independent beams (binomial), > 0: beta-binomial.
    alert_limit_m : float
        The largest protection radius [m] that ``tracking`` allows (the error the application must
        be warned of). A corridor (a direction unobserved) keeps ``tracking`` while its radius, with
        the dead-reckoning bias, stays within it; beyond it the status is ``degraded``.
    sigma_map_m : float or None
        Position uncertainty of the map [m]; None: the filter's ``sigma_map_r``.
    lost_after_s : float
        Failed NIS / beam / no-lines tests held this long [s] → ``lost``.
    recover_after_s : float
        Scans after a failure stay ``degraded`` this long [s].
    lost_sigma_m : float
        Position σ [m] above which the status is ``lost`` at once.
    matched_min_share : float
        A scan of ≥ ``matched_min_lines`` lines with at most this share matched fails (a jump of the
        robot: the map explains its lines nowhere near the prediction); 0: only none matched fails.
    """

    window: int = 10
    nis_false_alarm: float = 1e-3
    nis_map_share: float = 0.0
    explained_gate_sigma: float = 3.0
    explained_prob: float = 0.6
    explained_false_alarm: float = 1e-3
    beam_stride: int = 2
    beams_every: int = 6
    geometry_sigma_m: float = 0.1
    integrity_risk: float = 1e-3
    drift_per_m: float = 0.05
    explained_rho: float = 0.0
    alert_limit_m: float = 1.0
    sigma_map_m: float | None = None
    lost_after_s: float = 5.0
    recover_after_s: float = 1.0
    lost_sigma_m: float = 1.0
    matched_min_share: float = 0.25
    matched_min_lines: int = 4

    def __post_init__(self) -> None:
        for key in ("window", "beam_stride", "beams_every", "matched_min_lines"):
            v = getattr(self, key)
            if not (isinstance(v, int) and not isinstance(v, bool) and v >= 1):
                raise InputError(f"integrity.{key} must be an integer >= 1, got {v!r}")
        for key in ("nis_false_alarm", "explained_prob", "explained_false_alarm", "integrity_risk"):
            _prob(getattr(self, key), key)
        for key in ("explained_gate_sigma", "geometry_sigma_m", "lost_sigma_m"):
            _nonneg(getattr(self, key), key, positive=True)
        for key in ("drift_per_m", "lost_after_s", "recover_after_s"):
            _nonneg(getattr(self, key), key)
        _nonneg(self.alert_limit_m, "alert_limit_m", positive=True)
        f = self.nis_map_share
        if not (isinstance(f, int | float) and 0.0 <= f < 1.0):
            raise InputError(f"integrity.nis_map_share must be in [0, 1), got {f!r}")
        for key in ("explained_rho", "matched_min_share"):
            v = getattr(self, key)
            if not (isinstance(v, int | float) and 0.0 <= v < 1.0):
                raise InputError(f"integrity.{key} must be in [0, 1), got {v!r}")
        if self.sigma_map_m is not None:
            _nonneg(self.sigma_map_m, "sigma_map_m")

    @property
    def protection_k(self) -> float:
        """k of the protection radius, ``sqrt(−2 ln risk)``."""
        return protection_k(self.integrity_risk)


class IntegrityReport(NamedTuple):
    """One scan's integrity figures (a named tuple: built at the scan rate).

    ``status`` and ``reasons`` (empty while tracking); ``protection_m`` [m]; ``sigma_xy_m`` (largest
    position σ of the posterior), ``sigma_heading`` [rad]; ``nis_window`` over ``nis_dof`` dof against
    ``nis_bound``; ``explained`` (fraction of counted beams, NaN when none returned), ``n_beams``
    counted, ``n_no_return``, ``explained_min`` (the passing fraction); ``info_min``, ``info_max``
    [1/m²] of the window's position information and ``unobserved`` (2,) its weakest direction
    (world frame, unit) or None when observed; ``inflation`` (max(q, 1)); ``drift_m`` (the bias term)
    and ``unobserved_m`` (distance moved with a direction unobserved); ``n_matched``.
    """

    status: IntegrityStatus
    reasons: tuple[str, ...]
    protection_m: float
    sigma_xy_m: float
    sigma_heading: float
    nis_window: float
    nis_dof: int
    nis_bound: float
    explained: float
    n_beams: int
    n_no_return: int
    explained_min: float
    info_min: float
    info_max: float
    unobserved: FloatArray | None
    inflation: float
    drift_m: float
    unobserved_m: float
    n_matched: int

    @property
    def tracking(self) -> bool:
        return self.status is IntegrityStatus.TRACKING


class IntegrityState(NamedTuple):
    """What the monitor carries from scan to scan (immutable; `integrity_step` returns a new one).

    ``ring`` (W, 5): the last W scans' NIS, dof and position information (xx, xy, yy);
    ``n_scans`` seen; ``last_mean`` (3,) the previous posterior mean (None
    before the first scan); ``unobserved_m``; ``stamp`` of the last scan; ``hard_fail_since`` and
    ``last_fail`` stamps (NaN: none); ``status`` of the last scan; ``beams`` (explained, counted,
    no-return) of the last beam test; ``drift_m`` the bound on the dead-reckoning bias.
    """

    ring: FloatArray
    n_scans: int
    last_mean: FloatArray | None
    unobserved_m: float
    stamp: float
    hard_fail_since: float
    last_fail: float
    status: IntegrityStatus
    beams: tuple[int, int, int]
    drift_m: float = 0.0

    @classmethod
    def initial(cls, config: IntegrityConfig) -> IntegrityState:
        w = config.window
        nan = math.nan
        return cls(np.zeros((w, N_RING)), 0, None, 0.0, -math.inf,
                   nan, nan, IntegrityStatus.TRACKING, (0, 0, 0))  # fmt: skip


#: Floor of |cos| of a beam's incidence angle on a wall in the per-beam gate (84°: grazing beams).
MIN_INCIDENCE_COS = 0.1


def _params(config: IntegrityConfig, model: LineEkfModel) -> FloatArray:
    ext = model.extraction
    sig_map = model.config.sigma_map_r if config.sigma_map_m is None else config.sigma_map_m
    return pack_params(gate_sigma=config.explained_gate_sigma, var_d=(ext.sigma_d or 0.0) ** 2,
                       var_theta=(ext.sigma_theta or 0.0) ** 2, k_protect=config.protection_k,
                       var_map=sig_map**2, drift_per_m=config.drift_per_m,
                       info_min=1.0 / config.geometry_sigma_m**2,
                       var_map_psi=model.config.sigma_map_psi**2, min_cos=MIN_INCIDENCE_COS)  # fmt: skip


_NO_MEAN = np.full(3, np.nan)
_NO_MEAN.setflags(write=False)


def integrity_step(
    config: IntegrityConfig,
    state: IntegrityState,
    correction: Correction,
    model: LineEkfModel,
    ranges: ArrayLike,
    angles: ArrayLike,
    stamp: float,
    *,
    max_range: float = math.inf,
    params: FloatArray | None = None,
) -> tuple[IntegrityState, IntegrityReport]:
    """One scan of the monitor (a pure step): the new state and the scan's report.

    ``ranges``, ``angles`` (n,) the scan in the sensor frame (no-return beams ``inf``; angles evenly
    spaced), ``max_range`` [m] the scanner's (the map is cast from ``model``'s mounting pose);
    ``stamp`` [s]: hold times run on the largest stamp seen (a log's stamps may go back a little).
    ``params``: `_params` of (config, model), precomputed.
    """
    if not isinstance(stamp, int | float) or not math.isfinite(stamp):
        raise InputError(f"integrity: scan stamp must be a finite number, got {stamp!r}")
    stamp = max(float(stamp), state.stamp)  # hold times on a monotone clock (logs have stamps out of order)
    post = correction.belief
    mean = np.ascontiguousarray(post.mean, dtype=np.float64)
    post_cov = np.ascontiguousarray(post.cov, dtype=np.float64)
    prior_cov = np.ascontiguousarray(correction.prior.cov, dtype=np.float64)
    if mean.shape != (3,) or post_cov.shape != (3, 3) or prior_cov.shape != (3, 3):
        raise InputError("integrity: the correction's beliefs must be poses (3,) with covariances (3, 3)")
    r = np.asarray(ranges, dtype=np.float64)
    a = np.asarray(angles, dtype=np.float64)
    if r.ndim != 1 or r.shape != a.shape:
        raise InputError(f"integrity: ranges {r.shape} and angles {a.shape} must have the same length")
    beams_now = state.n_scans % config.beams_every == 0
    slot = state.n_scans % config.window
    ring = state.ring.copy()
    out = np.empty(N_OUT)
    code = integrity_kernel(
        prior_cov, mean, post_cov, _NO_MEAN if state.last_mean is None else state.last_mean,
        float(correction.nis), int(correction.n_matched), r, a, config.beam_stride, beams_now,
        model.segments, model.mounting_pose, float(max_range), ring, slot,
        state.unobserved_m, state.drift_m, _params(config, model) if params is None else params, out,
    )  # fmt: skip
    if code == STATUS_NON_FINITE:
        raise InputError("integrity: the correction's belief is not finite")
    if code == STATUS_UNEVEN_BEAMS:
        raise InputError("integrity: beam angles must be evenly spaced and increasing")
    f = figures(out)
    if not beams_now:
        f = f._replace(explained=state.beams[0], counted=state.beams[1], no_return=state.beams[2])
    n_lines = int(np.asarray(correction.matches).shape[0])
    return _decide(config, state, f, ring, mean, stamp, int(correction.n_matched), n_lines)


def _decide(
    config: IntegrityConfig,
    state: IntegrityState,
    o: StepFigures,
    ring: FloatArray,
    mean: FloatArray,
    stamp: float,
    n_matched: int,
    n_lines: int,
) -> tuple[IntegrityState, IntegrityReport]:
    """The tests' verdicts, the status with its hold times, the radius, the new state."""
    dof = int(o.dof_sum)
    nis_w = o.nis_sum
    bound = nis_window_bound(dof, config.nis_false_alarm, config.nis_map_share,
                             min(state.n_scans + 1, config.window))  # fmt: skip
    n_beams = int(o.counted)
    n_expl = int(o.explained)
    k_min = explained_min(n_beams, config.explained_prob, config.explained_false_alarm, config.explained_rho)
    info_lo, info_hi = o.info_min, o.info_max
    info_min = 1.0 / config.geometry_sigma_m**2
    sigma_xy = o.sigma_xy
    hard: list[str] = []
    soft: list[str] = []
    if nis_w > bound:
        hard.append(
            f"NIS: {nis_w:.1f} > chi2_{dof}({1 - config.nis_false_alarm:g}) = {bound:.1f} "
            f"over {config.window} scans"
        )
    if n_beams == 0:
        hard.append("explained: no beam returned")
    elif n_expl < k_min:
        hard.append(
            f"explained: {n_expl}/{n_beams} beams < {k_min} "
            f"(p={config.explained_prob:g}, rho={config.explained_rho:g})"
        )
    if n_lines >= config.matched_min_lines and n_matched <= config.matched_min_share * n_lines:
        hard.append(f"matched: {n_matched}/{n_lines} lines <= {config.matched_min_share:g}")
    unobserved = None
    unobs_m = o.unobserved_m
    if info_hi < info_min:
        hard.append("geometry: no matched lines" if dof == 0 else "geometry: too few matched lines")
    elif info_lo < info_min:
        unobserved = np.array([o.dir_x, o.dir_y])
    # the update's information reduces the dead-reckoning bias only when the scan passes the tests
    # (a wrong association, e.g. a repeated feature one spacing off, must not clear it)
    drift = o.drift * o.shrink if not hard else o.drift
    protection = config.protection_k * o.sigma_protect + drift
    if protection > config.alert_limit_m:
        if unobserved is not None:
            soft.append(
                f"{CORRIDOR_REASON} (direction {unobserved[0]:+.2f}, {unobserved[1]:+.2f}; "
                f"{unobs_m:.1f} m; protection {protection:.2f} m > {config.alert_limit_m:g} m)"
            )
        else:
            soft.append(f"protection: {protection:.2f} m > alert limit {config.alert_limit_m:g} m")
    since = state.hard_fail_since
    since = (stamp if math.isnan(since) else since) if hard else math.nan
    failed = bool(hard or soft)
    last_fail = stamp if failed else state.last_fail
    if sigma_xy > config.lost_sigma_m:
        status = IntegrityStatus.LOST
        hard.append(f"diverged: position sigma {sigma_xy:.2f} m > {config.lost_sigma_m:g} m")
    elif hard and stamp - since >= config.lost_after_s:
        status = IntegrityStatus.LOST
    elif failed:
        status = IntegrityStatus.DEGRADED
    elif not math.isnan(last_fail) and stamp - last_fail < config.recover_after_s:
        status = IntegrityStatus.DEGRADED
        soft.append(f"recovering: tests passed for {stamp - last_fail:.2f} s < {config.recover_after_s:g} s")
    else:
        status = IntegrityStatus.TRACKING
    beams = (n_expl, n_beams, int(o.no_return))
    new_state = IntegrityState(ring, state.n_scans + 1, mean.copy(), unobs_m, stamp,
                               since, last_fail, status, beams, drift)  # fmt: skip
    report = IntegrityReport(
        status, tuple(hard + soft), protection, sigma_xy, o.sigma_heading, nis_w, dof, bound,
        n_expl / n_beams if n_beams else math.nan, n_beams, int(o.no_return),
        k_min / n_beams if n_beams else math.nan, info_lo, info_hi, unobserved, o.inflation,
        drift, unobs_m, n_matched,
    )  # fmt: skip
    return new_state, report


def _model_range(model: LineEkfModel) -> float:
    seg = model.extraction.segmentation
    return float(seg.max_range) if seg is not None else math.inf


class IntegrityMonitor:
    """The monitor of one line-EKF run: `integrity_step` over a held state.

    ``max_range`` [m] of the scanner (beams beyond it are no-returns; default the model's
    segmentation range); ``update(correction, ranges, angles, stamp)`` → `IntegrityReport`;
    ``reset()`` starts over (a new start or lock). The monitor only reads the correction: the
    filter's trajectory does not depend on it.
    """

    def __init__(
        self, model: LineEkfModel, config: IntegrityConfig | None = None, *, max_range: float | None = None
    ):
        if not isinstance(model, LineEkfModel):
            raise InputError("IntegrityMonitor needs a LineEkfModel")
        self.config = config or IntegrityConfig()
        if not isinstance(self.config, IntegrityConfig):
            raise InputError("IntegrityMonitor: config must be an IntegrityConfig")
        rng = _model_range(model) if max_range is None else max_range
        if not (isinstance(rng, int | float) and rng > 0):
            raise InputError(f"IntegrityMonitor: max_range must be > 0, got {max_range!r}")
        self.model = model
        self.max_range = float(rng)
        self.params = _params(self.config, model)
        self.state = IntegrityState.initial(self.config)

    def reset(self) -> None:
        """Forget the window and the hold times."""
        self.state = IntegrityState.initial(self.config)

    def update(
        self, correction: Correction, ranges: ArrayLike, angles: ArrayLike, stamp: float
    ) -> IntegrityReport:
        """Monitor one scan; see `integrity_step`."""
        self.state, report = integrity_step(self.config, self.state, correction, self.model, ranges, angles,
                                            stamp, max_range=self.max_range, params=self.params)  # fmt: skip
        return report


class LineMonitor:
    """`IntegrityMonitor` with the model given per scan: ``update(model, correction, ranges, angles,
    stamp)`` and ``reset()`` (the ``Monitor`` protocol of `loc2d.estimation.line_tracker`). A new
    model (another map or scanner) resets the window."""

    def __init__(self, config: IntegrityConfig | None = None, *, max_range: float | None = None):
        self.config = config or IntegrityConfig()
        if not isinstance(self.config, IntegrityConfig):
            raise InputError("LineMonitor: config must be an IntegrityConfig")
        self.max_range = max_range
        self._monitor: IntegrityMonitor | None = None

    def reset(self) -> None:
        if self._monitor is not None:
            self._monitor.reset()

    def update(
        self, model: LineEkfModel, correction: Correction, ranges: ArrayLike, angles: ArrayLike, stamp: float
    ) -> IntegrityReport:
        if self._monitor is None or self._monitor.model is not model:
            self._monitor = IntegrityMonitor(model, self.config, max_range=self.max_range)
        return self._monitor.update(correction, ranges, angles, stamp)
