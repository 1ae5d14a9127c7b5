"""The line-EKF hypothesis bank: a wrong hypothesis loses, a symmetric map stays ambiguous."""

from __future__ import annotations

import math

import numpy as np
import pytest

from loc2d.errors import InputError
from loc2d.estimation.ekf import Gaussian
from loc2d.estimation.line_bank import (
    BankConfig,
    BankStatus,
    BankStep,
    bank_add,
    bank_init,
    bank_step,
    scan_log_likelihood,
)
from loc2d.estimation.line_ekf import LineEkfModel, extract
from loc2d.maps.builtin import builtin_line_map
from loc2d.maps.linemap import LineMap
from loc2d.sensors.lrf import LaserScanner, simulate
from loc2d.sensors.odometry import PoseIncrement

SCANNER = LaserScanner.create(fov_deg=360.0, resolution_deg=1.0, max_range=15.0, sigma_d=0.01)
COV0 = np.diag([0.05**2, 0.05**2, math.radians(2.0) ** 2])


def _rectangle() -> LineMap:
    c = [[0.0, 0.0], [6.0, 0.0], [6.0, 4.0], [0.0, 4.0]]
    return LineMap.from_segments([[c[i], c[(i + 1) % 4]] for i in range(4)], name="rectangle")


def _run(
    line_map: LineMap, truth: np.ndarray, hyps: list[np.ndarray], n: int, seed: int = 0
) -> tuple[list[BankStep], np.ndarray]:
    """Drive straight along x in small steps, weighing the hypotheses on each scan."""
    rng = np.random.default_rng(seed)
    model = LineEkfModel.create(line_map, sigma_d=0.01, max_range=15.0)
    state = bank_init([Gaussian(h.astype(float), COV0) for h in hyps])
    pose = truth.astype(float).copy()
    step = np.array([0.02, 0.0, 0.0])
    steps = []
    for k in range(n):
        inc = None
        if k:
            c, s = math.cos(pose[2]), math.sin(pose[2])
            pose = pose + np.array([c * step[0], s * step[0], 0.0])
            inc = PoseIncrement(step.copy(), np.diag([1e-6, 1e-6, 1e-6]))
        scan = simulate(SCANNER, line_map, pose, rng)
        out = bank_step(model, state, inc, extract(model, scan.ranges, scan.angles))
        state = out.state
        steps.append(out)
    return steps, pose


def test_wrong_hypothesis_loses_on_an_asymmetric_map() -> None:
    lm = builtin_line_map("office")
    truth = np.array([6.0, 6.5, 0.0])
    wrong = np.array([10.0, 3.0, math.pi / 2])
    steps, pose = _run(lm, truth, [wrong, truth], 10)
    final = steps[-1]
    assert final.status is BankStatus.TRACKING
    assert np.linalg.norm(final.best.mean[:2] - pose[:2]) < 0.05
    # the wrong hypothesis's scan likelihood is far lower on the first scan
    assert steps[0].log_likelihoods[0] < steps[0].log_likelihoods[1] - 10.0


def test_symmetric_map_ends_ambiguous_not_wrong() -> None:
    lm = _rectangle()
    truth = np.array([1.5, 1.2, 0.3])
    mirror = np.array([6.0 - 1.5, 4.0 - 1.2, 0.3 + math.pi])
    cfg = BankConfig(ambiguous_scans=10)
    rng = np.random.default_rng(3)
    model = LineEkfModel.create(lm, sigma_d=0.01, max_range=15.0)
    state = bank_init([Gaussian(truth, COV0), Gaussian(mirror, COV0)])
    statuses = []
    for _ in range(15):
        scan = simulate(SCANNER, lm, truth, rng)
        out = bank_step(model, state, None, extract(model, scan.ranges, scan.angles), cfg)
        state = out.state
        statuses.append(out.status)
    assert BankStatus.TRACKING not in statuses
    assert statuses[-1] is BankStatus.AMBIGUOUS
    assert len(state) == 2
    np.testing.assert_allclose(state.weights, [0.5, 0.5], atol=1e-6)


def test_a_lone_wrong_hypothesis_never_wins() -> None:
    lm = builtin_line_map("office")
    truth = np.array([6.0, 6.5, 0.0])
    wrong = np.array([6.0, 6.5, math.pi / 2])
    steps, _ = _run(lm, truth, [wrong], 12)
    assert all(s.status is not BankStatus.TRACKING for s in steps)


def test_a_newcomer_can_overtake_a_wrong_incumbent() -> None:
    lm = builtin_line_map("office")
    truth = np.array([6.0, 6.5, 0.0])
    model = LineEkfModel.create(lm, sigma_d=0.01, max_range=15.0)
    state = bank_init([Gaussian(np.array([10.0, 3.0, 1.0]), COV0)])
    state = bank_add(state, [Gaussian(truth, COV0)], math.log(1e-3))
    assert state.weights[1] == pytest.approx(1e-3 / (1 + 1e-3))
    rng = np.random.default_rng(5)
    out = None
    for _ in range(5):
        scan = simulate(SCANNER, lm, truth, rng)
        out = bank_step(model, state, None, extract(model, scan.ranges, scan.angles))
        state = out.state
    assert out is not None
    assert out.status is BankStatus.TRACKING
    assert np.linalg.norm(out.best.mean[:2] - truth[:2]) < 0.05


def test_duplicates_merge_and_weights_stay_normalised() -> None:
    lm = builtin_line_map("office")
    truth = np.array([6.0, 6.5, 0.0])
    near = truth + np.array([0.01, -0.01, 0.002])
    steps, _ = _run(lm, truth, [truth, near], 1)
    assert len(steps[0].state) == 1
    assert math.isclose(float(steps[0].state.weights.sum()), 1.0, rel_tol=1e-12)


