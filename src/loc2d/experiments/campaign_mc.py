"""Monte-Carlo reproductions split into chunks for the campaign executor (serial, local or a cluster).

**Teslić 2010, Tables 4–5** (`loc2d.experiments.teslic2010`). The serial reproduction draws every
trial from one generator, case after case, and a normal draw consumes a variable number of the
generator's outputs, so its trials cannot be split into independent streams that reproduce it
exactly. The chunked run seeds chunk i of K with ``SeedSequence(seed).spawn(K)[i]`` (so the chunks'
streams are independent and fixed by the seed and K) and runs the same six cases on its
``trials // K`` (+1 for the first ``trials % K``) trials; each chunk returns, per (table, line,
method), the count, mean and sum of squared deviations of every per-trial figure
(`TeslicChunk`), which `combine_teslic` merges in chunk order (Chan et al.'s pairwise update) into the
same `Teslic2010Result` the serial run gives. The same seed and chunk count give the same figures
serially and on any cluster, bit for bit; a different chunk count gives other draws of the same
Monte Carlo (its figures agree within the Monte-Carlo error).

**Hanebeck & Schmidt** (`loc2d.experiments.hanebeck`) is one simulated run per seed; `run_hanebeck`
executes it as one task on the executor, and the result equals the serial one.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from loc2d._typing import FloatArray
from loc2d.errors import InputError
from loc2d.experiments.campaign import Executor, execute
from loc2d.experiments.teslic2010 import (
    LINES,
    METHODS,
    N_POINTS,
    PUBLISHED,
    ROWS,
    SIGMA_D,
    SIGMA_THETA,
    Cell,
    Teslic2010Config,
    Teslic2010Result,
    cost_tables,
    simulate_line_points,
)
from loc2d.features.linefit import Method

__all__ = [
    "TeslicChunk",
    "chunk_trials",
    "combine_teslic",
    "run_hanebeck",
    "run_teslic_chunked",
    "teslic_chunk",
]

#: One series' moments: (count, mean, sum of squared deviations from the mean).
Moments = tuple[int, float, float]


def _moments(x: FloatArray) -> Moments:
    n = int(x.size)
    if n == 0:
        return (0, 0.0, 0.0)
    m = float(np.mean(x))
    return (n, m, float(np.sum((x - m) ** 2)))


def _merge(a: Moments, b: Moments) -> Moments:
    """Pairwise merge of two series' moments (Chan, Golub, LeVeque 1979)."""
    na, ma, sa = a
    nb, mb, sb = b
    n = na + nb
    if n == 0:
        return (0, 0.0, 0.0)
    d = mb - ma
    return (n, ma + d * nb / n, sa + sb + d * d * na * nb / n)


@dataclass(frozen=True)
class TeslicChunk:
    """One chunk's moments: ``stats[(table, line, method)][series]`` and the failed fits."""

    index: int
    trials: int
    stats: dict[tuple[int, int, Method], dict[str, Moments]]
    failures: int


def chunk_trials(trials: int, n_chunks: int) -> list[int]:
    """The trials of each chunk: ``trials // n`` each, one more for the first ``trials % n``."""
    if n_chunks < 1 or n_chunks > trials:
        raise InputError(f"--chunks must lie in [1, trials = {trials}], got {n_chunks}")
    q, r = divmod(trials, n_chunks)
    return [q + (i < r) for i in range(n_chunks)]


def _series(fit: Any, ok: Any, prefix: str) -> dict[str, FloatArray]:
    mm = 1000.0
    return {
        f"{prefix}sigma_r": mm * np.asarray(fit.sigma_r)[ok],
        f"{prefix}sigma_psi": np.asarray(fit.sigma_psi)[ok],
        f"{prefix}cov": mm * np.asarray(fit.cov)[ok][:, 0, 1],
    }


def teslic_chunk(task: tuple[Teslic2010Config, int, int]) -> TeslicChunk:
    """Chunk ``index`` of ``n_chunks`` of the Tables 4–5 Monte Carlo (see the module docstring)."""
    from loc2d.features.linefit import fit_line
    from loc2d.geometry.angles import wrap_angle

    cfg, index, n_chunks = task
    trials = chunk_trials(int(cfg.trials), n_chunks)[index]
    gen = np.random.default_rng(np.random.SeedSequence(cfg.seed).spawn(n_chunks)[index])
    stats: dict[tuple[int, int, Method], dict[str, Moments]] = {}
    failures = 0
    for table, sigma_t in SIGMA_THETA.items():
        for line_no, (r_e, psi_e, first_deg) in enumerate(LINES, start=1):
            theta = np.deg2rad(first_deg + np.arange(N_POINTS, dtype=np.float64))
            x, y = simulate_line_points(r_e, psi_e, theta, SIGMA_D, sigma_t, trials, gen)
            for method in METHODS:
                plain = fit_line(x, y, method)
                prior = fit_line(x, y, method, sigma_d=SIGMA_D, sigma_theta=sigma_t, covariance="paper")
                ok = np.asarray(plain.ok & prior.ok, dtype=bool)
                failures += int(np.sum(~ok))
                dr = np.asarray(plain.r)[ok] - r_e
                dpsi = np.asarray(wrap_angle(np.asarray(plain.psi)[ok] - psi_e))
                series = {"dr2": dr**2, "dpsi2": dpsi**2, "drdpsi": dr * dpsi}
                series.update(_series(plain, ok, ""))
                series.update(_series(prior, ok, "ap_"))
                if method == "clsq":
                    prop = fit_line(x, y, "clsq", sigma_d=SIGMA_D, sigma_theta=sigma_t)
                    series.update(_series(prop, ok, "prop_"))
                stats[(table, line_no, method)] = {k: _moments(v) for k, v in series.items()}
    return TeslicChunk(index, trials, stats, failures)


