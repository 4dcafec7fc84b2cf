"""Running a campaign: :func:`run_campaign` writes every stage of every criterion, the
worst cases, the threshold and the results into one results file, incrementally and
resumably.

The pieces a tuning campaign reuses for its verification clearances are public:
:func:`open_for_run`, :func:`warm_up`, :func:`run_criterion`, :func:`derive_threshold`,
:func:`write_results`, :func:`resolve_parallel`.
"""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import socket
import sys
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from clearance.campaign.baseline import run_baseline
from clearance.campaign.reader import (
    RESULTS_KIND,
    inspect_clearance,
    open_read,
    stage_attrs,
)
from clearance.campaign.rules import compare_rules
from clearance.campaign.spec import (
    KNOWN_TEXT_ATTR,
    REACH,
    REPEATED_METHODS,
    Campaign,
    CriterionConfig,
    reeval_stage,
)
from clearance.config import (
    finite_or_none,
)
from clearance.errors import ConfigError, StorageError
from clearance.io import layout
from clearance.search.criteria import (
    CriterionEvaluator,
)
from clearance.search.optimizers import (
    OPTIMIZERS,
    expected_evaluations,
    run_search,
)
from clearance.simd import numpy_simd_pinned

_num = finite_or_none

__all__ = [
    "NullBar",
    "SCHEDULER_ENV",
    "best_note",
    "campaign_cost",
    "config_hashes",
    "derive_threshold",
    "now_utc",
    "open_for_run",
    "process_tree_cpu_s",
    "re_search_stats",
    "reach_count",
    "reeval_reach",
    "reevaluation_points",
    "run_reevaluation",
    "resolve_parallel",
    "run_campaign",
    "run_criterion",
    "warm_up",
    "write_results",
]


class NullBar:
    def update(self, n: int) -> None:
        pass

    def close(self, note: str = "") -> None:
        pass


def _texts(campaign: Campaign) -> dict[str, str]:
    out = {"campaign_toml": campaign.text, "fdd_toml": campaign.fdd_text}
    for part, text in campaign.plant.texts:
        out[f"plant_toml_{part}"] = text
    if campaign.known is not None:
        out[KNOWN_TEXT_ATTR] = campaign.known.text
    return out


def _root_attrs(campaign: Campaign) -> dict[str, Any]:
    import numba

    a: dict[str, Any] = {
        "campaign_name": campaign.name, "campaign_source": campaign.source,
        "campaign_seed": int(campaign.seed), "host": socket.gethostname(),
        "python_version": sys.version.split()[0], "numpy_version": np.__version__,
        "numba_version": numba.__version__, "platform": platform.platform(),
        "numpy_avx512_off": bool(numpy_simd_pinned()),
        "stages": campaign.stage_names(), "criteria": [c.name for c in campaign.criteria],
        "started_utc": now_utc(), "resumes": 0, "smoke_test": bool(campaign.smoke_test),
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


def now_utc() -> str:
    import datetime as dt

    return dt.datetime.now(dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


def open_for_run(path: Path, campaign: Campaign, resume: bool, overwrite: bool, say):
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
                             "last_resumed_utc": now_utc()})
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
            return NullBar()
        return ProgressBar(label, total, stream=stream)

    # everything that can be refused is checked before the output file is touched
    par = campaign.parallel
    backend, sched = resolve_parallel(campaign, scheduler,
                                      allow_scheduler_from_file=allow_scheduler_from_file)
    rf = open_for_run(path, campaign, resume, overwrite, say)
    if rf is None:
        return inspect_clearance(path)
    t0 = time.perf_counter()
    cpu0 = process_tree_cpu_s()
    cost = campaign_cost(campaign)
    say(f"campaign {campaign.name}: {len(campaign.stage_names())} stages, at most "
        f"{sum(cost.values()) / 1e6:.4g} M scenario-steps of 10 ms ({campaign.source})")
    if not numpy_simd_pinned():
        print("clearance: warning: numpy runs its AVX-512 kernels (imported before clearance, "
              "or NPY_DISABLE_CPU_FEATURES set otherwise): the results can differ from those "
              "of another CPU and from the goldens (README, \"Reproducible on any x86-64 "
              "CPU\")", file=sys.stderr)
    try:
        warm_up(campaign, say)
        with BatchRunner(campaign.plant, backend=backend, n_jobs=par.n_jobs, scheduler=sched,
                         min_chunk=par.min_chunk) as runner:
            rf.write_attrs("/", {"parallel_backend": backend,
                                 "parallel_workers": int(runner.n_workers)})
            threshold, warnings = run_criteria(rf, campaign, runner, bar, say)
            write_results(rf, campaign, threshold, warnings)
            if campaign.baseline is not None:
                run_baseline(rf, campaign.baseline, say)
            write_run_time(rf, t0, cpu0)
            rf.mark_complete()
    finally:
        rf.close()
    return inspect_clearance(path)


