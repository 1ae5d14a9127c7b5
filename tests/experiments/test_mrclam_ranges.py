"""The MRCLAM bank's settings with ranges (`loc2d.experiments.mrclam.ranges_mht`)."""

from __future__ import annotations

from dataclasses import asdict

from loc2d.estimation.bearing_mht import MhtConfig
from loc2d.experiments.mrclam import ranges_mht


def test_ranges_mht_keeps_two_hypotheses_per_mode_and_nothing_else() -> None:
    base = MhtConfig()
    for modes in (1, 6, 12, 30):
        out = ranges_mht(base, modes)
        assert out.max_hypotheses == max(base.max_hypotheses, 2 * modes)
        rest = {k: v for k, v in asdict(out).items() if k != "max_hypotheses"}
        assert rest == {k: v for k, v in asdict(base).items() if k != "max_hypotheses"}
    big = MhtConfig(max_hypotheses=50)
    assert ranges_mht(big, 12).max_hypotheses == 50