def test_no_match_for_long_is_lost() -> None:
    lm = builtin_line_map("office")
    model = LineEkfModel.create(lm, sigma_d=0.01, max_range=15.0)
    far = Gaussian(np.array([200.0, 200.0, 0.0]), COV0)
    state = bank_init([far])
    cfg = BankConfig(lost_scans=3)
    rng = np.random.default_rng(1)
    scan = simulate(SCANNER, lm, np.array([6.0, 6.5, 0.0]), rng)
    lines = extract(model, scan.ranges, scan.angles)
    status = []
    for _ in range(3):
        out = bank_step(model, state, None, lines, cfg)
        state = out.state
        status.append(out.status)
    assert status[-1] is BankStatus.LOST
    assert status[0] is not BankStatus.LOST


def test_gated_likelihood_truncates_at_the_gate() -> None:
    d2 = np.array([1.0, np.inf, 30.0, 2.0])
    ok = np.array([True, True, True, False])
    assert scan_log_likelihood(d2, ok, 13.8) == pytest.approx(-0.5 * (1.0 + 13.8 + 13.8))


def test_standing_still_adds_no_evidence_and_wins_nothing() -> None:
    lm = builtin_line_map("office")
    truth = np.array([6.0, 6.5, 0.0])
    model = LineEkfModel.create(lm, sigma_d=0.01, max_range=15.0)
    state = bank_init([Gaussian(truth, COV0), Gaussian(np.array([10.0, 3.0, 1.0]), COV0)])
    rng = np.random.default_rng(7)
    first = None
    for _ in range(20):
        scan = simulate(SCANNER, lm, truth, rng)
        out = bank_step(model, state, None, extract(model, scan.ranges, scan.angles), moved=(0.0, 0.0))
        state = out.state
        first = first if first is not None else state.weights.copy()
        assert out.status is not BankStatus.TRACKING  # no travel: no winner, however sure one view is
    assert state.n_weighed == 1
    np.testing.assert_array_equal(state.weights, first)


@pytest.mark.parametrize(
    "kwargs", [{"dominance": 0.4}, {"prune_ratio": 0.0}, {"merge_prob": 1.0}, {"min_scans": 0}]
)
def test_bad_config_is_rejected(kwargs: dict[str, float]) -> None:
    with pytest.raises(InputError):
        BankConfig(**kwargs)  # type: ignore[arg-type]


def test_bad_hypotheses_are_rejected() -> None:
    with pytest.raises(InputError):
        bank_init([])
    with pytest.raises(InputError):
        bank_init([Gaussian(np.array([np.nan, 0.0, 0.0]), COV0)])


def _overtake(cfg: BankConfig) -> list[BankStep]:
    lm = builtin_line_map("office")
    truth = np.array([6.0, 6.5, 0.0])
    model = LineEkfModel.create(lm, sigma_d=0.01, max_range=15.0)
    state = bank_init([Gaussian(np.array([10.0, 3.0, 1.0]), COV0)])
    state = bank_add(state, [Gaussian(truth, COV0)], math.log(1e-3))
    rng = np.random.default_rng(5)
    steps = []
    for _ in range(8):
        scan = simulate(SCANNER, lm, truth, rng)
        out = bank_step(model, state, None, extract(model, scan.ranges, scan.angles), cfg)
        state = out.state
        steps.append(out)
    return steps


def test_a_new_leader_wins_only_after_holding_the_lead() -> None:
    """The newcomer takes the lead on the first weight update; it wins once it has led through
    ``min_lead`` updates, so a larger ``min_lead`` delays the win by the difference."""
    first = {}
    for lead in (1, 3, 5):
        steps = _overtake(BankConfig(min_lead=lead))
        wins = [k for k, s in enumerate(steps) if s.status is BankStatus.TRACKING]
        assert wins, f"min_lead={lead}: no winner"
        assert all(steps[k].state.lead[1] >= lead for k in wins)
        assert int(steps[wins[0]].state.ids[steps[wins[0]].state.best]) == 1  # the newcomer's id
        first[lead] = wins[0]
    assert first[1] <= first[3] < first[5]
    assert first[5] - first[3] == 2


def test_beam_evidence_adds_the_verification_score() -> None:
    """With the scan given, each hypothesis's scan log-likelihood gains beam_weight × (explained −
    through) of its corrected pose (`verify_poses`); without it, the lines alone."""
    from loc2d.estimation.global_lines_config import GlobalConfig
    from loc2d.estimation.global_lines_verify import verify_poses

    lm = builtin_line_map("office")
    model = LineEkfModel.create(lm, sigma_d=0.01, max_range=15.0)
    truth = np.array([6.0, 6.5, 0.0])
    hyps = [Gaussian(truth, COV0), Gaussian(np.array([6.0, 6.5, math.pi]), COV0)]
    scan = simulate(SCANNER, lm, truth, np.random.default_rng(9))
    lines = extract(model, scan.ranges, scan.angles)
    cfg = BankConfig(beam_weight=30.0)
    plain = bank_step(model, bank_init(hyps), None, lines, cfg)
    beams = bank_step(model, bank_init(hyps), None, lines, cfg, scan=(scan.ranges, scan.angles))
    poses = np.array([bank_step(model, bank_init([h]), None, lines, cfg).best.mean for h in hyps])
    ex, th = verify_poses((scan.ranges, scan.angles), model, poses, GlobalConfig())
    np.testing.assert_allclose(beams.log_likelihoods - plain.log_likelihoods, 30.0 * (ex - th), atol=1e-9)
    assert ex[0] > ex[1]
