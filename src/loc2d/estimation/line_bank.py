"""A bank of line EKFs, one per pose hypothesis, run until one wins.

A global start (`loc2d.estimation.global_lines`) leaves several poses that explain the first scan.
Each becomes a line EKF (`loc2d.estimation.line_ekf`); every later scan is predicted with the same
odometry increment and corrected in every filter, and each hypothesis's weight is multiplied by the
likelihood of the scan under it. The likelihood is the gated (truncated) Gaussian one of
multi-hypothesis tracking: every extracted line contributes ``exp(-d²/2)``, with ``d²`` its line
Mahalanobis distance ``νᵀ S⁻¹ ν`` to the matched map line, or the gate ``d²_gate`` when it matched
nothing (a missed or spurious line costs as much as the worst accepted match). Hypotheses whose
weight falls below ``prune_ratio`` of the best are dropped, and two whose poses are within the merge
distance (a χ²₃ quantile of the Mahalanobis distance between them) are merged (the lighter one's
weight goes to the heavier one).

Status of the bank (`BankStatus`, the integrity vocabulary of DESIGN.md):
Repeated scans from one place are not independent evidence (a robot standing still sees the same
scan errors again and again), so the weights are updated only after the robot has moved
``weigh_step_m`` or turned ``weigh_step_rad`` since the last update — AMCL's update thresholds,
for the same reason — and a winner needs the bank to have seen ``min_travel_m`` of travel or
``min_turn_rad`` of turning (a view from one place cannot tell a map's look-alike places apart).

- ``initializing`` while no hypothesis holds ``dominance`` of the total weight after ``min_scans``
  weight updates and the required travel;
- ``tracking`` once one does, has been the best through ``min_lead`` weight updates, and has itself
  matched at least ``min_match_share`` of the usable lines it was shown (weights are relative: a
  bank left with one wrong hypothesis must not win by default); the caller then keeps that EKF;
- ``ambiguous`` when two or more hypotheses still hold weight after ``ambiguous_scans`` scans (a
  symmetric map never resolves: the bank says so and reports the candidates instead of picking one);
- ``lost`` when no hypothesis has matched a line for ``lost_scans`` scans.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from loc2d._typing import FloatArray, IntArray
from loc2d.errors import InputError
from loc2d.estimation.ekf import Gaussian
from loc2d.estimation.global_lines_config import GlobalConfig, chi2_quantile
from loc2d.estimation.global_lines_verify import verify_poses
from loc2d.estimation.line_ekf import Correction, LineEkfModel, LinesLike, correct, predict_odometry
from loc2d.geometry.angles import wrap_angle
from loc2d.sensors.odometry import PoseIncrement

__all__ = [
    "BankConfig",
    "BankState",
    "BankStatus",
    "BankStep",
    "bank_add",
    "bank_init",
    "bank_step",
    "scan_log_likelihood",
]


class BankStatus(enum.StrEnum):
    INITIALIZING = "initializing"
    TRACKING = "tracking"
    AMBIGUOUS = "ambiguous"
    LOST = "lost"


@dataclass(frozen=True)
class BankConfig:
    """When the bank declares a winner, prunes, merges, and gives up.

    Attributes
    ----------
    dominance : share of the total weight the best hypothesis needs to win (0.99)
    min_scans : scans every hypothesis must have been weighed on before one can win (3)
    prune_ratio : a hypothesis below this fraction of the best one's weight is dropped (1e-4)
    merge_prob : two hypotheses closer than this χ²₃ quantile (Mahalanobis, summed covariances) merge
    ambiguous_scans : scans after which ≥ 2 surviving hypotheses make the bank ``ambiguous`` (30)
    lost_scans : scans without any matched line, in any hypothesis, after which it is ``lost`` (20)
    max_hypotheses : the heaviest this many are kept (64)
    min_match_share : share of its usable lines the winner must have matched over the bank's scans (0.6;
        on the Intel log right winners matched a median 93 %, 5 % of them under 74 %, wrong ones 59–88 %:
        a higher bar delays right locks before it stops wrong ones)
    weigh_step_m, weigh_step_rad : motion between two weight updates (0.25 m, 0.2 rad)
    min_travel_m, min_turn_rad : travel or turning the bank must have seen before a winner (0.5 m, π/4)
    min_lead : weight updates a winner must have been the best hypothesis through (3): a newcomer
        that takes the lead on one scan has not yet been tested by the scans after it
    beam_weight : with the scan's beams given, each weight update also adds
        ``beam_weight · (explained − through)`` (the global search's verification score,
        `loc2d.estimation.global_lines_verify`, at each hypothesis; 30 as the search's
        ``weight_explained``/``weight_through``; 0: lines only)
    """

    dominance: float = 0.99
    min_scans: int = 3
    prune_ratio: float = 1e-4
    merge_prob: float = 0.99
    ambiguous_scans: int = 30
    lost_scans: int = 20
    max_hypotheses: int = 64
    min_match_share: float = 0.6
    weigh_step_m: float = 0.25
    weigh_step_rad: float = 0.2
    min_travel_m: float = 0.5
    min_turn_rad: float = math.pi / 4
    min_lead: int = 3
    beam_weight: float = 30.0

    def __post_init__(self) -> None:
        if not 0.5 < self.dominance < 1.0:
            raise InputError(f"bank dominance must be in (0.5, 1), got {self.dominance}")
        if not 0.0 < self.prune_ratio < 1.0:
            raise InputError(f"bank prune_ratio must be in (0, 1), got {self.prune_ratio}")
        if not 0.0 < self.merge_prob < 1.0:
            raise InputError(f"bank merge_prob must be in (0, 1), got {self.merge_prob}")
        if not 0.0 <= self.min_match_share <= 1.0:
            raise InputError(f"bank min_match_share must be in [0, 1], got {self.min_match_share}")
        for key in ("weigh_step_m", "weigh_step_rad", "min_travel_m", "min_turn_rad", "beam_weight"):
            v = float(getattr(self, key))
            if not (math.isfinite(v) and v >= 0):
                raise InputError(f"bank {key} must be finite and ≥ 0, got {v}")
        for key in ("min_scans", "ambiguous_scans", "lost_scans", "max_hypotheses", "min_lead"):
            if int(getattr(self, key)) < 1:
                raise InputError(f"bank {key} must be ≥ 1, got {getattr(self, key)}")

    @property
    def merge_d2(self) -> float:
        return chi2_quantile(self.merge_prob, 3)


@dataclass(frozen=True, eq=False)
class BankState:
    """The hypotheses: beliefs (H,) with log weights (H,) normalised to log-sum-exp 0, the lines each
    matched and was shown (H,), the scans processed and the scans since any hypothesis last matched;
    ``ids`` (H,) name the hypotheses across scans, ``lead`` is (id of the best, weight updates it has
    been the best through)."""

    beliefs: tuple[Gaussian, ...]
    log_weights: FloatArray
    matched: FloatArray
    shown: FloatArray
    n_scans: int = 0
    scans_unmatched: int = 0
    n_weighed: int = 0
    travel: tuple[float, float] = (0.0, 0.0)
    since_weighed: tuple[float, float] = (0.0, 0.0)
    ids: IntArray = field(default_factory=lambda: np.zeros(0, dtype=np.intp))
    lead: tuple[int, int] = (-1, 0)

    def __len__(self) -> int:
        return len(self.beliefs)

    @property
    def weights(self) -> FloatArray:
        return np.asarray(np.exp(self.log_weights))

    @property
    def best(self) -> int:
        return int(np.argmax(self.log_weights))

    @property
    def means(self) -> FloatArray:
        """(H, 3) hypothesis poses."""
        return np.array([b.mean for b in self.beliefs]).reshape(-1, 3)


@dataclass(frozen=True, eq=False)
class BankStep:
    """One bank update: the new state, its status, the best belief, the per-hypothesis scan log
    likelihoods (H,) (before pruning, in the order of the previous state's hypotheses), the most lines
    any hypothesis matched, and the best hypothesis's correction record."""

    state: BankState
    status: BankStatus
    best: Gaussian
    log_likelihoods: FloatArray
    n_matched: int
    correction: Correction


#: The beam tolerances of the bank's scan evidence: the global search's verification defaults.
_VERIFY = GlobalConfig()


def _normalise(log_w: FloatArray) -> FloatArray:
    m = float(np.max(log_w))
    return np.asarray(log_w - (m + math.log(float(np.sum(np.exp(log_w - m))))))


def bank_init(hypotheses: Sequence[Gaussian], log_weights: Sequence[float] | None = None) -> BankState:
    """A bank from hypotheses (each a pose Gaussian) and optional prior log weights (default equal)."""
    if not hypotheses:
        raise InputError("a hypothesis bank needs at least one hypothesis")
    for h in hypotheses:
        if np.shape(h.mean) != (3,) or np.shape(h.cov) != (3, 3):
            raise InputError("every hypothesis must be a pose (3,) with covariance (3, 3)")
        if not (np.all(np.isfinite(h.mean)) and np.all(np.isfinite(h.cov))):
            raise InputError("hypothesis poses and covariances must be finite")
    lw = np.zeros(len(hypotheses)) if log_weights is None else np.asarray(log_weights, dtype=np.float64)
    if lw.shape != (len(hypotheses),) or not np.all(np.isfinite(lw)):
        raise InputError("log_weights must be finite, one per hypothesis")
    z = np.zeros(len(hypotheses))
    return BankState(tuple(hypotheses), _normalise(lw), z, z.copy(), ids=np.arange(len(hypotheses)))


def bank_add(state: BankState, hypotheses: Sequence[Gaussian], log_weight: float) -> BankState:
    """Add hypotheses to a running bank, each with ``log_weight`` relative to the current total
    (e.g. ``log(1e-3)``: a newcomer must earn its weight); their line counts start at zero."""
    if not hypotheses:
        return state
    fresh = bank_init(hypotheses)
    lw = np.concatenate([state.log_weights, np.full(len(fresh), float(log_weight))])
    first = int(state.ids.max()) + 1 if state.ids.size else 0
    return BankState(
        state.beliefs + fresh.beliefs, _normalise(lw), np.concatenate([state.matched, fresh.matched]),
        np.concatenate([state.shown, fresh.shown]), state.n_scans, state.scans_unmatched,
        state.n_weighed, state.travel, state.since_weighed,
        np.concatenate([state.ids, first + np.arange(len(fresh))]), state.lead,
    )  # fmt: skip


def scan_log_likelihood(nis_lines: FloatArray, ok: FloatArray | None, gate_d2: float) -> float:
    """The gated likelihood of one scan's lines, ``-½ Σ min(d²_i, d²_gate)`` over the usable lines."""
    d2 = np.minimum(np.asarray(nis_lines, dtype=np.float64), gate_d2)
    if ok is not None:
        d2 = d2[np.asarray(ok, dtype=bool)]
    return -0.5 * float(np.sum(d2))


def _merge(beliefs: list[Gaussian], log_w: FloatArray, d2_max: float) -> tuple[list[int], FloatArray]:
    """Indices of the hypotheses kept (heaviest first) and their merged log weights."""
    order = np.argsort(-log_w)
    kept: list[int] = []
    acc: dict[int, float] = {}
    for i in order.tolist():
        bi = beliefs[i]
        home = -1
        for j in kept:
            bj = beliefs[j]
            d = bi.mean - bj.mean
            d[2] = wrap_angle(d[2])
            s = bi.cov + bj.cov
            try:
                d2 = float(d @ np.linalg.solve(s, d))
            except np.linalg.LinAlgError:
                d2 = math.inf
            if d2 <= d2_max:
                home = j
                break
        if home < 0:
            kept.append(i)
            acc[i] = float(log_w[i])
        else:
            acc[home] = float(np.logaddexp(acc[home], log_w[i]))
    return kept, np.array([acc[j] for j in kept])


def bank_step(
    model: LineEkfModel,
    state: BankState,
    motion: PoseIncrement | Callable[[Gaussian], Gaussian] | None,
    lines: LinesLike,
    config: BankConfig | None = None,
    *,
    moved: tuple[float, float] = (math.inf, math.inf),
    scan: tuple[FloatArray, FloatArray] | None = None,
) -> BankStep:
    """Predict every hypothesis with ``motion`` (an odometry increment, or a function predicting a
    belief through the odometry since the last scan; None: no motion), correct it with ``lines``,
    reweigh (when the robot has moved enough since the last weight update: ``moved`` is this scan's
    odometry distance [m] and turn [rad], default: always), prune, merge, and classify the bank.
    ``scan`` (ranges, angles (n,)) adds the beams' evidence to each weight update (``beam_weight``)."""
    cfg = config or BankConfig()
    dist, turn = abs(float(moved[0])), abs(float(moved[1]))
    since = (state.since_weighed[0] + dist, state.since_weighed[1] + turn)
    weigh = state.n_weighed == 0 or since[0] >= cfg.weigh_step_m or since[1] >= cfg.weigh_step_rad
    travel = (state.travel[0] + dist, state.travel[1] + turn)
    gate = model.config.gate_d2
    ok = np.asarray(lines.fits.ok, dtype=bool).reshape(-1)
    beliefs: list[Gaussian] = []
    corrections: list[Correction] = []
    ll = np.zeros(len(state))
    any_match = 0
    n_ok = float(np.count_nonzero(ok))
    matched = state.matched.copy()
    for i, b in enumerate(state.beliefs):
        if motion is None:
            pred = b
        elif isinstance(motion, PoseIncrement):
            pred = predict_odometry(b, motion)
        else:
            pred = motion(b)
        corr = correct(model, pred, lines)
        beliefs.append(corr.belief)
        corrections.append(corr)
        ll[i] = scan_log_likelihood(corr.nis_lines, ok, gate)
        any_match = max(any_match, corr.n_matched)
        matched[i] += corr.n_matched
    shown = state.shown + n_ok
    if weigh and scan is not None and cfg.beam_weight > 0 and beliefs:
        poses = np.array([b.mean for b in beliefs])
        explained, through = verify_poses(scan, model, poses, _VERIFY)
        ll = ll + cfg.beam_weight * (explained - through)
    log_w = _normalise(state.log_weights + ll) if weigh else state.log_weights
    idx = np.flatnonzero(log_w >= log_w.max() + math.log(cfg.prune_ratio))
    kept, log_m = _merge([beliefs[i] for i in idx], log_w[idx], cfg.merge_d2)
    sel = idx[np.asarray(kept, dtype=np.intp)][: cfg.max_hypotheses]
    log_m = log_m[: cfg.max_hypotheses]
    n = state.n_scans + 1
    unmatched = 0 if any_match else state.scans_unmatched + 1
    ids = state.ids[sel] if state.ids.size == len(state) else np.asarray(sel, dtype=np.intp)
    log_n = _normalise(log_m)
    ib = int(np.argmax(log_n))
    lead_id = int(ids[ib])
    lead = (lead_id, state.lead[1] + int(weigh) if lead_id == state.lead[0] else int(weigh))
    new = BankState(
        tuple(beliefs[i] for i in sel), log_n, matched[sel], shown[sel], n, unmatched,
        state.n_weighed + int(weigh), travel, (0.0, 0.0) if weigh else since, ids, lead,
    )  # fmt: skip
    w = new.weights
    share = float(new.matched[ib] / new.shown[ib]) if new.shown[ib] > 0 else 0.0
    if unmatched >= cfg.lost_scans:
        status = BankStatus.LOST
    elif (
        new.n_weighed >= cfg.min_scans
        and lead[1] >= cfg.min_lead
        and (travel[0] >= cfg.min_travel_m or travel[1] >= cfg.min_turn_rad)
        and float(w[ib]) >= cfg.dominance
        and share >= cfg.min_match_share
    ):
        status = BankStatus.TRACKING
    elif n >= cfg.ambiguous_scans and len(new) >= 2:
        status = BankStatus.AMBIGUOUS
    else:
        status = BankStatus.INITIALIZING
    return BankStep(new, status, new.beliefs[ib], ll, any_match, corrections[int(sel[ib])])