def _std(m: Moments) -> float:
    return float(np.sqrt(m[2] / m[0])) if m[0] else float("nan")


def _cell_values(st: dict[str, Moments], own: bool) -> dict[str, float | None]:
    mm = 1000.0
    values: dict[str, float | None] = {
        "sigma_ru": mm * float(np.sqrt(st["dr2"][1])),  # eq. (27)
        "sigma_psiu": float(np.sqrt(st["dpsi2"][1])),
        "cov_u": mm * st["drdpsi"][1],
    }
    for prefix in ("ap_", ""):
        use = prefix == "ap_" or own
        for name, key in (("sigma_r", "sigma_r"), ("sigma_psi", "sigma_psi"), ("cov", "cov")):
            m = st[f"{prefix}{key}"]
            values[f"{prefix}mean_{name}"] = m[1] if use else None
            values[f"{prefix}std_{name}"] = _std(m) if use else None
    return values


def combine_teslic(cfg: Teslic2010Config, chunks: Sequence[TeslicChunk]) -> Teslic2010Result:
    """The reproduction's result from its chunks (merged in chunk order, whatever order they came)."""
    from loc2d.features.cost import cost_ratio

    ordered = sorted(chunks, key=lambda c: c.index)
    keys = list(ordered[0].stats)
    merged: dict[tuple[int, int, Method], dict[str, Moments]] = {}
    for key in keys:
        acc: dict[str, Moments] = {}
        for ch in ordered:
            for name, m in ch.stats[key].items():
                acc[name] = _merge(acc.get(name, (0, 0.0, 0.0)), m)
        merged[key] = acc
    cells: list[Cell] = []
    propagated: dict[tuple[int, int], dict[str, float]] = {}
    for (table, line_no, method), st in merged.items():
        values = _cell_values(st, own=method == "clsq" or SIGMA_THETA[table] == 0.0)
        if method == "clsq":
            propagated[(table, line_no)] = {
                "mean_sigma_r": st["prop_sigma_r"][1],
                "mean_sigma_psi": st["prop_sigma_psi"][1],
                "mean_cov": st["prop_cov"][1],
            }
        cells.extend(
            Cell(table, key, line_no, method, values[key], PUBLISHED[table][(key, line_no, method)])
            for key, _, _ in ROWS
        )
    n = np.arange(6, 201, dtype=np.float64)
    return Teslic2010Result(
        trials=sum(c.trials for c in ordered),
        seed=cfg.seed,
        cells=tuple(cells),
        propagated=propagated,
        fig2={"n": n, "C_r1": cost_ratio(n), "C_r2": cost_ratio(n, zero_theta=True)},
        cost=cost_tables(cfg.cost_n),
        failures=sum(c.failures for c in ordered),
    )


def run_teslic_chunked(
    config: Teslic2010Config, n_chunks: int, executor: Executor, *, progress: Any = None
) -> Teslic2010Result:
    """The Tables 4–5 Monte Carlo in ``n_chunks`` chunks on ``executor`` (see the module docstring)."""
    chunk_trials(int(config.trials), n_chunks)  # validates the chunk count
    items = [(f"teslic2010-{i}", (config, i, n_chunks)) for i in range(n_chunks)]
    chunks = []
    for key, out in execute(teslic_chunk, items, executor, progress=progress, desc="Monte Carlo chunks"):
        if isinstance(out, BaseException):
            raise InputError(f"chunk {key} failed on the cluster: {out}") from None
        chunks.append(out)
    return combine_teslic(config, chunks)


def _hanebeck_task(task: Any) -> Any:
    from loc2d.experiments.hanebeck import run

    return run(task)


def run_hanebeck(config: Any, executor: Executor) -> Any:
    """The Hanebeck & Schmidt run of ``config`` (a `HanebeckConfig`) as one task on ``executor``."""
    ((_, out),) = list(execute(_hanebeck_task, [("hanebeck", config)], executor))
    if isinstance(out, BaseException):
        raise InputError(f"the run failed on the cluster: {out}") from None
    return out
