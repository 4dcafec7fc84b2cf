"""Clearance campaigns: J_f (eq. 15), J_d (eq. 16), the threshold and ϑ_det (eq. 21) by
worst-case search, stored incrementally in an HDF5 results file (docs/design.md §5, §6, §8).

A campaign file (``campaigns/NAME.toml``) says what to search and how; see
``campaigns/quick.toml`` for a commented example of every table.  Tables::

    [campaign]        name, seed, description, plant, fdd, noise_seeds, noise_quantile,
                      noise_confidence, kappa, threshold, missed_penalty, diverged_theta,
                      smoke_test, repeats (independent runs of each seeded search),
                      spread_tolerance
    [parallel]        backend (serial|loky|dask), n_jobs, min_chunk; scheduler only with
                      --allow-scheduler-from-file (else --scheduler or $CLEARANCE_SCHEDULER)
    [envelope]        vcas_kt, altitude_ft, mass_kg, xcg_frac_mac (a number fixes, [lo, hi]
                      bounds; default the plant's envelope box), errors (true|false|table)
    [maneuvers]       start_s, and one table per kind with bounds of its parameters
    [[faults]]        the fault class F: kind, frequency_hz, amplitude_mm (number or [lo, hi])
    [false_alarm]     J_f: duration_s, maneuvers, wind, searches, validation
    [detection]       J_d: maneuvers, onset_s, phase_deg, faults, searches, validation
    [detection_time]  ϑ_det per fault case: maneuvers, wind, onset_s, phase_deg,
                      periods_after, cases, searches, validation
    [search.NAME]     method and its options (clearance.search.optimizers.METHOD_OPTIONS)

Stages (each a group ``stages/<criterion>/<stage>`` of the results file): for every criterion
(``J_f``, ``J_d``, ``theta_det/<case>``) its searches in the listed order, the Monte Carlo
``validation`` and the ``worst`` case (the most critical point of all its stages, simulated
again with time histories).  The threshold J_th = J_f + κ (J_d − J_f) is fixed after J_f and
J_d and used for the ϑ_det stages (``threshold = "derived"``; or ``"fdd"``: the FDD file's,
or a number).

Results file layout (plain datasets and attributes, readable with h5py alone):

``/`` attrs
    format, schema_version, package_version, created_utc, completed_utc, status, kind
    (``"campaign"``) -- from :mod:`clearance.io.storage` -- and campaign_name, campaign_source,
    campaign_toml, fdd_toml, plant_toml_<part>, campaign_seed, host, python/numpy/numba
    versions, stages (planned), criteria, started_utc, finished_utc, elapsed_s, resumes,
    smoke_test, config_sha256_json (SHA-256 of each embedded text, checked by
    ``clearance verify``).
``/stages/<criterion>`` attrs
    kind, sense, label, variables and their bounds, fixed parameters, noise_seeds,
    noise_quantile, noise_confidence, noise_rank, value (the criterion's worst case),
    search_bound, validation report, warnings, horizon_t_detec (ϑ_det runs), re_search_json
    (:func:`re_search_stats`).
``/stages/<criterion>/<stage>``
    ``evaluations`` (every evaluated point, see :mod:`clearance.search.stage`), ``history``
    (best so far per generation), attrs (method, options, seed, status, best_*, counts).
``/stages/<criterion>/worst``
    attrs (value, replay_value, stage, index, noise_seed, x, t_* of the run),
    ``scenario_toml`` (replayable with ``clearance simulate``), ``history/<channel>``.
``/results`` attrs
    J_f, J_d, gap, kappa, threshold, threshold_mode, negative_gap, warnings;
    ``/results/theta_det/<case>`` attrs (type, frequency_hz, amplitude_mm, t_detec_s,
    t_id_minus_tf_s, theta_det, identified).
"""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import re
import socket
import sys
import tempfile
import time
import zlib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from clearance.campaign.reader import (
    RESULTS_KIND,
    inspect_clearance,
    inspect_file,
    open_read,
    stage_attrs,
)
from clearance.config import (
    check_keys,
    check_number,
    did_you_mean,
    finite_or_none,
    loads_toml,
    read_text,
)
from clearance.errors import ConfigError, RangeError, StorageError
from clearance.io import layout
from clearance.search.criteria import (
    DIVERGED_THETA,
    MISSED_PENALTY,
    Criterion,
    CriterionEvaluator,
    noise_seed_set,
    order_rank,
)
from clearance.search.optimizers import (
    METHOD_OPTIONS,
    METHODS,
    OPTIMIZERS,
    expected_evaluations,
    grid_size,
    run_search,
)
from clearance.search.space import FaultCase, SearchSpace, SpaceSpec
from clearance.simulation.maneuvers import MANEUVER_KEYS, MANEUVER_KINDS
from clearance.simulation.scenario import (
    FAULT_BOUNDS,
    FLIGHT_KEYS,
    INTENSITIES,
)

_num = finite_or_none

__all__ = [
    "Campaign",
    "campaign_from_texts",
    "inspect_file",
    "inspect_results",
    "load_campaign",
    "parse_campaign",
    "run_campaign",
]

#: Methods whose runs depend on their seed: repeated ``campaign.repeats`` times.
REPEATED_METHODS = tuple(m for m in OPTIMIZERS if m != "direct") + ("montecarlo",)
TOP_TABLES = ("campaign", "parallel", "envelope", "maneuvers", "faults", "false_alarm",
              "detection", "detection_time", "frequency_error", "search")
CAMPAIGN_KEYS = ("name", "description", "seed", "plant", "fdd", "noise_seeds", "noise_quantile",
                 "noise_confidence", "kappa", "threshold", "missed_penalty", "diverged_theta",
                 "smoke_test", "repeats", "spread_tolerance")
#: Independent runs of every optimizer and Monte Carlo search of a criterion (``repeats``):
#: repeat k > 1 of search NAME is stage ``NAME.rK`` with its own seed.
REPEATS = 2
#: Largest relative spread (max - min)/|bound| of the independent searches' values of a
#: criterion that is not a warning (``spread_tolerance``).
SPREAD_TOLERANCE = 0.01
#: "Within 1 %": a search has reached the bound when its best is within this of it.
REACH = 0.01
#: Default and least run horizon of the ϑ_det scenarios after the latest onset, in t_detec
#: (``[detection_time] periods_after``): an identification later than that is not censored
#: into a value below it, and a miss within it is a real miss (ϑ_det ≥ this, a violation).
PERIODS_AFTER = 5.0
PERIODS_AFTER_MIN = 3.0
#: What the outputs of a campaign with ``smoke_test = true`` say (the quick campaigns).
SMOKE_NOTE = ("SMOKE TEST, NOT A CLEARANCE: small budgets, the structure of a campaign checked "
              "end to end; its bounds are not the design's worst cases")
PARALLEL_KEYS = ("backend", "n_jobs", "scheduler", "min_chunk")
SEARCHABLE_KINDS = tuple(k for k in MANEUVER_KINDS if k != "profile")
WIND_CLASSES = ("none",) + INTENSITIES
_NAME_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")  # used with fullmatch (no "$")


# ==================================================================================== parsing


@dataclasses.dataclass(frozen=True)
class SearchConfig:
    """A search stage of a criterion: stage name (the ``[search.NAME]`` table), method, options."""

    name: str
    method: str
    options: dict[str, Any]
    repeat: int = 1


@dataclasses.dataclass(frozen=True)
class CriterionConfig:
    """A criterion of the campaign with its space, searches and validation."""

    criterion: Criterion
    searches: tuple[SearchConfig, ...]
    validation: int
    validation_seed: int
    validation_batch: int
    search_seeds: dict[str, int]
    case: FaultCase | None = None
    noise_check: int = 0

    @property
    def name(self) -> str:
        return self.criterion.name

    @property
    def noise_check_seed(self) -> int:
        """Seed of the fresh noise draws of the worst-case noise check (no search's)."""
        return _seed32(self.validation_seed, self.name, "noise_check")

    def stage_names(self) -> list[str]:
        out = [f"{self.name}/{s.name}" for s in self.searches]
        if self.validation > 0:
            out.append(f"{self.name}/validation")
        out.append(f"{self.name}/worst")
        return out


@dataclasses.dataclass(frozen=True)
class ParallelConfig:
    backend: str = "loky"
    n_jobs: int = -1
    scheduler: str | None = None
    min_chunk: int = 32


@dataclasses.dataclass(frozen=True)
class Campaign:
    """A parsed, validated campaign (see the module docstring)."""

    name: str
    description: str
    seed: int
    source: str
    text: str
    plant: Any
    fdd: Any
    fdd_text: str
    kappa: float
    threshold: str | float
    parallel: ParallelConfig
    criteria: tuple[CriterionConfig, ...]
    smoke_test: bool = False
    repeats: int = REPEATS
    spread_tolerance: float = SPREAD_TOLERANCE

    def stage_names(self) -> list[str]:
        out: list[str] = []
        for c in self.criteria:
            out += c.stage_names()
        return out

    def criterion(self, name: str) -> CriterionConfig:
        for c in self.criteria:
            if c.name == name:
                return c
        raise KeyError(name)


def campaign_from_texts(root: Mapping[str, Any]) -> Campaign:
    """The :class:`~clearance.campaign.Campaign` of a results file, from the campaign, plant
    and FDD texts stored in its root attributes (not from the files on disk now).

    The ``[tuning]`` table of a tuning campaign's text is left out: its clearance part is
    the campaign whose verification clearances the file holds.  ``root`` may be the root
    attributes of a :class:`clearance.io.view.SubTree` of such a verification (their
    ``fdd_toml`` is the verified design's).
    """
    from clearance.config import dict_to_toml, tomllib
    from clearance.simulation.plant import PLANT_PARTS

    text = root.get("campaign_toml")
    fdd_text = root.get("fdd_toml")
    if not isinstance(text, str) or not isinstance(fdd_text, str):
        raise StorageError("the results file holds no campaign or FDD text")
    missing = [p for p in PLANT_PARTS if not isinstance(root.get(f"plant_toml_{p}"), str)]
    if missing:
        raise StorageError(f"the results file holds no plant text for {', '.join(missing)}")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise StorageError(f"the stored campaign text is not valid TOML ({exc})") from None
    data = {k: v for k, v in data.items() if k != "tuning"}
    with tempfile.TemporaryDirectory(prefix="clearance-campaign-") as d:
        base = Path(d)
        (base / "plant.toml").write_text(
            dict_to_toml({"plant": {p: f"{p}.toml" for p in PLANT_PARTS}}), encoding="utf-8")
        for p in PLANT_PARTS:
            (base / f"{p}.toml").write_text(root[f"plant_toml_{p}"], encoding="utf-8")
        (base / "fdd.toml").write_text(fdd_text, encoding="utf-8")
        camp_table = dict(data.get("campaign", {}))
        camp_table["plant"] = str(base / "plant.toml")
        camp_table["fdd"] = str(base / "fdd.toml")
        data = dict(data, campaign=camp_table)
        return parse_campaign(
            data, text=text, source=str(root.get("campaign_source", "")), base_dir=base
        )