def run_criteria(rf: Any, campaign: Campaign, runner: Any, bar: Callable,
                 say: Callable[[str], None]) -> tuple[dict[str, Any], list[str]]:
    """Every criterion of the campaign in order (:func:`run_criterion`); the timed ones
    (ϑ_det, frequency error) at the threshold J_th derived (:func:`derive_threshold`) once
    J_f and J_d are known.  Returns (the threshold record, the warnings)."""
    warnings: list[str] = []
    threshold = None
    for cc in campaign.criteria:
        timed = cc.criterion.kind in ("detection_time", "frequency_error")
        if timed and threshold is None:
            threshold = derive_threshold(rf, campaign, say)
        fdd = campaign.fdd
        if timed:
            fdd = fdd._replace(threshold=float(threshold["threshold"]))
        warnings += run_criterion(rf, campaign, cc, fdd, runner, bar, say)
    if threshold is None:
        threshold = derive_threshold(rf, campaign, say, final=True)
    return threshold, warnings


def write_run_time(rf: Any, t0: float, cpu0: float | None) -> None:
    """The run's end time, wall-clock and CPU seconds (since ``t0``, ``cpu0``) and core
    utilisation into the root attributes."""
    elapsed = float(time.perf_counter() - t0)
    cpu = process_tree_cpu_s()
    util = ((cpu - cpu0) / (elapsed * (os.cpu_count() or 1))
            if cpu is not None and cpu0 is not None and elapsed > 0 else None)
    rf.write_attrs("/", {"finished_utc": now_utc(), "elapsed_s": elapsed,
                         "cpu_s": float(cpu - cpu0) if util is not None else np.nan,
                         "cores": int(os.cpu_count() or 1),
                         "core_utilisation": float(util) if util is not None
                         else np.nan})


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
        steps = int(round(c.space.max_duration_s() / campaign.fdd.ts_s))
        per = len(c.noise_seeds) * steps
        for s in cc.searches:
            out[f"{c.name}/{s.name}"] = (expected_evaluations(s.method, s.method_options, c.space)
                                         * len(cc.stage_criterion(s.name).noise_seeds) * steps)
        if cc.validation:
            out[f"{c.name}/validation"] = cc.validation * per
        if cc.reevaluated:
            steps = int(round(c.space.max_duration_s() / campaign.fdd.ts_s))
            re = cc.reevaluation_points * len(cc.reeval_noise_seeds) * steps
            for st, method, _c in cc.stage_plan():
                if method == "reevaluation":
                    out[f"{c.name}/{st}"] = re
    return out


def warm_up(campaign: Campaign, say) -> None:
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
        **({"bound_noise_draws": len(cc.reeval_noise_seeds),
            "bound_quantile": float(cc.reeval_criterion.quantile),
            "bound_rank": int(cc.reeval_criterion.rank),
            "bound_fresh_wind": bool(cc.reeval_fresh_wind)} if cc.reevaluated else {}),
    }


def _stage_warnings(rf: Any, cc: CriterionConfig) -> list[str]:
    """The warnings of criterion ``cc``'s stored stages: diverged runs, ϑ_det misses within
    the run, untrimmable points."""
    c = cc.criterion
    cg = layout.criterion_group(c.name)
    warnings: list[str] = []
    for s in [st for st, _m, _c in cc.stage_plan()]:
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
    return warnings


