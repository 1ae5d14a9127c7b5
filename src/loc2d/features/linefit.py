"""Line fits in normal form with 2×2 covariances (Teslić, Škrjanc, Klančar 2010, §2.2–2.3).

A segment's points ``(x, y)`` (sensor frame, the sensor at the origin) are reduced to the normal
form ``x cos ψ + y sin ψ = r`` (r ≥ 0, ψ wrapped to [-π, π)) and the covariance of ``(r, ψ)``.

Methods
-------
``"clsq"``  classic LSQ ``y = k x + c`` (eqs. 10–12) with the −π/2 rotation of the points when the
            end points' slope exceeds 1 (eq. 10) and +π/2 on ψ afterwards.
``"olsq"``  orthogonal LSQ (eqs. 13–14), the minimising branch of eq. (13) (``arctan2`` form).

Covariances
-----------
Without sigmas (``sigma_d=None``):
  * cLSQ: eqs. (16)–(20) with the residual variance var(y) of eq. (17);
  * oLSQ: eqs. (21)–(23) with σd estimated from the points by eq. (31) and σθ = 0 (the range
    residuals ``d_s(j) − |P1(j)|`` along each beam, summed over all n points and divided by n − 1;
    the paper's upper limit n − 1 of the sum is read as a typo).
With the sensor model (``sigma_d`` [m], ``sigma_theta`` [rad], range and bearing noise of each
point, eq. 26):
  * ``covariance="propagated"`` (default): exact first-order propagation of the polar noise of every
    point through the estimator, ``C = Σ_j J_j B_j C_mj B_jᵀ J_jᵀ`` with ``J_j`` the Jacobian of
    ``(r, ψ)`` with respect to point j. For oLSQ this *is* the paper's eq. (21)–(23). For cLSQ it
    is the calibrated variant (mean NEES ≈ 2, see tests/features/test_linefit_nees.py).
  * ``covariance="paper"``: for cLSQ, var(y) from σd, σθ by eqs. (28)–(30), then eqs. (16)–(20)
    (kept for the reproduction of Tables 4–5; it is not calibrated when the points' vertical errors
    differ: Table 4 line 1 σ_r 7.4 mm predicted vs 7.8 mm true, Table 5 line 2 29.5 vs 26.9 mm).
    For oLSQ identical to ``"propagated"``.

Failures
--------
Every item carries ``ok`` and a ``reason`` code (`REASONS`); r, ψ and cov of failed items are 0.
Never NaN. A line through the sensor origin (r = 0) is a defined result: ψ is the normal
direction chosen in [-π/2, π/2) (oLSQ without sigmas fails there with ``grazing``: eq. 31 needs
beams that cross the line). With sigmas, a point exactly at the sensor has no range direction:
``degenerate``.

All fits run in one numba kernel over contiguous index ranges (`fit_ranges`); `fit_line` is the
batched ``(..., n)`` front end of the same kernel.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numba import get_num_threads, njit, prange

from loc2d._typing import ArrayLike, BoolArray, FloatArray, IntArray
from loc2d.errors import InputError

__all__ = [
    "DEGENERATE",
    "GRAZING",
    "NON_FINITE",
    "OK",
    "REASONS",
    "TOO_FEW_POINTS",
    "LineFit",
    "fit_jacobian",
    "fit_line",
    "fit_ranges",
]

Method = Literal["clsq", "olsq"]
CovarianceMode = Literal["propagated", "paper"]

#: Reason codes of `LineFit.reason` / the ``status`` of `fit_ranges`.
OK = 0
TOO_FEW_POINTS = 1  # n < 3
NON_FINITE = 2  # a NaN or inf coordinate
DEGENERATE = 3  # identical points / no defined direction (cLSQ: no spread along x) / a point at 0
GRAZING = 4  # a beam (nearly) parallel to the fitted line: eqs. (28)-(31) undefined
#: ``REASONS[code]`` is the human-readable name of a reason code.
REASONS: tuple[str, ...] = ("ok", "too_few_points", "non_finite", "degenerate", "grazing")

_METHODS = {"clsq": 0, "olsq": 1}
_MODE_RESIDUAL = 0  # eq. (17) / eq. (31)
_MODE_PAPER = 1  # eqs. (28)-(30) (cLSQ) / eq. (21) (oLSQ)
_MODE_PROPAGATED = 2  # exact first-order propagation
_HALF_PI = 0.5 * np.pi
_ZERO_TOL = 8.0 * np.finfo(np.float64).eps
_GRAZING_COS = 1e-3  # |cos| of the beam–normal angle below this is "grazing" (eqs. 28-31)


@dataclass(frozen=True)
class LineFit:
    """Normal-form line fits ``x cos ψ + y sin ψ = r`` with covariances; one item or a batch.

    Attributes
    ----------
    r : ndarray, shape (...)
        Distance of the line from the sensor origin [m], ≥ 0 (0 for failed items).
    psi : ndarray, shape (...)
        Normal direction [rad] in [-π, π) (0 for failed items).
    cov : ndarray, shape (..., 2, 2)
        Covariance of ``(r, ψ)`` (Teslić eq. 15); zeros for failed items.
    n : ndarray of int, shape (...)
        Number of points of each fit.
    ok : ndarray of bool, shape (...)
        True where the fit succeeded.
    reason : ndarray of int, shape (...)
        Reason code, an index into `REASONS` (0 = ok).
    method : str
        ``"clsq"`` or ``"olsq"``.
    covariance : str
        How ``cov`` was obtained: ``"residual"`` (eq. 17 / eq. 31), ``"paper"`` or ``"propagated"``.
    """

    r: FloatArray
    psi: FloatArray
    cov: FloatArray
    n: IntArray
    ok: BoolArray
    reason: IntArray
    method: str
    covariance: str

    @property
    def shape(self) -> tuple[int, ...]:
        """The batch shape ``...``."""
        return tuple(self.r.shape)

    def __len__(self) -> int:
        if self.r.ndim == 0:
            raise TypeError("len() of a single LineFit")
        return int(self.r.shape[0])

    def __bool__(self) -> bool:
        """True when every item succeeded (a failed single fit is falsy)."""
        return bool(np.all(self.ok))

    def __getitem__(self, index: Any) -> LineFit:
        """A sub-batch (numpy indexing on the batch axes)."""
        return LineFit(
            r=np.asarray(self.r[index]),
            psi=np.asarray(self.psi[index]),
            cov=np.asarray(self.cov[index]),
            n=np.asarray(self.n[index]),
            ok=np.asarray(self.ok[index]),
            reason=np.asarray(self.reason[index]),
            method=self.method,
            covariance=self.covariance,
        )

    @property
    def sigma_r(self) -> FloatArray:
        """Standard deviation of r [m], shape (...)."""
        return np.sqrt(np.maximum(self.cov[..., 0, 0], 0.0))

    @property
    def sigma_psi(self) -> FloatArray:
        """Standard deviation of ψ [rad], shape (...)."""
        return np.sqrt(np.maximum(self.cov[..., 1, 1], 0.0))

    @property
    def reason_names(self) -> list[str]:
        """`REASONS` names of the items, flattened in C order."""
        return [REASONS[int(c)] for c in np.ravel(self.reason)]

    @property
    def why(self) -> str:
        """A one-line summary of the failures ('' when all succeeded)."""
        if bool(self):
            return ""
        codes, counts = np.unique(self.reason[~self.ok], return_counts=True)
        return ", ".join(f"{REASONS[int(c)]}: {int(k)}" for c, k in zip(codes, counts, strict=True))


# ----------------------------------------------------------------------------------------------
# numba kernels
# ----------------------------------------------------------------------------------------------


_FM = {"reassoc", "contract", "nsz", "arcp"}  # no nnan/ninf: NaN checks must survive


@njit(cache=True, error_model="numpy")
def _wrap(a: float) -> float:  # pragma: no cover - jitted
    """Wrap an angle in (-3π, 3π) to [-π, π) (all the kernels need; cheaper than fmod)."""
    if a >= np.pi:
        a -= 2.0 * np.pi
    elif a < -np.pi:
        a += 2.0 * np.pi
    if a >= np.pi:  # rounding at the boundary
        a = -np.pi
    return a


@njit(cache=True, fastmath=_FM, error_model="numpy")
def _moments(
    ua: FloatArray, va: FloatArray, sv: float, a: int, b: int
) -> tuple[float, float, float, float, float]:  # pragma: no cover - jitted
    """Means and centred second moments of the points ``(ua[j], sv·va[j])``, ``j = a..b-1``.

    One pass, shifted by the first point for accuracy. Non-finite input gives non-finite means.
    """
    n = b - a
    u0 = ua[a]
    v0 = sv * va[a]
    s_u = 0.0
    s_v = 0.0
    s_uu = 0.0
    s_uv = 0.0
    s_vv = 0.0
    for j in range(a, b):
        du = ua[j] - u0
        dv = sv * va[j] - v0
        s_u += du
        s_v += dv
        s_uu += du * du
        s_uv += du * dv
        s_vv += dv * dv
    m_u = s_u / n
    m_v = s_v / n
    suu = max(s_uu - s_u * m_u, 0.0)
    svv = max(s_vv - s_v * m_v, 0.0)
    suv = s_uv - s_u * m_v
    return u0 + m_u, v0 + m_v, suu, suv, svv


@njit(cache=True, fastmath=_FM, error_model="numpy")
def _clsq_point_sums(
    ua: FloatArray, va: FloatArray, sv: float, a: int, b: int, mu: float, mv: float, k: float, suu: float
) -> tuple[float, float, float, float, float, float]:  # pragma: no cover - jitted
    """Σ_j G_j Σ_j G_jᵀ split into its σd² part (R) and σθ² part (T); G_j = ∂(k, c)/∂(u_j, v_j).

    ``Σ_j = (σd²/d²) p pᵀ + σθ² p⊥ p⊥ᵀ`` (eq. 22 with zero σdθ), p⊥ = (−v, u). With
    ∂k/∂u_j = (e_vj − 2k e_uj)/S_uu, ∂k/∂v_j = e_uj/S_uu, ∂c/∂(·) = (−k, 1)/n − ū ∂k/∂(·), the
    rows applied to p and p⊥ are ``ja = ∂k·p``, ``jb = (v − k u)/n − ū ja``, ``ka = ∂k·p⊥``,
    ``kb = (u + k v)/n − ū ka``. Branch-free so that it vectorises. Returns ``R00, R01, R11, T00,
    T01, T11``.
    """
    n = b - a
    inv_n = 1.0 / n
    inv_s = 1.0 / suu
    r00 = 0.0
    r01 = 0.0
    r11 = 0.0
    t00 = 0.0
    t01 = 0.0
    t11 = 0.0
    for j in range(a, b):
        pu = ua[j]
        pv = sv * va[j]
        eu = pu - mu
        ev = pv - mv
        gu = (ev - 2.0 * k * eu) * inv_s
        gv = eu * inv_s
        ja = gu * pu + gv * pv
        jb = (pv - k * pu) * inv_n - mu * ja
        ka = gv * pu - gu * pv
        kb = (pu + k * pv) * inv_n - mu * ka
        w = 1.0 / (pu * pu + pv * pv)
        r00 += w * ja * ja
        r01 += w * ja * jb
        r11 += w * jb * jb
        t00 += ka * ka
        t01 += ka * kb
        t11 += kb * kb
    return r00, r01, r11, t00, t01, t11


@njit(cache=True, error_model="numpy")
def _fit_clsq(
    x: FloatArray,
    y: FloatArray,
    a: int,
    b: int,
    mode: int,
    sigma_d: float,
    sigma_t: float,
    out: FloatArray,
) -> int:  # pragma: no cover - jitted
    """cLSQ fit of points ``a:b``; writes ``r, ψ, c_rr, c_rψ, c_ψψ`` into ``out``; returns status."""
    n = b - a
    rot = abs(y[b - 1] - y[a]) > abs(x[b - 1] - x[a])  # Teslić eq. (10)
    # working frame (u, v): rotated by -π/2 when eq. (10) holds, (x, y) -> (y, -x)
    if rot:
        ua = y
        va = x
        sv = -1.0
    else:
        ua = x
        va = y
        sv = 1.0
    mu, mv, suu, suv, svv = _moments(ua, va, sv, a, b)
    if not (np.isfinite(mu) and np.isfinite(mv) and np.isfinite(suv)):
        return NON_FINITE
    if not (suu > 1e-14 * (suu + svv)):
        return DEGENERATE
    k = suv / suu  # eq. (11): slope
    c = mv - k * mu  # intercept
    if abs(c) <= _ZERO_TOL * (abs(mv) + abs(k * mu)):  # rounding residue of a line through 0
        c = 0.0
    hk2 = k * k + 1.0
    hk = np.sqrt(hk2)
    rs = c / hk  # signed distance along the normal (-k, 1)/hk
    s = 1.0 if rs >= 0.0 else -1.0
    psi_w = np.arctan2(s / hk, -k * s / hk)  # eq. (12) in the working frame
    psi = _wrap(psi_w + _HALF_PI) if rot else psi_w
    if rs == 0.0 and (psi >= _HALF_PI or psi < -_HALF_PI):  # r = 0: ψ in [-π/2, π/2)
        s = -1.0
        psi_w = _wrap(psi_w + np.pi)
        psi = _wrap(psi + np.pi)
    r = abs(rs)
    # eq. (19)
    k_rk = -s * c * k / (hk * hk2)
    k_rc = s / hk
    k_pk = 1.0 / hk2
    # covariance of (k, c)
    if mode == _MODE_PROPAGATED:
        var_d = sigma_d * sigma_d
        var_t = sigma_t * sigma_t
        r00, r01, r11, t00, t01, t11 = _clsq_point_sums(ua, va, sv, a, b, mu, mv, k, suu)
        v_kk = var_d * r00 + var_t * t00
        v_kc = var_d * r01 + var_t * t01
        v_cc = var_d * r11 + var_t * t11
    else:
        if mode == _MODE_RESIDUAL:
            ssr = max(svv - k * suv, 0.0)  # Σ (v - v̂)², eq. (17)
            var_y = ssr / (n - 1)
        else:
            cp = np.cos(psi_w)
            sp = np.sin(psi_w)
            if abs(sp) < 1e-12:
                return DEGENERATE
            cst = np.cos(sigma_t)
            snt = np.sin(sigma_t)
            t1 = 0.0
            t2 = 0.0
            for j in range(a, b):
                pu = ua[j]
                pv = sv * va[j]
                dj = np.sqrt(pu * pu + pv * pv)
                if dj == 0.0:
                    return GRAZING
                ci = (pu * cp + pv * sp) / dj  # cos(θ_s - ψ)
                si = (pv * cp - pu * sp) / dj  # sin(θ_s - ψ)
                c2 = ci * cst - si * snt  # cos(θ_s + σθ - ψ)
                if ci < _GRAZING_COS or c2 < _GRAZING_COS:
                    return GRAZING
                # eqs. (28)-(29): y_p - y_σd = σd cosθ cosψ / sinψ  ⇒  term = σd cos(θ-ψ)/sinψ
                e1 = sigma_d * ci / sp
                t1 += e1 * e1
                # eq. (30): Δd_σθ = |P1| - |P2| along the beam, then the same vertical transform
                dd = r / ci - r / c2
                e2 = dd * ci / sp
                t2 += e2 * e2
            var_y = t1 / n + t2 / n  # eq. (28)
        v_kk = var_y / suu  # eq. (16), (UᵀU)⁻¹ by cofactors in centred moments
        v_kc = -var_y * mu / suu
        v_cc = var_y * (1.0 / n + mu * mu / suu)
    # eq. (20)
    out[0] = r
    out[1] = psi
    out[2] = k_rk * k_rk * v_kk + k_rc * k_rc * v_cc + 2.0 * k_rk * k_rc * v_kc
    out[3] = k_rk * k_pk * v_kk + k_rc * k_pk * v_kc
    out[4] = k_pk * k_pk * v_kk
    return OK


@njit(cache=True, fastmath=_FM, error_model="numpy")
def _olsq_point_sums(
    x: FloatArray,
    y: FloatArray,
    a: int,
    b: int,
    mx: float,
    my: float,
    num: float,
    den: float,
    c0: float,
    s0: float,
    s: float,
) -> tuple[float, float, float, float, float, float]:  # pragma: no cover - jitted
    """Σ_j A_j Σ_j A_jᵀ (eq. 21) split into its σd² (R) and σθ² (T) parts.

    ``A_j`` = ∂(r, ψ)/∂(x_j, y_j) (eq. 23), derived from eq. (13): with N = −2 S_xy,
    D = S_y² − S_x², ψ = ½ atan2(N, D): ∂ψ/∂x_j = (N e_xj − D e_yj)/(N² + D²),
    ∂ψ/∂y_j = −(D e_xj + N e_yj)/(N² + D²), ∂r/∂x_j = s (cos ψ/n + (−x̄ sin ψ + ȳ cos ψ) ∂ψ/∂x_j),
    and likewise for y_j (s = ±1 makes r ≥ 0). Applied to p and p⊥ = (−y, x):
    ``jb = ∂ψ·p``, ``ja = s (p·(cos ψ, sin ψ)/n + tang jb)``, the same with p⊥. Branch-free.
    Returns ``R00, R01, R11, T00, T01, T11``.
    """
    n = b - a
    inv_n = 1.0 / n
    inv_q = 1.0 / (num * num + den * den)
    tang = -mx * s0 + my * c0
    r00 = 0.0
    r01 = 0.0
    r11 = 0.0
    t00 = 0.0
    t01 = 0.0
    t11 = 0.0
    for j in range(a, b):
        px = x[j]
        py = y[j]
        ex = px - mx
        ey = py - my
        gx = (num * ex - den * ey) * inv_q
        gy = -(den * ex + num * ey) * inv_q
        jb = gx * px + gy * py
        ja = s * ((c0 * px + s0 * py) * inv_n + tang * jb)
        kb = gy * px - gx * py
        ka = s * ((s0 * px - c0 * py) * inv_n + tang * kb)
        w = 1.0 / (px * px + py * py)
        r00 += w * ja * ja
        r01 += w * ja * jb
        r11 += w * jb * jb
        t00 += ka * ka
        t01 += ka * kb
        t11 += kb * kb
    return r00, r01, r11, t00, t01, t11


@njit(cache=True, fastmath=_FM, error_model="numpy")
def _eq31_sums(
    x: FloatArray, y: FloatArray, a: int, b: int, r: float, cp: float, sp: float
) -> tuple[float, float]:  # pragma: no cover - jitted
    """Eq. (31) sum of squared range residuals ``d_s − |P1|`` along the beams, and the smallest
    cosine between a beam and the line's normal (grazing test)."""
    res2 = 0.0
    cmin = 1.0
    for j in range(a, b):
        px = x[j]
        py = y[j]
        dj = np.sqrt(px * px + py * py)
        pn = px * cp + py * sp  # = d cos(θ - ψ)
        cmin = min(cmin, pn / dj)
        res = dj - r * dj / pn
        res2 += res * res
    return res2, cmin


