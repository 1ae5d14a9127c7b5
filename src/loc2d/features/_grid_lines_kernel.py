"""Compiled kernels of the wall-line extraction from an occupancy grid: boundary chains and their
split-and-merge.

Private module: the typed front end and the description of each step is
`loc2d.features.grid_lines`. The split-and-merge is the scans' own (`split_merge` of
`loc2d.features._segmentation_kernel`), run on each chain of boundary-cell centres.
"""

from __future__ import annotations

import numpy as np

from loc2d._kernels.core import jit
from loc2d._typing import FloatArray, IntArray
from loc2d.features._segmentation_kernel import prefix_sums, split_merge

#: neighbour offsets: the four edge neighbours first, then the four corner neighbours
STEP_R = np.array([0, 1, 0, -1, 1, 1, -1, -1], dtype=np.intp)
STEP_C = np.array([1, 0, -1, 0, 1, -1, 1, -1], dtype=np.intp)


@jit
def walk(
    mask: np.ndarray,
    visited: np.ndarray,
    r0: int,
    c0: int,
    dr0: int,
    dc0: int,
    out_r: IntArray,
    out_c: IntArray,
) -> int:  # pragma: no cover - jitted
    """Walk from cell (r0, c0) over unvisited mask cells, marking them visited, into out_r/out_c.

    Each step goes to an unvisited 8-neighbour: an edge neighbour before a corner one, and among
    those the one straightest ahead of the previous step (first step: ahead of (dr0, dc0); (0, 0):
    the first in `STEP_R`/`STEP_C` order). Returns the number of cells appended."""
    h, w = mask.shape
    r, c, dr, dc = r0, c0, dr0, dc0
    n = 0
    while True:
        best = -1
        best_dot = -1e9
        for k in range(8):
            if k == 4 and best >= 0:
                break  # an edge neighbour wins over every corner neighbour
            rr = r + STEP_R[k]
            cc = c + STEP_C[k]
            if rr < 0 or rr >= h or cc < 0 or cc >= w or not mask[rr, cc] or visited[rr, cc]:
                continue
            dot = float(dr * STEP_R[k] + dc * STEP_C[k])
            if dot > best_dot:
                best_dot = dot
                best = k
        if best < 0:
            return n
        dr = STEP_R[best]
        dc = STEP_C[best]
        r += dr
        c += dc
        visited[r, c] = True
        out_r[n] = r
        out_c[n] = c
        n += 1


@jit
def junction_cell(
    mask: np.ndarray, owner: IntArray, chain: int, r: int, c: int, dr: int, dc: int
) -> int:  # pragma: no cover - jitted
    """The index (into `STEP_R`/`STEP_C`) of the neighbour of end cell (r, c) that another chain
    owns and that lies ahead of the last step (dr, dc), the straightest one; -1 if none."""
    h, w = mask.shape
    best = -1
    best_dot = 0.0
    for k in range(8):
        rr = r + STEP_R[k]
        cc = c + STEP_C[k]
        if rr < 0 or rr >= h or cc < 0 or cc >= w or not mask[rr, cc]:
            continue
        if owner[rr, cc] < 0 or owner[rr, cc] == chain:
            continue
        ar = float(STEP_R[k])
        ac = float(STEP_C[k])
        dot = (dr * ar + dc * ac) / np.sqrt(ar * ar + ac * ac)
        if dot > best_dot + 1e-9:
            best_dot = dot
            best = k
    return best


