"""Settings of Monte-Carlo localization (`loc2d.estimation.mcl`), with AMCL's published defaults.

The defaults are those of the ROS ``amcl`` node's documentation (wiki.ros.org/amcl) with the
comparison's choices where they differ: KLD between 500 and 2,000 particles (AMCL: 100–5,000),
60 beams (AMCL: 30), the uniform global start with 5,000 particles, recovery enabled
(``recovery_alpha_slow`` 0.001, ``recovery_alpha_fast`` 0.1; AMCL: 0, disabled). The book is
Thrun, Burgard, Fox, *Probabilistic Robotics* (2005); KLD-sampling is Fox (2003).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum

from loc2d.errors import InputError

__all__ = [
    "BeamCombination",
    "KldConfig",
    "LikelihoodFieldConfig",
    "MclConfig",
    "MotionNoise",
    "RecoveryConfig",
    "StatusConfig",
]


def _check(ok: bool, key: str, message: str) -> None:
    if not ok:
        raise InputError(f"mcl config: {key} {message}")


def _finite(v: float) -> bool:
    return isinstance(v, int | float) and math.isfinite(v)


@dataclass(frozen=True)
class MotionNoise:
    """``sample_motion_model_odometry`` (Table 5.6): α1 rotation from rotation, α2 rotation from
    translation, α3 translation from translation, α4 translation from rotation (AMCL's
    ``odom_alpha1..4``, 0.2 each). Variances: e.g. σ²_rot1 = α1 δrot1² + α2 δtrans²."""

    alpha1: float = 0.2
    alpha2: float = 0.2
    alpha3: float = 0.2
    alpha4: float = 0.2

    def __post_init__(self) -> None:
        for name in ("alpha1", "alpha2", "alpha3", "alpha4"):
            v = getattr(self, name)
            _check(_finite(v) and v >= 0, f"motion.{name}", f"must be a finite number >= 0, got {v!r}")


class BeamCombination(StrEnum):
    """How the beams' likelihoods make a particle's weight.

    ``product``: the book's Table 6.3, q = Π_k (z_hit · N(d_k; 0, σ_hit²) + z_rand / z_max), the
    Gaussian a density (the exact posterior for independent Gaussian beams; very peaked with 60 beams).
    ``cube_sum``: the AMCL node's combination, q = 1 + Σ_k p_k³ with
    p_k = z_hit · exp(−d_k² / (2 σ_hit²)) + z_rand / z_max (the Gaussian unnormalised, p_k ≤ 1): a
    far flatter weight, which is what lets AMCL's global start and tracking survive a sparse particle
    set and unmodelled clutter.
    """

    PRODUCT = "product"
    CUBE_SUM = "cube_sum"


@dataclass(frozen=True)
class LikelihoodFieldConfig:
    """The likelihood-field model (Table 6.3) on an occupancy grid rendered at ``resolution``.

    Per beam end point at distance d from the nearest occupied cell (clipped at ``max_dist``):
    p = z_hit · N(d; 0, σ_hit²) + z_rand / z_max, z_max the scan's maximum range; beams at or beyond
    z_max (no return) are skipped; ``max_beams`` beams evenly spread over the scan are used; the
    beams combine by ``combination`` (AMCL's ``cube_sum`` by default, the book's ``product``).
    AMCL: ``laser_z_hit`` 0.95, ``laser_z_rand`` 0.05, ``laser_sigma_hit`` 0.2 m,
    ``laser_likelihood_max_dist`` 2.0 m, ``laser_max_beams`` (60 here); AMCL maps are usually 5 cm.
    """

    z_hit: float = 0.95
    z_rand: float = 0.05
    sigma_hit: float = 0.2
    max_dist: float = 2.0
    max_beams: int = 60
    resolution: float = 0.05
    combination: BeamCombination = BeamCombination.CUBE_SUM

    def __post_init__(self) -> None:
        try:
            object.__setattr__(self, "combination", BeamCombination(self.combination))
        except ValueError:
            choices = ", ".join(m.value for m in BeamCombination)
            raise InputError(f"mcl config: laser.combination must be one of {choices}") from None
        for name in ("z_hit", "z_rand"):
            v = getattr(self, name)
            _check(_finite(v) and 0 <= v <= 1, f"laser.{name}", f"must lie in [0, 1], got {v!r}")
        _check(self.z_hit > 0, "laser.z_hit", "must be > 0")
        for name in ("sigma_hit", "max_dist", "resolution"):
            v = getattr(self, name)
            _check(_finite(v) and v > 0, f"laser.{name}", f"must be a finite number > 0, got {v!r}")
        _check(
            isinstance(self.max_beams, int) and self.max_beams >= 1,
            "laser.max_beams",
            f"must be an integer >= 1, got {self.max_beams!r}",
        )


@dataclass(frozen=True)
class KldConfig:
    """KLD-sampling (Fox 2003): the sample size after each resampling is the bound of Fox eq. (9) for
    the number k of occupied (x, y, θ) bins, between ``n_min`` and ``n_max``. ``err`` ε and ``z``
    are AMCL's ``kld_err`` 0.01 and ``kld_z`` 0.99 (z is used as the quantile z_{1−δ} itself, as
    AMCL does: 0.99 means δ ≈ 0.16). Bins are AMCL's: 0.5 m × 0.5 m × 10°."""

    n_min: int = 500
    n_max: int = 2000
    err: float = 0.01
    z: float = 0.99
    bin_xy: float = 0.5
    bin_heading: float = math.radians(10.0)

    def __post_init__(self) -> None:
        ok = isinstance(self.n_min, int) and self.n_min >= 1
        _check(ok, "kld.n_min", f"must be an integer >= 1, got {self.n_min!r}")
        _check(
            isinstance(self.n_max, int) and self.n_max >= self.n_min,
            "kld.n_max",
            f"must be an integer >= kld.n_min ({self.n_min}), got {self.n_max!r}",
        )
        _check(_finite(self.err) and self.err > 0, "kld.err", f"must be > 0, got {self.err!r}")
        _check(_finite(self.z), "kld.z", f"must be finite, got {self.z!r}")
        _check(_finite(self.bin_xy) and self.bin_xy > 0, "kld.bin_xy", f"must be > 0, got {self.bin_xy!r}")
        _check(
            _finite(self.bin_heading) and 2 * math.pi / 1024 <= self.bin_heading <= 2 * math.pi,
            "kld.bin_heading",
            f"must lie in [2π/1024, 2π] rad, got {self.bin_heading!r}",
        )

    @property
    def n_heading_bins(self) -> int:
        return max(1, round(2 * math.pi / self.bin_heading))