def with_fresh_seeds(campaign: Campaign, *words: str) -> Campaign:
    """The campaign with every search and validation seed drawn afresh from (campaign seed,
    criterion, stage, ``words``): an independent clearance (the tuning's verifications use it,
    ``words`` naming the verification), same criteria and noise seeds."""
    crits = []
    for cc in campaign.criteria:
        seeds = {s.name: _seed32(campaign.seed, cc.name, s.name, *words) for s in cc.searches}
        crits.append(dataclasses.replace(
            cc, search_seeds=seeds,
            validation_seed=_seed32(campaign.seed, cc.name, "validation", *words)))
    return dataclasses.replace(campaign, criteria=tuple(crits))


def _seq(seed: int, *words: str) -> np.random.SeedSequence:
    return np.random.SeedSequence([int(seed)] + [zlib.crc32(w.encode()) for w in words])


def _seed32(seed: int, *words: str) -> int:
    return int(_seq(seed, *words).generate_state(1, dtype=np.uint32)[0])


def _table(data: Mapping[str, Any], key: str, source: str, default=None) -> Any:
    t = data.get(key, {} if default is None else default)
    if not isinstance(t, Mapping):
        raise ConfigError("expected a table", source=source, key=key)
    return t


def _bounds(value: Any, key: str, source: str, lo: float | None = None,
            hi: float | None = None) -> tuple[float, float]:
    """A number (fixed) or [lo, hi] (bounds) inside [lo, hi]."""
    if isinstance(value, (list, tuple)):
        if len(value) != 2:
            raise ConfigError(f"expected a number or [lo, hi], got a list of {len(value)}",
                              source=source, key=key)
        a = check_number(value[0], key=key, source=source, lo=lo, hi=hi)
        b = check_number(value[1], key=key, source=source, lo=lo, hi=hi)
        if b < a:
            raise ConfigError(f"bounds [{a:g}, {b:g}] are reversed", source=source, key=key)
        return (a, b)
    v = check_number(value, key=key, source=source, lo=lo, hi=hi)
    return (v, v)


def _int(t: Mapping, key: str, default: int, source: str, prefix: str, lo=None, hi=None) -> int:
    return int(check_number(t.get(key, default), key=f"{prefix}{key}", source=source, lo=lo,
                            hi=hi, integer=True))


def _str_list(v: Any, key: str, source: str, allowed: tuple[str, ...] | list[str]) -> list[str]:
    if not isinstance(v, list) or not all(isinstance(s, str) for s in v):
        raise ConfigError("expected a list of strings", source=source, key=key)
    for s in v:
        if s not in allowed:
            raise ConfigError(f"unknown value {s!r}{did_you_mean(s, list(allowed))}",
                              source=source, key=key)
    if len(set(v)) != len(v):
        raise ConfigError("repeated values", source=source, key=key)
    return list(v)


def load_campaign(path: str | Path) -> Campaign:
    """Read and validate a campaign file (plant and FDD files included).

    Raises
    ------
    ConfigError (UnknownKeyError, MissingKeyError, RangeError)
        Any problem, with the file and the dotted key named, "did you mean" for a typo, and an
        empty search space reported as such.
    """
    path = Path(path)
    text = read_text(path)
    data = loads_toml(text, str(path))
    return parse_campaign(data, text=text, source=str(path), base_dir=path.parent)


def parse_campaign(data: Mapping[str, Any], *, text: str = "", source: str = "<campaign>",
                   base_dir: str | Path = ".") -> Campaign:
    """Validate a campaign given as nested dict; see :func:`load_campaign`."""
    from clearance.fdd.params import load_fdd
    from clearance.simulation.plant import load_plant

    check_keys(data, TOP_TABLES, required=("campaign",), source=source)
    base = Path(base_dir)
    c = _table(data, "campaign", source)
    check_keys(c, CAMPAIGN_KEYS, required=("name", "seed"), source=source, prefix="campaign.")
    name = c["name"]
    if not isinstance(name, str) or not _NAME_RE.fullmatch(name):
        raise ConfigError("expected a name of letters, digits, '.', '_' or '-'", source=source,
                          key="campaign.name")
    smoke = c.get("smoke_test", False)
    if not isinstance(smoke, bool):
        raise ConfigError(f"expected true or false, got {smoke!r}", source=source,
                          key="campaign.smoke_test")
    repeats = _int(c, "repeats", REPEATS, source, "campaign.", 1, 100)
    spread_tol = check_number(c.get("spread_tolerance", SPREAD_TOLERANCE),
                              key="campaign.spread_tolerance", source=source, lo=0.0, hi=1.0)
    desc = c.get("description", "")
    if not isinstance(desc, str):
        raise ConfigError("expected a string", source=source, key="campaign.description")
    seed = _int(c, "seed", 0, source, "campaign.", 0, 2**63 - 1)
    n_noise = _int(c, "noise_seeds", 3, source, "campaign.", 1, 1000)
    quant = check_number(c.get("noise_quantile", 0.5), key="campaign.noise_quantile",
                         source=source, lo=-1e9, hi=1e9)
    conf = check_number(c.get("noise_confidence", 0.9), key="campaign.noise_confidence",
                        source=source, lo=-1e9, hi=1e9)
    if not 0.0 < quant < 1.0:
        raise RangeError(f"expected a quantile in (0, 1), got {quant:g}", source=source,
                         key="campaign.noise_quantile")
    if not 0.0 < conf < 1.0:
        raise RangeError(f"expected a confidence in (0, 1), got {conf:g}", source=source,
                         key="campaign.noise_confidence")
    try:
        order_rank(n_noise, quant, conf)
    except ValueError as exc:
        raise RangeError(str(exc), source=source, key="campaign.noise_seeds") from None
    kappa = check_number(c.get("kappa", 0.5), key="campaign.kappa", source=source, lo=0.0,
                         hi=1.0)
    thr = c.get("threshold", "derived")
    if isinstance(thr, str):
        if thr not in ("derived", "fdd"):
            raise ConfigError(f"expected \"derived\", \"fdd\" or a number, got {thr!r}"
                              f"{did_you_mean(thr, ['derived', 'fdd'])}", source=source,
                              key="campaign.threshold")
    else:
        thr = check_number(thr, key="campaign.threshold", source=source, lo=0.0, hi=1e9)
    missed = check_number(c.get("missed_penalty", MISSED_PENALTY), key="campaign.missed_penalty",
                          source=source, lo=1.0, hi=1e6)
    div_theta = check_number(c.get("diverged_theta", DIVERGED_THETA),
                             key="campaign.diverged_theta", source=source, lo=1.0, hi=1e12)
    paths = {}
    for k in ("plant", "fdd"):
        v = c.get(k)
        if v is not None and not isinstance(v, str):
            raise ConfigError("expected a path", source=source, key=f"campaign.{k}")
        paths[k] = (base / v) if v else None
    plant = load_plant(paths["plant"])
    fdd = load_fdd(paths["fdd"])
    if paths["fdd"] is not None:
        fdd_text = read_text(paths["fdd"])
    else:
        from clearance.config import default_config_path

        fdd_text = read_text(default_config_path("fdd.toml"))

    par = _table(data, "parallel", source)
    check_keys(par, PARALLEL_KEYS, source=source, prefix="parallel.")
    backend = par.get("backend", "loky")
    from clearance.search.parallel import BACKENDS

    if backend not in BACKENDS:
        raise ConfigError(f"unknown backend {backend!r}{did_you_mean(str(backend), BACKENDS)}",
                          source=source, key="parallel.backend")
    sched = par.get("scheduler")
    if sched is not None and not isinstance(sched, str):
        raise ConfigError("expected an address string", source=source, key="parallel.scheduler")
    parallel = ParallelConfig(backend=backend,
                              n_jobs=_int(par, "n_jobs", -1, source, "parallel.", -1, 4096),
                              scheduler=sched or None,
                              min_chunk=_int(par, "min_chunk", 32, source, "parallel.", 1, 10**6))
    if parallel.n_jobs == 0:
        raise ConfigError("n_jobs must be >= 1 or -1 (all cores)", source=source,
                          key="parallel.n_jobs")

    env = plant.envelope
    flight, errors = _parse_envelope(_table(data, "envelope", source), env, source)
    start_s, man_bounds = _parse_maneuvers(_table(data, "maneuvers", source), source)
    faults = _parse_faults(data.get("faults", []), source, fdd)
    searches = _parse_searches(_table(data, "search", source), source)

    crits: list[CriterionConfig] = []
    common = dict(flight=flight, errors=errors, start_s=start_s, maneuver_bounds=man_bounds)
    opts = dict(seed=seed, n_noise=n_noise, quantile=quant, confidence=conf, missed=missed,
                div=div_theta, searches=searches, source=source, env=env, repeats=repeats)
    if "false_alarm" in data:
        t = _table(data, "false_alarm", source)
        check_keys(t, ("duration_s", "maneuvers", "wind", "gust", "searches", "validation",
                       "noise_check"),
                   required=("duration_s", "searches"), source=source, prefix="false_alarm.")
        dur = check_number(t["duration_s"], key="false_alarm.duration_s", source=source,
                           lo=0.5, hi=3600.0)
        gust, allev = _gust(t, "false_alarm", source, dur)
        spec = SpaceSpec(maneuvers=_kinds(t, "false_alarm", source, list(SEARCHABLE_KINDS)),
                         wind_max=_wind(t, "false_alarm", source, "severe"),
                         gust=gust, gust_alleviation=allev, duration_s=dur, **common)
        crits.append(_criterion("J_f", "false_alarm", spec, t, "false_alarm", opts))
    case_names = [f.name for f in faults]
    if "detection" in data:
        t = _table(data, "detection", source)
        check_keys(t, ("maneuvers", "onset_s", "phase_deg", "faults", "searches", "validation",
                       "noise_check"),
                   required=("searches",), source=source, prefix="detection.")
        if not faults:
            raise ConfigError("[detection] needs the fault class: at least one [[faults]]",
                              source=source, key="detection")
        sel = _str_list(t.get("faults", case_names), "detection.faults", source, case_names)
        if not sel:
            raise ConfigError("empty fault class", source=source, key="detection.faults")
        spec = SpaceSpec(maneuvers=_kinds(t, "detection", source, ["level"]), wind_max=0,
                         faults=tuple(f for f in faults if f.name in sel),
                         phase_deg=_bounds(t.get("phase_deg", [0.0, 360.0]),
                                           "detection.phase_deg", source, -360.0, 360.0),
                         onset_s=_onset(t, "detection", source), periods_after=1.0,
                         extra_s=0.5, **common)
        crits.append(_criterion("J_d", "detection", spec, t, "detection", opts))
    if "detection_time" in data:
        t = _table(data, "detection_time", source)
        check_keys(t, ("maneuvers", "wind", "onset_s", "phase_deg", "periods_after", "cases",
                       "searches", "validation"), required=("searches",), source=source,
                   prefix="detection_time.")
        crits += _case_criteria(t, "detection_time", "theta_det", faults, case_names, common,
                                opts, source)
    if "frequency_error" in data:
        crits += _parse_frequency_error(data, faults, case_names, seed, common, opts, source)
    if not crits:
        raise ConfigError("nothing to do: give at least one of [false_alarm], [detection], "
                          "[detection_time], [frequency_error]", source=source)
    has = {cc.criterion.kind for cc in crits}
    if (has & {"detection_time", "frequency_error"} and thr == "derived"
            and not {"false_alarm", "detection"} <= has):
        raise ConfigError("threshold = \"derived\" needs [false_alarm] and [detection] (J_th "
                          "comes from J_f and J_d); or set threshold = \"fdd\" or a number",
                          source=source, key="campaign.threshold")
    return Campaign(name=name, description=desc, seed=seed, source=source, text=text,
                    plant=plant, fdd=fdd, fdd_text=fdd_text, kappa=kappa, threshold=thr,
                    parallel=parallel, criteria=tuple(crits), smoke_test=smoke,
                    repeats=repeats, spread_tolerance=spread_tol)


