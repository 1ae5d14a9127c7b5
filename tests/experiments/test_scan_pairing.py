"""Reference poses tied to scans by identical ranges (`loc2d.experiments.scan_pairing`), and
`loc2d evaluate --scans` on a log whose stamps come in bursts."""

from __future__ import annotations

import gzip
import json
from pathlib import Path

import numpy as np
import pytest

from loc2d.errors import InputError
from loc2d.estimation.metrics import pose_errors
from loc2d.experiments.scan_pairing import ScanKeys, paired_reference
from loc2d.io.carmen import read_carmen
from loc2d.io.tum import write_tum

HEAD = "intel/intel-corrected-head.log.gz"


def _burst(stamps: np.ndarray, size: int = 4) -> np.ndarray:
    """Stamps as a bursty logger writes them: each group of ``size`` scans stamped 1 ms apart at its
    last."""
    out = stamps.copy()
    for g in range(0, stamps.size, size):
        last = stamps[min(g + size - 1, stamps.size - 1)]
        for k in range(g, min(g + size, stamps.size)):
            out[k] = last + 1e-3 * (k - g)
    return out


def test_pairing_by_ranges_beats_nearest_stamp() -> None:
    rng = np.random.default_rng(3)
    n = 40
    true_t = np.arange(n) * 0.2
    ranges = [rng.uniform(0.5, 8.0, 181).astype(np.float32) for _ in range(n)]
    poses = np.column_stack([np.arange(n) * 0.05, np.zeros(n), np.zeros(n)])
    keys = ScanKeys(_burst(true_t), tuple(ranges))
    paired = paired_reference(keys, true_t, poses, ranges)
    assert paired.n_unpaired == 0
    assert paired.n_reference == n
    # the estimate is the true pose at the bursty stamps: pairing by ranges gives zero error
    err = pose_errors(keys.stamps, poses, paired.stamps, paired.poses, max_dt=1e-6)
    assert err.n_used == n
    assert err.summary()["position_max_m"] == pytest.approx(0.0, abs=1e-12)
    # by nearest stamp within 0.1 s, several reference poses pair with a neighbouring scan
    naive = pose_errors(keys.stamps, poses, true_t, poses, max_dt=0.1)
    assert naive.summary()["position_max_m"] > 0.04


def test_unpaired_reference_scans_are_counted() -> None:
    rng = np.random.default_rng(4)
    ranges = [rng.uniform(0.5, 8.0, 50) for _ in range(6)]
    keys = ScanKeys(np.arange(5.0), tuple(ranges[:5]))
    other = [*ranges[:5], rng.uniform(0.5, 8.0, 50)]
    paired = paired_reference(keys, np.arange(6.0), np.zeros((6, 3)), other)
    assert paired.n_unpaired == 1
    assert paired.stamps.shape == (5,)
    with pytest.raises(InputError, match="same length"):
        paired_reference(keys, np.arange(6.0), np.zeros((5, 3)), other)


def _rewrite_stamps(src: Path, dst: Path, stamps: np.ndarray) -> None:
    """Copy a CARMEN log with its FLASER ipc_timestamps replaced, in order."""
    k = 0
    with gzip.open(src, "rt") as f, gzip.open(dst, "wt") as g:
        for line in f:
            tok = line.split()
            if tok and tok[0] == "FLASER":
                tok[-3] = f"{stamps[k]:.6f}"
                k += 1
                line = " ".join(tok) + "\n"
            g.write(line)


def test_evaluate_scans_flag(test_data_dir: Path, tmp_path: Path) -> None:
    from loc2d.cli import main

    log = read_carmen(test_data_dir / HEAD, odometry=False)
    t = log.scan_stamps
    bursty = tmp_path / "bursty.log.gz"
    b = _burst(t, 2)  # these scans are 1-6 s apart
    _rewrite_stamps(test_data_dir / HEAD, bursty, b)
    far = int(np.count_nonzero(np.abs(b - t) > 3.0))  # beyond the pairing window: reported, not paired
    assert 0 < far < t.size // 2
    # an estimate equal to the reference, stamped as the bursty log stamps its scans
    est = tmp_path / "est.tum"
    write_tum(est, read_carmen(bursty, odometry=False).scan_stamps, log.scan_poses)
    js = tmp_path / "e.json"
    base = ["evaluate", "--estimate", str(est), "--reference", str(test_data_dir / HEAD), "--json", str(js)]
    assert main([*base, "--max-dt", "1.0", "--no-progress"]) == 0
    naive = json.loads(js.read_text())["pose_errors"]
    assert main([*base, "--scans", str(bursty), "--no-progress"]) == 0
    out = json.loads(js.read_text())
    assert out["reference_unpaired"] == far
    assert out["pose_errors"]["n_used"] == t.size - far
    assert out["pose_errors"]["position_max_m"] == pytest.approx(0.0, abs=1e-9)
    assert naive["position_max_m"] > 0.01


def test_evaluate_scans_needs_carmen_reference(tmp_path: Path, test_data_dir: Path) -> None:
    from loc2d.cli import main

    est = tmp_path / "est.tum"
    write_tum(est, np.arange(3.0), np.zeros((3, 3)))
    rc = main(["evaluate", "--estimate", str(est), "--reference", str(est), "--scans",
               str(test_data_dir / HEAD)])  # fmt: skip
    assert rc == 1