@njit(cache=True, error_model="numpy")
def _fit_olsq(
    x: FloatArray,
    y: FloatArray,
    a: int,
    b: int,
    mode: int,
    sigma_d: float,
    sigma_t: float,
    out: FloatArray,
) -> int:  # pragma: no cover - jitted
    """oLSQ fit of points ``a:b`` (eqs. 13–14) with covariance eqs. (21)–(23)."""
    n = b - a
    mx, my, sxx, sxy, syy = _moments(x, y, 1.0, a, b)
    if not (np.isfinite(mx) and np.isfinite(my) and np.isfinite(sxy)):
        return NON_FINITE
    num = -2.0 * sxy
    den = syy - sxx
    tot = sxx + syy
    if tot == 0.0 or not (np.sqrt(num * num + den * den) > 1e-12 * tot):
        return DEGENERATE
    psi0 = 0.5 * np.arctan2(num, den)  # eq. (13), minimising branch
    c0 = np.cos(psi0)
    s0 = np.sin(psi0)
    rs = mx * c0 + my * s0
    if abs(rs) <= _ZERO_TOL * (abs(mx) + abs(my)):  # rounding residue of a line through 0
        rs = 0.0
    s = 1.0 if rs >= 0.0 else -1.0
    if rs == 0.0 and psi0 >= _HALF_PI:  # r = 0: ψ in [-π/2, π/2)
        s = -1.0
    psi = _wrap(psi0 + np.pi) if s < 0.0 else _wrap(psi0)
    r = abs(rs)
    r00, r01, r11, t00, t01, t11 = _olsq_point_sums(x, y, a, b, mx, my, num, den, c0, s0, s)
    if mode == _MODE_RESIDUAL:
        res2, cmin = _eq31_sums(x, y, a, b, r, s * c0, s * s0)
        if not (cmin >= _GRAZING_COS):
            return GRAZING
        var_d = res2 / (n - 1)  # eq. (31), σθ = 0
        var_t = 0.0
    else:
        var_d = sigma_d * sigma_d
        var_t = sigma_t * sigma_t
    out[0] = r
    out[1] = psi
    out[2] = var_d * r00 + var_t * t00
    out[3] = var_d * r01 + var_t * t01
    out[4] = var_d * r11 + var_t * t11
    return OK