def _case_criteria(t: Mapping, kind: str, name: str, faults, case_names, common: dict,
                   opts: dict, source: str) -> list[CriterionConfig]:
    """One criterion ``NAME/<case>`` of ``kind`` per selected fault case, over the class of
    the table ``t`` (:func:`_case_class`)."""
    sel, kinds, wind, per, phase, onset = _case_class(t, kind, faults, case_names, source)
    out = []
    for f in faults:
        if f.name not in sel:
            continue
        spec = SpaceSpec(maneuvers=kinds, wind_max=wind, faults=(f,), phase_deg=phase,
                         onset_s=onset, periods_after=per, extra_s=0.5, **common)
        out.append(_criterion(f"{name}/{f.name}", kind, spec, t, kind, opts, case=f))
    return out


def _case_class(t: Mapping, prefix: str, faults, case_names, source: str):
    """The class of a per-fault-case criterion table (``[detection_time]``,
    ``[frequency_error]``): the selected cases, manoeuvre kinds, wind bound, run horizon in
    t_detec after the latest onset (at least ``PERIODS_AFTER_MIN``), phase and onset bounds."""
    if not faults:
        raise ConfigError(f"[{prefix}] needs at least one [[faults]] case", source=source,
                          key=prefix)
    sel = _str_list(t.get("cases", case_names), f"{prefix}.cases", source, case_names)
    kinds = _kinds(t, prefix, source, ["level"])
    wind = _wind(t, prefix, source, "none")
    per = check_number(t.get("periods_after", PERIODS_AFTER), key=f"{prefix}.periods_after",
                       source=source, lo=PERIODS_AFTER_MIN, hi=100.0)
    phase = _bounds(t.get("phase_deg", [0.0, 360.0]), f"{prefix}.phase_deg", source, -360.0,
                    360.0)
    return sel, kinds, wind, per, phase, _onset(t, prefix, source)


def _parse_frequency_error(data: Mapping, faults, case_names, seed: int, common: dict,
                           opts: dict, source: str) -> list[CriterionConfig]:
    """``[frequency_error]``: per fault case, the worst frequency error (0: the OFC is named in
    the bin of its frequency, 1: not) over the same class as ``[detection_time]`` (same keys),
    run with the campaign's J_th."""
    t = _table(data, "frequency_error", source)
    check_keys(t, ("maneuvers", "wind", "onset_s", "phase_deg", "periods_after", "cases",
                   "searches", "validation"), required=("searches",), source=source,
               prefix="frequency_error.")
    return _case_criteria(t, "frequency_error", "frequency_error", faults, case_names, common,
                          opts, source)


def _parse_envelope(t: Mapping, env: Any, source: str):
    check_keys(t, list(FLIGHT_KEYS) + ["errors"], source=source, prefix="envelope.")
    box = {"vcas_kt": (env.vcas_min_kt, env.vcas_max_kt),
           "altitude_ft": (env.altitude_min_ft, env.altitude_max_ft),
           "mass_kg": (env.mass_min_kg, env.mass_max_kg),
           "xcg_frac_mac": (env.xcg_min_frac_mac, env.xcg_max_frac_mac)}
    flight = {}
    for k in FLIGHT_KEYS:
        lo, hi = box[k]
        flight[k] = _bounds(t.get(k, [lo, hi]), f"envelope.{k}", source, lo, hi)
    emax = {"vcas_kt": env.vcas_error_max_kt, "altitude_ft": env.altitude_error_max_ft,
            "mass_kg": env.mass_error_max_kg, "xcg_frac_mac": env.xcg_error_max_frac_mac}
    e = t.get("errors", True)
    errors = {}
    if isinstance(e, bool):
        for k in FLIGHT_KEYS:
            errors[k] = (-emax[k], emax[k]) if e else (0.0, 0.0)
    elif isinstance(e, Mapping):
        check_keys(e, FLIGHT_KEYS, source=source, prefix="envelope.errors.")
        for k in FLIGHT_KEYS:
            errors[k] = _bounds(e.get(k, 0.0), f"envelope.errors.{k}", source, -emax[k], emax[k])
    else:
        raise ConfigError("expected true, false or a table of error bounds", source=source,
                          key="envelope.errors")
    # the Mach limit cuts the box; the lowest speed at the lowest altitude has the lowest Mach
    from clearance.models.aircraft import envelope_margin

    m = envelope_margin(env, flight["vcas_kt"][0], flight["altitude_ft"][0],
                        flight["mass_kg"][0], flight["xcg_frac_mac"][0])
    if float(np.max(m)) > 0.0:
        raise ConfigError("the [envelope] box lies entirely above the Mach limit of the plant's "
                          "envelope", source=source, key="envelope")
    return flight, errors


def _parse_maneuvers(t: Mapping, source: str):
    check_keys(t, ["start_s"] + list(SEARCHABLE_KINDS), source=source, prefix="maneuvers.")
    start = _bounds(t.get("start_s", 1.0), "maneuvers.start_s", source, 0.0, 600.0)
    bounds: dict[str, dict[str, tuple[float, float]]] = {}
    for kind in SEARCHABLE_KINDS:
        kt = t.get(kind, {})
        if not isinstance(kt, Mapping):
            raise ConfigError("expected a table", source=source, key=f"maneuvers.{kind}")
        keys = [k for k in MANEUVER_KEYS[kind] if k.slot != 0]
        check_keys(kt, [k.name for k in keys], source=source, prefix=f"maneuvers.{kind}.")
        bounds[kind] = {k.name: _bounds(kt.get(k.name, [k.lo, k.hi]),
                                        f"maneuvers.{kind}.{k.name}", source, k.lo, k.hi)
                        for k in keys}
    return start, bounds


def _parse_faults(v: Any, source: str, fdd: Any = None) -> tuple[FaultCase, ...]:
    """``[[faults]]``: kind, frequency_hz (a value or a range), amplitude_mm, and for a band
    case ``a_req = { frequency_hz = [...], amplitude_mm = [...] }`` (the requirement curve
    A_req(f), piecewise linear in mm, positive, covering the frequency range).  Every case's
    frequencies must lie inside the covered band of the campaign's DFT grid (eq. 19)."""
    if not isinstance(v, list):
        raise ConfigError("expected an array of tables [[faults]]", source=source, key="faults")
    out = []
    for i, f in enumerate(v):
        key = f"faults[{i}]"
        if not isinstance(f, Mapping):
            raise ConfigError("expected a table", source=source, key=key)
        check_keys(f, ("kind", "frequency_hz", "amplitude_mm", "a_req"),
                   required=("kind", "frequency_hz", "amplitude_mm"), source=source,
                   prefix=f"{key}.")
        kind = f["kind"]
        if kind not in ("liquid", "solid"):
            raise ConfigError(f"unknown fault kind {kind!r}"
                              f"{did_you_mean(str(kind), ['liquid', 'solid'])}",
                              source=source, key=f"{key}.kind")
        fr = _bounds(f["frequency_hz"], f"{key}.frequency_hz", source,
                     *FAULT_BOUNDS["frequency_hz"])
        am = _bounds(f["amplitude_mm"], f"{key}.amplitude_mm", source,
                     *FAULT_BOUNDS["amplitude_mm"])
        req_hz, req_mm = (_a_req(f["a_req"], fr, am, f"{key}.a_req", source) if "a_req" in f
                          else ((), ()))
        if fdd is not None:
            from clearance.fdd.dft import dft_grid_from_params

            g = dft_grid_from_params(fdd)
            lo_ok, hi_ok = g.covered_min_hz * (1 - 1e-9), float(g.upper_hz[0]) * (1 + 1e-9)
            if not (lo_ok <= fr[0] and fr[1] <= hi_ok):
                raise ConfigError(
                    f"frequency range [{fr[0]:g}, {fr[1]:g}] Hz outside the DFT grid's coverage "
                    f"[{g.covered_min_hz:g}, {g.upper_hz[0]:g}] Hz (eq. 19: f_min_hz, f_max_hz of "
                    f"the FDD file): expected frequencies the bank can name",
                    source=source, key=f"{key}.frequency_hz")
        out.append(FaultCase(kind, fr, am, req_hz, req_mm))
    names = [c.name for c in out]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ConfigError(f"repeated fault cases {dup}", source=source, key="faults")
    return tuple(out)


def _a_req(t: Any, fr: tuple[float, float], am: tuple[float, float], key: str,
           source: str) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """The requirement curve A_req(f) of a band case: breakpoints, validated."""
    if not isinstance(t, Mapping):
        raise ConfigError("expected a table { frequency_hz = [...], amplitude_mm = [...] }",
                          source=source, key=key)
    check_keys(t, ("frequency_hz", "amplitude_mm"), required=("frequency_hz", "amplitude_mm"),
               source=source, prefix=f"{key}.")
    vals = {}
    for k in ("frequency_hz", "amplitude_mm"):
        v = t[k]
        if (not isinstance(v, list) or len(v) < 1
                or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)):
            raise ConfigError("expected an array of numbers", source=source, key=f"{key}.{k}")
        vals[k] = tuple(float(x) for x in v)
    hz, mm = vals["frequency_hz"], vals["amplitude_mm"]
    if len(hz) != len(mm):
        raise ConfigError(f"{len(hz)} frequencies but {len(mm)} amplitudes: expected one "
                          "amplitude per breakpoint", source=source, key=f"{key}.amplitude_mm")
    if not all(np.isfinite(x) and x > 0.0 for x in mm):
        raise ConfigError(f"A_req(f) = {list(mm)} mm: expected positive finite amplitudes",
                          source=source, key=f"{key}.amplitude_mm")
    if not all(np.isfinite(x) and x > 0.0 for x in hz) or any(b <= a for a, b in
                                                              zip(hz, hz[1:])):
        raise ConfigError(f"breakpoints {list(hz)} Hz: expected positive, strictly increasing "
                          "frequencies", source=source, key=f"{key}.frequency_hz")
    if not (hz[0] <= fr[0] and hz[-1] >= fr[1]):
        raise ConfigError(f"A_req(f) defined on [{hz[0]:g}, {hz[-1]:g}] Hz does not cover the "
                          f"case's range [{fr[0]:g}, {fr[1]:g}] Hz: expected breakpoints "
                          "from its lower to its upper frequency", source=source,
                          key=f"{key}.frequency_hz")
    inside = [m for f, m in zip(hz, mm) if fr[0] <= f <= fr[1]]
    top = max(inside + [float(np.interp(fr[0], hz, mm)), float(np.interp(fr[1], hz, mm))])
    if am[1] < top:
        raise ConfigError(f"amplitude_mm upper bound {am[1]:g} mm below max A_req = {top:g} mm "
                          "over the range: expected an upper bound >= A_req(f)",
                          source=source, key=f"{key[:-len('.a_req')]}.amplitude_mm")
    return hz, mm


