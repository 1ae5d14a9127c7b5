"""Monte-Carlo reproductions in chunks: the same chunks serially and on Dask give the same figures."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from loc2d.errors import InputError
from loc2d.experiments.campaign import Executor
from loc2d.experiments.campaign_mc import (
    _merge,
    chunk_trials,
    combine_teslic,
    run_teslic_chunked,
    teslic_chunk,
)
from loc2d.experiments.teslic2010 import Teslic2010Config, Teslic2010Result
from loc2d.experiments.teslic2010 import run as run_teslic


def _figures(res: Teslic2010Result) -> str:
    return json.dumps(res.summary(), default=lambda a: np.asarray(a).tolist(), sort_keys=True)


def test_chunk_sizes() -> None:
    assert chunk_trials(10, 3) == [4, 3, 3]
    assert sum(chunk_trials(10_000, 7)) == 10_000
    with pytest.raises(InputError, match="--chunks"):
        chunk_trials(5, 6)
    with pytest.raises(InputError, match="--chunks"):
        chunk_trials(5, 0)


def test_merged_moments_equal_the_whole_series() -> None:
    x = np.random.default_rng(3).normal(2.0, 0.5, 101)
    acc = (0, 0.0, 0.0)
    for part in np.array_split(x, 4):
        m = float(np.mean(part))
        acc = _merge(acc, (part.size, m, float(np.sum((part - m) ** 2))))
    assert acc[0] == 101
    assert acc[1] == pytest.approx(np.mean(x), rel=1e-14)
    assert math.sqrt(acc[2] / acc[0]) == pytest.approx(np.std(x), rel=1e-12)


def test_one_chunk_equals_the_serial_figures_with_that_stream_and_order_does_not_matter() -> None:
    cfg = Teslic2010Config(trials=400, seed=5)
    chunks = [teslic_chunk((cfg, i, 3)) for i in range(3)]
    a = combine_teslic(cfg, chunks)
    b = combine_teslic(cfg, chunks[::-1])
    assert _figures(a) == _figures(b)
    assert a.trials == 400
    # a single chunk draws from SeedSequence(seed).spawn(1)[0]: the serial run with that generator
    one = combine_teslic(cfg, [teslic_chunk((cfg, 0, 1))])
    gen = np.random.default_rng(np.random.SeedSequence(5).spawn(1)[0])
    ref = run_teslic(cfg, rng=gen)
    for c1, c2 in zip(one.cells, ref.cells, strict=True):
        assert (c1.table, c1.row, c1.line, c1.method) == (c2.table, c2.row, c2.line, c2.method)
        if c2.value is None:
            assert c1.value is None
        else:
            assert c1.value == pytest.approx(c2.value, rel=1e-9, abs=1e-15)


def test_chunked_on_an_in_process_cluster_equals_chunked_serially() -> None:
    pytest.importorskip("distributed")
    cfg = Teslic2010Config(trials=900, seed=2)
    serial = run_teslic_chunked(cfg, 4, Executor(workers=0))
    dask = run_teslic_chunked(cfg, 4, Executor(workers=2, processes=False))
    assert _figures(serial) == _figures(dask)
    whole = run_teslic(cfg)  # other draws of the same Monte Carlo: close, not equal
    s, w = serial.cell(5, "sigma_ru", 2, "clsq").value, whole.cell(5, "sigma_ru", 2, "clsq").value
    assert s is not None
    assert w is not None
    assert s != w
    assert s == pytest.approx(w, rel=0.15)
    assert serial.n_within >= whole.n_within - 15