@jit
def trace_chains_kernel(mask: np.ndarray, through: int) -> tuple[IntArray, IntArray]:  # pragma: no cover
    """Order the cells of ``mask`` (H, W) into chains of 8-connected neighbours.

    Chains start at cells with at most one neighbour (chain ends) in raster order, then at any cell
    left (closed loops). From its start a chain is walked both ways (`walk`), so a start inside a
    curve still gives one chain. Every cell is owned by exactly one chain; a chain that ends beside
    a cell of an earlier chain, ahead of its last step, also gets that cell and up to ``through − 1``
    more straight on through the earlier chains' cells as its end points (a wall ending on another
    reaches it; a door frame crossing a two-cell-thick wall goes through it), so a cell may appear
    in more than one chain.

    Returns ``cells`` (2, N): rows and columns in chain order, and ``starts`` (C + 1,): chain k is
    ``cells[:, starts[k]:starts[k + 1]]``. One function on purpose (~70 lines): the walk buffers
    and the ownership grid are shared by every chain."""
    h, w = mask.shape
    n_cells = 0
    for r in range(h):
        for c in range(w):
            if mask[r, c]:
                n_cells += 1
    visited = np.zeros((h, w), dtype=np.bool_)
    owner = np.full((h, w), -1, dtype=np.intp)
    cells = np.empty((2, (2 * through + 1) * n_cells), dtype=np.intp)
    starts = np.empty(n_cells + 1, dtype=np.intp)
    fwd_r = np.empty(n_cells + through, dtype=np.intp)
    fwd_c = np.empty(n_cells + through, dtype=np.intp)
    bwd_r = np.empty(n_cells + through, dtype=np.intp)
    bwd_c = np.empty(n_cells + through, dtype=np.intp)
    n = 0
    n_chains = 0
    for phase in range(2):
        for r in range(h):
            for c in range(w):
                if not mask[r, c] or visited[r, c]:
                    continue
                if phase == 0:
                    deg = 0
                    for k in range(8):
                        rr = r + STEP_R[k]
                        cc = c + STEP_C[k]
                        if 0 <= rr < h and 0 <= cc < w and mask[rr, cc]:
                            deg += 1
                    if deg > 1:
                        continue
                visited[r, c] = True
                nf = walk(mask, visited, r, c, 0, 0, fwd_r, fwd_c)
                dr = 0
                dc = 0
                if nf > 0:
                    dr = r - fwd_r[0]
                    dc = c - fwd_c[0]
                nb = walk(mask, visited, r, c, dr, dc, bwd_r, bwd_c)
                chain = n_chains
                owner[r, c] = chain
                for i in range(nf):
                    owner[fwd_r[i], fwd_c[i]] = chain
                for i in range(nb):
                    owner[bwd_r[i], bwd_c[i]] = chain
                # the end cells and their last steps, then the junction cells ahead of them
                for side in range(2):
                    m = nf if side == 0 else nb
                    er = fwd_r if side == 0 else bwd_r
                    ec = fwd_c if side == 0 else bwd_c
                    if m == 0 and nf + nb == 0:
                        continue
                    end_r = er[m - 1] if m > 0 else r
                    end_c = ec[m - 1] if m > 0 else c
                    if m >= 2:
                        sr, sc = er[m - 1] - er[m - 2], ec[m - 1] - ec[m - 2]
                    elif m == 1:
                        sr, sc = er[0] - r, ec[0] - c
                    else:  # this end is the start: away from the other side's first cell
                        sr = r - (bwd_r[0] if side == 0 else fwd_r[0])
                        sc = c - (bwd_c[0] if side == 0 else fwd_c[0])
                    k = junction_cell(mask, owner, chain, end_r, end_c, sr, sc)
                    for _ in range(through):  # on, straight, through the other chains' cells
                        if k < 0:
                            break
                        end_r += STEP_R[k]
                        end_c += STEP_C[k]
                        er[m] = end_r
                        ec[m] = end_c
                        m += 1
                        rr = end_r + STEP_R[k]
                        cc = end_c + STEP_C[k]
                        if not (0 <= rr < h and 0 <= cc < w and mask[rr, cc] and owner[rr, cc] >= 0
                                and owner[rr, cc] != chain):
                            k = -1
                    if side == 0:
                        nf = m
                    else:
                        nb = m
                starts[n_chains] = n
                n_chains += 1
                for i in range(nb - 1, -1, -1):
                    cells[0, n] = bwd_r[i]
                    cells[1, n] = bwd_c[i]
                    n += 1
                cells[0, n] = r
                cells[1, n] = c
                n += 1
                for i in range(nf):
                    cells[0, n] = fwd_r[i]
                    cells[1, n] = fwd_c[i]
                    n += 1
    starts[n_chains] = n
    return cells[:, :n].copy(), starts[: n_chains + 1].copy()


@jit
def split_chains_kernel(
    x: FloatArray, y: FloatArray, chain_starts: IntArray, params: FloatArray
) -> IntArray:  # pragma: no cover - jitted
    """Split-and-merge every chain of points (``x``, ``y`` (N,), chain k = ``chain_starts[k]:
    chain_starts[k + 1]``) with the scans' `split_merge`.

    ``params`` = (n_min, split_distance, merge_chi2, merge_sigma_floor). Chains and parts of fewer
    than n_min points are dropped. Returns ``ss`` (2, K): part starts and stops into the points."""
    n_min = int(params[0])
    split_distance = params[1]
    merge_chi2 = params[2]
    var_floor = params[3] * params[3]
    n = x.shape[0]
    ps = prefix_sums(x, y)  # O(1) residuals of any range, as the scans'
    out_s = np.empty(n, dtype=np.intp)
    out_e = np.empty(n, dtype=np.intp)
    stack = np.empty(2 * n + 4, dtype=np.intp)
    part_s = np.empty(n, dtype=np.intp)
    part_e = np.empty(n, dtype=np.intp)
    n_out = 0
    for k in range(chain_starts.shape[0] - 1):
        a = chain_starts[k]
        b = chain_starts[k + 1]
        if b - a >= n_min:
            n_out = split_merge(
                x, y, ps, a, b, split_distance, merge_chi2, var_floor,
                out_s, out_e, n_out, stack, part_s, part_e,
            )
    m = 0
    for q in range(n_out):
        if out_e[q] - out_s[q] >= n_min:
            out_s[m] = out_s[q]
            out_e[m] = out_e[q]
            m += 1
    ss = np.empty((2, m), dtype=np.intp)
    for q in range(m):
        ss[0, q] = out_s[q]
        ss[1, q] = out_e[q]
    return ss