@njit(cache=True, error_model="numpy")
def _fit_items(
    x: FloatArray,
    y: FloatArray,
    starts: IntArray,
    stops: IntArray,
    method: int,
    mode: int,
    sigma_d: FloatArray,
    sigma_t: FloatArray,
    out_r: FloatArray,
    out_psi: FloatArray,
    out_cov: FloatArray,
    out_status: IntArray,
    lo: int,
    hi: int,
) -> None:  # pragma: no cover - jitted
    """Fit items ``lo..hi-1`` of the ragged batch into the output arrays."""
    buf = np.zeros(5)
    for i in range(lo, hi):
        a = starts[i]
        b = stops[i]
        if b - a < 3:
            status = TOO_FEW_POINTS
        elif method == 0:
            status = _fit_clsq(x, y, a, b, mode, sigma_d[i], sigma_t[i], buf)
        else:
            status = _fit_olsq(x, y, a, b, mode, sigma_d[i], sigma_t[i], buf)
        if status == OK and not (
            np.isfinite(buf[0])
            and np.isfinite(buf[1])
            and np.isfinite(buf[2])
            and np.isfinite(buf[3])
            and np.isfinite(buf[4])
        ):
            status = DEGENERATE
        out_status[i] = status
        if status == OK:
            out_r[i] = buf[0]
            out_psi[i] = buf[1]
            out_cov[i, 0, 0] = buf[2]
            out_cov[i, 0, 1] = buf[3]
            out_cov[i, 1, 0] = buf[3]
            out_cov[i, 1, 1] = buf[4]
        else:
            out_r[i] = 0.0
            out_psi[i] = 0.0
            out_cov[i, 0, 0] = 0.0
            out_cov[i, 0, 1] = 0.0
            out_cov[i, 1, 0] = 0.0
            out_cov[i, 1, 1] = 0.0


