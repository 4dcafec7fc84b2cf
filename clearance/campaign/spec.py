"""The campaign file: parsing and validation (:func:`load_campaign`, :func:`parse_campaign`)
into a :class:`Campaign` (the file format is documented in :mod:`clearance.campaign`).

Every input error is one :class:`clearance.errors.ConfigError` naming the file and the key.
"""

from __future__ import annotations

import dataclasses
import re
import tempfile
import zlib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from clearance.campaign.known import KNOWN_METHOD, KNOWN_STAGE, known_points, load_known
from clearance.config import (
    check_keys,
    check_number,
    did_you_mean,
    finite_or_none,
    loads_toml,
    read_text,
)
from clearance.errors import ConfigError, RangeError, StorageError
from clearance.search.criteria import (
    DIVERGED_THETA,
    MISSED_PENALTY,
    Criterion,
    noise_seed_set,
    order_rank,
)
from clearance.search.optimizers import (
    METHOD_OPTIONS,
    METHODS,
    OPTIMIZERS,
    grid_size,
)
from clearance.search.space import FaultCase, SearchSpace, SpaceSpec
from clearance.search.stage import search_bounds
from clearance.simulation.maneuvers import MANEUVER_KEYS, MANEUVER_KINDS
from clearance.simulation.scenario import (
    FAULT_BOUNDS,
    FLIGHT_KEYS,
    INTENSITIES,
)

_num = finite_or_none

__all__ = [
    "CAMPAIGN_KEYS",
    "Campaign",
    "CriterionConfig",
    "GUST_CLASS_KEYS",
    "PARALLEL_KEYS",
    "PERIODS_AFTER",
    "PERIODS_AFTER_MIN",
    "ParallelConfig",
    "REACH",
    "REPEATED_METHODS",
    "REPEATS",
    "SEARCHABLE_KINDS",
    "SEARCH_KEYS",
    "BOUNDED_METHODS",
    "SMOKE_NOTE",
    "SPREAD_TOLERANCE",
    "SearchConfig",
    "TOP_TABLES",
    "WIND_CLASSES",
    "campaign_from_texts",
    "get_table",
    "load_campaign",
    "parse_bounds",
    "parse_campaign",
    "parse_searches",
    "search_box",
    "parse_str_list",
    "seed32",
    "with_fresh_seeds",
    "REEVAL_SUFFIX",
    "KNOWN_TEXT_ATTR",
    "reeval_stage",
    "reeval_source",
]


#: Methods whose runs depend on their seed: repeated ``campaign.repeats`` times.
REPEATED_METHODS = tuple(m for m in OPTIMIZERS if m != "direct") + ("montecarlo",)
TOP_TABLES = ("campaign", "parallel", "envelope", "maneuvers", "faults", "false_alarm",
              "detection", "detection_time", "frequency_error", "search", "baseline")
#: Keys of a campaign's ``[baseline]`` table (:class:`BaselineConfig`).
BASELINE_KEYS = ("points", "config", "amplitudes")
CAMPAIGN_KEYS = ("name", "description", "seed", "plant", "fdd", "noise_seeds", "noise_quantile",
                 "noise_confidence", "kappa", "threshold", "missed_penalty", "diverged_theta",
                 "smoke_test", "repeats", "spread_tolerance", "compare_identification",
                 "known_cases")
#: Independent runs of every optimizer and Monte Carlo search of a criterion (``repeats``):
#: repeat k > 1 of search NAME is stage ``NAME.rK`` with its own seed.
REPEATS = 2
#: Largest relative spread (max - min)/|bound| of the independent searches' values of a
#: criterion that is not a warning (``spread_tolerance``).
SPREAD_TOLERANCE = 0.01
#: "Within 1 %": a search has reached the bound when its best is within this of it.
REACH = 0.01
#: ``wind_realisation`` of a criterion table: ``"searched"`` (the turbulence realisation is
#: the search variable ``wind.seed``; the default) or ``"random"`` (no such variable: each noise
#: draw of a candidate runs in its own fresh realisation, :attr:`Criterion.fresh_wind`, so the
#: criterion is the (q, c) statistic over the realisation and the noise together).
WIND_REALISATIONS = ("searched", "random")
#: Keys of a ``[search.NAME]`` table besides its method's options: ``sensor_noise = false``
#: runs the search without sensor noise (its candidates are re-evaluated with it);
#: ``repeats = R`` runs a seeded search R times (stages NAME, NAME.r2 ... NAME.rR) instead of
#: ``campaign.repeats`` times; ``bounds = { VARIABLE = value or [lo, hi], ... }`` searches a
#: box of its own inside the criterion's (:meth:`SearchConfig.box`).
SEARCH_KEYS = ("sensor_noise", "repeats", "bounds")
#: Methods that take a box of their own (``bounds``): those that draw and move their points
#: inside the problem's bounds (the grid's levels and the multi-start's and DIRECT's steps
#: are defined on the criterion's box).
BOUNDED_METHODS = ("differential_evolution", "pymoo_ga", "pymoo_de", "montecarlo")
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