def _parse_searches(t: Mapping, source: str) -> dict[str, tuple[str, dict]]:
    out = {}
    for name, s in t.items():
        key = f"search.{name}"
        if not isinstance(s, Mapping):
            raise ConfigError("expected a table", source=source, key=key)
        if not _NAME_RE.fullmatch(name) or name in ("validation", "worst"):
            raise ConfigError("a search name of letters, digits, '.', '_' or '-' (not "
                              "'validation' or 'worst')", source=source, key=key)
        method = s.get("method")
        if method not in METHODS:
            raise ConfigError(f"unknown method {method!r}{did_you_mean(str(method), METHODS)}",
                              source=source, key=f"{key}.method")
        spec = METHOD_OPTIONS[method]
        check_keys(s, ["method"] + list(spec), source=source, prefix=f"{key}.")
        opts = {}
        for k, o in spec.items():
            if k not in s:
                continue
            v = s[k]
            kk = f"{key}.{k}"
            if o.kind is bool:
                if not isinstance(v, bool):
                    raise ConfigError(f"expected true or false, got {v!r}", source=source, key=kk)
            elif o.kind is str:
                if v not in o.choices:
                    raise ConfigError(f"invalid value {v!r}{did_you_mean(str(v), o.choices)}",
                                      source=source, key=kk)
            elif o.kind is list:
                if not isinstance(v, list) or not all(isinstance(x, str) for x in v):
                    raise ConfigError("expected a list of variable names", source=source, key=kk)
            else:
                v = check_number(v, key=kk, source=source, lo=o.lo, hi=o.hi,
                                 integer=o.kind is int)
            opts[k] = v
        if method == "differential_evolution":
            lo = opts.get("mutation_min", spec["mutation_min"].default)
            hi = opts.get("mutation_max", spec["mutation_max"].default)
            if hi < lo:
                raise ConfigError("mutation_max < mutation_min", source=source,
                                  key=f"{key}.mutation_max")
        out[name] = (method, opts)
    return out


def _kinds(t: Mapping, prefix: str, source: str, default: list[str]) -> tuple[str, ...]:
    k = _str_list(t.get("maneuvers", default), f"{prefix}.maneuvers", source, SEARCHABLE_KINDS)
    if not k:
        raise ConfigError("empty manoeuvre class", source=source, key=f"{prefix}.maneuvers")
    return tuple(k)


def _wind(t: Mapping, prefix: str, source: str, default: str) -> int:
    w = t.get("wind", default)
    if w not in WIND_CLASSES:
        raise ConfigError(f"unknown wind class {w!r}{did_you_mean(str(w), WIND_CLASSES)}",
                          source=source, key=f"{prefix}.wind")
    return WIND_CLASSES.index(w)


#: Keys of a criterion's discrete-gust class ``gust = {...}`` (CS-25.341 1-cosine gusts).
GUST_CLASS_KEYS = ("length_m", "onset_s", "vertical", "longitudinal", "alleviation")


def _gust(t: Mapping, prefix: str, source: str, duration_s: float
          ) -> tuple[dict[str, tuple[float, float]] | None, float]:
    """The criterion's discrete-gust class: bounds of H, onset and the signed fractions of
    U_ds (CS-25.341), and the alleviation factor F_g; (None, 1) without a gust class."""
    g = t.get("gust")
    if g is None:
        return None, 1.0
    key = f"{prefix}.gust"
    if not isinstance(g, Mapping):
        raise ConfigError("expected a table { length_m = [lo, hi], onset_s = [lo, hi], ... }",
                          source=source, key=key)
    check_keys(g, GUST_CLASS_KEYS, required=("onset_s",), source=source, prefix=f"{key}.")
    out = {
        "length_m": _bounds(g.get("length_m", [9.0, 107.0]), f"{key}.length_m", source, 9.0,
                            107.0),
        "onset_s": _bounds(g["onset_s"], f"{key}.onset_s", source, 0.0, 3600.0),
        "vertical": _bounds(g.get("vertical", [-1.0, 1.0]), f"{key}.vertical", source, -1.0,
                            1.0),
        "longitudinal": _bounds(g.get("longitudinal", [0.0, 0.0]), f"{key}.longitudinal",
                                source, -1.0, 1.0),
    }
    if out["onset_s"][1] >= duration_s:
        raise RangeError(f"gust onsets up to {out['onset_s'][1]:g} s must lie before the end of "
                         f"the run ({duration_s:g} s)", source=source, key=f"{key}.onset_s")
    allev = check_number(g.get("alleviation", 1.0), key=f"{key}.alleviation", source=source,
                         lo=0.0, hi=1.0)
    if not allev > 0.0:
        raise RangeError("expected F_g in (0, 1]", source=source, key=f"{key}.alleviation")
    return out, float(allev)


def _onset(t: Mapping, prefix: str, source: str) -> tuple[float, float]:
    return _bounds(t.get("onset_s", [2.0, 3.0]), f"{prefix}.onset_s", source, 0.0, 3000.0)


def _criterion(name: str, kind: str, spec: SpaceSpec, t: Mapping, prefix: str, o: dict,
               case: FaultCase | None = None) -> CriterionConfig:
    source = o["source"]
    try:
        space = SearchSpace(spec, o["env"])
    except ValueError as exc:
        raise ConfigError(str(exc), source=source, key=prefix) from None
    if space.n_var == 0:
        raise ConfigError(f"{name}: empty search space (every parameter is fixed); give "
                          "bounds [lo, hi] to at least one parameter", source=source, key=prefix)
    crit = Criterion(name=name, kind=kind, space=space,
                     noise_seeds=noise_seed_set(_seq(o["seed"], name, "noise"), o["n_noise"]),
                     missed_penalty=o["missed"], diverged_theta=o["div"],
                     quantile=o["quantile"], confidence=o["confidence"])
    names = _str_list(t["searches"], f"{prefix}.searches", source, list(o["searches"]))
    searches = []
    for s in names:
        method, opts = o["searches"][s]
        if method == "grid":
            bad = [v for v in opts.get("variables", []) if v not in space.names]
            if bad:
                raise ConfigError(f"grid variables {bad} are not variables of {name} "
                                  f"({', '.join(space.names)})", source=source,
                                  key=f"search.{s}.variables")
            lv = opts.get("levels", METHOD_OPTIONS["grid"]["levels"].default)
            mx = opts.get("max_points", METHOD_OPTIONS["grid"]["max_points"].default)
            n = grid_size(space, lv, opts.get("variables", []))
            if n > mx:
                raise ConfigError(f"grid of {n} points for {name} exceeds max_points = {mx}; "
                                  "reduce levels or list the gridded variables", source=source,
                                  key=f"search.{s}")
        searches.append(SearchConfig(s, method, dict(opts)))
        if method in REPEATED_METHODS:
            for k in range(2, int(o["repeats"]) + 1):
                rname = f"{s}.r{k}"
                if rname in o["searches"]:
                    raise ConfigError(f"search name {rname!r} is taken by repeat {k} of "
                                      f"search {s!r} (campaign.repeats); rename it",
                                      source=source, key=f"search.{rname}")
                searches.append(SearchConfig(rname, method, dict(opts), repeat=k))
    if not searches:
        raise ConfigError("at least one search", source=source, key=f"{prefix}.searches")
    v = t.get("validation", 0)
    vseed = _seed32(o["seed"], name, "validation")
    vbatch = 256
    if isinstance(v, Mapping):
        check_keys(v, ("samples", "seed", "batch"), required=("samples",), source=source,
                   prefix=f"{prefix}.validation.")
        vseed = _int(v, "seed", vseed, source, f"{prefix}.validation.", 0, 2**32 - 1)
        vbatch = _int(v, "batch", vbatch, source, f"{prefix}.validation.", 1, 10**7)
        v = v["samples"]
    nval = int(check_number(v, key=f"{prefix}.validation", source=source, lo=0, hi=10**9,
                            integer=True))
    # repeat 1 keeps the seed of the search's name; repeat k its own, independent one
    seeds = {s.name: (_seed32(o["seed"], name, s.name) if s.repeat == 1 else
                      _seed32(o["seed"], name, s.name.rsplit(".r", 1)[0], f"repeat-{s.repeat}"))
             for s in searches}
    nchk = int(check_number(t.get("noise_check", 0), key=f"{prefix}.noise_check",
                            source=source, lo=0, hi=10**7, integer=True))
    return CriterionConfig(crit, tuple(searches), nval, vseed, vbatch, seeds, case, nchk)


# ==================================================================================== running


class _NullBar:
    def update(self, n: int) -> None:
        pass

    def close(self, note: str = "") -> None:
        pass


def _texts(campaign: Campaign) -> dict[str, str]:
    out = {"campaign_toml": campaign.text, "fdd_toml": campaign.fdd_text}
    for part, text in campaign.plant.texts:
        out[f"plant_toml_{part}"] = text
    return out


def _root_attrs(campaign: Campaign) -> dict[str, Any]:
    import numba

    a: dict[str, Any] = {
        "campaign_name": campaign.name, "campaign_source": campaign.source,
        "campaign_seed": int(campaign.seed), "host": socket.gethostname(),
        "python_version": sys.version.split()[0], "numpy_version": np.__version__,
        "numba_version": numba.__version__, "platform": platform.platform(),
        "stages": campaign.stage_names(), "criteria": [c.name for c in campaign.criteria],
        "started_utc": _now(), "resumes": 0, "smoke_test": bool(campaign.smoke_test),
        "seeds_json": json.dumps({cc.name: {
            "noise": list(cc.criterion.noise_seeds),
            "noise_quantile": cc.criterion.quantile,
            "noise_confidence": cc.criterion.confidence, "noise_rank": cc.criterion.rank,
            "searches": cc.search_seeds, "validation": cc.validation_seed}
            for cc in campaign.criteria}),
    }
    a.update(_texts(campaign))
    a["config_sha256_json"] = config_hashes(_texts(campaign))
    return a


def config_hashes(texts: Mapping[str, str]) -> str:
    """SHA-256 of each embedded configuration text (UTF-8), as JSON ``{attribute: hex}``;
    stored with the texts and checked by ``clearance verify``."""
    import hashlib

    return json.dumps({k: hashlib.sha256(v.encode("utf-8")).hexdigest()
                       for k, v in sorted(texts.items())}, sort_keys=True)