# The ragged kernel behind `fit_ranges` and `fit_line`. loc2d.features.extract calls it directly
# (with _method_code, _mode_code, _covariance_label) to skip input validation: keep its
# signature stable.
@njit(cache=True, error_model="numpy")
def _fit_ranges_kernel(
    x: FloatArray,
    y: FloatArray,
    starts: IntArray,
    stops: IntArray,
    method: int,
    mode: int,
    sigma_d: FloatArray,
    sigma_t: FloatArray,
    out_r: FloatArray,
    out_psi: FloatArray,
    out_cov: FloatArray,
    out_status: IntArray,
) -> None:  # pragma: no cover - jitted
    _fit_items(
        x, y, starts, stops, method, mode, sigma_d, sigma_t, out_r, out_psi, out_cov, out_status,
        0, starts.shape[0],
    )


@njit(cache=True, parallel=True, error_model="numpy")
def _fit_ranges_kernel_parallel(
    x: FloatArray,
    y: FloatArray,
    starts: IntArray,
    stops: IntArray,
    method: int,
    mode: int,
    sigma_d: FloatArray,
    sigma_t: FloatArray,
    out_r: FloatArray,
    out_psi: FloatArray,
    out_cov: FloatArray,
    out_status: IntArray,
    n_chunks: int,
) -> None:  # pragma: no cover - jitted
    """`_fit_ranges_kernel` over ``n_chunks`` contiguous blocks of items on numba's threads."""
    n_items = starts.shape[0]
    for c in prange(n_chunks):
        lo = c * n_items // n_chunks
        hi = (c + 1) * n_items // n_chunks
        _fit_items(
            x, y, starts, stops, method, mode, sigma_d, sigma_t, out_r, out_psi, out_cov, out_status,
            lo, hi,
        )


