"""Integrity of the bearing trackers: a status and a protection radius on every pose.

Two monitors, one vocabulary (`loc2d.estimation.localizer_config.LocalizerStatus`): `SetMonitor`
for the set-membership tracker (Hanebeck & Schmidt §4, `loc2d.estimation.set_membership`) and
`BankMonitor` for the multi-hypothesis EKF bank (`loc2d.estimation.bearing_mht`). Both observe one
bearing event at a time and keep a sliding window of the last ``window`` *candidate* bearings (every
bearing; with identities given, the identified ones). Each returns an `IntegrityStep`.

**Set-membership** (per event: fused, inconsistent, or not associated):

- *inconsistent intersection*: the bearing's strip misses the set, Ω^P ∩ Ω^M = ∅ (the empty case of
  eqs. (24)–(26)); ``lost_inconsistent`` of them in a row, or the caller's external contradiction (the
  bank's estimate outside the set), is ``lost``;
- *consistency measure* CM = W_E / √(W_P W_M) ∈ [0, 1] of eq. (29), per fused bearing: the window's
  mean below ``cm_min`` is ``degraded`` (the bearings barely overlap the set: the set is too small
  for the data or the association is wrong);
- *share fused* over the window: below ``lost_explained`` ``lost``, below ``degraded_explained``
  ``degraded``.

Protection radius: the bounding set itself — the largest semi-axis ``√λmax(C_xy)`` of its projection
onto x, y (the 2 × 2 position block C_xy of the shape matrix C^E, eq. (7)) — plus the camera lever
``|o| · √C_ψψ`` (a robot pose reported from a camera set with the camera at ``o`` in the robot frame)
and ``margin``.

**EKF bank** (per event: the reported hypothesis associated the bearing with a landmark, or not):

- *windowed NIS*: the normalised innovation squared of each associated bearing, summed over the
  window's associated bearings (n of them), against the χ²ₙ quantile at ``1 − nis_risk`` (a consistent
  EKF's innovations are white: the sum is χ²ₙ); above it ``degraded``. The NIS is computed from the
  *posterior* of each event: the residual ``r⁺ = β − h(x⁺)`` has variance ``σ² − H P⁺ Hᵀ`` and for a
  linear update ``r⁺² / (σ² − H P⁺ Hᵀ) = ν² / (H P⁻ Hᵀ + σ²)`` exactly (``r⁺ = σ² S⁻¹ ν``), so the
  posterior alone gives the innovation test;
- *the hypotheses' weights*: the reported hypothesis' share of the weight, bounded above by
  ``1 / (1 + e^{Δ})`` (Δ ≤ 0 the runner-up's log-weight relative to the best); below ``dominance``
  ``ambiguous`` (no hypothesis dominates); and for ``ambiguous_hold`` seconds after the reported
  hypothesis switched to a distinct one (its position moved beyond its odometry prediction by more
  than ``switch_distance`` and k σ of the previous event): on MRCLAM a wrong hypothesis often wins a
  close contest and is then as consistent with the bearings as the right one would be;
- *look-alike poses*: the caller's ``twin`` flag, set while the bearings of the last ``twin_window``
  seconds do not separate the bank's trajectory from a twin trajectory of the map's near symmetries
  (`loc2d.estimation.bearing_twins`; the rival the weights cannot show once it was pruned):
  ``ambiguous``;
- *share associated* over the window (``lost_explained``, ``degraded_explained`` as above) and the
  position spread ``√tr P_xy`` above ``lost_sigma``: ``lost``.

Protection radius: ``k · √(q · λmax(P_xy)) + |o| · k · √(q · P_ψψ) + margin`` with ``q = max(1, NIS_W / n)``
the window's NIS ratio (the residuals say the covariance is optimistic by q) and k the radius of the
``protection_probability`` disc of a 2-D Gaussian, ``k = √χ²₂(p)`` (3.72 at 0.999).

Both: ``initializing`` until ``settle`` bearings were fused / associated after a (re)start and for
``relock_hold`` seconds after the last ``lost`` (re-acquiring; the set also while its association
source, the bank, is lost or initialising), and
``degraded`` whenever the protection radius exceeds ``alert_limit`` (the radius says the pose is not
good enough to be called tracking). The order is lost > initializing > ambiguous > degraded > tracking.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.stats import chi2

from loc2d._typing import FloatArray
from loc2d.errors import InputError
from loc2d.estimation.localizer_config import LocalizerStatus

__all__ = [
    "STATUS_CODES",
    "BankMonitor",
    "BearingIntegrityConfig",
    "IntegrityStep",
    "IntegrityTrace",
    "SetMonitor",
    "posterior_nis",
    "status_names",
]

#: The status words in code order (an `IntegrityTrace` stores the index into this tuple).
STATUS_CODES: tuple[LocalizerStatus, ...] = tuple(LocalizerStatus)
_CODE = {s: i for i, s in enumerate(STATUS_CODES)}


@dataclass(frozen=True)
class BearingIntegrityConfig:
    """Thresholds of the bearing trackers' integrity monitors (see the module docstring).

    window : candidate bearings in the sliding window.
    settle : bearings fused (associated) after a (re)start before the status can be ``tracking``.
    lost_explained, degraded_explained : shares of the window's candidate bearings fused (associated)
        below which the status is ``lost`` / ``degraded`` (the lost test needs half a window).
    lost_sigma : EKF position spread √tr P_xy [m] at which the bank is ``lost``.
    lost_inconsistent : consecutive inconsistent intersections at which the set is ``lost``.
    cm_min : the window's mean consistency measure (eq. (29)) below which the set is ``degraded``.
    nis_risk : false-alarm probability of the windowed NIS test per event.
    dominance : the reported hypothesis' weight share below which the bank is ``ambiguous``.
    ambiguous_hold : the bank stays ``ambiguous`` this long [s] after its reported hypothesis switched
        to a distinct one (a hypothesis that just took over has not yet shown that it is the right one).
    relock_hold : after ``lost``, the status is ``initializing`` this long [s] (re-acquiring: a tracker
        that found bearings to explain again after losing the robot may have found the wrong pose).
    switch_distance : the reported pose moving farther than this [m] (and farther than k σ) beyond its
        odometry prediction in one event is a switch of hypothesis.
    protection_probability : probability of the EKF protection disc (k = √χ²₂(p)).
    margin : added to both protection radii [m].
    alert_limit : protection radius [m] above which the status is ``degraded``.
    twin_window : the bank is ``ambiguous`` while the bearings of this many seconds do not separate its
        trajectory from a twin trajectory (`loc2d.estimation.bearing_twins`) by the likelihood ratio
        1 / ``nis_risk`` (the monitor's one risk); 0 disables the test.
    twin_share : a rigid motion mapping this share of the landmarks onto landmarks makes twins.
    """

    window: int = 12
    settle: int = 4
    lost_explained: float = 0.4
    degraded_explained: float = 0.55
    lost_sigma: float = 0.5
    lost_inconsistent: int = 12
    cm_min: float = 0.2
    nis_risk: float = 0.001
    dominance: float = 0.9
    ambiguous_hold: float = 20.0
    relock_hold: float = 30.0
    switch_distance: float = 0.3
    protection_probability: float = 0.999
    margin: float = 0.0
    alert_limit: float = 1.0
    twin_window: float = 10.0
    twin_share: float = 0.5

    def __post_init__(self) -> None:
        if self.window < 2 or self.settle < 0 or self.lost_inconsistent < 1:
            raise InputError("integrity window must be >= 2, settle >= 0 and lost_inconsistent >= 1")
        shares = {
            "lost_explained": self.lost_explained,
            "degraded_explained": self.degraded_explained,
            "cm_min": self.cm_min,
        }
        for name, v in shares.items():
            if not 0.0 <= v <= 1.0:
                raise InputError(f"integrity {name} must be in [0, 1], got {v}")
        opens = {
            "nis_risk": self.nis_risk,
            "dominance": self.dominance,
            "protection_probability": self.protection_probability,
        }
        for name, v in opens.items():
            if not 0.0 < v < 1.0:
                raise InputError(f"integrity {name} must be in (0, 1), got {v}")
        for name, v in {"ambiguous_hold": self.ambiguous_hold, "relock_hold": self.relock_hold}.items():
            if not (math.isfinite(v) and v >= 0):
                raise InputError(f"integrity {name} must be a finite number >= 0, got {v}")
        pos = {
            "lost_sigma": self.lost_sigma,
            "alert_limit": self.alert_limit,
            "switch_distance": self.switch_distance,
        }
        for name, v in pos.items():
            if not (math.isfinite(v) and v > 0):
                raise InputError(f"integrity {name} must be a finite number > 0, got {v}")
        if not (math.isfinite(self.twin_window) and self.twin_window >= 0 and 0.0 < self.twin_share <= 1.0):
            raise InputError("integrity twin_window must be >= 0 and twin_share in (0, 1]")
        if not (math.isfinite(self.margin) and self.margin >= 0):
            raise InputError(f"integrity margin must be a finite number >= 0, got {self.margin}")

    @property
    def k_sigma(self) -> float:
        """Radius in σ of the ``protection_probability`` disc of a 2-D Gaussian: √χ²₂(p)."""
        return math.sqrt(-2.0 * math.log1p(-self.protection_probability))


@dataclass(frozen=True)
class IntegrityStep:
    """One event's verdict: the status, the protection radius [m], the largest position σ (for the
    set: the largest position semi-axis) [m], the heading σ (semi-axis) [rad], the share of the
    window's candidate bearings fused / associated, and the names of the failed tests (set:
    ``contradicted``, ``inconsistent``, ``explained_lost``, ``settling``, ``relocking``,
    ``source_settling``, ``ambiguous``, ``explained``, ``consistency``, ``protection``; bank: ``spread``,
    ``explained_lost``, ``settling``, ``relocking``, ``ambiguous``, ``twin``, ``explained``, ``nis``,
    ``protection``)."""

    status: LocalizerStatus
    protection: float
    sigma_xy: float
    sigma_heading: float
    explained: float
    reasons: tuple[str, ...] = ()


@dataclass(frozen=True, eq=False)
class IntegrityTrace:
    """Per-event integrity of one tracker over K events: status codes (K,) (indices into
    `STATUS_CODES`), protection radii (K,) [m], position σ / semi-axis (K,) [m], heading σ /
    semi-axis (K,) [rad], whether each bearing was fused / associated (K,), the window's share of
    them (K,), and the failed tests of
    each event (K,) (`IntegrityStep.reasons`, space separated)."""

    status: np.ndarray
    protection: FloatArray
    sigma_xy: FloatArray
    sigma_heading: FloatArray
    used: np.ndarray
    explained: FloatArray
    reasons: tuple[str, ...] = ()

    @classmethod
    def collect(cls, steps: list[IntegrityStep], used: np.ndarray) -> IntegrityTrace:
        return cls(
            np.array([_CODE[s.status] for s in steps], dtype=np.int8),
            np.array([s.protection for s in steps], dtype=np.float64),
            np.array([s.sigma_xy for s in steps], dtype=np.float64),
            np.array([s.sigma_heading for s in steps], dtype=np.float64),
            np.asarray(used, dtype=bool),
            np.array([s.explained for s in steps], dtype=np.float64),
            tuple(" ".join(s.reasons) for s in steps),
        )

    def rows(self, sl: slice) -> IntegrityTrace:
        """The trace of the events ``sl``."""
        return IntegrityTrace(
            self.status[sl], self.protection[sl], self.sigma_xy[sl], self.sigma_heading[sl], self.used[sl],
            self.explained[sl], self.reasons[sl],
        )  # fmt: skip

    def names(self) -> list[str]:
        """The status words (K,)."""
        return status_names(self.status)


def status_names(codes: np.ndarray) -> list[str]:
    """Status words for codes (K,) (indices into `STATUS_CODES`)."""
    return [str(STATUS_CODES[int(c)]) for c in codes]


def _position_axes(shape: FloatArray) -> tuple[float, float]:
    """√λmax of the x, y block and √ of the heading entry of a (3, 3) shape or covariance (the larger
    eigenvalue of a symmetric 2 × 2 block in closed form)."""
    a, b, d = float(shape[0, 0]), 0.5 * float(shape[0, 1] + shape[1, 0]), float(shape[1, 1])
    lam = 0.5 * (a + d) + math.hypot(0.5 * (a - d), b)
    return math.sqrt(max(lam, 0.0)), math.sqrt(max(float(shape[2, 2]), 0.0))


def posterior_nis(
    pose: FloatArray, cov: FloatArray, bearing: float, landmark: FloatArray, sigma: float
) -> float:
    """NIS of one bearing from the EKF's posterior pose (3,) and covariance (3, 3) after fusing it:
    ``r⁺² / (σ² − H P⁺ Hᵀ)``, equal to the innovation's ``ν² / (H P⁻ Hᵀ + σ²)`` for a linear update (see
    the module docstring); H the bearing Jacobian ``(Δy/q, −Δx/q, −1)``, q the squared range."""
    dx, dy = float(landmark[0] - pose[0]), float(landmark[1] - pose[1])
    q = max(dx * dx + dy * dy, 1e-12)
    h = (dy / q, -dx / q, -1.0)
    r = math.remainder(bearing - (math.atan2(dy, dx) - float(pose[2])), 2.0 * math.pi)
    c = cov.tolist()
    s = sigma * sigma - float(sum(h[i] * c[i][j] * h[j] for i in range(3) for j in range(3)))
    return r * r / max(s, 1e-3 * sigma * sigma)


@dataclass
class _Window:
    """The last ``n`` candidate bearings: used flags and a value (CM or NIS) of the used ones."""

    n: int
    used: deque[bool] = field(default_factory=deque)
    values: deque[float] = field(default_factory=deque)

    def push(self, used: bool, value: float) -> None:
        self.used.append(used)
        self.values.append(value if used else 0.0)
        if len(self.used) > self.n:
            self.used.popleft()
            self.values.popleft()

    def share(self) -> float:
        return sum(self.used) / len(self.used) if self.used else 1.0

    def n_used(self) -> int:
        return sum(self.used)

    def sum_values(self) -> float:
        return sum(self.values)

    def clear(self) -> None:
        self.used.clear()
        self.values.clear()


#: The tests whose failure makes the status ``lost``; `SETTLING_REASONS` give ``initializing``,
#: ``ambiguous`` ``ambiguous``, any other failure ``degraded``.
LOST_REASONS = frozenset({"contradicted", "inconsistent", "explained_lost", "spread"})
#: The tests whose failure makes the status ``initializing``.
SETTLING_REASONS = frozenset({"settling", "relocking", "source_settling"})


def _verdict(reasons: tuple[str, ...]) -> LocalizerStatus:
    """The status from the failed tests, in the order lost > initializing > ambiguous > degraded."""
    if LOST_REASONS.intersection(reasons):
        return LocalizerStatus.LOST
    if SETTLING_REASONS.intersection(reasons):
        return LocalizerStatus.INITIALIZING
    if "ambiguous" in reasons or "twin" in reasons:
        return LocalizerStatus.AMBIGUOUS
    return LocalizerStatus.DEGRADED if reasons else LocalizerStatus.TRACKING


def _explained_status(cfg: BearingIntegrityConfig, w: _Window) -> LocalizerStatus | None:
    share = w.share()
    if len(w.used) >= w.n // 2 and share < cfg.lost_explained:
        return LocalizerStatus.LOST
    if len(w.used) >= w.n // 2 and share < cfg.degraded_explained:
        return LocalizerStatus.DEGRADED
    return None


class SetMonitor:
    """Integrity of the set-membership tracker, one event at a time (see the module docstring).

    ``offset`` (2,) is the camera's position in the robot frame (the set is the camera's pose)."""

    def __init__(self, config: BearingIntegrityConfig, offset: FloatArray | None = None) -> None:
        self.cfg = config
        self.lever = 0.0 if offset is None else float(np.hypot(offset[0], offset[1]))
        self.win = _Window(config.window)
        self.last_lost = -math.inf
        self.restart()

    def restart(self) -> None:
        """A new set (start or re-seed): the window and the counts begin again."""
        self.win.clear()
        self.fused_since = 0
        self.inconsistent_run = 0

    def update(
        self,
        shape: FloatArray,
        *,
        candidate: bool,
        fused: bool,
        inconsistent: bool,
        cm: float = 0.0,
        contradicted: bool = False,
        ambiguous: bool = False,
        source_settling: bool = False,
        stamp: float = 0.0,
    ) -> IntegrityStep:
        """The status after one event at ``stamp`` [s]: the set's shape C^E (3, 3); whether the bearing
        counts (``candidate``), was fused with consistency measure ``cm`` (eq. (29)), or its strip
        missed the set (``inconsistent``); ``contradicted``: an outside check says the set lost the
        robot; ``ambiguous``: the association source has no dominant hypothesis; ``source_settling``:
        the association source is itself lost or (re-)initialising."""
        cfg = self.cfg
        if candidate:
            self.win.push(fused, cm)
        self.fused_since += int(fused)
        self.inconsistent_run = (
            self.inconsistent_run + 1 if inconsistent else (0 if fused else self.inconsistent_run)
        )
        semi, semi_psi = _position_axes(shape)
        radius = semi + self.lever * semi_psi + cfg.margin
        n = self.win.n_used()
        by_share = _explained_status(cfg, self.win)
        fails = (
            ("contradicted", contradicted),
            ("inconsistent", self.inconsistent_run >= cfg.lost_inconsistent),
            ("explained_lost", by_share == LocalizerStatus.LOST),
            ("settling", self.fused_since < cfg.settle),
            ("relocking", stamp - self.last_lost <= cfg.relock_hold),
            ("source_settling", source_settling),
            ("ambiguous", ambiguous),
            ("explained", by_share is not None),
            ("consistency", n >= cfg.settle and n > 0 and self.win.sum_values() / n < cfg.cm_min),
            ("protection", radius > cfg.alert_limit),
        )
        reasons = tuple(name for name, failed in fails if failed)
        verdict = _verdict(reasons)
        if verdict == LocalizerStatus.LOST:
            self.last_lost = stamp
        return IntegrityStep(verdict, radius, semi, semi_psi, self.win.share(), reasons)


class BankMonitor:
    """Integrity of the EKF bank's reported hypothesis, one event at a time (see the module
    docstring). ``offset`` (2,) is the camera's position in the robot frame."""

    def __init__(self, config: BearingIntegrityConfig, offset: FloatArray | None = None) -> None:
        self.cfg = config
        self.lever = 0.0 if offset is None else float(np.hypot(offset[0], offset[1]))
        self.win = _Window(config.window)
        self.associated_since = 0
        self.last_switch = -math.inf
        self.last_lost = -math.inf
        self.prev_sigma = math.inf
        self._limits: dict[int, float] = {}

    def nis_limit(self, n: int) -> float:
        """χ²ₙ quantile at ``1 − nis_risk`` (cached)."""
        if n not in self._limits:
            self._limits[n] = float(chi2.ppf(1.0 - self.cfg.nis_risk, n))
        return self._limits[n]

    def observe(self, candidate: bool, associated: bool, nis: float = 0.0) -> None:
        """One bearing into the window (``candidate``: it counts), associated or not, with its NIS."""
        if candidate:
            self.win.push(associated, nis)
        self.associated_since += int(associated)

    def lost(self, cov: FloatArray) -> bool:
        """The bank's lost test on what the bank itself sees (the window's share associated and the
        position spread of covariance (3, 3)): the test the re-seeding runs at each frame."""
        spread = math.sqrt(max(float(cov[0, 0] + cov[1, 1]), 0.0))
        return spread >= self.cfg.lost_sigma or _explained_status(self.cfg, self.win) == LocalizerStatus.LOST

    def update(
        self,
        cov: FloatArray,
        *,
        candidate: bool,
        associated: bool,
        nis: float = 0.0,
        runner_up: float = -math.inf,
        stamp: float = 0.0,
        jump: float = 0.0,
        twin: bool | Callable[[], bool] = False,
    ) -> IntegrityStep:
        """The status after one event: the reported hypothesis' pose covariance (3, 3); whether the
        bearing counts (``candidate``) and was associated, with its NIS (`posterior_nis`); the
        runner-up's log-weight relative to the best (−inf: none); the event's ``stamp`` [s] and how far
        [m] the reported position moved beyond its odometry prediction from the previous event
        (``jump``: a switch of hypothesis starts ``ambiguous_hold``); ``twin``: the bearings do not
        separate the pose from a look-alike pose of the map (`loc2d.estimation.bearing_twins`), or a
        callable giving it, asked only when every other test passes (a costly test run only where it
        decides between ``tracking`` and ``ambiguous``)."""
        cfg = self.cfg
        self.observe(candidate, associated, nis)
        n = self.win.n_used()
        nis_sum = self.win.sum_values()
        q = max(1.0, nis_sum / n) if n else 1.0
        sig, sig_psi = _position_axes(cov)
        k = cfg.k_sigma
        radius = k * math.sqrt(q) * (sig + self.lever * sig_psi) + cfg.margin
        share_best = 1.0 / (1.0 + math.exp(runner_up)) if math.isfinite(runner_up) else 1.0
        if jump > max(cfg.switch_distance, k * self.prev_sigma):
            self.last_switch = stamp
        self.prev_sigma = sig
        spread = math.sqrt(max(float(cov[0, 0] + cov[1, 1]), 0.0))
        by_share = _explained_status(cfg, self.win)
        fails = (
            ("spread", spread >= cfg.lost_sigma),
            ("explained_lost", by_share == LocalizerStatus.LOST),
            ("settling", self.associated_since < cfg.settle),
            ("relocking", stamp - self.last_lost <= cfg.relock_hold),
            ("ambiguous", share_best < cfg.dominance or stamp - self.last_switch <= cfg.ambiguous_hold),
            ("explained", by_share is not None),
            ("nis", n > 0 and nis_sum > self.nis_limit(n)),
            ("protection", radius > cfg.alert_limit),
        )
        reasons = tuple(name for name, failed in fails if failed)
        if not reasons and (twin() if callable(twin) else twin):
            reasons = ("twin",)
        verdict = _verdict(reasons)
        if verdict == LocalizerStatus.LOST:
            self.last_lost = stamp
        return IntegrityStep(verdict, radius, sig, sig_psi, self.win.share(), reasons)
