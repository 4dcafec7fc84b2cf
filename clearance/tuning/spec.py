"""The tuning campaign file: a clearance campaign file (:mod:`clearance.campaign.spec`) plus a
``[tuning]`` table, parsed and validated into a :class:`TuningCampaign` (the method is
described in :mod:`clearance.tuning.campaign`).

``[tuning.variables]`` (optional, docs/tuning-variables.md): the DFT identification's own
parameters to tune beside (α, β, γ), one ``KEY = [lo, hi]`` per variable, KEY one of
:data:`~clearance.tuning.library.BANK_VARIABLES`; every value of the range must be one the FDD
file accepts (:func:`clearance.fdd.params.fdd_from_table` with the campaign's FDD file).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from clearance import campaign as C
from clearance.config import (
    check_keys,
    check_number,
    did_you_mean,
    finite_or_none,
    load_toml,
    record_to_dict,
)
from clearance.errors import ConfigError
from clearance.fdd.params import FddParams, fdd_from_table
from clearance.io import layout
from clearance.tuning.library import BANK_VARIABLES
from clearance.tuning.nsga import GAMMA_RANGE, OBJECTIVES, decode_variables

_num = finite_or_none

__all__ = [
    "CAMPAIGN_TYPE",
    "KIND_KEY",
    "LIBRARY_KEYS",
    "PAPER_DESIGN",
    "PAPER_KEYS",
    "TUNING_KEYS",
    "VARIABLE_KEYS",
    "TuningCampaign",
    "TuningConfig",
    "is_tuning_campaign",
    "load_tuning_campaign",
    "parse_tuning_campaign",
]


CAMPAIGN_TYPE = layout.TUNING_TYPE
TUNING_KEYS = ("objectives", "population", "generations", "seed", "threshold_scale",
               "theta_max", "gamma_range", "keep_tolerance", "grow_every", "grow_designs",
               "grow_points", "grow_search",
               "max_iterations", "tolerance", "store_residuals", "speedup", "library", "paper",
               "variables")
#: The keys of ``[tuning.variables]``: the DFT identification's parameters that a tuning may
#: vary (:data:`clearance.tuning.library.BANK_VARIABLES`).
VARIABLE_KEYS = BANK_VARIABLES
LIBRARY_KEYS = ("samples", "sampler", "noise_seeds")
PAPER_KEYS = ("enabled", "alpha", "beta", "gamma_per_s", "threshold")
#: The paper's design (sec. 7): α, β, γ [1/s], J_th.
PAPER_DESIGN = {"alpha": 0.85, "beta": 0.8, "gamma_per_s": 0.08, "threshold": 0.7}
#: The ``[tuning.library] samples`` key of each criterion kind.
KIND_KEY = {"false_alarm": "J_f", "detection": "J_d", "detection_time": "theta_det"}




@dataclasses.dataclass(frozen=True)
class TuningConfig:
    """The ``[tuning]`` table (see the module docstring and campaigns/quick-tuning.toml)."""

    objectives: tuple[str, ...]
    population: int
    generations: int
    seed: int
    threshold_scale: float
    theta_max: float
    gamma_range: tuple[float, float]
    keep_tolerance: float
    grow_every: int
    grow_designs: int
    grow_points: int
    grow_search: C.SearchConfig | None
    max_iterations: int
    tolerance: float
    store_residuals: bool
    speedup: bool
    samples: dict[str, int]
    sampler: str
    library_noise_seeds: int | None
    paper: dict[str, float] | None
    #: ``[tuning.variables]``: (FddParams field, lo, hi) per tuned DFT variable, in the file's
    #: order (the search vector's columns 2, 3, ...); () without the table.
    variables: tuple[tuple[str, float, float], ...] = ()


@dataclasses.dataclass(frozen=True)
class TuningCampaign:
    """A parsed tuning campaign: the clearance campaign and its ``[tuning]`` table."""

    campaign: C.Campaign
    tuning: TuningConfig
    case_names: tuple[str, ...]
    #: Per case of ``case_names``: whether it is a requirement (a Table 1 point below its
    #: kind's A_req(f) is not, ``FaultCase.required``); empty: every case.
    required: tuple[bool, ...] = ()

    @property
    def required_mask(self) -> np.ndarray:
        """(C,) bool of :attr:`required` (all True when it is empty)."""
        if not self.required:
            return np.ones(len(self.case_names), bool)
        return np.asarray(self.required, bool)

    @property
    def name(self) -> str:
        return self.campaign.name


def is_tuning_campaign(path: str | Path) -> bool:
    """Whether a campaign file has a ``[tuning]`` table."""
    return "tuning" in load_toml(Path(path))


def load_tuning_campaign(path: str | Path) -> TuningCampaign:
    """Read and validate a tuning campaign file (errors as in
    :func:`clearance.campaign.load_campaign`)."""
    path = Path(path)
    data = load_toml(path)
    return parse_tuning_campaign(data, text=path.read_text(encoding="utf-8"), source=str(path),
                                 base_dir=path.parent)


def parse_tuning_campaign(data: Mapping[str, Any], *, text: str = "",
                          source: str = "<campaign>", base_dir: str | Path = ".") -> TuningCampaign:
    """Validate a tuning campaign given as nested dict."""
    data = dict(data)
    if "tuning" not in data:
        raise ConfigError("a tuning campaign needs a [tuning] table", source=source, key="tuning")
    t = data.pop("tuning")
    if not isinstance(t, Mapping):
        raise ConfigError("expected a table", source=source, key="tuning")
    camp = C.parse_campaign(data, text=text, source=source, base_dir=base_dir)
    kinds = {cc.criterion.kind for cc in camp.criteria}
    if "frequency_error" in kinds:
        raise ConfigError("[frequency_error] is a clearance criterion, not tuned here: clear the "
                          "exported design with a clearance campaign that has it", source=source,
                          key="frequency_error")
    if not {"false_alarm", "detection"} <= kinds:
        raise ConfigError("a tuning campaign needs [false_alarm] and [detection] (the gap "
                          "J_d - J_f is its objective)", source=source, key="tuning")
    check_keys(t, TUNING_KEYS, source=source, prefix="tuning.")

    def num(key, default, lo, hi, integer=False):
        return check_number(t.get(key, default), key=f"tuning.{key}", source=source, lo=lo,
                            hi=hi, integer=integer)

    objs = t.get("objectives", ["gap", "theta_det"])
    objs = C.parse_str_list(objs, "tuning.objectives", source, OBJECTIVES)
    if not objs or objs[0] != "gap":
        raise ConfigError("the first objective must be \"gap\"", source=source,
                          key="tuning.objectives")
    for o in ("theta_det", "frequency_error"):
        if "detection_time" not in kinds and o in objs:
            raise ConfigError(f"objective \"{o}\" needs [detection_time]", source=source,
                              key="tuning.objectives")
    searches = C.parse_searches(C.get_table(data, "search", source), source)
    ge = int(num("grow_every", 0, 0, 10**6, True))
    gs = t.get("grow_search")
    grow_search = None
    if gs is not None:
        if not isinstance(gs, str) or gs not in searches:
            raise ConfigError(f"unknown search {gs!r}{did_you_mean(str(gs), list(searches))}",
                              source=source, key="tuning.grow_search")
        if "bounds" in searches[gs][1]:
            raise ConfigError("the grow search runs over every criterion's whole box: "
                              "expected no bounds key", source=source,
                              key=f"search.{gs}.bounds")
        grow_search = C.SearchConfig(gs, searches[gs][0], dict(searches[gs][1]))
    elif ge > 0:
        raise ConfigError("grow_every > 0 needs grow_search (a [search.NAME] table)",
                          source=source, key="tuning.grow_search")
    samples, sampler, lns = _parse_library(t, source)
    paper = _parse_paper(t, source)
    variables = _parse_variables(t, camp.fdd, "detection_time" in kinds, source)
    for k in ("store_residuals", "speedup"):
        if k in t and not isinstance(t[k], bool):
            raise ConfigError("expected true or false", source=source, key=f"tuning.{k}")
    gr = t.get("gamma_range", list(GAMMA_RANGE))
    if C.parse_bounds(gr, "tuning.gamma_range", source, 1e-4, 1e3)[0] >= \
            C.parse_bounds(gr, "tuning.gamma_range", source, 1e-4, 1e3)[1]:
        raise ConfigError("expected [lo, hi] with lo < hi", source=source,
                          key="tuning.gamma_range")
    cfg = TuningConfig(
        objectives=tuple(objs),
        population=int(num("population", 24, 4, 10**5, True)),
        generations=int(num("generations", 12, 1, 10**5, True)),
        seed=int(num("seed", C.seed32(camp.seed, "tuning"), 0, 2**32 - 1, True)),
        threshold_scale=num("threshold_scale", 0.7, 1e-6, 1e6),
        theta_max=num("theta_max", 1.0, 0.0, 100.0),
        gamma_range=C.parse_bounds(t.get("gamma_range", list(GAMMA_RANGE)), "tuning.gamma_range",
                              source, 1e-4, 1e3),
        keep_tolerance=num("keep_tolerance", 0.01, 0.0, 1.0),
        grow_every=ge,
        grow_designs=int(num("grow_designs", 1, 1, 100, True)),
        grow_points=int(num("grow_points", 2, 1, 10**4, True)),
        grow_search=grow_search,
        max_iterations=int(num("max_iterations", 3, 1, 100, True)),
        tolerance=num("tolerance", 1e-9, 0.0, 0.1),
        store_residuals=bool(t.get("store_residuals", False)),
        speedup=bool(t.get("speedup", True)),
        samples=samples, sampler=sampler, library_noise_seeds=lns, paper=paper,
        variables=variables,
    )
    names: list[str] = []
    required: list[bool] = []
    for cc in camp.criteria:
        for f in cc.criterion.space.spec.faults:
            if f.name not in names:
                names.append(f.name)
                required.append(bool(f.required))
    return TuningCampaign(campaign=camp, tuning=cfg, case_names=tuple(names),
                          required=tuple(required))


def _parse_library(t: Mapping[str, Any], source: str) -> tuple[dict[str, int], str, int | None]:
    """``[tuning.library]``: samples per criterion kind, the sampler, the noise seeds."""
    lt = C.get_table(t, "library", source)
    check_keys(lt, LIBRARY_KEYS, source=source, prefix="tuning.library.")
    sm = lt.get("samples", 64)
    samples: dict[str, int] = {}
    if isinstance(sm, Mapping):
        check_keys(sm, ("J_f", "J_d", "theta_det"), source=source,
                   prefix="tuning.library.samples.")
        for k in ("J_f", "J_d", "theta_det"):
            samples[k] = int(check_number(sm.get(k, 64), key=f"tuning.library.samples.{k}",
                                          source=source, lo=0, hi=10**6, integer=True))
    else:
        v = int(check_number(sm, key="tuning.library.samples", source=source, lo=0, hi=10**6,
                             integer=True))
        samples = {"J_f": v, "J_d": v, "theta_det": v}
    sampler = lt.get("sampler", "sobol")
    if sampler not in ("sobol", "lhs", "random"):
        raise ConfigError(f"unknown sampler {sampler!r}"
                          f"{did_you_mean(str(sampler), ['sobol', 'lhs', 'random'])}",
                          source=source, key="tuning.library.sampler")
    lns = lt.get("noise_seeds")
    if lns is not None:
        lns = int(check_number(lns, key="tuning.library.noise_seeds", source=source, lo=1,
                               hi=1000, integer=True))
    return samples, sampler, lns


def _parse_paper(t: Mapping[str, Any], source: str) -> dict[str, float] | None:
    """``[tuning.paper]``: the paper design to verify beside the tuned one (None: not)."""
    pt = t.get("paper", {})
    if isinstance(pt, bool):
        paper = dict(PAPER_DESIGN) if pt else None
    elif isinstance(pt, Mapping):
        check_keys(pt, PAPER_KEYS, source=source, prefix="tuning.paper.")
        if not pt.get("enabled", True):
            paper = None
        else:
            paper = {k: check_number(pt.get(k, v), key=f"tuning.paper.{k}", source=source,
                                     lo=1e-9 if k == "gamma_per_s" else 0.0, hi=1e6)
                     for k, v in PAPER_DESIGN.items()}
    else:
        raise ConfigError("expected true, false or a table", source=source, key="tuning.paper")
    return paper


def _parse_variables(t: Mapping[str, Any], fdd: FddParams, has_theta: bool,
                     source: str) -> tuple[tuple[str, float, float], ...]:
    """``[tuning.variables]``: ``KEY = [lo, hi]`` per tuned DFT variable (lo < hi).

    Every value a candidate can take must be one the FDD file accepts.  Each end of every
    range is validated on the campaign's FDD file (:func:`clearance.fdd.params.fdd_from_table`)
    with the other tuned variables all at their lower, then all at their upper ends: the FDD
    file's bounds are per key and its cross-field rules (the rod veto needs dft_dominance > 0,
    dft_dominance_confirmed <= dft_dominance) are monotone in a pair of keys, so this covers
    every combination (with both dominance factors tuned the confirmed one is capped at the
    other, :func:`clearance.tuning.nsga.decode_variables`).  An error names
    ``tuning.variables.KEY``.
    """
    vt = t.get("variables", {})
    if not isinstance(vt, Mapping):
        raise ConfigError("expected a table of KEY = [lo, hi]", source=source,
                          key="tuning.variables")
    check_keys(vt, VARIABLE_KEYS, source=source, prefix="tuning.variables.")
    out: list[tuple[str, float, float]] = []
    for name, v in vt.items():
        key = f"tuning.variables.{name}"
        if not isinstance(v, (list, tuple)) or len(v) != 2:
            raise ConfigError(f"expected [lo, hi], got {v!r}"[:200], source=source, key=key)
        lo, hi = (check_number(x, key=key, source=source) for x in v)
        if not lo < hi:
            raise ConfigError(f"expected [lo, hi] with lo < hi, got [{lo:g}, {hi:g}] (a fixed "
                              "value belongs in the FDD file)", source=source, key=key)
        out.append((name, float(lo), float(hi)))
    if not out:
        return ()
    if not has_theta:
        raise ConfigError("the DFT identification's parameters act on theta_det only: tuning "
                          "them needs [detection_time]", source=source, key="tuning.variables")
    for name, _, _ in out:
        if name != "a_id_mm" and fdd.identification != "selective":
            raise ConfigError(f"{name} is a parameter of the selective rule, which the FDD file "
                              f"does not use (identification = {fdd.identification!r})",
                              source=source, key=f"tuning.variables.{name}")
    ends = [(lo, hi) for _, lo, hi in out]
    for j, (name, lo, hi) in enumerate(out):
        for v in (lo, hi):
            for side in (0, 1):
                x = [e[side] for e in ends]
                x[j] = v
                vals = decode_variables(np.array([[0.5, 0.0, *x]]), out)
                cand = fdd._replace(**{n: float(a[0]) for n, a in vals.items()})
                try:
                    fdd_from_table(record_to_dict(cand), source=None, prefix="")
                except ConfigError as exc:
                    raise ConfigError(
                        f"[{lo:g}, {hi:g}] reaches {name} = {v:g}, which the FDD file does not "
                        f"accept: {exc}", source=source, key=f"tuning.variables.{name}"
                    ) from None
    return tuple(out)