#: Batches with at least this many points are fitted on all of numba's threads (set the thread
#: count with ``numba.set_num_threads``; 1 keeps every fit on the calling thread).
PARALLEL_MIN_POINTS = 400_000
_PARALLEL_LOCK = threading.Lock()


def _run_kernel(
    x: FloatArray,
    y: FloatArray,
    starts: IntArray,
    stops: IntArray,
    method: int,
    mode: int,
    sigma_d: FloatArray,
    sigma_t: FloatArray,
    out_r: FloatArray,
    out_psi: FloatArray,
    out_cov: FloatArray,
    out_status: IntArray,
    n_points: int,
) -> None:
    threads = int(get_num_threads())
    k = starts.shape[0]
    if threads > 1 and n_points >= PARALLEL_MIN_POINTS and k >= 4 * threads:
        with _PARALLEL_LOCK:  # numba's default workqueue layer must not be entered concurrently
            _fit_ranges_kernel_parallel(
                x, y, starts, stops, method, mode, sigma_d, sigma_t, out_r, out_psi, out_cov, out_status,
                4 * threads,
            )
    else:
        _fit_ranges_kernel(
            x, y, starts, stops, method, mode, sigma_d, sigma_t, out_r, out_psi, out_cov, out_status
        )


@njit(cache=True)
def _ranges_valid(starts: IntArray, stops: IntArray, n: int) -> bool:  # pragma: no cover - jitted
    for i in range(starts.shape[0]):  # noqa: SIM110 - a generator in all() does not jit
        if starts[i] < 0 or stops[i] > n or starts[i] > stops[i]:
            return False
    return True


