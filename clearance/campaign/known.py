"""Known worst cases: a regression set that every run of a campaign simulates again beside its
searches (``[campaign] known_cases = "FILE.toml"``).

Why
---
A worst-case search is a lower bound of the criterion's worst case: a search that misses a
worst case an earlier run found is not evidence that the worst case went away.  Measured in
the cruise clearance: the same campaign with 0.3 % higher threshold (the J_f search with twice
the generations) sent both ϑ_det DE searches of each case elsewhere, and its Table 1 came out
lower (solid 7 Hz 0.770 against 1.120) while the first run's exported worst cases, simulated
at the new threshold, still gave 1.120 (README, "Known worst cases").  So the campaign keeps
the worst cases of earlier runs in a file and re-simulates them in every run: a criterion's
bound is never below a known worst case of its class, and a search that does not come within
the spread tolerance of a known case is *beaten* by it (the warning of
:func:`clearance.search.validation.compare_searches`, a failure under ``--strict``).

File format (``clearance export-known RESULTS.h5 -o FILE.toml [--merge]`` writes it)::

    [[case]]
    criterion = "theta_det/solid-7"      # a criterion of the campaign
    value = 1.12                         # its value when found (a record, not used)
    found_in = "..."                     # where it was found (a record)
    note = "..."                         # optional
    x = { "flight.vcas_kt" = 250.0, ... }     # the search vector, by variable name
    [case.scenario]                      # the scenario (clearance simulate's tables)
    flight = { ... }
    ...

A case is simulated at ``x`` exactly when ``x`` names exactly the criterion's variables and
decodes to the stored scenario (flight point, errors, manoeuvre, wind, fault; the turbulence
seed and the run table are not compared: a re-evaluated case's scenario carries the fresh
realisation of its worst draw) -- then the known stage reproduces the values of the run that
found it bit for bit.  Otherwise (another campaign's space, e.g. other bounds or manoeuvre
kinds) the scenario is encoded into the criterion's space
(:meth:`clearance.search.space.SearchSpace.encode`); a scenario outside the criterion's class
or the envelope is an error naming the case.

Each criterion with cases gets a stage ``known`` (method ``"known"``, run before its searches;
with a re-evaluation, ``known.reeval``): its points are evaluated like any search's (the
criterion's noise draws) and re-evaluated like any search's, and the stored options hold the
points, so the stage's integrity check (and ``clearance verify``) compares the stored rows with
them.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from clearance.config import check_keys, did_you_mean, loads_toml, read_text
from clearance.errors import ConfigError

__all__ = [
    "KNOWN_METHOD",
    "KNOWN_STAGE",
    "KnownCase",
    "KnownCases",
    "case_points",
    "case_table",
    "known_points",
    "load_known",
    "merge_cases",
    "parse_known",
    "write_known",
]

#: Stage name and method of a criterion's known worst cases.
KNOWN_STAGE = "known"
KNOWN_METHOD = "known"
CASE_KEYS = ("criterion", "value", "stage", "found_in", "note", "x", "scenario")
#: Scenario tables compared between ``x`` decoded and the stored scenario.
_COMPARED = ("flight", "errors", "maneuver", "wind", "fault")


@dataclasses.dataclass(frozen=True)
class KnownCase:
    """One known worst case (``[[case]]`` number ``index``, from 1, of the file)."""

    index: int
    criterion: str
    scenario: dict[str, Any]
    x: dict[str, float]
    value: float | None = None
    stage: str = ""
    found_in: str = ""
    note: str = ""


@dataclasses.dataclass(frozen=True)
class KnownCases:
    """The parsed file: its cases, its text (embedded in the results) and its source."""

    cases: tuple[KnownCase, ...]
    text: str
    source: str

    def of(self, criterion: str) -> list[KnownCase]:
        return [c for c in self.cases if c.criterion == criterion]

    def check_criteria(self, names: Sequence[str]) -> None:
        """ConfigError for a case whose criterion is not one of ``names``."""
        for c in self.cases:
            if c.criterion not in names:
                raise ConfigError(f"unknown criterion {c.criterion!r}"
                                  f"{did_you_mean(c.criterion, list(names))} (the campaign's: "
                                  f"{', '.join(names)})", source=self.source,
                                  key=f"case[{c.index}].criterion")


def load_known(path: str | Path) -> KnownCases:
    """Read and validate a known-cases file (see the module docstring)."""
    text = read_text(path)
    return parse_known(loads_toml(text, str(path)), text=text, source=str(path))


def parse_known(data: Mapping[str, Any], *, text: str = "", source: str = "<known cases>"
                ) -> KnownCases:
    """Validate a known-cases file given as nested dict; ConfigError naming the key."""
    check_keys(data, ("case",), source=source)
    raw = data.get("case", [])
    if not isinstance(raw, list):
        raise ConfigError("expected [[case]] tables", source=source, key="case")
    cases = []
    for i, t in enumerate(raw, start=1):
        key = f"case[{i}]"
        if not isinstance(t, Mapping):
            raise ConfigError("expected a table", source=source, key=key)
        check_keys(t, CASE_KEYS, required=("criterion", "scenario"), source=source,
                   prefix=f"{key}.")
        crit = t["criterion"]
        if not isinstance(crit, str) or not crit:
            raise ConfigError("expected a criterion name (J_f, J_d, theta_det/<case>, ...)",
                              source=source, key=f"{key}.criterion")
        scen = t["scenario"]
        if not isinstance(scen, Mapping):
            raise ConfigError("expected a table of scenario tables (flight, errors, maneuver, "
                              "wind, fault, run)", source=source, key=f"{key}.scenario")
        x = t.get("x", {})
        if not isinstance(x, Mapping) or not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                for v in x.values()):
            raise ConfigError("expected a table of VARIABLE = number", source=source,
                              key=f"{key}.x")
        value = t.get("value")
        if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))):
            raise ConfigError(f"expected a number, got {value!r}", source=source,
                              key=f"{key}.value")
        for k in ("stage", "found_in", "note"):
            if not isinstance(t.get(k, ""), str):
                raise ConfigError("expected a string", source=source, key=f"{key}.{k}")
        cases.append(KnownCase(index=i, criterion=crit, scenario=_plain(scen),
                               x={str(k): float(v) for k, v in x.items()},
                               value=None if value is None else float(value),
                               stage=str(t.get("stage", "")), found_in=str(t.get("found_in", "")),
                               note=str(t.get("note", ""))))
    return KnownCases(tuple(cases), text, source)


def _plain(v: Any) -> Any:
    if isinstance(v, Mapping):
        return {str(k): _plain(w) for k, w in v.items()}
    if isinstance(v, list):
        return [_plain(w) for w in v]
    return v


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, Mapping) and isinstance(b, Mapping):
        return set(a) == set(b) and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, bool) or isinstance(b, bool) or isinstance(a, str) or isinstance(b, str):
        return a == b
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        return math.isclose(float(a), float(b), rel_tol=1e-9, abs_tol=1e-12)
    return a == b


def _decodes_to(space: Any, x: np.ndarray, scenario: Mapping[str, Any]) -> bool:
    """Whether ``x`` decodes to ``scenario`` (the compared tables; no turbulence seed)."""
    try:
        mine = space.scenario_tables(x[None, :], 0)[0]
    except ValueError:
        return False
    for k in _COMPARED:
        a, b = dict(mine.get(k, {})), dict(scenario.get(k, {}))
        if k == "wind":
            a.pop("seed", None)
            b.pop("seed", None)
        if not _same(a, b):
            return False
    return True


def known_points(known: KnownCases, criterion: Any) -> np.ndarray:
    """The points of ``criterion``'s known cases in its space, shape (k, n_var), distinct, in
    file order (see the module docstring for when ``x`` is used as it stands).

    Raises
    ------
    ConfigError
        A case whose scenario is invalid, outside the criterion's class or outside the
        envelope Π, naming the case.
    """
    out: list[np.ndarray] = []
    seen: set[bytes] = set()
    for _c, x in case_points(known, criterion):
        b = np.ascontiguousarray(x).tobytes()
        if b not in seen:
            seen.add(b)
            out.append(x)
    return np.array(out, float).reshape(-1, criterion.space.n_var)


def case_points(known: KnownCases, criterion: Any) -> list[tuple[KnownCase, np.ndarray]]:
    """Each known case of ``criterion`` with its point (n_var,), in file order (two cases may
    share a point); the errors of :func:`known_points`."""
    from clearance.simulation.scenario import ScenarioBatch, parse_scenario

    space = criterion.space
    out: list[tuple[KnownCase, np.ndarray]] = []
    for c in known.of(criterion.name):
        key = f"case[{c.index}]"
        x = None
        if c.x and list(c.x) == list(space.names):
            cand = np.array([c.x[n] for n in space.names], float)
            try:
                space.check(cand)
            except ValueError:
                cand = None
            if cand is not None and _decodes_to(space, cand, c.scenario):
                x = cand
        if x is None:
            tables = {k: v for k, v in c.scenario.items() if k != "files"}
            scen = parse_scenario(tables, source=f"{known.source}: {key}.scenario")
            try:
                x = space.encode(ScenarioBatch.from_scenarios([scen]))[0]
                x = space.check(space.quantize(x))[0]
            except ValueError as exc:
                raise ConfigError(f"{c.criterion}: the case is not in the criterion's class "
                                  f"({exc}); remove it or widen the class",
                                  source=known.source, key=f"{key}.scenario") from None
        if float(space.margin(x[None, :])[0]) > 0.0:
            raise ConfigError(f"{c.criterion}: the case's flight point lies outside the "
                              "envelope Π", source=known.source, key=f"{key}.scenario.flight")
        out.append((c, x))
    return out


def case_table(criterion: str, names: Sequence[str], x: np.ndarray, scenario: Mapping,
               value: float, stage: str, found_in: str, note: str = "") -> dict[str, Any]:
    """One ``[[case]]`` table (what :func:`parse_known` reads back)."""
    t: dict[str, Any] = {"criterion": criterion, "value": float(value), "stage": stage,
                         "found_in": found_in}
    if note:
        t["note"] = note
    t["x"] = {n: float(v) for n, v in zip(names, np.asarray(x, float))}
    t["scenario"] = {k: v for k, v in _plain(scenario).items() if k != "files"}
    return t


def merge_cases(old: Sequence[Mapping[str, Any]], new: Sequence[Mapping[str, Any]]
                ) -> tuple[list[dict[str, Any]], int]:
    """``old`` followed by the tables of ``new`` that are not already there (same criterion
    and scenario); returns the list and the number added."""
    out = [dict(t) for t in old]
    added = 0
    for t in new:
        if any(o.get("criterion") == t["criterion"]
               and _same(_strip(o.get("scenario", {})), _strip(t["scenario"])) for o in out):
            continue
        out.append(dict(t))
        added += 1
    return out, added


#: First lines of every known-cases file this package writes.
KNOWN_HEADER = ("Known worst cases: every run of a campaign naming this file in [campaign]\n"
                "known_cases simulates them again beside its searches "
                "(clearance.campaign.known).")


def write_known(path: str | Path, new: Sequence[Mapping[str, Any]], *, keep_existing: bool,
                overwrite: bool = False, note: str = "") -> dict[str, int]:
    """Write the ``[[case]]`` tables ``new`` (:func:`case_table`) to the known-cases file
    ``path`` (atomically), after its existing cases when ``keep_existing`` (the file is read
    and validated first; a case already there is not repeated, :func:`merge_cases`).  Without
    ``keep_existing`` an existing file is refused unless ``overwrite``.  ``note`` is added to
    the header.  Returns the counts ``added``, ``kept`` and ``cases``."""
    from clearance.config import check_writable, dict_to_toml, tomllib, write_text_file

    path = Path(path)
    old: list[dict[str, Any]] = []
    if keep_existing and path.exists():
        old = list(tomllib.loads(load_known(path).text).get("case", []))
    elif not overwrite:
        check_writable([path], overwrite=False)
    cases, added = merge_cases(old, new)
    header = KNOWN_HEADER + (f"\n{note}" if note else "")
    write_text_file(path, dict_to_toml({"case": cases}, header=header),
                    overwrite=overwrite or keep_existing)
    return {"added": added, "kept": len(old), "cases": len(cases)}


def _strip(s: Mapping[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in s.items() if k in _COMPARED}