@dataclasses.dataclass(frozen=True)
class SearchConfig:
    """A search stage of a criterion: stage name (the ``[search.NAME]`` table), method, options."""

    name: str
    method: str
    options: dict[str, Any]
    repeat: int = 1

    @property
    def sensor_noise(self) -> bool:
        """False (``sensor_noise = false`` in its table): the search runs without sensor
        noise, one draw per candidate (:meth:`Criterion.without_sensor_noise`)."""
        return bool(self.options.get("sensor_noise", True))

    def box(self, space: SearchSpace) -> tuple[np.ndarray, np.ndarray]:
        """The search's bounds ``(xl, xu)`` (each (n_var,)): the criterion's box ``space``,
        narrowed by the ``bounds`` table (validated against that space when the campaign was
        loaded).  A search in a smaller box explores a sub-class of the criterion's class: a
        value it finds is one of the class (a lower bound of its worst case like any
        search's); the other searches cover the rest of the box."""
        return search_bounds(space, self.options)

    @property
    def method_options(self) -> dict[str, Any]:
        """The options the method itself takes (:data:`METHOD_OPTIONS`)."""
        return {k: v for k, v in self.options.items() if k not in SEARCH_KEYS}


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
    #: Re-evaluation of each search's best candidates (``reevaluation = { points = K,
    #: noise_seeds = S }`` of the criterion's table; 0: none): the K most critical distinct
    #: candidates of every search and of the validation, simulated again with S fresh noise
    #: draws (:attr:`reeval_criterion`); the bound is then taken over those re-evaluations.
    reevaluation_points: int = 0
    reeval_noise_seeds: tuple[int, ...] = ()
    #: ``reevaluation = { ..., fresh_wind = true }``: each re-evaluation draw also runs in a
    #: fresh turbulence realisation (:attr:`Criterion.fresh_wind`), so the re-evaluated value
    #: is a quantile over (realisation, noise) instead of over the noise at the searched
    #: ``wind.seed``.
    reeval_fresh_wind: bool = False
    #: ``reevaluation = { ..., quantile = Q }``: the re-evaluation's order statistic bounds the
    #: Q quantile (at the campaign's confidence) instead of the campaign's ``noise_quantile``
    #: (None): a bound with no margin above it (ϑ_det ≤ 1) can be stated for nearly every
    #: flight (Q = 0.99: the largest of 256 draws) while the searches rank their candidates
    #: by the campaign's statistic of a few draws.
    reeval_quantile: float | None = None

    @property
    def name(self) -> str:
        return self.criterion.name

    @property
    def reevaluated(self) -> bool:
        """Whether the bound comes from re-evaluated candidates (:attr:`reevaluation_points`)."""
        return self.reevaluation_points > 0

    @property
    def reeval_criterion(self) -> Criterion:
        """The criterion of the re-evaluation stages: the same space, order statistic (q, c)
        and penalties, with the S re-evaluation noise seeds (mixed with each candidate's
        coordinates, as the searches' are, so independent of every search's draws); with
        :attr:`reeval_fresh_wind` each draw in a fresh turbulence realisation too."""
        c = dataclasses.replace(self.criterion, noise_seeds=self.reeval_noise_seeds,
                                fresh_wind=self.reeval_fresh_wind)
        if self.reeval_quantile is not None:
            c = dataclasses.replace(c, quantile=float(self.reeval_quantile))
        return c

    def reeval_options(self) -> dict[str, Any]:
        """The stored options of every re-evaluation stage but ``samples`` (the number of
        points its source gave): ``points``, ``noise_seeds`` and ``fresh_wind`` when true."""
        o: dict[str, Any] = {"points": int(self.reevaluation_points),
                             "noise_seeds": len(self.reeval_noise_seeds)}
        if self.reeval_fresh_wind:
            o["fresh_wind"] = True
        if self.reeval_quantile is not None:
            o["quantile"] = float(self.reeval_quantile)
        return o

    def stage_criterion(self, stage: str) -> Criterion:
        """The criterion whose noise seeds the runs of ``stage`` used: the re-evaluation
        criterion for a ``<stage>.reeval``, the noise-free one for a search with
        ``sensor_noise = false``, the criterion itself for any other stage."""
        if reeval_source(stage) is not None:
            return self.reeval_criterion
        for s in self.searches:
            if s.name == stage and not s.sensor_noise:
                return self.criterion.without_sensor_noise()
        return self.criterion

    def stage_plan(self) -> list[tuple[str, str, Criterion]]:
        """``(stage, method, criterion)`` of every stage of the criterion, in run order: each
        search, followed by its re-evaluation ``<search>.reeval`` (when
        :attr:`reevaluated`), then the validation and its re-evaluation."""
        out: list[tuple[str, str, Criterion]] = []
        srcs = [(s.name, s.method) for s in self.searches]
        if self.validation > 0:
            srcs.append(("validation", "validation"))
        for name, method in srcs:
            out.append((name, method, self.criterion))
            if self.reevaluated:
                out.append((reeval_stage(name), "reevaluation", self.reeval_criterion))
        return out

    @property
    def noise_check_seed(self) -> int:
        """Seed of the fresh noise draws of the worst-case noise check (no search's)."""
        return seed32(self.validation_seed, self.name, "noise_check")

    def stage_names(self) -> list[str]:
        out = [f"{self.name}/{st}" for st, _m, _c in self.stage_plan()]
        out.append(f"{self.name}/worst")
        return out