# ----------------------------------------------------------------------------------------------
# Python front ends
# ----------------------------------------------------------------------------------------------


def _method_code(method: str) -> int:
    try:
        return _METHODS[method]
    except KeyError:
        raise InputError(f"method must be 'clsq' or 'olsq', got {method!r}") from None


def _mode_code(sigma_d: object, sigma_theta: object, covariance: str) -> int:
    if covariance not in ("propagated", "paper"):
        raise InputError(f"covariance must be 'propagated' or 'paper', got {covariance!r}")
    if sigma_d is None:
        if sigma_theta is not None:
            raise InputError("sigma_theta needs sigma_d (eq. 31 estimates σd only with σθ = 0)")
        return _MODE_RESIDUAL
    return _MODE_PAPER if covariance == "paper" else _MODE_PROPAGATED


def _sigma_array(value: ArrayLike | None, shape: tuple[int, ...], name: str) -> FloatArray:
    size = math.prod(shape)
    if value is None:
        return np.zeros(size)
    if isinstance(value, float | int) and not isinstance(value, bool):
        v0 = float(value)
        if not (math.isfinite(v0) and v0 >= 0):
            raise InputError(f"{name} must be finite and >= 0, got {v0}")
        return np.full(size, v0)
    v = np.asarray(value, dtype=np.float64)
    try:
        v = np.broadcast_to(v, shape)
    except ValueError:
        raise InputError(f"{name} must be a scalar or broadcast to the batch shape {shape}") from None
    if not np.all(np.isfinite(v)) or np.any(v < 0):
        raise InputError(f"{name} must be finite and >= 0")
    return np.array(v, dtype=np.float64, order="C").reshape(-1)  # a writable copy


def _covariance_label(mode: int) -> str:
    return ("residual", "paper", "propagated")[mode]