def _now() -> str:
    import datetime as dt

    return dt.datetime.now(dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


def _open_for_run(path: Path, campaign: Campaign, resume: bool, overwrite: bool, say):
    from clearance.io.lock import raise_if_held
    from clearance.io.storage import create_results, open_results

    if resume and overwrite:
        raise ConfigError("--resume and --overwrite exclude each other")
    raise_if_held(path)  # a live writer's file is not even read (the writers lock it again)
    if path.exists() and not overwrite:
        if not resume:
            try:
                with open_read(path) as rf:
                    st = rf.status
            except StorageError as exc:
                raise StorageError(f"{exc}; it is left as it is (pass --overwrite to replace "
                                   "it)") from None
            if st == "complete":
                raise StorageError(f"{path}: holds a finished run; pass --overwrite to replace "
                                   "it, or -o another file")
            raise StorageError(f"{path}: holds an unfinished run; pass --resume to continue "
                               "it or --overwrite to start again")
        # check it read-only first: a file that is not ours is never opened for writing
        with open_read(path) as rf:
            a = rf.read_attrs("/")
            st = rf.status
        for k, text in _texts(campaign).items():
            if a.get(k) != text:
                what = k.replace("_toml", "").replace("_", " ")
                raise StorageError(f"{path}: was written by another campaign or configuration "
                                   f"({what} differs); cannot resume it (use --overwrite or "
                                   "-o another file)")
        if st == "complete":
            say(f"{path}: the run is complete already; nothing to resume")
            return None
        rf = open_results(path, "a", kind=RESULTS_KIND, allow_incomplete=True)
        rf.write_attrs("/", {"resumes": int(a.get("resumes", 0)) + 1,
                             "last_resumed_utc": _now()})
        rf.flush()
        say(f"resuming {path}")
        return rf
    if resume and not path.exists():
        say(f"{path}: no file to resume, starting a new run")
    return create_results(path, RESULTS_KIND, overwrite=overwrite, incremental=True,
                          attrs=_root_attrs(campaign))


#: Environment variable naming the Dask scheduler (like ``--scheduler``).
SCHEDULER_ENV = "CLEARANCE_SCHEDULER"


def resolve_parallel(campaign: Campaign, scheduler: str | None = None, *,
                     allow_scheduler_from_file: bool = False) -> tuple[str, str | None]:
    """The backend and Dask scheduler address of a run, checked before any file is touched.

    The address comes from ``scheduler`` (the command line's ``--scheduler``) or the
    environment variable :data:`SCHEDULER_ENV`, never silently from the campaign file: a Dask
    client connects to that host and unpickles what it sends back, so a campaign file received
    from someone else must not choose it.  ``[parallel] scheduler`` is honoured only with
    ``allow_scheduler_from_file`` (``--allow-scheduler-from-file``).

    Returns
    -------
    (backend, scheduler)
        ``("dask", address)`` when an address is given, else the file's backend and None.

    Raises
    ------
    ConfigError
        ``[parallel] scheduler`` set without the permission, or the dask backend without an
        address.
    """
    par = campaign.parallel
    sched = scheduler or os.environ.get(SCHEDULER_ENV) or None
    if sched:
        return "dask", sched
    if par.scheduler:
        if not allow_scheduler_from_file:
            raise ConfigError(f"a campaign file may not choose the Dask scheduler "
                              f"({par.scheduler!r}: the client would connect to it and unpickle "
                              f"its replies); expected --scheduler ADDRESS or ${SCHEDULER_ENV}, "
                              "or --allow-scheduler-from-file if you trust this file",
                              source=campaign.source, key="parallel.scheduler")
        return "dask", par.scheduler
    if par.backend == "dask":
        raise ConfigError("backend = \"dask\" needs a scheduler address: expected --scheduler "
                          f"ADDRESS or ${SCHEDULER_ENV}", source=campaign.source,
                          key="parallel.backend")
    return par.backend, None


def run_campaign(campaign: Campaign, output: str | Path | None = None, *, resume: bool = False,
                 overwrite: bool = False, scheduler: str | None = None, quiet: bool = False,
                 stream: Any = None, allow_scheduler_from_file: bool = False) -> dict[str, Any]:
    """Run (or resume) a campaign into ``output`` (default ``results/<name>.h5``).

    Parameters
    ----------
    campaign
        From :func:`load_campaign`.
    output
        Results file.  An existing file is refused unless ``resume`` (continue an unfinished
        run of the same campaign) or ``overwrite`` (start again).
    scheduler
        Dask scheduler address: overrides ``[parallel]`` with the Dask backend (see
        :func:`resolve_parallel`; ``$CLEARANCE_SCHEDULER`` too).
    allow_scheduler_from_file
        Honour ``[parallel] scheduler`` of the campaign file (off by default).
    quiet
        No progress bars (messages still go to ``stream``).
    stream
        Where progress and messages go (default stderr).

    Returns
    -------
    dict
        :func:`inspect_results` of the finished file.
    """
    from clearance.search.parallel import BatchRunner
    from clearance.search.progress import ProgressBar

    stream = stream if stream is not None else sys.stderr
    path = Path(output) if output is not None else Path("results") / f"{campaign.name}.h5"

    def say(msg: str) -> None:
        print(msg, file=stream, flush=True)

    def bar(label: str, total: int):
        if quiet:
            return _NullBar()
        return ProgressBar(label, total, stream=stream)

    # everything that can be refused is checked before the output file is touched
    par = campaign.parallel
    backend, sched = resolve_parallel(campaign, scheduler,
                                      allow_scheduler_from_file=allow_scheduler_from_file)
    rf = _open_for_run(path, campaign, resume, overwrite, say)
    if rf is None:
        return inspect_results(path)
    t0 = time.perf_counter()
    cpu0 = process_tree_cpu_s()
    cost = campaign_cost(campaign)
    say(f"campaign {campaign.name}: {len(campaign.stage_names())} stages, at most "
        f"{sum(cost.values()) / 1e6:.4g} M scenario-steps of 10 ms ({campaign.source})")
    try:
        _warm_up(campaign, say)
        with BatchRunner(campaign.plant, backend=backend, n_jobs=par.n_jobs, scheduler=sched,
                         min_chunk=par.min_chunk) as runner:
            rf.write_attrs("/", {"parallel_backend": backend,
                                 "parallel_workers": int(runner.n_workers)})
            warnings: list[str] = []
            threshold = None
            for cc in campaign.criteria:
                timed = cc.criterion.kind in ("detection_time", "frequency_error")
                if timed and threshold is None:
                    threshold = _threshold(rf, campaign, say)
                fdd = campaign.fdd
                if timed:
                    fdd = fdd._replace(threshold=float(threshold["threshold"]))
                warnings += _run_criterion(rf, campaign, cc, fdd, runner, bar, say)
            if threshold is None:
                threshold = _threshold(rf, campaign, say, final=True)
            _write_results(rf, campaign, threshold, warnings)
            elapsed = float(time.perf_counter() - t0)
            cpu = process_tree_cpu_s()
            util = ((cpu - cpu0) / (elapsed * (os.cpu_count() or 1))
                    if cpu is not None and cpu0 is not None and elapsed > 0 else None)
            rf.write_attrs("/", {"finished_utc": _now(), "elapsed_s": elapsed,
                                 "cpu_s": float(cpu - cpu0) if util is not None else np.nan,
                                 "cores": int(os.cpu_count() or 1),
                                 "core_utilisation": float(util) if util is not None
                                 else np.nan})
            rf.mark_complete()
    finally:
        rf.close()
    return inspect_results(path)


def process_tree_cpu_s() -> float | None:
    """CPU seconds (user + system) of this process, its reaped children and its live
    descendants (the worker processes), from ``/proc``; None where there is no ``/proc``.

    A campaign's core utilisation is the difference over the run divided by wall time times
    the number of cores (``core_utilisation`` in ``inspect``).
    """
    import resource

    proc = Path("/proc")
    if not (proc / "self" / "stat").exists():
        return None
    tick = os.sysconf("SC_CLK_TCK")
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    total = own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime
    seen: set[int] = set()
    todo = [os.getpid()]
    while todo:
        pid = todo.pop()
        try:
            kids_of = []
            for task in (proc / str(pid) / "task").iterdir():
                txt = (task / "children").read_text().split()
                kids_of += [int(c) for c in txt]
        except OSError:
            continue
        for c in kids_of:
            if c in seen:
                continue
            seen.add(c)
            todo.append(c)
            try:
                fields = (proc / str(c) / "stat").read_text().rsplit(")", 1)[1].split()
                total += (int(fields[11]) + int(fields[12])) / tick  # utime, stime
            except (OSError, IndexError, ValueError):
                continue
    return float(total)


def campaign_cost(campaign: Campaign) -> dict[str, int]:
    """Upper bound of the simulated scenario-steps of each stage (candidates x noise seeds x
    the longest run of the criterion), for the budget message and the docs."""
    out = {}
    for cc in campaign.criteria:
        c = cc.criterion
        per = len(c.noise_seeds) * int(round(c.space.max_duration_s() / campaign.fdd.ts_s))
        for s in cc.searches:
            out[f"{c.name}/{s.name}"] = expected_evaluations(s.method, s.options, c.space) * per
        if cc.validation:
            out[f"{c.name}/validation"] = cc.validation * per
    return out


def _warm_up(campaign: Campaign, say) -> None:
    """Load (or compile, after an update of the package: about 15 s) the simulation kernel in
    this process, so that the worker processes find it in the disk cache."""
    from clearance.simulation.engine import simulate

    t = time.perf_counter()
    sp = campaign.criteria[0].criterion.space
    x = sp.xl.copy()  # the lowest speed at the lowest altitude: inside Π (checked on loading)
    b = dataclasses.replace(sp.decode(x[None, :]), duration_s=np.array([0.1]))
    simulate(b, campaign.plant, campaign.fdd)
    dt = time.perf_counter() - t
    if dt > 2.0:
        say(f"compiled the simulation kernel in {dt:.1f} s (cached for the next runs)")


def _criterion_group_attrs(cc: CriterionConfig) -> dict[str, Any]:
    c = cc.criterion
    sp = c.space
    fixed = {k: v for k, v in sp.fixed.items()}
    return {
        "kind": c.kind, "label": c.label, "sense": int(c.sense),
        "variables": sp.names, "lower": sp.xl, "upper": sp.xu,
        "integer": sp.integrality.astype(np.int64),
        "fixed_json": json.dumps(fixed, sort_keys=True, default=str),
        "space_json": json.dumps(dataclasses.asdict(sp.spec), default=str),
        "noise_seeds": np.asarray(c.noise_seeds, np.int64),
        "noise_quantile": float(c.quantile) if c.quantile is not None else float("nan"),
        "noise_confidence": float(c.confidence) if c.confidence is not None else float("nan"),
        "noise_rank": int(c.rank),
        "missed_penalty": float(c.missed_penalty), "diverged_theta": float(c.diverged_theta),
        "validation_seed": int(cc.validation_seed), "validation_samples": int(cc.validation),
        "max_duration_s": float(sp.max_duration_s()),
        "horizon_t_detec": float(sp.spec.periods_after) if c.kind == "detection_time" else 0.0,
    }


def _run_criterion(rf: Any, campaign: Campaign, cc: CriterionConfig, fdd: Any, runner: Any,
                   bar, say) -> list[str]:
    """Run the stages of one criterion (skipping complete ones) and its worst case."""
    from clearance.search.stage import RecordedProblem, recheck_on_resume, stage_rows
    from clearance.search.validation import compare_searches, exceedance_report, run_validation

    c = cc.criterion
    cg = layout.criterion_group(c.name)
    if not rf.has(cg):
        rf.write_attrs(cg, _criterion_group_attrs(cc))
    rf.write_attrs(cg, {"threshold_used": float(fdd.threshold)})
    evaluator = CriterionEvaluator(c, campaign.plant, fdd, runner)
    done: list[tuple[str, str, float | None]] = []
    ran = False  # a stage (re)computed now: the worst case is taken again
    for s in cc.searches:
        g = f"{cg}/{s.name}"
        a = recheck_on_resume(rf, g, c.space, say)
        if a.get("status") != "complete":
            ran = True
            total = expected_evaluations(s.method, s.options, c.space)
            pb = bar(f"{c.name}/{s.name}", total)
            prob = RecordedProblem(c, evaluator, rf, g, progress=pb, attrs={
                "method": s.method, "options_json": json.dumps(s.options, sort_keys=True),
                "seed": int(cc.search_seeds[s.name])})
            out = run_search(s.method, prob, s.options, cc.search_seeds[s.name])
            a = prob.finish(out)
            pb.close(_best_note(a))
        done.append((s.name, s.method, a.get("best_value") if a.get("best_index", -1) >= 0
                     else None))
    bounds = [v for _, _, v in done if v is not None]
    if not bounds:
        raise ConfigError(f"{c.name}: no search found a feasible point inside the envelope")
    search_bound = max(bounds) if c.sense > 0 else min(bounds)
    report = None
    if cc.validation > 0:
        g = f"{cg}/validation"
        a = recheck_on_resume(rf, g, c.space, say)
        if a.get("status") != "complete":
            ran = True
            pb = bar(f"{c.name}/validation", cc.validation)
            prob = RecordedProblem(c, evaluator, rf, g, progress=pb, attrs={
                "method": "validation", "seed": int(cc.validation_seed),
                "samples": int(cc.validation)})
            out = run_validation(prob, cc.validation, cc.validation_seed, cc.validation_batch)
            a = prob.finish(out)
            pb.close(_best_note(a))
        rows = stage_rows(rf, g)
        vals = rows["value"][rows["feasible"] == 1]
        report = exceedance_report(vals, search_bound, c.sense)
        done.append(("validation", "validation", report["worst"]))
    warnings = compare_searches(c.name, c.sense, done)
    for s in [x.name for x in cc.searches] + (["validation"] if cc.validation > 0 else []):
        sa = stage_attrs(rf, f"{cg}/{s}")
        if sa.get("n_diverged", 0):
            warnings.append(f"{c.name}: {sa['n_diverged']} simulations DIVERGED in stage {s} "
                            "(each counted as the worst value)")
        if sa.get("n_missed", 0):
            warnings.append(
                f"{c.name}: {sa['n_missed']} of the {sa.get('n_simulated')} candidates "
                f"simulated in stage {s} ({sa.get('n_missed_runs', 0)} runs) NOT IDENTIFIED "
                "within the run, at "
                f"least {c.space.spec.periods_after:g} t_detec after the onset: real misses "
                f"(ϑ_det ≥ {c.space.spec.periods_after:g}), each counted as ϑ = "
                f"{c.missed_penalty:g}")
        if sa.get("n_untrimmable", 0):
            warnings.append(f"{c.name}: {sa['n_untrimmable']} points of stage {s} inside the "
                            "envelope box could not be trimmed (not simulated)")
    if report is not None and report["exceedances"] > 0:
        warnings.append(f"{c.name}: validation: {report['text']}")
    # the criterion's worst case over all its stages (the validation included)
    best_stage, best_val = None, None
    for name, _m, v in done:
        if v is not None and (best_val is None or c.worse(v, best_val)):
            best_stage, best_val = name, v
    rs = re_search_stats(rf, cc, float(best_val), campaign.spread_tolerance)
    if rs["warning"]:
        warnings.append(rs["warning"])
    attrs: dict[str, Any] = {"value": float(best_val), "worst_stage": best_stage,
                             "search_bound": float(search_bound), "warnings": warnings or [""],
                             "re_search_json": json.dumps(rs)}
    if report is not None:
        attrs.update({"validation_n": report["n"], "validation_exceedances": report["exceedances"],
                      "validation_worst": float(report["worst"]),
                      "validation_p95_upper": float(report["p95_upper"] or np.nan),
                      "validation_text": report["text"]})
    rf.write_attrs(cg, attrs)
    rf.flush()
    for w in warnings:
        say(f"WARNING: {w}")
    if ran and rf.has(f"{cg}/worst"):
        rf.write_attrs(f"{cg}/worst", {"status": "partial"})
    _worst_case(rf, campaign, cc, fdd, best_stage, say)
    if cc.noise_check > 0:
        warnings += _noise_check(rf, cc, fdd, runner, best_stage, say)
    return warnings


def _noise_check(rf: Any, cc: CriterionConfig, fdd: Any, runner: Any, stage: str,
                 say) -> list[str]:
    """The worst case again with fresh noise draws (:func:`clearance.search.noise.noise_check`)."""
    from clearance.search.noise import noise_check

    c = cc.criterion
    g = layout.stage_group(c.name, layout.NOISE_CHECK)
    a = stage_attrs(rf, g)
    if a.get("status") != "complete":
        sa = rf.read_attrs(layout.stage_group(c.name, stage))
        bound = float(rf.read_attrs(layout.criterion_group(c.name))["value"])
        res = noise_check(c, np.asarray(sa["best_x"], float), bound, cc.noise_check,
                          cc.noise_check_seed, runner, fdd)
        rf.write_attrs(g, {"json": json.dumps(res), "status": "complete"})
        rf.flush()
        a = stage_attrs(rf, g)
    res = json.loads(a["json"])
    b = res["beyond_bound"]
    say(f"{c.name}: noise check at the worst case, {res['draws']} fresh noise draws: "
        f"{b['count']} beyond the bound ({100 * b['fraction']:.2f} %, 95 % CI "
        f"{100 * b['ci95'][0]:.2f}-{100 * b['ci95'][1]:.2f} %; the stated quantile allows "
        f"{100 * (res['expected_at_most'] or 0):.0f} %)")
    if not res["consistent"]:
        return [f"{c.name}: noise check: {100 * b['fraction']:.2f} % of fresh noise draws at the "
                f"worst case exceed the bound, more than the stated quantile allows "
                f"({100 * res['expected_at_most']:.0f} %)"]
    return []


def reach_count(rows: np.ndarray, bound: float, sense: int, n_seeds: int,
                reach: float = REACH) -> int | None:
    """Simulations (candidates x noise seeds) a stage needed before its best came within
    ``reach`` (relative) of ``bound``; None when it never did."""
    if len(rows) == 0:
        return None
    ok = rows["feasible"] == 1
    v = np.where(ok, rows["value"], -np.inf if sense > 0 else np.inf)
    tol = reach * max(abs(float(bound)), 1e-12)
    hit = (v >= bound - tol) if sense > 0 else (v <= bound + tol)
    idx = np.flatnonzero(hit)
    if idx.size == 0:
        return None
    return int(np.cumsum(rows["simulated"])[idx[0]]) * int(n_seeds)


def re_search_stats(rf: Any, cc: CriterionConfig, bound: float, tolerance: float
                    ) -> dict[str, Any]:
    """The independent searches of a criterion against its final ``bound``: each search's
    value and the simulations it needed to come within 1 % of the bound (``reach``), the
    relative spread (max − min)/|bound| of their values, the tolerance and, when the spread
    exceeds it (or only one search ran), the warning."""
    from clearance.search.stage import stage_rows

    c = cc.criterion
    out = []
    for s in cc.searches:
        g = layout.stage_group(c.name, s.name)
        a = stage_attrs(rf, g)
        rows = stage_rows(rf, g)
        v = _num(a.get("best_value")) if a.get("best_index", -1) >= 0 else None
        out.append({"stage": s.name, "method": s.method, "repeat": s.repeat,
                    "seed": int(cc.search_seeds[s.name]), "value": v,
                    "simulations": int(rows["simulated"].sum()) * len(c.noise_seeds)
                    if rows is not None else 0,
                    "reach_1pct": (reach_count(rows, bound, c.sense, len(c.noise_seeds))
                                   if rows is not None else None)})
    # the spread is that of the optimizers (the samplers are checks on them: "beaten by"),
    # or of the seeded samplers when no optimizer runs
    pool = [r for r in out if r["method"] in OPTIMIZERS] or [
        r for r in out if r["method"] in REPEATED_METHODS]
    vals = [r["value"] for r in pool if r["value"] is not None]
    spread = ((max(vals) - min(vals)) / max(abs(bound), 1e-12)) if vals else None
    reached = sum(1 for r in pool if r["reach_1pct"] is not None)
    warning = ""
    if len(pool) < 2:
        warning = (f"{c.name}: one seeded search only: its bound has no independent "
                   "re-search (set campaign.repeats >= 2 or list two optimizers)")
    elif spread is not None and spread > tolerance:
        warning = (f"{c.name}: the independent searches DISAGREE: spread {spread:.2%} of the "
                   f"bound > tolerance {tolerance:.2%} ("
                   + ", ".join(f"{r['stage']} {r['value']:.6g}" for r in pool
                               if r["value"] is not None)
                   + f"); {reached} of {len(pool)} came within 1 % of the bound {bound:.6g}")
    return {"searches": out, "spread_of": [r["stage"] for r in pool], "spread": spread,
            "tolerance": float(tolerance), "reached": reached, "n": len(pool),
            "warning": warning}


def _best_note(a: Mapping[str, Any]) -> str:
    if a.get("best_index", -1) < 0:
        return "no feasible point"
    return f"worst {a['best_value']:.6g}"


def _worst_case(rf: Any, campaign: Campaign, cc: CriterionConfig, fdd: Any, stage: str,
                say) -> None:
    """Simulate the criterion's worst case again with time histories and store it."""
    from clearance.simulation.engine import simulate
    from clearance.simulation.result import TimeHistory

    c = cc.criterion
    g = layout.worst_group(c.name)
    if stage_attrs(rf, g).get("status") == "complete":
        return
    sa = rf.read_attrs(layout.stage_group(c.name, stage))
    x = np.asarray(sa["best_x"], float)
    seed_idx = int(sa["best_worst_seed"])
    noise_seed = int(c.seeds_of(x[None, :])[0, seed_idx])
    batch = SearchSpace.with_noise(c.space.decode(x[None, :]), [noise_seed])
    res = simulate(batch, campaign.plant, fdd, history=[0])
    replay = float(c.scenario_values(res)[0])
    stored = float(sa["best_value"])
    if replay != stored:
        say(f"WARNING: {c.name}: the worst case replays to {replay!r}, stored {stored!r}")
    scen = c.space.scenario(x, noise_seed)
    header = (f"Worst case of {c.name} ({c.label}) of campaign {campaign.name}\n"
              f"value {stored!r} (stage {stage}); replay with: clearance export-scenario "
              f"RESULTS.h5 {c.name} -o wc.toml && clearance simulate wc.toml\n"
              "(export-scenario writes the run's plant and FDD files beside wc.toml, with "
              f"J_th = {fdd.threshold!r})")
    if c.kind in ("detection_time", "frequency_error"):
        header += f"\nsimulate with the campaign's threshold J_th = {fdd.threshold!r} (--fdd)"
    rf.write_text(g, "scenario_toml", scen.to_toml(header=header), replace=True)
    h = res.histories[0]
    from clearance.fdd.dft import dft_grid_from_params

    bins = {"abs_y": {"bin_hz": np.asarray(dft_grid_from_params(fdd).freq_hz, float)}}
    for f in dataclasses.fields(TimeHistory):
        rf.write_array(f"{g}/history", f.name, np.asarray(getattr(h, f.name), float),
                       replace=True, attrs=bins.get(f.name))
    summ = res.summary(0)
    rf.write_attrs(g, {
        "status": "complete", "value": stored, "replay_value": replay, "stage": stage,
        "index": int(sa["best_index"]), "noise_seed": noise_seed, "noise_seed_index": seed_idx,
        "x": x, "variables": c.space.names, "threshold": float(fdd.threshold),
        "summary_json": json.dumps(summ),
        "t_fault_s": float(res.t_fault_s[0]), "t_detec_s": float(res.t_detec_s[0]),
        "t_identify_s": float(res.t_identify_s[0]), "identified": bool(res.identified[0]),
        "max_theta": float(res.max_theta[0]), "theta_det": float(res.theta_det[0]),
        "frequency_hz": float(batch.fault.frequency_hz[0]),
        "amplitude_mm": float(batch.fault.amplitude_mm[0]),
    })
    rf.flush()


def _threshold(rf: Any, campaign: Campaign, say, final: bool = False) -> dict[str, Any]:
    """J_f, J_d, the gap and J_th (stored in /results)."""
    vals = {}
    for name in ("J_f", "J_d"):
        g = layout.criterion_group(name)
        vals[name] = float(rf.read_attrs(g)["value"]) if rf.has(g) else None
    jf, jd = vals["J_f"], vals["J_d"]
    gap = jd - jf if jf is not None and jd is not None else None
    if campaign.threshold == "derived" and gap is not None:
        thr, mode = jf + campaign.kappa * gap, "derived"
    elif campaign.threshold == "derived" or campaign.threshold == "fdd":
        thr, mode = float(campaign.fdd.threshold), "fdd"
    else:
        thr, mode = float(campaign.threshold), "fixed"
    out = {"J_f": jf, "J_d": jd, "gap": gap, "kappa": campaign.kappa, "threshold": thr,
           "threshold_mode": mode, "negative_gap": bool(gap is not None and gap <= 0.0)}
    rf.write_attrs(layout.RESULTS, {k: (np.nan if v is None else v) for k, v in out.items()})
    rf.flush()
    if gap is not None and gap <= 0.0:
        say(f"WARNING: NEGATIVE DETECTION GAP J_d - J_f = {gap:.6g} (J_f = {jf:.6g}, J_d = "
            f"{jd:.6g}): no constant threshold avoids both false alarms and missed detections")
    if not final and gap is not None:
        say(f"J_f = {jf:.6g}, J_d = {jd:.6g}, gap = {gap:.6g}, J_th = {thr:.6g} "
            f"(kappa = {campaign.kappa:g})")
    return out


def _write_results(rf: Any, campaign: Campaign, thr: dict, warnings: list[str]) -> None:
    from clearance.search.noise import run_statistics
    from clearance.search.stage import stage_rows

    if thr.get("negative_gap"):
        warnings = warnings + [f"NEGATIVE DETECTION GAP J_d - J_f = {thr['gap']:.6g}"]
    for cc in campaign.criteria:
        c = cc.criterion
        if c.kind == "frequency_error":
            warnings += _write_frequency_error(rf, c.name, cc)
            continue
        if c.kind == "detection_time" or cc.validation <= 0:
            continue
        rows = stage_rows(rf, layout.stage_group(c.name, layout.VALIDATION))
        if rows is None:
            continue
        ok = rows["feasible"] == 1
        # against the searches' bound: the validation is part of the final bound, so runs
        # beyond that are not informative
        st = run_statistics(rows["seed_values"][ok], float(rf.read_attrs(
            layout.criterion_group(c.name))["search_bound"]), float(thr["threshold"]), c.sense)
        rf.write_attrs(layout.result_group(c.name), {"run_statistics_json": json.dumps(st)})
        k = st["beyond_threshold"]["count"]
        if k:
            what = "FALSE ALARMS" if c.sense > 0 else "MISSED DETECTIONS"
            warnings.append(f"{c.name}: {k} {what} at J_th = {thr['threshold']:.4g} in "
                            f"{st['runs']} fresh validation runs")
    for cc in campaign.criteria:
        c = cc.criterion
        if c.kind != "detection_time":
            continue
        w = rf.read_attrs(layout.worst_group(c.name))
        v = float(rf.read_attrs(layout.criterion_group(c.name))["value"])
        ident = bool(w["identified"])
        td = float(w["t_detec_s"])
        summ = json.loads(w["summary_json"])
        ident_hz = summ.get("frequency_hz")
        # a miss: (t_end - t_f)/t_detec, the least ϑ it can have (the run's horizon)
        lower = summ.get("normalized_detection_time") if not ident else None
        ca = rf.read_attrs(layout.criterion_group(c.name))
        rf.write_attrs(layout.result_group(c.name), {
            "missed_lower_bound": float(lower) if lower is not None else np.nan,
            "n_missed": int(sum(int(rf.read_attrs(layout.stage_group(c.name, s)).get("n_missed", 0))
                                for s in [x.name for x in cc.searches]
                                + (["validation"] if cc.validation > 0 else []))),
            "horizon_t_detec": float(ca.get("horizon_t_detec", c.space.spec.periods_after)),
            "identified_hz": float(ident_hz) if ident_hz is not None else np.nan,
            "type": cc.case.kind, "frequency_hz": float(w["frequency_hz"]),
            "amplitude_mm": float(w["amplitude_mm"]), "t_detec_s": td,
            "t_id_minus_tf_s": (round(float(w["t_identify_s"]) - float(w["t_fault_s"]), 9)
                                if ident else np.nan), "theta_det": v,
            "identified": ident, "violation": bool(v > 1.0)})
        if not ident:
            lb = "" if lower is None else f"ϑ_det ≥ {float(lower):.3g}, "
            warnings.append(f"{c.name}: the OFC was NOT IDENTIFIED in its worst case within "
                            f"the run ({lb}a real miss: the run lasts at least "
                            f"{c.space.spec.periods_after:g} t_detec after the onset; counted "
                            f"as ϑ = {v:g})")
        elif v > 1.0:
            warnings.append(f"{c.name}: ϑ_det = {v:.4g} > 1 violates the detection-time "
                            "requirement")
    rf.write_attrs(layout.RESULTS, {"warnings": warnings or [""], "status": "complete"})
    rf.flush()


def _write_frequency_error(rf: Any, name: str, cc: CriterionConfig) -> list[str]:
    """``results/<frequency_error/case>``: the worst case's true and named frequency."""
    w = rf.read_attrs(layout.worst_group(name))
    v = float(rf.read_attrs(layout.criterion_group(name))["value"])
    summ = json.loads(w["summary_json"])
    ident_hz = summ.get("frequency_hz")
    rf.write_attrs(layout.result_group(name), {
        "type": cc.case.kind, "frequency_hz": float(w["frequency_hz"]),
        "amplitude_mm": float(w["amplitude_mm"]), "frequency_error": v,
        "identified_hz": float(ident_hz) if ident_hz is not None else np.nan,
        "identified": bool(w["identified"]),
        "false_identification": bool(summ.get("false_identification", False)),
        "violation": bool(v > 0.0)})
    if v > 0.0:
        named = (f"named {ident_hz:g} Hz" if ident_hz is not None and w["identified"]
                 else "not identified")
        return [f"{name}: a {float(w['frequency_hz']):g} Hz OFC of the class is {named} "
                "(wrong frequency bin: a violation)"]
    return []


# ==================================================================================== reading


def inspect_results(path: str | Path) -> dict[str, Any]:
    """What a clearance campaign's results file holds
    (:func:`clearance.campaign.reader.inspect_file` of the file).  A tuning campaign's file is
    read by :func:`clearance.results.inspect_results`."""
    return inspect_clearance(path)


def format_summary(info: Mapping[str, Any]) -> str:
    """The summary table printed at the end of ``clearance run`` and by ``clearance inspect``."""
    lines = [f"campaign {info.get('campaign')}  ({info.get('file')}, status {info.get('status')})"]
    if info.get("smoke_test"):
        lines.append(SMOKE_NOTE)
    lines.append(f"{'criterion':<22} {'stage':<14} {'method':<24} {'evals':>7} {'outside':>7} "
                 f"{'worst':>12} {'time':>8}")
    # evals: points simulated (inside Π); outside: points outside Π, never simulated
    for name, c in info.get("criteria", {}).items():
        first = True
        for s, d in c["stages"].items():
            w = "—" if d["worst"] is None else f"{d['worst']:.6g}"
            t = "" if d["elapsed_s"] is None else f"{d['elapsed_s']:.1f} s"
            mark = " *" if s == c.get("worst_stage") else ""
            if d["status"] != "complete":
                mark += f" ({d['status']})"
            out_pi = int(d.get("outside_envelope", 0))
            lines.append(f"{name if first else '':<22} {s:<14} {str(d['method']):<24} "
                         f"{d['evaluations'] - out_pi:>7} {out_pi:>7} {w:>12} {t:>8}{mark}")
            first = False
        v = info.get("validation", {}).get(name)
        if v:
            lines.append(f"{'':<22} {'':<14} {v['text']}")
        rsj = c.get("re_search")
        if rsj and rsj.get("spread") is not None:
            reach = ", ".join(f"{r['stage']} " + ("—" if r["reach_1pct"] is None
                                                  else f"{r['reach_1pct']}")
                              for r in rsj["searches"])
            lines.append(f"{'':<22} {'':<14} {rsj['n']} independent searches "
                         f"({', '.join(rsj.get('spread_of', []))}), spread "
                         f"{rsj['spread']:.2%} (tolerance {rsj['tolerance']:.2%}); "
                         f"simulations to within 1 % of the bound: {reach}")
    f = info.get("J_f"), info.get("J_d"), info.get("gap"), info.get("threshold")

    def s(v):
        return "—" if v is None else f"{v:.6g}"

    lines.append("")
    mode = (f" ({info.get('threshold_mode')}, kappa = {s(info.get('kappa'))})"
            if info.get("threshold_mode") else "")
    lines.append(f"J_f = {s(f[0])}   J_d = {s(f[1])}   gap J_d - J_f = {s(f[2])}"
                 f"{'  (NEGATIVE)' if info.get('negative_gap') else ''}   J_th = {s(f[3])}"
                 f"{mode}")
    if info.get("theta_det"):
        lines.append("")
        lines.append(f"{'OFC type':<9} {'frequency':>10} {'amplitude':>10} {'t_detec':>9} "
                     f"{'t_id - t_f':>11} {'theta_det':>10}  identified bin")
        for r in info["theta_det"]:
            tid = "MISSED" if not r["identified"] else f"{r['t_id_minus_tf_s']:.2f} s"
            if not r["identified"] and r.get("missed_lower_bound") is not None:
                tid = f"MISSED (ϑ ≥ {r['missed_lower_bound']:.2f})"
            hz = r.get("identified_hz")
            lines.append(f"{r['type']:<9} {r['frequency_hz']:>7.3g} Hz "
                         f"{r['amplitude_mm']:>7.3g} mm "
                         f"{r['t_detec_s']:>7.3g} s {tid:>11} {r['theta_det']:>10.3f}  "
                         f"{'—' if hz is None else f'{hz:g} Hz'}")
        miss = sum(int(r.get("n_missed") or 0) for r in info["theta_det"])
        hor = [r.get("horizon_t_detec") for r in info["theta_det"] if r.get("horizon_t_detec")]
        if hor:
            lines.append(f"ϑ_det runs last at least {min(hor):g} t_detec after the onset; "
                         f"{miss} evaluations not identified within them (real misses, "
                         f"ϑ_det ≥ {min(hor):g})")
    if info.get("frequency_error"):
        lines.append("")
        lines.append(f"{'OFC type':<9} {'frequency':>10} {'amplitude':>10}  frequency error "
                     "of the worst case")
        for r in info["frequency_error"]:
            hz = r.get("identified_hz")
            what = ("right bin" if not r["violation"] else
                    f"WRONG: named {hz:g} Hz" if r["identified"] and hz is not None else
                    "WRONG: not identified")
            lines.append(f"{r['type']:<9} {r['frequency_hz']:>7.3g} Hz "
                         f"{r['amplitude_mm']:>7.3g} mm  {what}")
    return "\n".join(lines + summary_tail(info))


def summary_tail(info: Mapping[str, Any]) -> list[str]:
    """The closing lines of a printed summary: the warnings and the run time."""
    lines = [f"WARNING: {w}" for w in info.get("warnings", [])]
    if info.get("elapsed_s") is not None:
        u = info.get("core_utilisation")
        lines.append(f"run time {info['elapsed_s']:.1f} s" + (
            f" (CPU {info['cpu_s']:.0f} s on {info['cores']} cores: {100 * u:.0f} % "
            "utilisation)" if u is not None else ""))
    return lines


# ============================================================================= cleared domain


def cleared_record(rf: Any, path: Path, campaign_name: str) -> dict[str, Any]:
    """What a finished clearance (in ``rf``, a results file or a
    :class:`clearance.io.view.SubTree` of a tuning's verification) cleared the design
    for, as the ``[cleared]`` table of an FDD file.

    Keys: ``campaign``, ``results_file``, ``results_sha256`` (of the whole file), the
    envelope box of J_f (``vcas_kt``, ``altitude_ft``, ``mass_kg``, ``xcg_frac_mac`` as
    ``[lo, hi]``; the envelope's Mach limit applies too), ``maneuvers`` and ``wind`` (the J_f
    classes U and D),
    ``gust`` (the discrete-gust class, when there is one), ``faults`` (kind, frequency and
    amplitude ranges of J_d's fault class), ``J_f``, ``J_d``, ``J_th``, ``noise_quantile``,
    ``noise_confidence``, ``violations`` (the ϑ_det and frequency-error cases that failed) and
    ``requirements_met``.  Read back by :func:`in_cleared_domain`.
    """
    import hashlib

    from clearance.simulation.scenario import INTENSITIES

    res = rf.read_attrs(layout.RESULTS) if rf.has(layout.RESULTS) else {}
    if res.get("status") != "complete":
        raise StorageError(f"{path}: the clearance is not finished")
    jf = layout.criterion_group("J_f")
    ca = rf.read_attrs(jf) if rf.has(jf) else None
    if ca is None:
        raise StorageError(f"{path}: no false-alarm criterion J_f: nothing was cleared")
    sp = json.loads(ca["space_json"])
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    rec: dict[str, Any] = {"campaign": campaign_name, "results_file": str(path),
                           "results_sha256": h.hexdigest()}
    for k in FLIGHT_KEYS:
        rec[k] = [float(v) for v in sp["flight"][k]]
    rec["maneuvers"] = list(sp["maneuvers"])
    rec["wind"] = ("none",) + INTENSITIES
    rec["wind"] = rec["wind"][int(sp["wind_max"])]
    if sp.get("gust"):
        rec["gust"] = {k: [float(v) for v in b] for k, b in sp["gust"].items()}
        rec["gust"]["alleviation"] = float(sp.get("gust_alleviation", 1.0))
    if rf.has(layout.criterion_group("J_d")):
        dsp = json.loads(rf.read_attrs(layout.criterion_group("J_d"))["space_json"])
        rec["faults"] = [{"kind": f["kind"], "frequency_hz": [float(v) for v in
                                                               f["frequency_hz"]],
                          "amplitude_mm": [float(v) for v in f["amplitude_mm"]]}
                         for f in dsp["faults"]]
    for k, key in (("J_f", "J_f"), ("J_d", "J_d"), ("J_th", "threshold")):
        v = _num(res.get(key))
        if v is not None:
            rec[k] = float(v)
    q, c = _num(ca.get("noise_quantile")), _num(ca.get("noise_confidence"))
    if q is not None:
        rec["noise_quantile"], rec["noise_confidence"] = float(q), float(c)
    # what did not clear: the detection-time and frequency-error cases that failed
    bad = []
    for name in rf.read_attrs("/").get("criteria", []):
        if (name.startswith(("theta_det/", "frequency_error/"))
                and rf.has(layout.result_group(name))):
            ra = rf.read_attrs(layout.result_group(name))
            if bool(ra.get("violation")):
                v = _num(ra.get("theta_det"))
                bad.append(name + (f" = {v:.4g}" if v is not None and name.startswith("theta")
                                   else ""))
    rec["violations"] = bad
    rec["requirements_met"] = bool(not bad and rec.get("J_f", np.inf) < rec.get("J_th", 0.0)
                                   < rec.get("J_d", -np.inf))
    return rec


def in_cleared_domain(cleared: Mapping[str, Any] | None, scen: Any, envelope: Any
                      ) -> tuple[bool | None, list[str]]:
    """Whether a scenario lies in the domain an FDD file was cleared for.

    Returns ``(None, [])`` when the FDD file has no ``[cleared]`` record, else the verdict and
    the reasons it is outside (flight point outside the box or above the Mach limit,
    manoeuvre kind, wind intensity or gust outside the classes, an OFC outside the fault
    class).
    """
    from clearance.models.aircraft import envelope_margin
    from clearance.simulation.scenario import INTENSITIES

    if not cleared:
        return None, []
    why: list[str] = []
    fl = scen.flight
    for k in FLIGHT_KEYS:
        lo, hi = cleared.get(k, (-np.inf, np.inf))
        if not lo - 1e-9 <= fl[k] <= hi + 1e-9:
            why.append(f"flight.{k} = {fl[k]:g} outside the cleared [{lo:g}, {hi:g}]")
    m = float(np.asarray(envelope_margin(envelope, fl["vcas_kt"], fl["altitude_ft"],
                                         fl["mass_kg"], fl["xcg_frac_mac"])).reshape(-1)[0])
    if m > 0.0:
        why.append("flight point outside the envelope (Mach limit)")
    kind = scen.maneuver["kind"]
    if kind not in cleared.get("maneuvers", []):
        why.append(f"manoeuvre {kind!r} not in the cleared class {cleared.get('maneuvers')}")
    w = scen.wind
    levels = ("none",) + INTENSITIES
    if "intensity" in w and levels.index(w["intensity"]) > levels.index(cleared.get("wind",
                                                                                    "none")):
        why.append(f"turbulence {w['intensity']!r} beyond the cleared {cleared.get('wind')!r}")
    if "onset_s" in w:
        g = cleared.get("gust")
        if not g:
            why.append("a discrete gust, but no gust class was cleared")
        else:
            for k in ("length_m", "onset_s", "vertical", "longitudinal"):
                lo, hi = g[k]
                if not lo - 1e-9 <= w[k] <= hi + 1e-9:
                    why.append(f"wind.{k} = {w[k]:g} outside the cleared gust class "
                               f"[{lo:g}, {hi:g}]")
    f = scen.fault
    if f.get("kind", "none") != "none":
        ok = any(c["kind"] == f["kind"]
                 and c["frequency_hz"][0] - 1e-9 <= f["frequency_hz"] <= c["frequency_hz"][1]
                 + 1e-9 and f["amplitude_mm"] >= c["amplitude_mm"][0] - 1e-9
                 for c in cleared.get("faults", []))
        if not ok:
            why.append(f"{f['kind']} OFC of {f['amplitude_mm']:g} mm at {f['frequency_hz']:g} Hz "
                       "is outside the cleared fault class")
    return not why, why


def export_clearance_fdd(path: str | Path, output: str | Path, *, command: str | None = None,
                         overwrite: bool = False) -> dict[str, Any]:
    """The FDD file of a finished clearance: the campaign's FDD parameters with the
    threshold the clearance used (J_th, derived or given) and the ``[cleared]`` record
    (:func:`cleared_record`), so that the design carries the domain it was cleared for."""
    from clearance.config import check_writable, tomllib
    from clearance.fdd.params import fdd_from_table, fdd_to_toml

    path = Path(path)
    check_writable([Path(output)], overwrite=overwrite)
    with open_read(path) as rf:
        root = rf.read_attrs("/")
        rec = cleared_record(rf, path, str(root.get("campaign_name")))
        fdd_text = root.get("fdd_toml", "")
        res = rf.read_attrs(layout.RESULTS)
    try:
        base = fdd_from_table(tomllib.loads(fdd_text)["fdd"], source=f"{path}:fdd_toml")
    except (tomllib.TOMLDecodeError, KeyError, TypeError):
        raise StorageError(f"{path}: the stored FDD configuration is not readable") from None
    thr = _num(res.get("threshold"))
    fdd = base._replace(threshold=float(thr)) if thr is not None else base
    cmd = command or f"clearance export-fdd {path} -o {output}"
    header = "\n".join([
        "FDD chain parameters (residual generator eq. 7/11, Narendra eq. 12/13, decision eq. 14,",
        "recursive DFT bank eq. 18-20), read by clearance.fdd.params.load_fdd.",
        f"Written by: {cmd}",
        f"from the clearance campaign {root.get('campaign_name')} "
        f"({root.get('campaign_source')}), finished {root.get('completed_utc')}.",
        "threshold is the J_th the clearance used; [cleared] records the domain it was cleared",
        "for (clearance simulate --json reports in_cleared_domain against it).",
    ])
    text = fdd_to_toml(fdd, header=header, cleared=rec)
    from clearance.config import write_text_file

    out = write_text_file(output, text, overwrite=overwrite)
    return {"output": str(out), "alpha": fdd.alpha, "beta": fdd.beta,
            "gamma_per_s": fdd.gamma_per_s, "threshold": fdd.threshold, "verified": True,
            "cleared": rec}
