"""Search benchmark: methods x independent seeds on the criteria of a campaign (issue 13).

For every chosen criterion of a campaign file, every chosen search of the campaign (its
method and budget, optionally scaled) is run with ``--seeds`` independent seeds on the real
criterion (the campaign's plant, FDD, noise seeds and search space; nothing is written to a
results file).  The best-known value of a criterion is the most critical value any run found;
for each method the table gives each seed's value, how many seeds came within 1 % of the
best-known value, and the simulations (candidates x noise seeds) each needed to get there --
the convergence-reliability figures falsification benchmarks report.

Usage (from the repository root)::

    python scripts/bench_search.py campaigns/quick.toml --criteria theta_det/solid-1.5 \\
        --search-file scripts/bench_searches.toml --searches ga de16 de_rand ms sobol \\
        --seeds 5 [--scale 1.0] [--threshold 0.79] [--json OUT.json]

The ϑ_det criteria need J_th: ``--threshold`` (default: the FDD file's).  Budgets are the
campaign's; ``--scale`` multiplies population-free budgets (samples, evaluations, starts) and
generations.  This is a measurement tool: the shipped budgets are chosen from its output.

``--reevaluate K S`` also re-evaluates each run's K most critical distinct candidates with S
fresh noise draws, as a campaign's ``reevaluation`` stages do
(:func:`clearance.campaign.reevaluation_points`), and gives the same table for those values
(its best-known value is the best re-evaluated one).  With ``--reevaluate-wind W`` each
candidate is re-evaluated in W fresh turbulence realisations (its ``wind.seed`` replaced) x S
noise draws, and its value is the (q, c) order statistic over all W·S runs: the turbulence
treated as a random disturbance like the noise, not as a searched realisation.
``--fresh-wind`` (with ``--reevaluate K S``) draws each of the S runs in its own turbulence
realisation, exactly as a campaign's ``reevaluation = { ..., fresh_wind = true }`` does.
``--search-fresh-wind`` makes the searched criterion itself random in the realisation: no
``wind.seed`` variable, each of a candidate's noise draws in its own fresh realisation (what
the re-evaluation with ``fresh_wind`` does, now inside the search).
``--reevaluate-quantile Q`` makes the re-evaluation (and the confirmation) bound the Q
quantile; by default it is the criterion's campaign ``reevaluation = { ..., quantile }``, else
the campaign's ``noise_quantile``.
``--confirm C`` (with ``--reevaluate``) draws each run's re-evaluated best point once more
with C draws of its own (fresh noise, and a fresh turbulence realisation per draw with
``--fresh-wind``), none of which the run or its re-evaluation used, and gives the table for
those values too.  A re-evaluated best is the most critical of K estimates, each with its
own scatter, so it lies above its point's value (the winner's curse); the confirmed value is
an unbiased estimate of the point's (q, c) statistic, so its table says whether a search
found a point as critical as the best-known one rather than a lucky estimate.
``--search-noise-off`` (with ``--reevaluate``) searches the criterion without sensor noise
(the plant's ``rod_noise_std_mm`` = 0, one draw per candidate: the disturbance's share of the
criterion, deterministic for a given turbulence realisation) and re-evaluates the K most
critical candidates with the noise on: a search of the manoeuvres, gusts and flight points
that make the disturbance largest, at an eighth of the simulations per candidate.
``--combined R`` also scores the *campaign's* bound rather than one search: a campaign runs
every search of a criterion ``repeats`` = R times with independent seeds and takes the most
critical of their values.  With ``--seeds`` a multiple of R, campaign seed g combines seeds
gR .. gR + R - 1 of every chosen search; its value is the most critical of those runs' (own,
re-evaluated and confirmed) values, and the tables ``combined`` count how many of the
``seeds / R`` campaign seeds came within 1 % of the best-known value (the same pool of runs,
so the same best-known value).
``--common-noise W`` replaces the criterion by its common-random-numbers variant: every
candidate with the criterion's base noise seeds themselves and the turbulence realisation
``wind.seed`` restricted to 0..W-1.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import zlib
from pathlib import Path
from typing import Any

import clearance  # noqa: F401  (before numpy: keeps it off its AVX-512 kernels, README)

# isort: split
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from clearance.campaign import REACH, load_campaign  # noqa: E402
from clearance.search.optimizers import run_search  # noqa: E402


class BenchProblem:
    """A batch problem on a real criterion that records (simulations so far, value) of every
    new feasible point; no results file."""

    def __init__(self, criterion: Any, evaluator: Any):
        sp = criterion.space
        self.c, self.ev, self.space = criterion, evaluator, sp
        self.n_var, self.names = sp.n_var, list(sp.names)
        self.xl, self.xu, self.integrality = sp.xl, sp.xu, sp.integrality
        self.cache: dict[bytes, float] = {}
        self.trace: list[tuple[int, float]] = []
        self.sims = 0

    def constraint(self, X: np.ndarray) -> np.ndarray:
        return self.space.margin(X)

    def evaluate(self, X: np.ndarray) -> np.ndarray:
        X = self.space.check(np.atleast_2d(X))
        G = self.space.margin(X)
        keys = [x.tobytes() for x in X]
        todo = [i for i in range(len(X)) if G[i] <= 0.0 and keys[i] not in self.cache]
        uniq = []
        seen = set()
        for i in todo:
            if keys[i] not in seen:
                seen.add(keys[i])
                uniq.append(i)
        if uniq:
            e = self.ev(X[uniq])
            for k, i in enumerate(uniq):
                v = float(e.values[k]) if e.ok[k] else np.nan
                self.cache[keys[i]] = v
                if np.isfinite(v):
                    self.sims += len(self.c.noise_seeds)
                    self.trace.append((self.sims, v))
        F = np.empty(len(X))
        for i in range(len(X)):
            v = self.cache.get(keys[i], np.nan) if G[i] <= 0.0 else np.nan
            F[i] = (self.c.objective(v) if np.isfinite(v)
                    else self.c.infeasible_objective + max(G[i], 1e-6))
        return F


def _print_table(table: dict[str, Any]) -> None:
    for name, t in table.items():
        vs = ", ".join("—" if v is None else f"{v:.4g}" for v in t["values"])
        rs = ", ".join("—" if v is None else str(v) for v in t["reach_1pct"])
        print(f"  {name:<10} {t['method']:<24} within 1 %: {t['within_1pct']}/"
              f"{len(t['values'])}   values {vs}   simulations to 1 %: {rs}")


def _common_noise(c: Any, w: int) -> Any:
    """The common-random-numbers variant of criterion ``c`` (module docstring)."""
    import dataclasses

    from clearance.search.space import SearchSpace

    sp = SearchSpace(dataclasses.replace(c.space.spec, wind_seed_max=max(0, w - 1)),
                     c.space.envelope)
    return dataclasses.replace(c, space=sp, fresh_noise=False)


def _search_fresh_wind(c: Any) -> Any:
    """Criterion ``c`` with its turbulence realisation random inside the search (module
    docstring): the space without ``wind.seed``, every draw in a fresh realisation."""
    import dataclasses

    from clearance.search.space import SearchSpace

    sp = SearchSpace(dataclasses.replace(c.space.spec, wind_seed_max=0), c.space.envelope)
    return dataclasses.replace(c, space=sp, fresh_wind=True)


def _reevaluation_criterion(seed: int, c: Any, n: int, fresh_wind: bool = False,
                            quantile: float | None = None) -> Any:
    """``c`` with ``n`` re-evaluation noise seeds of the benchmark's own (fresh per point);
    with ``fresh_wind`` each draw in its own turbulence realisation, as a campaign's
    ``reevaluation = { ..., fresh_wind = true }`` (:attr:`Criterion.fresh_wind`)."""
    import dataclasses

    from clearance.search.criteria import noise_seed_set

    seq = np.random.SeedSequence([seed, zlib.crc32(f"bench/{c.name}/reevaluation".encode())])
    # a criterion whose realisation is random (wind_realisation = "random") has no searched
    # one to keep: its re-evaluation draws the realisation too
    out = dataclasses.replace(c, noise_seeds=noise_seed_set(seq, n), fresh_noise=True,
                              fresh_wind=bool(fresh_wind) or bool(c.fresh_wind))
    return out if quantile is None else dataclasses.replace(out, quantile=float(quantile))


def _reevaluate(prob: BenchProblem, c: Any, rc: Any, k: int, fdd: Any, plant: Any,
                runner: Any, winds: int = 0) -> dict[str, Any]:
    """The run's ``k`` most critical distinct candidates re-evaluated with ``rc`` (in ``winds``
    fresh turbulence realisations each when > 0, module docstring)."""
    from clearance.campaign import reevaluation_points
    from clearance.search.criteria import CriterionEvaluator
    from clearance.search.stage import row_dtype

    keys = [kk for kk, v in prob.cache.items() if np.isfinite(v)]
    rows = np.zeros(len(keys), row_dtype(c.space.n_var, 1))
    for i, kk in enumerate(keys):
        rows["x"][i] = np.frombuffer(kk, dtype=float)
        rows["objective"][i] = c.objective(prob.cache[kk])
    rows["feasible"] = 1
    rows["simulated"] = 1
    X = reevaluation_points(rows, c, k)
    if X.shape[0] == 0:
        return {"value": None, "simulations": 0}
    if winds > 0:
        return _reevaluate_winds(X, c, rc, winds, fdd, plant, runner)
    e = CriterionEvaluator(rc, plant, fdd, runner)(X)
    v = np.where(e.ok, e.values, -np.inf * c.sense)
    if not e.ok.any():
        return {"value": None, "simulations": 0}
    i = int(np.argmax(v) if c.sense > 0 else np.argmin(v))
    return {"value": float(v[i]), "simulations": int(e.ok.sum()) * len(rc.noise_seeds),
            "x": X[i].tolist()}


def _confirm(x: list[float], c: Any, cc: Any, fdd: Any, plant: Any, runner: Any
             ) -> float | None:
    """The criterion ``cc`` (``C`` confirmation draws of its own) at the point ``x``."""
    from clearance.search.criteria import CriterionEvaluator

    e = CriterionEvaluator(cc, plant, fdd, runner)(np.asarray([x], float))
    return float(e.values[0]) if e.ok[0] else None


def _reevaluate_winds(X: np.ndarray, c: Any, rc: Any, winds: int, fdd: Any, plant: Any,
                      runner: Any) -> dict[str, Any]:
    """:func:`_reevaluate` over ``winds`` fresh turbulence realisations per candidate: the
    (q, c) order statistic of all winds x noise draws of each candidate, the most critical."""
    import dataclasses

    from clearance.search.criteria import CriterionEvaluator

    names = list(c.space.names)
    if "wind.seed" not in names:
        raise SystemExit(f"{c.name}: no wind.seed variable to redraw (--reevaluate-wind)")
    j = names.index("wind.seed")
    rng = np.random.default_rng(zlib.crc32(f"bench/{c.name}/winds".encode()))
    Xw = np.repeat(X, winds, axis=0)
    Xw[:, j] = rng.integers(0, int(c.space.xu[j]) + 1, size=Xw.shape[0])
    e = CriterionEvaluator(rc, plant, fdd, runner)(Xw)
    sv = e.seed_values.reshape(X.shape[0], winds * len(rc.noise_seeds))
    ok = e.ok.reshape(X.shape[0], winds).all(axis=1)
    # the criterion's own order statistic, over all winds x noise draws of a candidate
    pooled = dataclasses.replace(rc, noise_seeds=tuple(range(1, sv.shape[1] + 1)))
    v = pooled.reduce(sv[ok])[0]
    best = (float(v.max()) if c.sense > 0 else float(v.min())) if v.size else None
    return {"value": best, "simulations": int(e.ok.sum()) * len(rc.noise_seeds)}


def _value_table(runs: list[dict[str, Any]], get: Any, known: float) -> dict[str, Any]:
    """Per search: the runs' values ``get(run)`` (re-evaluated or confirmed), how many lie
    within 1 % of ``known``, and the simulations (search + re-evaluation) of those that do."""
    table: dict[str, Any] = {}
    for r in runs:
        v = get(r)
        t = table.setdefault(r["search"], {"method": r["method"], "values": [],
                                           "reach_1pct": [], "within_1pct": 0})
        ok = v is not None and abs(v - known) <= REACH * abs(known)
        t["values"].append(v)
        t["reach_1pct"].append(r["simulations"] + r["reevaluated"]["simulations"]
                               if ok else None)
        t["within_1pct"] += ok
    return table


def _combined(runs: list[dict[str, Any]], sense: int, r: int, seeds: int, name: str
              ) -> dict[str, Any]:
    """The campaign-seed scores of ``--combined R`` (module docstring): per kind of value
    (own, re-evaluated, confirmed), each campaign seed's most critical value over its runs and
    how many came within 1 % of the best-known value of all runs."""
    kinds = {"value": lambda x: x.get("value"),
             "reevaluated": lambda x: (x.get("reevaluated") or {}).get("value"),
             "confirmed": lambda x: x.get("confirmed")}
    pick = max if sense > 0 else min
    out: dict[str, Any] = {"repeats": r, "campaign_seeds": seeds // r}
    for kind, get in kinds.items():
        allv = [get(x) for x in runs if get(x) is not None]
        if not allv:
            continue
        known = pick(allv)
        vals = []
        for g in range(seeds // r):
            v = [get(x) for x in runs if g * r <= x["k"] < (g + 1) * r and get(x) is not None]
            vals.append(pick(v) if v else None)
        ok = sum(v is not None and abs(v - known) <= REACH * abs(known) for v in vals)
        out[kind] = {"best_known": known, "values": vals, "within_1pct": ok}
        print(f"{name} combined ({kind}; {seeds // r} campaign seeds of {r} repeats of every "
              f"search): within 1 %: {ok}/{seeds // r} of {known:.6g}   values "
              + ", ".join("—" if v is None else f"{v:.4g}" for v in vals))
    return out


def _scaled(method: str, options: dict, scale: float) -> dict:
    from clearance.campaign import SEARCH_KEYS

    o = {k: v for k, v in options.items() if k not in SEARCH_KEYS}
    for k in ("generations", "samples", "evaluations", "starts", "iterations"):
        if k in o:
            o[k] = max(1, int(round(o[k] * scale)))
    return o


def _reach(trace: list[tuple[int, float]], best: float, sense: int) -> int | None:
    tol = REACH * max(abs(best), 1e-12)
    for sims, v in trace:
        if (v >= best - tol) if sense > 0 else (v <= best + tol):
            return sims
    return None


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("campaign")
    p.add_argument("--criteria", nargs="*", default=None, help="default: all")
    p.add_argument("--searches", nargs="*", default=None,
                   help="[search.NAME] tables of the campaign file to run on each criterion "
                        "(default: the criterion's own searches)")
    p.add_argument("--search-file", nargs="*", default=None, metavar="SEARCHES.toml",
                   help="files of further [search.NAME] tables (e.g. "
                        "scripts/bench_searches.toml)")
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--scale", type=float, default=1.0)
    p.add_argument("--threshold", type=float, default=None)
    p.add_argument("--json", default=None, metavar="OUT.json")
    p.add_argument("--known-out", default=None, metavar="KNOWN.toml",
                   help="with --reevaluate: append each criterion's most critical re-evaluated "
                        "point to this known-cases file (created if missing; a case already "
                        "there is not repeated), for a campaign's known_cases")
    p.add_argument("--reevaluate", nargs=2, type=int, default=None, metavar=("K", "S"),
                   help="re-evaluate each run's K best candidates with S fresh noise draws")
    p.add_argument("--reevaluate-wind", type=int, default=0, metavar="W",
                   help="with --reevaluate: W fresh turbulence realisations per candidate")
    p.add_argument("--fresh-wind", action="store_true",
                   help="with --reevaluate: each of the S draws in its own turbulence "
                        "realisation (the campaign's reevaluation fresh_wind = true)")
    p.add_argument("--search-fresh-wind", action="store_true",
                   help="search without a wind.seed variable, each noise draw of a candidate "
                        "in its own fresh turbulence realisation")
    p.add_argument("--reevaluate-quantile", type=float, default=None, metavar="Q",
                   help="with --reevaluate: the re-evaluation bounds the Q quantile (default: "
                        "the campaign's reevaluation quantile, else its noise_quantile)")
    p.add_argument("--confirm", type=int, default=0, metavar="C",
                   help="with --reevaluate: draw each run's re-evaluated best point once more "
                        "with C fresh draws (unbiased by the choice of the best)")
    p.add_argument("--search-noise-off", action="store_true",
                   help="with --reevaluate: search without sensor noise (one draw per "
                        "candidate), re-evaluate the best with it")
    p.add_argument("--combined", type=int, default=0, metavar="R",
                   help="also score campaign seeds: seeds gR..gR+R-1 of every chosen search "
                        "combined, as a campaign with repeats = R takes the most critical")
    p.add_argument("--common-noise", type=int, default=None, metavar="W",
                   help="common random numbers: the base noise seeds for every candidate, "
                        "wind.seed in 0..W-1")
    p.add_argument("--n-jobs", type=int, default=1,
                   help="loky workers (default 1: serial, in this process)")
    a = p.parse_args(argv)
    if a.search_noise_off and not a.reevaluate:
        p.error("--search-noise-off needs --reevaluate (the bound is taken with the noise on)")
    if a.combined and (a.combined < 1 or a.seeds % a.combined):
        p.error(f"--combined {a.combined}: --seeds ({a.seeds}) must be a multiple of it")
    from clearance.search.criteria import CriterionEvaluator
    from clearance.search.parallel import BatchRunner

    camp = load_campaign(a.campaign)
    from clearance.campaign import SearchConfig, parse_searches, search_box
    from clearance.config import load_toml

    tables = parse_searches(load_toml(a.campaign).get("search", {}), a.campaign)
    for extra in a.search_file or []:  # more [search.NAME] tables, same schema
        tables.update(parse_searches(load_toml(extra).get("search", {}), extra))
    known_cases: list = []
    out: dict[str, Any] = {"campaign": a.campaign, "seeds": a.seeds, "scale": a.scale,
                           "criteria": {}}
    backend = "serial" if a.n_jobs == 1 else "loky"
    with BatchRunner(camp.plant, backend=backend, n_jobs=a.n_jobs) as runner:
        for cc in camp.criteria:
            c = cc.criterion
            if a.criteria and c.name not in a.criteria:
                continue
            if a.common_noise is not None:
                c = _common_noise(c, a.common_noise)
            if a.search_fresh_wind:
                if c.space.spec.wind_max == 0:
                    raise SystemExit(f"{c.name}: --search-fresh-wind needs a turbulence class")
                c = _search_fresh_wind(c)
            elif a.fresh_wind and (not a.reevaluate or ("wind.seed" not in c.space.names
                                                          and not c.fresh_wind)):
                raise SystemExit(f"{c.name}: --fresh-wind needs --reevaluate and a "
                                 "turbulence class (a wind.seed variable)")
            # the re-evaluation's quantile: the option, else the campaign's own for this
            # criterion (reevaluation = { ..., quantile = Q }), else the criterion's
            rq = a.reevaluate_quantile if a.reevaluate_quantile else cc.reeval_quantile
            rc = (_reevaluation_criterion(camp.seed, c, a.reevaluate[1], a.fresh_wind, rq)
                  if a.reevaluate else None)
            if a.confirm and (rc is None or a.reevaluate_wind):
                raise SystemExit("--confirm needs --reevaluate (and not --reevaluate-wind)")
            conf_c = (_reevaluation_criterion(camp.seed + 1, c, a.confirm, a.fresh_wind, rq)
                      if a.confirm else None)
            fdd = camp.fdd
            if c.kind == "detection_time" and a.threshold is not None:
                fdd = fdd._replace(threshold=float(a.threshold))
            runs = []
            chosen = [s for s in cc.searches if s.repeat == 1
                      and (not a.searches or s.name in a.searches)]
            for name in a.searches or []:  # any [search.NAME] of the file, on this criterion
                if name in tables and name not in [s.name for s in chosen]:
                    opts = dict(tables[name][1])
                    if "bounds" in opts:  # the search's own box, as the campaign checks it
                        opts["bounds"] = search_box(c.space, opts["bounds"], a.campaign,
                                                    f"search.{name}.bounds", c.name)
                    chosen.append(SearchConfig(name, tables[name][0], opts))
            for s in chosen:
                for k in range(a.seeds):
                    seed = int(np.random.SeedSequence(
                        [camp.seed, zlib.crc32(f"bench/{c.name}/{s.name}".encode()), k])
                        .generate_state(1, np.uint32)[0])
                    # --search-noise-off: the disturbance's share (no noise, one draw), as a
                    # campaign's sensor_noise = false search
                    cs = c.without_sensor_noise() if a.search_noise_off else c
                    prob = BenchProblem(cs, CriterionEvaluator(cs, camp.plant, fdd, runner))
                    prob.xl, prob.xu = s.box(c.space)  # a [search.NAME] table's bounds
                    t0 = time.perf_counter()
                    o = run_search(s.method, prob, _scaled(s.method, s.options, a.scale), seed)
                    vals = [v for _, v in prob.trace]
                    best = (max(vals) if c.sense > 0 else min(vals)) if vals else None
                    run = {"search": s.name, "method": s.method, "seed": seed, "k": k,
                           "value": best, "simulations": prob.sims,
                           "seconds": time.perf_counter() - t0, "trace": prob.trace,
                           "message": o.message}
                    if rc is not None:
                        run["reevaluated"] = _reevaluate(prob, c, rc, a.reevaluate[0], fdd,
                                                         camp.plant, runner,
                                                         a.reevaluate_wind)
                        if conf_c is not None and "x" in run["reevaluated"]:
                            run["confirmed"] = _confirm(run["reevaluated"]["x"], c, conf_c,
                                                        fdd, camp.plant, runner)
                    runs.append(run)
                    extra = (f", re-evaluated {run['reevaluated']['value']!r}"
                             if rc is not None else "")
                    if "confirmed" in run:
                        extra += f", confirmed {run['confirmed']!r}"
                    print(f"{c.name} {s.name} seed {k}: {best!r} ({prob.sims} simulations"
                          f"{extra})", file=sys.stderr, flush=True)
            vals = [r["value"] for r in runs if r["value"] is not None]
            if not vals:
                continue
            known = max(vals) if c.sense > 0 else min(vals)
            table = {}
            for r in runs:
                r["reach_1pct"] = _reach(r.pop("trace"), known, c.sense)
                t = table.setdefault(r["search"], {"method": r["method"], "values": [],
                                                   "reach_1pct": [], "within_1pct": 0})
                t["values"].append(r["value"])
                t["reach_1pct"].append(r["reach_1pct"])
                t["within_1pct"] += r["reach_1pct"] is not None
            out["criteria"][c.name] = {"best_known": known, "searches": table, "runs": runs}
            print(f"\n{c.name}: best known {known:.6g}")
            _print_table(table)
            if rc is not None:
                rv = [r["reevaluated"]["value"] for r in runs
                      if r["reevaluated"]["value"] is not None]
                rknown = max(rv) if c.sense > 0 else min(rv)
                rtable = _value_table(runs, lambda r: r["reevaluated"]["value"], rknown)
                out["criteria"][c.name].update(reevaluated_best_known=rknown,
                                               reevaluated=rtable)
                winds = (f"{a.reevaluate_wind} fresh turbulence realisations x "
                         if a.reevaluate_wind else
                         "a fresh turbulence realisation per draw, " if a.fresh_wind else "")
                print(f"{c.name} re-evaluated ({a.reevaluate[0]} points x {winds}"
                      f"{a.reevaluate[1]} draws): best known {rknown:.6g}")
                _print_table(rtable)
            cv = [r.get("confirmed") for r in runs if r.get("confirmed") is not None]
            if cv:
                cknown = max(cv) if c.sense > 0 else min(cv)
                ctable = _value_table(runs, lambda r: r.get("confirmed"), cknown)
                out["criteria"][c.name].update(confirmed_best_known=cknown, confirmed=ctable)
                print(f"{c.name} confirmed (each run's re-evaluated best with {a.confirm} "
                      f"fresh draws): best known {cknown:.6g}")
                _print_table(ctable)
            if a.combined:
                out["criteria"][c.name]["combined"] = _combined(runs, c.sense, a.combined,
                                                                a.seeds, c.name)
            if a.known_out and rc is not None:
                known_cases.append(_known_case(runs, c, rc, a, rknown))
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=2), encoding="utf-8")
    if a.known_out and known_cases:
        _write_known(a.known_out, [k for k in known_cases if k is not None])
    return 0


def _known_case(runs: list, c, rc, a, rknown: float):
    """The ``[[case]]`` table of the run whose re-evaluated best is ``rknown``."""
    from clearance.campaign.known import case_table

    for r in runs:
        re_ = r.get("reevaluated") or {}
        if re_.get("value") == rknown and "x" in re_:
            x = np.asarray(re_["x"], float)
            scen = c.space.scenario_tables(x[None, :], int(rc.noise_seeds[0]))[0]
            return case_table(c.name, c.space.names, x, scen, rknown,
                              f"bench {r['search']} seed {r['k']}",
                              "scripts/bench_search.py " + " ".join(sys.argv[1:]))
    return None


def _write_known(path: str, cases: list) -> None:
    from clearance.campaign.known import write_known

    n = write_known(path, cases, keep_existing=True)
    print(f"{n['added']} known cases added to {path} ({n['cases']} cases)", file=sys.stderr)


if __name__ == "__main__":
    sys.exit(main())