def fit_ranges(
    x: ArrayLike,
    y: ArrayLike,
    starts: ArrayLike,
    stops: ArrayLike,
    method: Method = "clsq",
    sigma_d: ArrayLike | None = None,
    sigma_theta: ArrayLike | None = None,
    *,
    covariance: CovarianceMode = "propagated",
) -> tuple[FloatArray, FloatArray, FloatArray, IntArray]:
    """Fit lines to contiguous index ranges ``[starts[k], stops[k])`` of 1-D point arrays, in one call.

    Parameters
    ----------
    x, y : array_like, shape (N,)
        Point coordinates in the sensor frame [m].
    starts, stops : array_like of int, shape (K,)
        Ranges of point indices, ``0 <= starts[k] <= stops[k] <= N``; they may overlap.
    method : {"clsq", "olsq"}
    sigma_d, sigma_theta : float or array_like shape (K,), optional
        Range [m] and bearing [rad] noise standard deviations (Teslić eq. 26); see the module
        docstring for what they select.
    covariance : {"propagated", "paper"}

    Returns
    -------
    r : ndarray (K,)
    psi : ndarray (K,)
    cov : ndarray (K, 2, 2)
    status : ndarray of int (K,)
        Reason codes (`REASONS`, 0 = ok). Failed items have r = ψ = 0 and cov = 0.

    Equal to `fit_line` on each range.
    """
    code = _method_code(method)
    mode = _mode_code(sigma_d, sigma_theta, covariance)
    xa = np.ascontiguousarray(x, dtype=np.float64)
    ya = np.ascontiguousarray(y, dtype=np.float64)
    if xa.ndim != 1 or xa.shape != ya.shape:
        raise InputError(f"x and y must be 1-D of equal length, got {xa.shape} and {ya.shape}")
    s0 = np.asarray(starts)
    s1 = np.asarray(stops)
    if s0.ndim != 1 or s0.shape != s1.shape:
        raise InputError(f"starts and stops must be 1-D of equal length, got {s0.shape} and {s1.shape}")
    if s0.size and not (s0.dtype.kind in "iu" and s1.dtype.kind in "iu"):
        raise InputError("starts and stops must be integer arrays")
    sa = np.ascontiguousarray(s0, dtype=np.int64)
    sb = np.ascontiguousarray(s1, dtype=np.int64)
    if sa.size and not _ranges_valid(sa, sb, xa.size):
        raise InputError(f"ranges must satisfy 0 <= starts <= stops <= {xa.size}")
    k = sa.size
    sd = _sigma_array(sigma_d, (k,), "sigma_d")
    st = _sigma_array(sigma_theta, (k,), "sigma_theta")
    r = np.empty(k)
    psi = np.empty(k)
    cov = np.empty((k, 2, 2))
    status = np.empty(k, dtype=np.int64)
    if k:
        n_points = int((sb - sa).sum()) if k > 64 else 0
        _run_kernel(xa, ya, sa, sb, code, mode, sd, st, r, psi, cov, status, n_points)
    return r, psi, cov, status.astype(np.intp, copy=False)


def fit_line(
    x: ArrayLike,
    y: ArrayLike,
    method: Method = "clsq",
    *,
    sigma_d: ArrayLike | None = None,
    sigma_theta: ArrayLike | None = None,
    covariance: CovarianceMode = "propagated",
) -> LineFit:
    """Fit ``x cos ψ + y sin ψ = r`` to points, with the covariance of ``(r, ψ)`` (Teslić §2.2–2.3).

    Parameters
    ----------
    x, y : array_like, shape (..., n)
        Points in the sensor frame [m] (sensor at the origin), in scan order (the cLSQ rotation test,
        eq. 10, uses the first and last point). Leading axes are a batch of independent segments.
    method : {"clsq", "olsq"}
        Classic LSQ (eqs. 10–12) or orthogonal LSQ (eqs. 13–14).
    sigma_d : float or array_like shape (...), optional
        Range noise standard deviation [m]. None: covariance from the points' residuals (cLSQ
        eq. 17; oLSQ σd by eq. 31 with σθ = 0).
    sigma_theta : float or array_like shape (...), optional
        Bearing noise standard deviation [rad] (default 0 when ``sigma_d`` is given).
    covariance : {"propagated", "paper"}
        With sigmas: exact first-order propagation (default, calibrated) or the paper's formulas
        (cLSQ eqs. 28–30 + 16–20). oLSQ is the same for both (eqs. 21–23).

    Returns
    -------
    LineFit
        ``.r``, ``.psi`` shape (...), ``.cov`` (..., 2, 2), ``.n``, ``.ok``, ``.reason``. Falsy
        when any item failed; ``.why`` says why.
    """
    xa = np.asarray(x, dtype=np.float64)
    ya = np.asarray(y, dtype=np.float64)
    if xa.shape != ya.shape:
        raise InputError(f"x and y must have the same shape, got {xa.shape} and {ya.shape}")
    if xa.ndim == 0:
        raise InputError("x and y must have shape (..., n)")
    batch = xa.shape[:-1]
    n = xa.shape[-1]
    code = _method_code(method)
    mode = _mode_code(sigma_d, sigma_theta, covariance)
    k = math.prod(batch)
    sd = _sigma_array(sigma_d, batch, "sigma_d")
    st = _sigma_array(sigma_theta, batch, "sigma_theta")
    starts = np.arange(k, dtype=np.int64) * n
    stops = starts + n
    r = np.empty(k)
    psi = np.empty(k)
    cov = np.empty((k, 2, 2))
    status = np.empty(k, dtype=np.int64)
    if k:
        _run_kernel(
            np.ascontiguousarray(xa).reshape(-1),
            np.ascontiguousarray(ya).reshape(-1),
            starts,
            stops,
            code,
            mode,
            sd,
            st,
            r,
            psi,
            cov,
            status,
            k * n,
        )
    reason = status.astype(np.intp, copy=False).reshape(batch)
    return LineFit(
        r=r.reshape(batch),
        psi=psi.reshape(batch),
        cov=cov.reshape(*batch, 2, 2),
        n=np.full(batch, n, dtype=np.intp),
        ok=reason == OK,
        reason=reason,
        method=method,
        covariance=_covariance_label(mode),
    )