@dataclass(frozen=True)
class RecoveryConfig:
    """Augmented MCL (Table 8.3): exponential averages of the measurement likelihood with rates
    ``alpha_slow`` ≪ ``alpha_fast``; at each resampling a particle is replaced by a uniform pose in
    free space with probability max(0, 1 − w_fast / w_slow). Both 0 disables recovery."""

    alpha_slow: float = 0.001
    alpha_fast: float = 0.1

    def __post_init__(self) -> None:
        for name in ("alpha_slow", "alpha_fast"):
            v = getattr(self, name)
            _check(_finite(v) and 0 <= v <= 1, f"recovery.{name}", f"must lie in [0, 1], got {v!r}")
        _check(
            self.alpha_fast >= self.alpha_slow,
            "recovery.alpha_fast",
            f"must be >= recovery.alpha_slow ({self.alpha_slow}), got {self.alpha_fast}",
        )

    @property
    def enabled(self) -> bool:
        return self.alpha_slow > 0 and self.alpha_fast > 0


@dataclass(frozen=True)
class StatusConfig:
    """The integrity vocabulary for MCL: ``lost`` while the recovery's injection probability
    1 − w_fast / w_slow exceeds ``lost_injection``; else ``tracking`` when the dominant cluster holds
    at least ``cluster_weight`` of the weight and its largest position σ is ≤ ``sigma_xy`` [m] and
    its heading σ ≤ ``sigma_heading`` [rad] (AMCL's default motion noise keeps a cloud about 10° wide
    in heading); else ``initializing``. The protection radius reported is ``protection_sigmas`` × the
    dominant cluster's largest position σ (a covariance bound, no integrity risk attached)."""

    lost_injection: float = 0.1
    cluster_weight: float = 0.9
    sigma_xy: float = 0.5
    sigma_heading: float = math.radians(20.0)
    protection_sigmas: float = 3.0

    def __post_init__(self) -> None:
        for name in ("lost_injection", "cluster_weight"):
            v = getattr(self, name)
            _check(_finite(v) and 0 < v <= 1, f"status.{name}", f"must lie in (0, 1], got {v!r}")
        for name in ("sigma_xy", "sigma_heading", "protection_sigmas"):
            v = getattr(self, name)
            _check(_finite(v) and v > 0, f"status.{name}", f"must be > 0, got {v!r}")


@dataclass(frozen=True)
class MclConfig:
    """Monte-Carlo localization with AMCL's design (see the module notes for the defaults).

    Attributes
    ----------
    motion, laser, kld, recovery, status : the nested settings above
    n_global : particles of the uniform global start; the KLD cap while the status is
        ``initializing`` or ``lost`` (``kld.n_max`` caps it while tracking)
    update_min_d, update_min_a : a filter update needs this much odometry motion since the last
        one [m], [rad] (AMCL ``update_min_d`` 0.25, ``update_min_a`` 0.2); the first scan always updates
    resample_interval : resample every this many filter updates (AMCL: 2)
    """

    motion: MotionNoise = field(default_factory=MotionNoise)
    laser: LikelihoodFieldConfig = field(default_factory=LikelihoodFieldConfig)
    kld: KldConfig = field(default_factory=KldConfig)
    recovery: RecoveryConfig = field(default_factory=RecoveryConfig)
    status: StatusConfig = field(default_factory=StatusConfig)
    n_global: int = 5000
    update_min_d: float = 0.25
    update_min_a: float = 0.2
    resample_interval: int = 2

    def __post_init__(self) -> None:
        _check(
            isinstance(self.n_global, int) and self.n_global >= 1,
            "n_global",
            f"must be an integer >= 1, got {self.n_global!r}",
        )
        for name in ("update_min_d", "update_min_a"):
            v = getattr(self, name)
            _check(_finite(v) and v >= 0, name, f"must be a finite number >= 0, got {v!r}")
        _check(
            isinstance(self.resample_interval, int) and self.resample_interval >= 1,
            "resample_interval",
            f"must be an integer >= 1, got {self.resample_interval!r}",
        )

    @classmethod
    def amcl(cls) -> MclConfig:
        """AMCL's documented defaults with the comparison's particle counts, beams and recovery
        (the module notes list each value): the same as ``MclConfig()``."""
        return cls()
