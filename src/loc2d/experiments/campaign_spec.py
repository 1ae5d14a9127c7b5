"""Campaign files (TOML, read with the standard library's `tomllib`) and their expansion into runs.

A campaign is one kind of run (`loc2d.experiments.campaign_kinds.KINDS`) × a parameter grid × seeds::

    [campaign]
    name = "intel-grid"          # optional (default: the file's stem)
    kind = "log_localize"
    seeds = [0]                  # optional (default [0])
    retries = 2                  # optional: Dask retries of a run whose task raised

    [params]                     # the same for every run
    log = "intel.orig.bag"       # paths relative to this file's folder
    map = "intel_map.json"

    [grid]                       # lists; every combination, in the order the keys appear
    sigma_d = [0.01, 0.02]
    fit = ["clsq", "olsq"]

`expand` gives one `RunSpec` per grid point and seed, with a stable id: a hash of the kind, the
parameters as written in the file (float parameters as floats, paths as written) and the seed, so a
run keeps its id when the file is reordered, moved, or other grid values are added. Every validation
error is one line naming the file and the TOML key (`CampaignError`). The format is documented in
``docs/campaign.md``.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from loc2d.errors import InputError
from loc2d.experiments.campaign_kinds import KINDS, REQUIRED, Param, RunKind

__all__ = ["Campaign", "CampaignError", "RunSpec", "expand", "load_campaign", "parse_campaign", "run_id"]

_CAMPAIGN_KEYS = ("name", "kind", "seeds", "retries", "description")
_TABLES = ("campaign", "params", "grid")


class CampaignError(InputError):
    """A campaign file that cannot be read or does not validate (the message names the TOML key)."""


@dataclass(frozen=True)
class RunSpec:
    """One run of a campaign.

    ``params`` are the parameters as written in the campaign (names in file order, values as TOML
    decoded them, float parameters as floats); ``resolved`` adds every default and makes the path
    parameters absolute (relative to ``base_dir``, the campaign file's folder).
    """

    id: str
    kind: str
    seed: int
    params: tuple[tuple[str, Any], ...]
    base_dir: str

    @property
    def run_kind(self) -> RunKind:
        return KINDS[self.kind]

    def resolved(self) -> dict[str, Any]:
        """Every parameter of the kind: the run's value, else the default; paths made absolute."""
        given = dict(self.params)
        out: dict[str, Any] = {}
        for p in self.run_kind.params:
            v = given.get(p.name, p.default)
            if p.path and isinstance(v, str):
                path = Path(v).expanduser()
                v = str(path if path.is_absolute() else Path(self.base_dir) / path)
            out[p.name] = v
        return out


@dataclass(frozen=True)
class Campaign:
    """A parsed campaign file: its kind, fixed parameters, grid (name → values, in file order), seeds."""

    name: str
    kind: str
    params: tuple[tuple[str, Any], ...]
    grid: tuple[tuple[str, tuple[Any, ...]], ...]
    seeds: tuple[int, ...]
    retries: int
    source: str
    description: str = ""

    @property
    def grid_keys(self) -> tuple[str, ...]:
        return tuple(k for k, _ in self.grid)

    def runs(self) -> list[RunSpec]:
        return expand(self)


def run_id(kind: str, params: dict[str, Any], seed: int) -> str:
    """The stable id of a run: 12 hex digits of the SHA-256 of its kind, parameters and seed."""
    text = json.dumps({"kind": kind, "params": params, "seed": seed}, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:12]


def expand(campaign: Campaign) -> list[RunSpec]:
    """The campaign's runs: every combination of the grid's values (the first key varying slowest)
    for every seed (innermost), each with the fixed parameters."""
    base_dir = str(Path(campaign.source).resolve().parent) if campaign.source else str(Path.cwd())
    keys = campaign.grid_keys
    out: list[RunSpec] = []
    seen: set[str] = set()
    for combo in itertools.product(*(values for _, values in campaign.grid)):
        params = (*campaign.params, *zip(keys, combo, strict=True))
        for seed in campaign.seeds:
            rid = run_id(campaign.kind, dict(params), seed)
            if rid in seen:  # a value listed twice in the grid
                continue
            seen.add(rid)
            out.append(RunSpec(rid, campaign.kind, seed, params, base_dir))
    return out


def load_campaign(path: str | Path) -> Campaign:
    """Read and validate a campaign file (`CampaignError` naming the file and key on any problem)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise CampaignError(f"{p}: cannot read the campaign: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise CampaignError(f"{p}: not a campaign file (not UTF-8 text)") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CampaignError(f"{p}: not valid TOML: {exc}") from None
    return parse_campaign(data, source=str(p))


def parse_campaign(data: dict[str, Any], *, source: str = "") -> Campaign:
    """Validate decoded TOML (see the module docstring); ``source`` is the file, for messages and for
    resolving relative paths."""
    where = source or "campaign"

    def fail(key: str, message: str) -> CampaignError:
        return CampaignError(f"{where}: {key}: {message}")

    for key in data:
        if key not in _TABLES:
            raise fail(key, f"unknown table (expected {', '.join(f'[{t}]' for t in _TABLES)})")
    head = _table(data, "campaign", fail)
    for key in head:
        if key not in _CAMPAIGN_KEYS:
            raise fail(f"campaign.{key}", f"unknown key (expected one of {', '.join(_CAMPAIGN_KEYS)})")
    kind_name = head.get("kind")
    if kind_name is None:
        raise fail("campaign.kind", f"missing (one of {', '.join(KINDS)})")
    if kind_name not in KINDS:
        raise fail("campaign.kind", f"unknown kind {kind_name!r} (one of {', '.join(KINDS)})")
    kind = KINDS[kind_name]
    name = head.get("name", Path(source).stem if source else "campaign")
    if not isinstance(name, str) or not name:
        raise fail("campaign.name", f"must be a non-empty string, got {name!r}")
    description = head.get("description", "")
    if not isinstance(description, str):
        raise fail("campaign.description", "must be a string")
    seeds = head.get("seeds", [0])
    if (
        not isinstance(seeds, list)
        or not seeds
        or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in seeds)
    ):
        raise fail("campaign.seeds", f"must be a non-empty list of integers >= 0, got {seeds!r}")
    if not kind.seeded and len(seeds) > 1:
        raise fail("campaign.seeds", f"kind {kind.name!r} is deterministic: give at most one seed")
    retries = head.get("retries", 2)
    if not isinstance(retries, int) or isinstance(retries, bool) or retries < 0:
        raise fail("campaign.retries", f"must be an integer >= 0, got {retries!r}")
    fixed = _table(data, "params", fail)
    grid = _table(data, "grid", fail)
    params = tuple((k, _value(kind, f"params.{k}", k, v, fail)) for k, v in fixed.items())
    axes: list[tuple[str, tuple[Any, ...]]] = []
    for k, values in grid.items():
        _known(kind, f"grid.{k}", k, fail)
        if k in fixed:
            raise fail(f"grid.{k}", "also set in [params]: set it in one place")
        if not isinstance(values, list) or not values:
            raise fail(f"grid.{k}", f"must be a non-empty list of values, got {values!r}")
        axes.append((k, tuple(_value(kind, f"grid.{k}[{i}]", k, v, fail) for i, v in enumerate(values))))
    given = {k for k, _ in params} | {k for k, _ in axes}
    for p in kind.params:
        if p.default is REQUIRED and p.name not in given:
            raise fail(f"params.{p.name}", f"missing: kind {kind.name!r} needs it ({p.help})")
    return Campaign(
        name, kind.name, params, tuple(axes), tuple(dict.fromkeys(seeds)), retries, source, description
    )


def _table(data: dict[str, Any], key: str, fail: Any) -> dict[str, Any]:
    table = data.get(key, {})
    if not isinstance(table, dict):
        raise fail(key, f"must be a table ([{key}])")
    return table


def _known(kind: RunKind, where: str, name: str, fail: Any) -> Param:
    param = kind.param(name)
    if param is None:
        known = ", ".join(p.name for p in kind.params)
        raise fail(where, f"unknown parameter of kind {kind.name!r} (known: {known})")
    return param


def _value(kind: RunKind, where: str, name: str, value: Any, fail: Any) -> Any:
    """A parameter value checked against the kind (float parameters as floats); ``where`` is its
    TOML key."""
    param = _known(kind, where, name, fail)
    problem = param.check(value)
    if problem is not None:
        raise fail(where, problem)
    if param.is_float:
        return float(value)
    if param.length is not None:
        return [float(v) for v in value]
    return value