def fit_jacobian(x: ArrayLike, y: ArrayLike, method: Method = "clsq") -> FloatArray:
    """Jacobian of the fitted ``(r, ψ)`` with respect to the points, shape ``(..., 2, n, 2)``.

    ``J[..., i, j, :]`` = ∂(r, ψ)[i] / ∂(x_j, y_j). For oLSQ these are the entries of Teslić's
    ``A_j`` (eq. 23, after Garulli et al. 2005); for cLSQ the chain ``K · ∂(k, c)/∂(x_j, y_j)``
    (eq. 19 with the derivatives of eq. 11), in the original frame (the −π/2 rotation undone).
    Pure numpy (an independent implementation from the kernel); valid items only — failed items
    give zeros.
    """
    xa = np.asarray(x, dtype=np.float64)
    ya = np.asarray(y, dtype=np.float64)
    if xa.shape != ya.shape or xa.ndim == 0:
        raise InputError(f"x and y must have the same shape (..., n), got {xa.shape} and {ya.shape}")
    code = _method_code(method)
    fit = fit_line(xa, ya, method)
    n = xa.shape[-1]
    jac = np.zeros((*xa.shape[:-1], 2, n, 2))
    if code == 1:
        mx = xa.mean(axis=-1, keepdims=True)
        my = ya.mean(axis=-1, keepdims=True)
        ex = xa - mx
        ey = ya - my
        sxx = np.sum(ex * ex, axis=-1, keepdims=True)
        syy = np.sum(ey * ey, axis=-1, keepdims=True)
        sxy = np.sum(ex * ey, axis=-1, keepdims=True)
        num = -2.0 * sxy
        den = syy - sxx
        q = np.where(fit.ok[..., None], num * num + den * den, 1.0)
        psi0 = 0.5 * np.arctan2(num, den)
        s = np.where(np.cos(fit.psi - psi0[..., 0]) > 0.0, 1.0, -1.0)[..., None]
        dp_dx = (num * ex - den * ey) / q
        dp_dy = -(den * ex + num * ey) / q
        tang = -mx * np.sin(psi0) + my * np.cos(psi0)
        jac[..., 0, :, 0] = s * (np.cos(psi0) / n + tang * dp_dx)
        jac[..., 0, :, 1] = s * (np.sin(psi0) / n + tang * dp_dy)
        jac[..., 1, :, 0] = dp_dx
        jac[..., 1, :, 1] = dp_dy
    else:
        rot = (np.abs(ya[..., -1] - ya[..., 0]) > np.abs(xa[..., -1] - xa[..., 0]))[..., None]
        u = np.where(rot, ya, xa)
        v = np.where(rot, -xa, ya)
        mu = u.mean(axis=-1, keepdims=True)
        mv = v.mean(axis=-1, keepdims=True)
        eu = u - mu
        ev = v - mv
        suu = np.where(fit.ok[..., None], np.sum(eu * eu, axis=-1, keepdims=True), 1.0)
        suv = np.sum(eu * ev, axis=-1, keepdims=True)
        k = suv / suu
        c = mv - k * mu
        hk2 = k * k + 1.0
        hk = np.sqrt(hk2)
        psi_w = np.arctan2(1.0 / hk, -k / hk)  # normal for s = +1
        psi_s = np.where(rot, psi_w + np.pi / 2, psi_w)
        s = np.where(np.cos(fit.psi[..., None] - psi_s) > 0.0, 1.0, -1.0)
        dk_du = (ev - 2.0 * k * eu) / suu
        dk_dv = eu / suu
        dc_du = -k / n - mu * dk_du
        dc_dv = 1.0 / n - mu * dk_dv
        k_rk = -s * c * k / (hk * hk2)
        k_rc = s / hk
        k_pk = 1.0 / hk2
        dr_du = k_rk * dk_du + k_rc * dc_du
        dr_dv = k_rk * dk_dv + k_rc * dc_dv
        dp_du = k_pk * dk_du
        dp_dv = k_pk * dk_dv
        # (u, v) = (y, -x) when rotated: ∂/∂x = -∂/∂v, ∂/∂y = ∂/∂u
        jac[..., 0, :, 0] = np.where(rot, -dr_dv, dr_du)
        jac[..., 0, :, 1] = np.where(rot, dr_du, dr_dv)
        jac[..., 1, :, 0] = np.where(rot, -dp_dv, dp_du)
        jac[..., 1, :, 1] = np.where(rot, dp_du, dp_dv)
    jac[~fit.ok] = 0.0
    return jac