#: Suffix of a re-evaluation stage: ``de.reeval`` re-evaluates the best candidates of ``de``.
REEVAL_SUFFIX = ".reeval"
#: Root attribute of a results file holding the known-cases text (``[campaign] known_cases``).
KNOWN_TEXT_ATTR = "known_toml"


def reeval_stage(source: str) -> str:
    """Name of the re-evaluation stage of stage ``source``."""
    return source + REEVAL_SUFFIX


def reeval_source(stage: str) -> str | None:
    """The stage a re-evaluation stage re-evaluates, None for any other stage."""
    return stage[: -len(REEVAL_SUFFIX)] if stage.endswith(REEVAL_SUFFIX) else None


@dataclasses.dataclass(frozen=True)
class BaselineConfig:
    """A campaign's ``[baseline]`` table: ``points`` per criterion re-simulated, the
    baseline monitor's tuning file ``config`` (None: the shipped configs/baseline.toml),
    read and validated with the campaign (``params``,
    :class:`clearance.fdd.baseline.BaselineParams`), and whether the smallest detectable
    ``amplitudes`` are scanned."""

    points: int = 256
    config: str | None = None
    amplitudes: bool = True
    params: Any = None


def parse_baseline(table: Any, source: str, base_dir: Any) -> BaselineConfig:
    """The ``[baseline]`` table of a campaign file (``config`` relative to the file)."""
    if not isinstance(table, Mapping):
        raise ConfigError("[baseline] must be a table", source=source, key="baseline")
    check_keys(table, BASELINE_KEYS, source=source, prefix="baseline.")
    points = table.get("points", 256)
    if isinstance(points, bool) or not isinstance(points, int) or not 1 <= points <= 100000:
        raise ConfigError(f"expected a whole number of points in [1, 100000], got {points!r}",
                          source=source, key="baseline.points")
    amps = table.get("amplitudes", True)
    if not isinstance(amps, bool):
        raise ConfigError(f"expected true or false, got {amps!r}", source=source,
                          key="baseline.amplitudes")
    cfg = table.get("config")
    if cfg is not None:
        if not isinstance(cfg, str) or not cfg:
            raise ConfigError(f"expected a file name, got {cfg!r}", source=source,
                              key="baseline.config")
        cfg = str(Path(base_dir) / cfg)
    from clearance.fdd.baseline import load_baseline

    return BaselineConfig(points=int(points), config=cfg, amplitudes=amps,
                          params=load_baseline(cfg))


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
    #: The other identification rule (``"paper"`` or ``"selective"``) run on the validation
    #: runs of every ϑ_det and frequency-error criterion (:mod:`clearance.campaign.rules`).
    compare_identification: str | None = None
    baseline: BaselineConfig | None = None  # the [baseline] table, None without one
    #: ``[campaign] known_cases``: the known worst cases re-simulated by every run
    #: (:class:`clearance.campaign.known.KnownCases`; its text is embedded in the results as
    #: :data:`KNOWN_TEXT_ATTR`), None without one.
    known: Any = None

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
    the campaign whose verification clearances the file holds; so is ``[baseline]`` (its
    stored record holds the monitor's tuning text, and its ``config`` file is not stored).
    ``root`` may be the root attributes of a :class:`clearance.io.view.SubTree` of such a
    verification (their ``fdd_toml`` is the verified design's).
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
    data = {k: v for k, v in data.items() if k not in ("tuning", "baseline")}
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
        known_text = root.get(KNOWN_TEXT_ATTR)
        if isinstance(known_text, str):
            (base / "known.toml").write_text(known_text, encoding="utf-8")
            camp_table["known_cases"] = str(base / "known.toml")
        data = dict(data, campaign=camp_table)
        return parse_campaign(
            data, text=text, source=str(root.get("campaign_source", "")), base_dir=base
        )


def with_fresh_seeds(campaign: Campaign, *words: str) -> Campaign:
    """The campaign with every search and validation seed drawn afresh from (campaign seed,
    criterion, stage, ``words``): an independent clearance (the tuning's verifications use it,
    ``words`` naming the verification), same criteria and noise seeds; the re-evaluation
    noise seeds are drawn afresh too."""
    crits = []
    for cc in campaign.criteria:
        seeds = {s.name: seed32(campaign.seed, cc.name, s.name, *words) for s in cc.searches}
        re_seeds = (noise_seed_set(_seq(campaign.seed, cc.name, "reevaluation", *words),
                                   len(cc.reeval_noise_seeds))
                    if cc.reevaluated else ())
        crits.append(dataclasses.replace(
            cc, search_seeds=seeds,
            validation_seed=seed32(campaign.seed, cc.name, "validation", *words),
            reeval_noise_seeds=re_seeds))
    return dataclasses.replace(campaign, criteria=tuple(crits))


def _seq(seed: int, *words: str) -> np.random.SeedSequence:
    return np.random.SeedSequence([int(seed)] + [zlib.crc32(w.encode()) for w in words])


def seed32(seed: int, *words: str) -> int:
    return int(_seq(seed, *words).generate_state(1, dtype=np.uint32)[0])


def get_table(data: Mapping[str, Any], key: str, source: str, default=None) -> Any:
    t = data.get(key, {} if default is None else default)
    if not isinstance(t, Mapping):
        raise ConfigError("expected a table", source=source, key=key)
    return t


def parse_bounds(value: Any, key: str, source: str, lo: float | None = None,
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


def parse_str_list(v: Any, key: str, source: str, allowed: tuple[str, ...] | list[str]
                   ) -> list[str]:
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
    check_keys(data, TOP_TABLES, required=("campaign",), source=source)
    c = get_table(data, "campaign", source)
    check_keys(c, CAMPAIGN_KEYS, required=("name", "seed"), source=source, prefix="campaign.")
    h = _parse_campaign_table(c, source)
    plant, fdd, fdd_text = _parse_configs(c, Path(base_dir), source)
    known = _parse_known(c, Path(base_dir), source)
    compare_rule = _parse_compare_identification(c, fdd, source)
    parallel = _parse_parallel(data, source)
    env = plant.envelope
    flight, errors = _parse_envelope(get_table(data, "envelope", source), env, source)
    start_s, man_bounds = _parse_maneuvers(get_table(data, "maneuvers", source), source)
    faults = _parse_faults(data.get("faults", []), source, fdd)
    searches = parse_searches(get_table(data, "search", source), source)

    crits: list[CriterionConfig] = []
    common = dict(flight=flight, errors=errors, start_s=start_s, maneuver_bounds=man_bounds)
    opts = dict(seed=h["seed"], n_noise=h["n_noise"], quantile=h["quantile"],
                confidence=h["confidence"], missed=h["missed"], div=h["div_theta"],
                searches=searches, source=source, env=env, repeats=h["repeats"], known=known)
    if known is not None and KNOWN_STAGE in searches:
        raise ConfigError(f"the search name {KNOWN_STAGE!r} is the stage of the known cases "
                          "(campaign.known_cases); rename the search", source=source,
                          key=f"search.{KNOWN_STAGE}")
    if "false_alarm" in data:
        crits.append(_parse_false_alarm(data, common, opts, source))
    case_names = [f.name for f in faults]
    if "detection" in data:
        crits.append(_parse_detection(data, faults, case_names, common, opts, source))
    if "detection_time" in data:
        t = get_table(data, "detection_time", source)
        check_keys(t, ("maneuvers", "wind", "onset_s", "phase_deg", "periods_after", "cases",
                       "searches", "validation", "reevaluation", "noise_seeds",
                       "wind_realisation"),
                   required=("searches",),
                   source=source, prefix="detection_time.")
        crits += _case_criteria(t, "detection_time", "theta_det", faults, case_names, common,
                                opts, source)
    if "frequency_error" in data:
        crits += _parse_frequency_error(data, faults, case_names, h["seed"], common, opts,
                                        source)
    if not crits:
        raise ConfigError("nothing to do: give at least one of [false_alarm], [detection], "
                          "[detection_time], [frequency_error]", source=source)
    if known is not None:
        known.check_criteria([cc.name for cc in crits])
    thr = h["threshold"]
    has = {cc.criterion.kind for cc in crits}
    if (has & {"detection_time", "frequency_error"} and thr == "derived"
            and not {"false_alarm", "detection"} <= has):
        raise ConfigError("threshold = \"derived\" needs [false_alarm] and [detection] (J_th "
                          "comes from J_f and J_d); or set threshold = \"fdd\" or a number",
                          source=source, key="campaign.threshold")
    return Campaign(name=h["name"], description=h["description"], seed=h["seed"],
                    source=source, text=text, plant=plant, fdd=fdd, fdd_text=fdd_text,
                    kappa=h["kappa"], threshold=thr, parallel=parallel, criteria=tuple(crits),
                    smoke_test=h["smoke"], repeats=h["repeats"],
                    spread_tolerance=h["spread_tolerance"],
                    compare_identification=compare_rule,
                    baseline=(parse_baseline(data["baseline"], source, base_dir)
                              if "baseline" in data else None),
                    known=known)


def _parse_known(c: Mapping[str, Any], base: Path, source: str) -> Any:
    """``[campaign] known_cases``: the known worst cases (relative to the campaign file)."""
    v = c.get("known_cases")
    if v is None:
        return None
    if not isinstance(v, str) or not v:
        raise ConfigError("expected a path (a known-cases TOML file, relative to the campaign "
                          "file)", source=source, key="campaign.known_cases")
    path = base / v
    if not path.is_file():
        raise ConfigError(f"no such file: {path}", source=source, key="campaign.known_cases")
    return load_known(path)


def _parse_compare_identification(c: Mapping[str, Any], fdd: Any, source: str) -> str | None:
    """``[campaign] compare_identification``: the identification rule other than the FDD
    file's, or None."""
    from clearance.fdd.dft import IDENTIFICATION_RULES

    rule = c.get("compare_identification")
    if rule is None:
        return None
    key = "campaign.compare_identification"
    if not isinstance(rule, str) or rule not in IDENTIFICATION_RULES:
        raise ConfigError(f"expected one of {', '.join(map(repr, IDENTIFICATION_RULES))}, got "
                          f"{rule!r}{did_you_mean(str(rule), list(IDENTIFICATION_RULES))}",
                          source=source, key=key)
    if rule == fdd.identification:
        raise ConfigError(f"{rule!r} is the FDD file's own rule (identification = {rule!r}); "
                          "expected the other one", source=source, key=key)
    return rule


def _parse_campaign_table(c: Mapping[str, Any], source: str) -> dict[str, Any]:
    """The scalar keys of ``[campaign]``, validated (the noise order statistic too)."""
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
    return {"name": name, "smoke": smoke, "repeats": repeats, "spread_tolerance": spread_tol,
            "description": desc, "seed": seed, "n_noise": n_noise, "quantile": quant,
            "confidence": conf, "kappa": kappa, "threshold": thr, "missed": missed,
            "div_theta": div_theta}


def _parse_configs(c: Mapping[str, Any], base: Path, source: str) -> tuple[Any, Any, str]:
    """The plant, the FDD parameters and the FDD text of ``[campaign] plant, fdd``."""
    from clearance.fdd.params import load_fdd
    from clearance.simulation.plant import load_plant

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
    return plant, fdd, fdd_text


def _parse_parallel(data: Mapping[str, Any], source: str) -> ParallelConfig:
    """The ``[parallel]`` table."""
    par = get_table(data, "parallel", source)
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
    return parallel


def _parse_false_alarm(data: Mapping[str, Any], common: dict, opts: dict, source: str
                       ) -> CriterionConfig:
    """The J_f criterion of ``[false_alarm]``."""
    t = get_table(data, "false_alarm", source)
    check_keys(t, ("duration_s", "maneuvers", "wind", "gust", "searches", "validation",
                   "noise_check", "reevaluation", "noise_seeds", "wind_realisation"),
               required=("duration_s", "searches"), source=source, prefix="false_alarm.")
    dur = check_number(t["duration_s"], key="false_alarm.duration_s", source=source,
                       lo=0.5, hi=3600.0)
    gust, allev = _gust(t, "false_alarm", source, dur)
    spec = SpaceSpec(maneuvers=_kinds(t, "false_alarm", source, list(SEARCHABLE_KINDS)),
                     wind_max=_wind(t, "false_alarm", source, "severe"),
                     gust=gust, gust_alleviation=allev, duration_s=dur, **common)
    return _criterion("J_f", "false_alarm", spec, t, "false_alarm", opts)


def _parse_detection(data: Mapping[str, Any], faults: tuple[FaultCase, ...],
                     case_names: list[str], common: dict, opts: dict, source: str
                     ) -> CriterionConfig:
    """The J_d criterion of ``[detection]`` (its fault class from ``[[faults]]``)."""
    t = get_table(data, "detection", source)
    check_keys(t, ("maneuvers", "onset_s", "phase_deg", "faults", "searches", "validation",
                   "noise_check", "reevaluation", "noise_seeds"),
               required=("searches",), source=source, prefix="detection.")
    if not faults:
        raise ConfigError("[detection] needs the fault class: at least one [[faults]]",
                          source=source, key="detection")
    sel = parse_str_list(t.get("faults", case_names), "detection.faults", source, case_names)
    if not sel:
        raise ConfigError("empty fault class", source=source, key="detection.faults")
    spec = SpaceSpec(maneuvers=_kinds(t, "detection", source, ["level"]), wind_max=0,
                     faults=tuple(f for f in faults if f.name in sel),
                     phase_deg=parse_bounds(t.get("phase_deg", [0.0, 360.0]),
                                            "detection.phase_deg", source, -360.0, 360.0),
                     onset_s=_onset(t, "detection", source), periods_after=1.0,
                     extra_s=0.5, **common)
    return _criterion("J_d", "detection", spec, t, "detection", opts)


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
                         onset_s=onset, periods_after=per, extra_s=0.5,
                         stop_at_identification=True, **common)
        out.append(_criterion(f"{name}/{f.name}", kind, spec, t, kind, opts, case=f))
    return out


def _case_class(t: Mapping, prefix: str, faults, case_names, source: str):
    """The class of a per-fault-case criterion table (``[detection_time]``,
    ``[frequency_error]``): the selected cases, manoeuvre kinds, wind bound, run horizon in
    t_detec after the latest onset (at least ``PERIODS_AFTER_MIN``), phase and onset bounds."""
    if not faults:
        raise ConfigError(f"[{prefix}] needs at least one [[faults]] case", source=source,
                          key=prefix)
    sel = parse_str_list(t.get("cases", case_names), f"{prefix}.cases", source, case_names)
    kinds = _kinds(t, prefix, source, ["level"])
    wind = _wind(t, prefix, source, "none")
    per = check_number(t.get("periods_after", PERIODS_AFTER), key=f"{prefix}.periods_after",
                       source=source, lo=PERIODS_AFTER_MIN, hi=100.0)
    phase = parse_bounds(t.get("phase_deg", [0.0, 360.0]), f"{prefix}.phase_deg", source, -360.0,
                    360.0)
    return sel, kinds, wind, per, phase, _onset(t, prefix, source)


def _parse_frequency_error(data: Mapping, faults, case_names, seed: int, common: dict,
                           opts: dict, source: str) -> list[CriterionConfig]:
    """``[frequency_error]``: per fault case, the worst frequency error (0: the OFC is named in
    the bin of its frequency, 1: not) over the same class as ``[detection_time]`` (same keys),
    run with the campaign's J_th.  ``edge_tolerance`` (relative, 0-0.25): how far outside the
    named bin the true frequency may lie and still count as named right
    (:func:`clearance.search.criteria.frequency_error_values`); without it the simulator's
    ``frequency_correct`` (2 %)."""
    t = get_table(data, "frequency_error", source)
    check_keys(t, ("maneuvers", "wind", "onset_s", "phase_deg", "periods_after", "cases",
                   "searches", "validation", "wind_realisation", "edge_tolerance"),
               required=("searches",), source=source, prefix="frequency_error.")
    if "edge_tolerance" in t:
        # below a third of an octave bin: a larger one would accept a neighbour's centre
        check_number(t["edge_tolerance"], key="frequency_error.edge_tolerance", source=source,
                     lo=0.0, hi=0.25)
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
        flight[k] = parse_bounds(t.get(k, [lo, hi]), f"envelope.{k}", source, lo, hi)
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
            errors[k] = parse_bounds(e.get(k, 0.0), f"envelope.errors.{k}", source, -emax[k],
                                     emax[k])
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
    start = parse_bounds(t.get("start_s", 1.0), "maneuvers.start_s", source, 0.0, 600.0)
    bounds: dict[str, dict[str, tuple[float, float]]] = {}
    for kind in SEARCHABLE_KINDS:
        kt = t.get(kind, {})
        if not isinstance(kt, Mapping):
            raise ConfigError("expected a table", source=source, key=f"maneuvers.{kind}")
        keys = [k for k in MANEUVER_KEYS[kind] if k.slot != 0]
        check_keys(kt, [k.name for k in keys], source=source, prefix=f"maneuvers.{kind}.")
        bounds[kind] = {k.name: parse_bounds(kt.get(k.name, [k.lo, k.hi]),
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
        fr = parse_bounds(f["frequency_hz"], f"{key}.frequency_hz", source,
                     *FAULT_BOUNDS["frequency_hz"])
        am = parse_bounds(f["amplitude_mm"], f"{key}.amplitude_mm", source,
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
    out = [_below_requirement(c, out) for c in out]
    names = [c.name for c in out]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ConfigError(f"repeated fault cases {dup}", source=source, key="faults")
    return tuple(out)


def _below_requirement(case: FaultCase, cases: list[FaultCase]) -> FaultCase:
    """``case`` marked as below the requirement when it is a point case (not a band) whose
    largest amplitude lies below A_req(f) of a band case of the same kind covering its
    frequencies (``FaultCase.below_a_req_mm``): the band's A_req(f) defines which OFCs must
    be identified within three periods, and a smaller Table 1 point is a comparison with the
    paper, not a requirement."""
    if case.band:
        return case
    for b in cases:
        if not b.band or b.kind != case.kind:
            continue
        if not (b.frequency_hz[0] <= case.frequency_hz[0] and case.frequency_hz[1]
                <= b.frequency_hz[1]):
            continue
        req = float(np.max(b.a_req(np.asarray(case.frequency_hz, float))))
        if case.amplitude_mm[1] < req:
            return dataclasses.replace(case, below_a_req_mm=req)
    return case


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


def search_box(space: SearchSpace, raw: Mapping, source: str, key: str, crit: str
               ) -> dict[str, list[float]]:
    """A search's ``bounds`` table checked against the criterion's variables: name ->
    ``[lo, hi]`` in the space's values (a level's name of an integer variable with named
    levels, e.g. ``"wind.intensity" = "none"``, is its index; a single value fixes the
    variable).  One line naming the key on anything else."""
    out = {}
    for name, v in raw.items():
        k = f"{key}.{name}"
        if name not in space.names:
            raise ConfigError(f"{name!r} is not a variable of {crit}"
                              f"{did_you_mean(name, list(space.names))}", source=source,
                              key=k)
        var = space.variables[space.names.index(name)]
        vals = list(v) if isinstance(v, list) else [v, v]
        if len(vals) != 2:
            raise ConfigError(f"expected a value or [lo, hi], got {v!r}", source=source,
                              key=k)
        num = []
        for x in vals:
            if isinstance(x, str):
                if x not in var.choices:
                    raise ConfigError(f"unknown value {x!r}"
                                      f"{did_you_mean(x, list(var.choices))}"
                                      if var.choices else
                                      f"expected a number, got {x!r}", source=source, key=k)
                num.append(float(var.choices.index(x)))
            elif isinstance(x, (int, float)) and not isinstance(x, bool) and np.isfinite(x):
                num.append(float(x))
            else:
                raise ConfigError(f"expected a number or a level name, got {x!r}",
                                  source=source, key=k)
        lo, hi = num
        if var.integer and (lo != round(lo) or hi != round(hi)):
            raise ConfigError(f"expected integer values of {name}, got {v!r}",
                              source=source, key=k)
        if not var.lo <= lo <= hi <= var.hi:
            raise ConfigError(f"expected {var.lo:g} <= lo <= hi <= {var.hi:g} (the "
                              f"criterion's range of {name}), got {v!r}", source=source,
                              key=k)
        out[name] = [lo, hi]
    return out


def parse_searches(t: Mapping, source: str) -> dict[str, tuple[str, dict]]:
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
        check_keys(s, ["method", *SEARCH_KEYS] + list(spec), source=source, prefix=f"{key}.")
        opts = {}
        if "sensor_noise" in s:
            if not isinstance(s["sensor_noise"], bool):
                raise ConfigError(f"expected true or false, got {s['sensor_noise']!r}",
                                  source=source, key=f"{key}.sensor_noise")
            if not s["sensor_noise"]:
                opts["sensor_noise"] = False
        if "repeats" in s:
            if method not in REPEATED_METHODS:
                raise ConfigError(f"method {method!r} has no seed to repeat with: expected no "
                                  f"repeats key (seeded methods: {', '.join(REPEATED_METHODS)})",
                                  source=source, key=f"{key}.repeats")
            opts["repeats"] = _int(s, "repeats", REPEATS, source, f"{key}.", 1, 100)
        if "bounds" in s:
            if method not in BOUNDED_METHODS:
                raise ConfigError(f"method {method!r} searches the criterion's whole box: "
                                  "expected no bounds key (methods with a box of their own: "
                                  f"{', '.join(BOUNDED_METHODS)})", source=source,
                                  key=f"{key}.bounds")
            if not isinstance(s["bounds"], Mapping) or not s["bounds"]:
                raise ConfigError("expected a table of VARIABLE = value or [lo, hi]",
                                  source=source, key=f"{key}.bounds")
            # checked against each criterion's variables when its searches are built
            opts["bounds"] = {str(k): v for k, v in s["bounds"].items()}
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
    k = parse_str_list(t.get("maneuvers", default), f"{prefix}.maneuvers", source, SEARCHABLE_KINDS)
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
        "length_m": parse_bounds(g.get("length_m", [9.0, 107.0]), f"{key}.length_m", source, 9.0,
                            107.0),
        "onset_s": parse_bounds(g["onset_s"], f"{key}.onset_s", source, 0.0, 3600.0),
        "vertical": parse_bounds(g.get("vertical", [-1.0, 1.0]), f"{key}.vertical", source, -1.0,
                            1.0),
        "longitudinal": parse_bounds(g.get("longitudinal", [0.0, 0.0]), f"{key}.longitudinal",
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
    return parse_bounds(t.get("onset_s", [2.0, 3.0]), f"{prefix}.onset_s", source, 0.0, 3000.0)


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
    # the turbulence realisation: searched (the variable wind.seed, the default) or random
    # (every draw of a candidate in its own fresh realisation, Criterion.fresh_wind)
    realisation = t.get("wind_realisation", "searched")
    if realisation not in WIND_REALISATIONS:
        raise ConfigError(f"expected one of {', '.join(map(repr, WIND_REALISATIONS))}, got "
                          f"{realisation!r}", source=source, key=f"{prefix}.wind_realisation")
    random_wind = realisation == "random"
    if random_wind:
        if spec.wind_max == 0:
            raise ConfigError("wind_realisation = 'random' needs a turbulence class (the "
                              "criterion's wind is 'none')", source=source,
                              key=f"{prefix}.wind_realisation")
        spec = dataclasses.replace(spec, wind_seed_max=0)
        space = SearchSpace(spec, o["env"])
    # the criterion's own number of noise draws per candidate (default: [campaign]'s)
    n_noise = _int(t, "noise_seeds", o["n_noise"], source, f"{prefix}.", 1, 1000)
    try:
        order_rank(n_noise, o["quantile"], o["confidence"])
    except ValueError as exc:
        raise RangeError(str(exc), source=source, key=f"{prefix}.noise_seeds") from None
    crit = Criterion(name=name, kind=kind, space=space,
                     noise_seeds=noise_seed_set(_seq(o["seed"], name, "noise"), n_noise),
                     missed_penalty=o["missed"], diverged_theta=o["div"],
                     quantile=o["quantile"], confidence=o["confidence"],
                     fresh_wind=random_wind,
                     edge_tolerance=(float(t["edge_tolerance"])
                                     if kind == "frequency_error" and "edge_tolerance" in t
                                     else None))
    names = parse_str_list(t["searches"], f"{prefix}.searches", source, list(o["searches"]))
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
        if "bounds" in opts:
            opts = {**opts, "bounds": search_box(space, opts["bounds"], source,
                                                 f"search.{s}.bounds", name)}
        searches.append(SearchConfig(s, method, dict(opts)))
        if method in REPEATED_METHODS:
            for k in range(2, int(opts.get("repeats", o["repeats"])) + 1):
                rname = f"{s}.r{k}"
                if rname in o["searches"]:
                    raise ConfigError(f"search name {rname!r} is taken by repeat {k} of "
                                      f"search {s!r} (repeats); rename it",
                                      source=source, key=f"search.{rname}")
                searches.append(SearchConfig(rname, method, dict(opts), repeat=k))
    if not searches:
        raise ConfigError("at least one search", source=source, key=f"{prefix}.searches")
    known = o.get("known")
    if known is not None and known.of(name):
        P = known_points(known, crit)
        if P.shape[0]:  # after the searches (a tie names the search that found it again)
            searches.append(SearchConfig(KNOWN_STAGE, KNOWN_METHOD, {
                "samples": int(P.shape[0]), "points": P.tolist()}))
    v = t.get("validation", 0)
    vseed = seed32(o["seed"], name, "validation")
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
    seeds = {s.name: (seed32(o["seed"], name, s.name) if s.repeat == 1 else
                      seed32(o["seed"], name, s.name.rsplit(".r", 1)[0], f"repeat-{s.repeat}"))
             for s in searches}
    nchk = int(check_number(t.get("noise_check", 0), key=f"{prefix}.noise_check",
                            source=source, lo=0, hi=10**7, integer=True))
    k_re, re_seeds, fresh_wind, re_q = _reevaluation(t, name, prefix, o)
    if fresh_wind and crit.space.spec.wind_max == 0:
        raise ConfigError("fresh_wind = true needs a turbulence class (the criterion's wind "
                          "is 'none')", source=source, key=f"{prefix}.reevaluation.fresh_wind")
    quiet = [s.name for s in searches if not s.sensor_noise]
    if quiet and not k_re:
        raise ConfigError(f"search {quiet[0]!r} runs without sensor noise (sensor_noise = "
                          "false): the criterion needs a reevaluation = { points, noise_seeds } "
                          "to bound it with the noise", source=source,
                          key=f"{prefix}.reevaluation")
    if random_wind and k_re and not fresh_wind:
        if isinstance(t.get("reevaluation"), Mapping) and "fresh_wind" in t["reevaluation"]:
            raise ConfigError("with wind_realisation = 'random' there is no searched "
                              "realisation to re-evaluate in: fresh_wind must be true",
                              source=source, key=f"{prefix}.reevaluation.fresh_wind")
        fresh_wind = True  # the re-evaluation draws the realisation as the search did
    return CriterionConfig(crit, tuple(searches), nval, vseed, vbatch, seeds, case, nchk,
                           k_re, re_seeds, fresh_wind, re_q)


def _reevaluation(t: Mapping, name: str, prefix: str, o: dict
                  ) -> tuple[int, tuple[int, ...], bool, float | None]:
    """``reevaluation = { points = K, noise_seeds = S [, fresh_wind = B] [, quantile = Q] }``
    of a criterion table: (K, the S re-evaluation noise seeds, B, Q or None); (0, (), False,
    None) when absent.  S must admit the order statistic (Q or the campaign's noise quantile,
    at the campaign's confidence)."""
    source = o["source"]
    r = t.get("reevaluation")
    if r is None:
        return 0, (), False, None
    key = f"{prefix}.reevaluation"
    if not isinstance(r, Mapping):
        raise ConfigError("expected a table { points = K, noise_seeds = S }", source=source,
                          key=key)
    check_keys(r, ("points", "noise_seeds", "fresh_wind", "quantile"),
               required=("points", "noise_seeds"), source=source, prefix=f"{key}.")
    k = _int(r, "points", 0, source, f"{key}.", 1, 10**5)
    n = _int(r, "noise_seeds", 0, source, f"{key}.", 1, 10**5)
    q = None
    if "quantile" in r:
        q = check_number(r["quantile"], key=f"{key}.quantile", source=source, lo=0.0, hi=1.0)
        if not 0.0 < q < 1.0:
            raise RangeError(f"expected a quantile in (0, 1), got {q:g}", source=source,
                             key=f"{key}.quantile")
    try:
        order_rank(n, o["quantile"] if q is None else q, o["confidence"])
    except ValueError as exc:
        raise RangeError(str(exc), source=source, key=f"{key}.noise_seeds") from None
    fw = r.get("fresh_wind", False)
    if not isinstance(fw, bool):
        raise ConfigError(f"expected true or false, got {fw!r}", source=source,
                          key=f"{key}.fresh_wind")
    return k, noise_seed_set(_seq(o["seed"], name, "reevaluation"), n), fw, q
