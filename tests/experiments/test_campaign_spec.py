"""Campaign files: expansion into runs, stable ids, one-line validation errors naming the TOML key."""

from __future__ import annotations

from pathlib import Path

import pytest

from loc2d.experiments.campaign_kinds import KINDS
from loc2d.experiments.campaign_spec import CampaignError, expand, load_campaign, parse_campaign, run_id

DOCS = Path(__file__).resolve().parents[2] / "docs"


def _campaign(grid: dict[str, object], **head: object) -> dict[str, object]:
    return {"campaign": {"kind": "ekf_sim", **head}, "params": {"seconds": 2.0}, "grid": grid}


def test_grid_times_seeds_in_file_order_with_stable_ids() -> None:
    c = parse_campaign(_campaign({"fit": ["clsq", "olsq"], "sigma_d": [0.01, 0.02, 0.03]}, seeds=[4, 5]))
    runs = expand(c)
    assert len(runs) == 2 * 3 * 2
    assert [(dict(r.params)["fit"], dict(r.params)["sigma_d"], r.seed) for r in runs[:4]] == [
        ("clsq", 0.01, 4), ("clsq", 0.01, 5), ("clsq", 0.02, 4), ("clsq", 0.02, 5),
    ]  # fmt: skip
    assert len({r.id for r in runs}) == len(runs)
    # reordering the grid's keys, writing 2 for 2.0, or adding a value keeps every old id
    again = parse_campaign(
        {"campaign": {"kind": "ekf_sim", "seeds": [5, 4]}, "params": {"seconds": 2},
         "grid": {"sigma_d": [0.03, 0.01, 0.02, 0.05], "fit": ["olsq", "clsq"]}}
    )  # fmt: skip
    assert {r.id for r in runs} < {r.id for r in expand(again)}
    assert runs[0].id == run_id("ekf_sim", {"seconds": 2.0, "fit": "clsq", "sigma_d": 0.01}, 4)
    assert run_id("ekf_sim", {"seconds": 2.0}, 0) != run_id("ekf_sim", {"seconds": 2.0}, 1)


def test_defaults_and_paths_resolve_relative_to_the_file(tmp_path: Path) -> None:
    f = tmp_path / "sub" / "c.toml"
    f.parent.mkdir()
    f.write_text('[campaign]\nkind = "log_localize"\n[params]\nlog = "a.log"\nmap = "/abs/map.json"\n'
                 '[grid]\nstride = [1, 3]\n')  # fmt: skip
    c = load_campaign(f)
    assert c.name == "c"
    runs = c.runs()
    p = runs[1].resolved()
    assert p["log"] == str(f.parent / "a.log")
    assert p["map"] == "/abs/map.json"
    assert p["stride"] == 3
    assert p["sigma_d"] == KINDS["log_localize"].param("sigma_d").default  # type: ignore[union-attr]
    assert dict(runs[1].params)["log"] == "a.log"  # the id hashes the path as written


def test_the_documented_examples_parse() -> None:
    intel = load_campaign(DOCS / "campaign_intel.toml")
    assert intel.kind == "log_localize"
    assert len(intel.runs()) == 16
    sim = load_campaign(DOCS / "campaign_sim.toml")
    assert len(sim.runs()) >= 2


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"campaign": {}}, "campaign.kind: missing"),
        ({"campaign": {"kind": "nope"}}, "campaign.kind: unknown kind 'nope'"),
        ({"campaign": {"kind": "ekf_sim", "seed": [1]}}, "campaign.seed: unknown key"),
        ({"campaign": {"kind": "ekf_sim"}, "gird": {}}, "gird: unknown table"),
        (_campaign({"sigma": [0.1]}), "grid.sigma: unknown parameter of kind 'ekf_sim'"),
        (_campaign({"sigma_d": 0.1}), "grid.sigma_d: must be a non-empty list"),
        (_campaign({"sigma_d": []}), "grid.sigma_d: must be a non-empty list"),
        (_campaign({"sigma_d": [0.1, "x"]}), "grid.sigma_d[1]: must be a number, got 'x'"),
        (_campaign({"sigma_d": [-1.0]}), "grid.sigma_d[0]: must be >= 0"),
        (_campaign({"fit": ["lsq"]}), "grid.fit[0]: must be one of 'clsq', 'olsq'"),
        (_campaign({"process_every": [1.5]}), "grid.process_every[0]: must be an integer"),
        (_campaign({"seconds": [1.0]}), "grid.seconds: also set in [params]"),
        (_campaign({}, seeds=[]), "campaign.seeds: must be a non-empty list"),
        (_campaign({}, seeds=[-1]), "campaign.seeds"),
        (_campaign({}, retries=-1), "campaign.retries"),
        ({"campaign": {"kind": "log_localize"}, "params": {"log": "x"}}, "params.map: missing"),
        ({"campaign": {"kind": "log_localize", "seeds": [0, 1]}}, "campaign.seeds: kind 'log_localize' is"),
        ({"campaign": {"kind": "log_localize"}, "params": {"initial_pose": [1, 2]}}, "params.initial_pose"),
    ],
)
def test_validation_errors_are_one_line_naming_the_key(data: dict[str, object], message: str) -> None:
    with pytest.raises(CampaignError) as info:
        parse_campaign(data, source="c.toml")
    text = str(info.value)
    assert text.startswith("c.toml: ")
    assert message in text
    assert "\n" not in text


def test_unreadable_and_invalid_toml(tmp_path: Path) -> None:
    with pytest.raises(CampaignError, match="cannot read the campaign"):
        load_campaign(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[campaign\nkind = 1\n")
    with pytest.raises(CampaignError, match=r"bad.toml: not valid TOML: .*line 1"):
        load_campaign(bad)
