"""MRCLAM robots in parallel processes (`loc2d.experiments.mrclam_jobs`): the same result as one after
the other, the workers' progress replayed in the parent, a worker's error raised."""

from __future__ import annotations

import gzip
import shutil
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import TypeVar

import numpy as np
import pytest

from loc2d.errors import InputError
from loc2d.experiments.mrclam import Association, Estimator, InitConfig, MrclamConfig, Start, run

T = TypeVar("T")


def _short_dataset(src: Path, dst: Path, seconds: float) -> Path:
    """The dataset's first ``seconds`` of robots 1 and 2 (the map and barcodes whole)."""
    dst.mkdir()
    for name in ("Barcodes.dat.gz", "Landmark_Groundtruth.dat.gz"):
        shutil.copy(src / name, dst / name)
    t0 = None
    for robot in (1, 2):
        for kind in ("Odometry", "Measurement", "Groundtruth"):
            with gzip.open(src / f"Robot{robot}_{kind}.dat.gz", "rt") as fin:
                lines = fin.readlines()
            data = [ln for ln in lines if ln.strip() and not ln.startswith("#")]
            t0 = float(data[0].split()[0]) if t0 is None else t0
            keep = [ln for ln in data if float(ln.split()[0]) < t0 + seconds]
            with gzip.open(dst / f"Robot{robot}_{kind}.dat.gz", "wt") as fout:
                fout.writelines(keep)
    return dst


class _Recorder:
    """A `Progress` that counts the steps of each bar by label."""

    def __init__(self) -> None:
        self.steps: dict[str, int] = {}
        self.totals: dict[str, int | None] = {}

    def __call__(self, iterable: Iterable[T], *, total: int | None = None, desc: str = "") -> Iterator[T]:
        self.totals[desc] = total
        self.steps.setdefault(desc, 0)
        for item in iterable:
            self.steps[desc] += 1
            yield item


@pytest.fixture(scope="module")
def short_dataset(datasets_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _short_dataset(datasets_dir / "mrclam_dataset7", tmp_path_factory.mktemp("jobs") / "m7", 80.0)


def test_parallel_robots_give_the_same_result(short_dataset: Path) -> None:
    folder = short_dataset
    cfg = MrclamConfig(
        estimators=(Estimator.SET_MEMBERSHIP, Estimator.EKF_BANK),
        association=Association.BARCODES,
        init=InitConfig(start=Start.GROUNDTRUTH),
    )
    seen = _Recorder()
    par = run(cfg, dataset=folder, robots=(1, 2), jobs=2, progress=seen)
    seq = run(cfg, dataset=folder, robots=(1, 2), jobs=1)
    assert [r.robot for r in par.robots] == [1, 2]
    for a, b in zip(par.robots, seq.robots, strict=True):
        assert a.n_bearings == b.n_bearings > 50
        for ea, eb in zip(a.estimators, b.estimators, strict=True):
            assert ea.name == eb.name
            np.testing.assert_array_equal(ea.poses, eb.poses)
            np.testing.assert_array_equal(ea.position_error, eb.position_error)
            np.testing.assert_array_equal(ea.association, eb.association)
    # every frame of each robot's bank and set tracker reported in the parent, under the robot's label
    for r in (1, 2):
        for est in ("EKF bank", "set-membership"):
            desc = f"robot {r}: {est}"
            assert seen.totals[desc] is not None
            assert seen.steps[desc] == seen.totals[desc] > 30


def test_a_worker_error_is_raised(short_dataset: Path, tmp_path: Path) -> None:
    folder = tmp_path / "m7"
    shutil.copytree(short_dataset, folder)
    (folder / "Robot2_Measurement.dat.gz").unlink()
    with pytest.raises(InputError, match="Robot2_Measurement"):
        run(MrclamConfig(estimators=(Estimator.EKF_BANK,)), dataset=folder, robots=(1, 2), jobs=2)


def test_bad_jobs_raise(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="jobs"):
        run(MrclamConfig(), dataset=tmp_path, robots=(1,), jobs=0)