def run_criterion(rf: Any, campaign: Campaign, cc: CriterionConfig, fdd: Any, runner: Any,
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
    re_eval = (CriterionEvaluator(cc.reeval_criterion, campaign.plant, fdd, runner)
               if cc.reevaluated else None)
    done: list[tuple[str, str, float | None]] = []
    ran = False  # a stage (re)computed now: the worst case is taken again

    def reevaluated(src: str) -> float | None:
        # the value of stage src's re-evaluation (run now unless complete); None when src
        # has no feasible point to re-evaluate
        nonlocal ran
        if stage_attrs(rf, f"{cg}/{src}").get("best_index", -1) < 0:
            return None
        g = f"{cg}/{reeval_stage(src)}"
        a = recheck_on_resume(rf, g, c.space, say)
        if a.get("status") != "complete":
            ran = True
            a = run_reevaluation(rf, cc, f"{cg}/{src}", g, re_eval, bar)
        return a.get("best_value") if a.get("best_index", -1) >= 0 else None

    for s in cc.searches:
        g = f"{cg}/{s.name}"
        a = recheck_on_resume(rf, g, c.space, say)
        if a.get("status") != "complete":
            ran = True
            total = expected_evaluations(s.method, s.method_options, c.space)
            pb = bar(f"{c.name}/{s.name}", total)
            sc = cc.stage_criterion(s.name)  # without sensor noise for sensor_noise = false
            ev = evaluator if sc is c else CriterionEvaluator(sc, campaign.plant, fdd, runner)
            prob = RecordedProblem(sc, ev, rf, g, progress=pb, box=s.box(c.space), attrs={
                "method": s.method, "options_json": json.dumps(s.options, sort_keys=True),
                "seed": int(cc.search_seeds[s.name])})
            out = run_search(s.method, prob, s.method_options, cc.search_seeds[s.name])
            a = prob.finish(out)
            pb.close(best_note(a))
        own = a.get("best_value") if a.get("best_index", -1) >= 0 else None
        done.append((s.name, s.method, reevaluated(s.name) if cc.reevaluated else own))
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
            pb.close(best_note(a))
        if cc.reevaluated:  # the validation's most critical points, re-evaluated alike
            reevaluated("validation")
            g = f"{cg}/{reeval_stage('validation')}"
        rows = stage_rows(rf, g)
        vals = rows["value"][rows["feasible"] == 1]
        report = exceedance_report(vals, search_bound, c.sense,
                                   campaign.spread_tolerance if cc.reevaluated else 0.0)
        if cc.reevaluated:  # K points selected from the sample: no 3/n bound
            report["p95_upper"] = None
            head = (f"the {report['n']} most critical of the validation's {cc.validation} "
                    f"points re-evaluated with {len(cc.reeval_noise_seeds)} fresh noise draws"
                    + (" (each in a fresh turbulence realisation)" if cc.reeval_fresh_wind
                       else "")
                    + (f", bounding their {cc.reeval_quantile:g} quantile"
                       if cc.reeval_quantile is not None else ""))
            report["n"] = int(cc.validation)  # the sample's size; its worst re-evaluated
            report["text"] = (
                f"{head}: worst {report['worst']:.6g}, not more critical than the search "
                f"bound {search_bound:.6g} beyond {campaign.spread_tolerance:.0%}"
                if report["exceedances"] == 0 else
                f"{head}: {report['exceedances']} EXCEED the search bound {search_bound:.6g} "
                f"(worst {report['worst']:.6g}): the searches missed the worst case")
        done.append(("validation", "validation", report["worst"]))
    warnings = compare_searches(c.name, c.sense, done,
                                campaign.spread_tolerance if cc.reevaluated else 0.0)
    warnings += _stage_warnings(rf, cc)
    if report is not None and report["exceedances"] > 0:
        warnings.append(f"{c.name}: validation: {report['text']}")
    # the criterion's worst case over all its stages (the validation included; of a
    # re-evaluated criterion, over the re-evaluation stages)
    best_stage, best_val = None, None
    for name, _m, v in done:
        if v is not None and (best_val is None or c.worse(v, best_val)):
            best_stage, best_val = name, v
    if cc.reevaluated and best_stage is not None:
        best_stage = reeval_stage(best_stage)
    rs = re_search_stats(rf, cc, float(best_val), campaign.spread_tolerance, campaign.known)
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
    compare_rules(rf, campaign, cc, fdd, runner, say, recompute=ran)
    return warnings


def reevaluation_points(rows: np.ndarray, criterion: Any, k: int) -> np.ndarray:
    """The ``k`` most critical distinct feasible candidates of a stage's rows, most critical
    first (ties in row order): shape (<= k, n_var).

    A search's best value is the most critical of many noisy estimates (an order statistic
    of S noise draws per candidate), so it is biased by the selection; the re-evaluation
    simulates these candidates again with fresh draws (:attr:`CriterionConfig.reeval_criterion`).
    """
    if rows is None or len(rows) == 0:
        return np.zeros((0, criterion.space.n_var))
    ok = np.flatnonzero((rows["feasible"] == 1) & (rows["simulated"] == 1))
    order = ok[np.argsort(rows["objective"][ok], kind="stable")]
    out, seen = [], set()
    for i in order:
        key = np.asarray(rows["x"][i], float).tobytes()
        if key in seen:
            continue
        seen.add(key)
        out.append(np.asarray(rows["x"][i], float))
        if len(out) == int(k):
            break
    return np.array(out, float).reshape(-1, criterion.space.n_var)


def run_reevaluation(rf: Any, cc: CriterionConfig, src_group: str, group: str, evaluator: Any,
                     bar: Callable) -> dict[str, Any]:
    """Stage ``group``: the :func:`reevaluation_points` of the complete stage ``src_group``
    simulated with the re-evaluation noise seeds (one batch per 64 points); returns its
    summary attributes.

    Its method is ``"reevaluation"`` with options ``points``, ``noise_seeds``,
    ``samples`` (the number of points taken) and ``fresh_wind`` (when true), so that the
    stage checks (:func:`clearance.search.stage.check_stage`) know how many rows it must
    hold.
    """
    from clearance.search.stage import RecordedProblem, stage_rows

    rc = cc.reeval_criterion
    X = reevaluation_points(stage_rows(rf, src_group), rc, cc.reevaluation_points)
    name = group.rsplit("/", 1)[-1]
    pb = bar(f"{cc.name}/{name}", X.shape[0])
    opts = dict(cc.reeval_options(), samples=int(X.shape[0]))
    prob = RecordedProblem(rc, evaluator, rf, group, progress=pb, attrs={
        "method": "reevaluation", "options_json": json.dumps(opts, sort_keys=True),
        "seed": 0, "source": src_group.rsplit("/", 1)[-1]})
    for i in range(0, X.shape[0], 64):
        prob.evaluate(X[i:i + 64])
    a = prob.finish()
    pb.close(best_note(a))
    return a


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
        # the worst stage's criterion: with fresh_wind the draws also redraw the turbulence
        res = noise_check(cc.stage_criterion(stage), np.asarray(sa["best_x"], float), bound,
                          cc.noise_check,
                          cc.noise_check_seed, runner, fdd)
        rf.write_attrs(g, {"json": json.dumps(res), "status": "complete"})
        rf.flush()
        a = stage_attrs(rf, g)
    res = json.loads(a["json"])
    b = res["beyond_bound"]
    what = ("noise and turbulence draws" if cc.stage_criterion(stage).fresh_wind
            else "noise draws")
    say(f"{c.name}: noise check at the worst case, {res['draws']} fresh {what}: "
        f"{b['count']} beyond the bound ({100 * b['fraction']:.2f} %, 95 % CI "
        f"{100 * b['ci95'][0]:.2f}-{100 * b['ci95'][1]:.2f} %; the stated quantile allows "
        f"{100 * (res['expected_at_most'] or 0):.0f} %)")
    if not res["consistent"]:
        return [f"{c.name}: noise check: {100 * b['fraction']:.2f} % of fresh {what} at the "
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


def reeval_reach(rows: np.ndarray | None, rrows: np.ndarray | None, bound: float, sense: int,
                 n_seeds: int, n_reeval: int, reach: float = REACH) -> int | None:
    """Simulations a re-evaluated search needed to come within ``reach`` of ``bound``: those of
    the search up to the first candidate whose re-evaluation is within ``reach`` of the bound,
    plus the re-evaluation's ``n_reeval``; None when no re-evaluated candidate is."""
    if rows is None or rrows is None or len(rrows) == 0:
        return None
    ok = rrows["feasible"] == 1
    v = np.where(ok, rrows["value"], -np.inf if sense > 0 else np.inf)
    tol = reach * max(abs(float(bound)), 1e-12)
    hit = np.flatnonzero((v >= bound - tol) if sense > 0 else (v <= bound + tol))
    if hit.size == 0:
        return None
    first = {}
    for i, x in enumerate(np.asarray(rows["x"], float)):
        first.setdefault(x.tobytes(), i)
    cum = np.cumsum(rows["simulated"])
    at = min(first[np.asarray(rrows["x"][j], float).tobytes()] for j in hit)
    return int(cum[at]) * int(n_seeds) + int(n_reeval)


def re_search_stats(rf: Any, cc: CriterionConfig, bound: float, tolerance: float,
                    known: Any = None) -> dict[str, Any]:
    """The independent searches of a criterion against its final ``bound``: each search's
    value and the simulations it needed to come within 1 % of the bound (``reach``), the
    relative spread (max − min)/|bound| of their values, the tolerance and, when the spread
    exceeds it (or only one search ran), the warning; with the campaign's ``known`` cases
    (:class:`clearance.campaign.known.KnownCases`), each case of the criterion (``known``:
    its number in the file, the value recorded when it was found, where, and its value in
    this run)."""
    from clearance.search.stage import stage_rows

    c = cc.criterion
    S = len(c.noise_seeds)
    out = []
    for s in cc.searches:
        g = layout.stage_group(c.name, s.name)
        a = stage_attrs(rf, g)
        rows = stage_rows(rf, g)
        v = _num(a.get("best_value")) if a.get("best_index", -1) >= 0 else None
        sims = int(rows["simulated"].sum()) * S if rows is not None else 0
        reach = reach_count(rows, bound, c.sense, S) if rows is not None else None
        rec: dict[str, Any] = {"stage": s.name, "method": s.method, "repeat": s.repeat,
                               "seed": int(cc.search_seeds[s.name])}
        if cc.reevaluated:  # the search's value is that of its re-evaluated candidates
            rg = layout.stage_group(c.name, reeval_stage(s.name))
            ra, rrows = stage_attrs(rf, rg), stage_rows(rf, rg)
            rec["search_value"] = v
            v = _num(ra.get("best_value")) if ra.get("best_index", -1) >= 0 else None
            n_re = (int(rrows["simulated"].sum()) * len(cc.reeval_noise_seeds)
                    if rrows is not None else 0)
            sims += n_re
            reach = reeval_reach(rows, rrows, bound, c.sense, S, n_re)
        rec.update({"value": v, "simulations": sims, "reach_1pct": reach})
        out.append(rec)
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
    res = {"searches": out, "spread_of": [r["stage"] for r in pool], "spread": spread,
           "tolerance": float(tolerance), "reached": reached, "n": len(pool),
           "reevaluated": bool(cc.reevaluated), "warning": warning}
    if known is not None and known.of(c.name):
        res["known"] = _known_case_values(rf, cc, known)
    return res


def _known_case_values(rf: Any, cc: CriterionConfig, known: Any) -> list[dict[str, Any]]:
    """Each known case of the criterion: its number, recorded value, where it was found, and
    its value in this run (of its re-evaluation when the criterion is re-evaluated)."""
    from clearance.campaign.known import KNOWN_STAGE, case_points
    from clearance.search.stage import stage_rows

    name = reeval_stage(KNOWN_STAGE) if cc.reevaluated else KNOWN_STAGE
    rows = stage_rows(rf, layout.stage_group(cc.name, name))
    vals: dict[bytes, float] = {}
    if rows is not None:
        for r in rows:
            if r["feasible"] == 1:
                vals[np.ascontiguousarray(np.asarray(r["x"], float)).tobytes()] = float(
                    r["value"])
    return [{"case": c.index, "recorded": c.value, "found_in": c.found_in,
             "found_stage": c.stage,
             "value": vals.get(np.ascontiguousarray(x).tobytes())}
            for c, x in case_points(known, cc.criterion)]


def best_note(a: Mapping[str, Any]) -> str:
    if a.get("best_index", -1) < 0:
        return "no feasible point"
    return f"worst {a['best_value']:.6g}"


def _worst_case(rf: Any, campaign: Campaign, cc: CriterionConfig, fdd: Any, stage: str,
                say) -> None:
    """Simulate the criterion's worst case again with time histories and store it."""
    from clearance.simulation.engine import simulate
    from clearance.simulation.result import TimeHistory

    g = layout.worst_group(cc.name)
    if stage_attrs(rf, g).get("status") == "complete":
        return
    c = cc.stage_criterion(stage)  # a re-evaluation stage's runs have its noise seeds
    sa = rf.read_attrs(layout.stage_group(c.name, stage))
    x = np.asarray(sa["best_x"], float)
    seed_idx = int(sa["best_worst_seed"])
    noise_seed = int(c.seeds_of(x[None, :])[0, seed_idx])
    batch = c.batch(x[None, :], [[noise_seed]])
    res = simulate(batch, campaign.plant, fdd, history=[0])
    replay = float(c.scenario_values(res)[0])
    stored = float(sa["best_value"])
    if replay != stored:
        say(f"WARNING: {c.name}: the worst case replays to {replay!r}, stored {stored!r}")
    scen = c.scenario(x, noise_seed)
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


def derive_threshold(rf: Any, campaign: Campaign, say, final: bool = False) -> dict[str, Any]:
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


def write_results(rf: Any, campaign: Campaign, thr: dict, warnings: list[str]) -> None:
    from clearance.search.noise import run_statistics
    from clearance.search.stage import stage_rows

    if thr.get("negative_gap"):
        warnings = warnings + [f"NEGATIVE DETECTION GAP J_d - J_f = {thr['gap']:.6g}"]
    for cc in campaign.criteria:
        c = cc.criterion
        if c.kind == "frequency_error":
            warnings += _write_frequency_error(rf, c.name, cc)
        if cc.validation <= 0:
            continue
        rows = stage_rows(rf, layout.stage_group(c.name, layout.VALIDATION))
        if rows is None:
            continue
        ok = rows["feasible"] == 1
        if c.kind in ("frequency_error", "detection_time"):
            # per run over the fresh validation runs: a wrong bin (frequency error 1) or a
            # late identification (theta_det > 1), with its Clopper-Pearson interval
            lim = 0.5 if c.kind == "frequency_error" else 1.0 + 1e-12
            st = run_statistics(rows["seed_values"][ok], float(rf.read_attrs(
                layout.criterion_group(c.name))["search_bound"]), lim, +1)
            st["violation_per_run"] = "wrong bin" if c.kind == "frequency_error" else \
                "theta_det > 1"
            rf.write_attrs(layout.result_group(c.name), {"run_statistics_json": json.dumps(st)})
            k = st["beyond_threshold"]["count"]
            # a Table 1 point below A_req(f) is reported (its statistics stored), not required
            if k and cc.case.required:
                lo, hi = st["beyond_threshold"]["ci95"]
                warnings.append(f"{c.name}: {k} of {st['runs']} fresh validation runs "
                                f"{'named in a WRONG BIN' if lim == 0.5 else 'LATE (ϑ > 1)'} "
                                f"({100 * k / st['runs']:.3g} %, 95 % interval "
                                f"[{100 * lo:.3g}, {100 * hi:.3g}] %)")
            continue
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
            "identified": ident, "required": bool(cc.case.required),
            "a_req_mm": (float(cc.case.below_a_req_mm) if cc.case.below_a_req_mm is not None
                         else np.nan),
            "violation": bool(v > 1.0 and cc.case.required)})
        if not cc.case.required:
            # a Table 1 point below A_req(f): reported beside the paper's, not a requirement
            continue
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
    tol = cc.criterion.edge_tolerance
    off = summ.get("frequency_offset")
    required = cc.case.required
    rf.write_attrs(layout.result_group(name), {
        "type": cc.case.kind, "frequency_hz": float(w["frequency_hz"]),
        "amplitude_mm": float(w["amplitude_mm"]), "frequency_error": v,
        "identified_hz": float(ident_hz) if ident_hz is not None else np.nan,
        "identified": bool(w["identified"]),
        "false_identification": bool(summ.get("false_identification", False)),
        "frequency_offset": float(off) if off is not None else np.nan,
        "edge_tolerance": float(tol) if tol is not None else np.nan,
        "required": bool(required),
        "violation": bool(v > 0.0 and required)})
    if v > 0.0:
        named = (f"named {ident_hz:g} Hz" if ident_hz is not None and w["identified"]
                 else "not identified")
        if off is not None:
            named += f", {100 * float(off):.3g} % outside its bin"
        if tol is not None:
            named += f" (tolerance {100 * float(tol):g} %)"
        if not required:
            return []
        return [f"{name}: a {float(w['frequency_hz']):g} Hz OFC of the class is {named} "
                "(wrong frequency bin: a violation)"]
    return []
