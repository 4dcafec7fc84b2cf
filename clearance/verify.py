"""``clearance verify RESULTS.h5``: does a results file hold what its searches computed?

Checks, in order (each a record ``{check, ok, detail}``; the first failed one is the file's
verdict):

1. **Configuration texts.** The SHA-256 of every embedded text (campaign, FDD, plant parts)
   equals the hash stored beside it when the run started (``config_sha256_json``), and the
   campaign text, parsed again with the stored plant and FDD texts, gives the stored stages,
   criteria and seeds (``seeds_json``, each criterion's ``noise_seeds``).
2. **Stage integrity** of every search and validation stage
   (:func:`clearance.search.stage.check_stage`): the points its method and budget imply, and
   each stage's stored options and seed are the campaign's.
3. **Stored bounds against the stored evaluations.** Each stage's ``best_value`` is the most
   critical of its rows; each criterion's ``value`` the most critical of its stages (the
   validation included) and ``search_bound`` that of its searches; ``/results`` holds those
   values, the gap and J_th = J_f + κ (J_d − J_f) (derived threshold), and ϑ_det per case.
4. **Worst cases re-simulated.** Every stored worst case (its x and noise seed) is simulated
   again with the run's plant and FDD (the threshold the criterion used): the value must be
   the stored one bit for bit, and x must be the row of the stage it names.
5. **A random sample of stored evaluations re-simulated** (``sample`` simulated rows over all
   stages, all noise seeds each): value, per-seed values and worst seed bit for bit.

Re-simulation uses the compiled kernel in-process; results are bit for bit those of any
backend and worker count (:mod:`clearance.search.parallel`).  A tuning campaign's file is
checked the same way for every verification clearance it holds (each iteration's and the
paper design's), with the FDD parameters and the fresh seeds of that clearance, and the
integrity of its growth searches is checked too.
"""

from __future__ import annotations

import hashlib
import json
import tempfile
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from clearance.campaign.spec import KNOWN_TEXT_ATTR
from clearance.errors import StorageError
from clearance.io import layout

__all__ = ["format_verify", "verify_results"]


class _Checks:
    def __init__(self) -> None:
        self.items: list[dict[str, Any]] = []

    def add(self, check: str, ok: bool, detail: str = "") -> bool:
        self.items.append({"check": check, "ok": bool(ok), "detail": detail})
        return bool(ok)

    @property
    def first_failure(self) -> dict[str, Any] | None:
        return next((c for c in self.items if not c["ok"]), None)


def _same(a: Any, b: Any) -> bool:
    """Bit-for-bit equality of numbers or arrays (NaN equals NaN)."""
    a, b = np.asarray(a), np.asarray(b)
    if a.shape != b.shape:
        return False
    if a.dtype.kind == "f" or b.dtype.kind == "f":
        return bool(np.array_equal(a.astype(float), b.astype(float), equal_nan=True))
    return bool(np.array_equal(a, b))


def _write_configs(root: dict[str, Any], fdd_text: str, tmp: Path) -> tuple[Path, Path]:
    """The stored plant and FDD texts as files (the plant table's relative paths kept)."""
    from clearance.config import tomllib

    pdir = tmp / "a" / "b" / "c"  # deep enough for "../" part paths
    pdir.mkdir(parents=True)
    plant_text = root.get("plant_toml_plant")
    if not isinstance(plant_text, str):
        raise StorageError("the file holds no plant configuration text (plant_toml_plant)")
    (pdir / "plant.toml").write_text(plant_text, encoding="utf-8")
    try:
        table = tomllib.loads(plant_text)["plant"]
    except (tomllib.TOMLDecodeError, KeyError) as exc:
        raise StorageError(f"the stored plant text is not a plant file ({exc})") from None
    for part, rel in table.items():
        text = root.get(f"plant_toml_{part}")
        if isinstance(text, str):
            f = (pdir / str(rel)).resolve()
            f.parent.mkdir(parents=True, exist_ok=True)
            f.write_text(text, encoding="utf-8")
    fdd = tmp / "fdd.toml"
    fdd.write_text(fdd_text, encoding="utf-8")
    return pdir / "plant.toml", fdd


def _campaign_of(root: dict[str, Any], fdd_text: str, tuning: bool, tmp: Path) -> Any:
    """The campaign of the stored texts (plant and FDD from the stored texts)."""
    from clearance.campaign import parse_campaign
    from clearance.config import tomllib

    text = root.get("campaign_toml")
    if not isinstance(text, str):
        raise StorageError("the file holds no campaign text (campaign_toml)")
    plant, fdd = _write_configs(root, fdd_text, tmp)
    data = tomllib.loads(text)
    c = dict(data.get("campaign", {}))
    c["plant"], c["fdd"] = str(plant), str(fdd)
    known_text = root.get(KNOWN_TEXT_ATTR)
    if isinstance(known_text, str):  # the known worst cases the run simulated
        (tmp / "known.toml").write_text(known_text, encoding="utf-8")
        c["known_cases"] = str(tmp / "known.toml")
    data["campaign"] = c
    src = f"{root.get('campaign_source', '<stored campaign>')} (stored text)"
    if tuning:
        from clearance.tuning.campaign import parse_tuning_campaign

        return parse_tuning_campaign(data, text=text, source=src, base_dir=tmp).campaign
    return parse_campaign(data, text=text, source=src, base_dir=tmp)


def _check_texts(root: dict[str, Any], ck: _Checks) -> None:
    texts = {k: v for k, v in root.items()
             if (k in ("campaign_toml", "fdd_toml", KNOWN_TEXT_ATTR)
                 or k.startswith("plant_toml_"))}
    stored = root.get("config_sha256_json")
    if not isinstance(stored, str):
        ck.add("config hashes", False, "the file stores no hashes of its configuration texts "
               "(config_sha256_json): written by an older clearance, its texts cannot be "
               "checked")
        return
    want = json.loads(stored)
    for k in sorted(set(want) | set(texts)):
        if k not in texts:
            ck.add(f"config text {k}", False, f"text {k} is missing (its hash is stored)")
            return
        if k not in want:
            ck.add(f"config text {k}", False, f"text {k} has no stored hash")
            return
        h = hashlib.sha256(str(texts[k]).encode("utf-8")).hexdigest()
        if h != want[k]:
            ck.add(f"config text {k}", False, f"embedded text {k} does not match its stored "
                   f"SHA-256 ({h[:12]}... != {want[k][:12]}...): it was altered")
            return
    ck.add("config hashes", True, f"{len(texts)} texts match their SHA-256")


def _verify_clearance(view: Any, root: dict[str, Any], camp: Any, ck: _Checks, label: str,
                      sample: int, rng: np.random.Generator, say: Callable[[str], None]) -> int:
    """Checks 1 (structure), 2-5 of one clearance (a file, or a sub-tree of a tuning file);
    returns the number of re-simulated evaluations."""
    from clearance.config import tomllib
    from clearance.fdd.params import fdd_from_table
    from clearance.search.parallel import BatchRunner

    pre = f"{label}: " if label else ""
    va = view.read_attrs("/")
    if not _check_structure(va, root, camp, ck, pre, label):
        return 0
    fdd_text = va.get("fdd_toml", root.get("fdd_toml"))
    fdd0 = fdd_from_table(tomllib.loads(fdd_text)["fdd"], source="fdd_toml")
    n_resim = 0
    with BatchRunner(camp.plant, backend="serial") as runner:
        for cc in camp.criteria:
            c = cc.criterion
            cg = layout.criterion_group(c.name)
            if not view.has(cg):
                ck.add(f"{pre}{c.name}", False, f"{pre}{c.name}: not in the file (unfinished run)")
                continue
            ca = view.read_attrs(cg)
            if not _same(ca.get("noise_seeds", []), np.asarray(c.noise_seeds, np.int64)):
                ck.add(f"{pre}{c.name} noise seeds", False,
                       f"{pre}{c.name}: stored noise seeds differ from the campaign's")
                continue
            fdd = fdd0._replace(threshold=float(ca.get("threshold_used", fdd0.threshold)))
            rows_of = _check_stages(view, cc, ck, pre)
            if rows_of is None:
                continue
            worst = _check_bound(cc, ca, rows_of, ck, pre)
            if worst is None:
                continue
            ok, n = _check_worst(view, cc, camp, fdd, rows_of, worst, ck, pre)
            n_resim += n
            if ok and sample > 0:
                n_resim += _check_sample(c, camp, fdd, runner, rows_of, sample, rng, ck, pre,
                                         cc.stage_criterion)
    _check_results(view, camp, ck, pre)
    return n_resim


def _check_structure(va: Mapping[str, Any], root: Mapping[str, Any], camp: Any, ck: _Checks,
                     pre: str, label: str) -> bool:
    """Check 1: the stored stage list, criteria and (of a file) seeds are the campaign
    text's."""
    if list(va.get("stages", [])) != camp.stage_names():
        ck.add(f"{pre}stages", False, f"{pre}the stored stage list is not the campaign text's")
        return False
    if list(va.get("criteria", [])) != [cc.name for cc in camp.criteria]:
        ck.add(f"{pre}criteria", False, f"{pre}the stored criteria are not the campaign text's")
        return False
    if not label:
        seeds = json.loads(root.get("seeds_json", "{}"))
        for cc in camp.criteria:
            s = seeds.get(cc.name, {})
            if (list(s.get("noise", [])) != list(cc.criterion.noise_seeds)
                    or dict(s.get("searches", {})) != dict(cc.search_seeds)):
                ck.add(f"seeds {cc.name}", False, f"the stored seeds of {cc.name} are not "
                       "those of the campaign text")
                return False
    return True


def _planned_stages(cc: Any) -> list[tuple[str, str, dict[str, Any], int]]:
    """``(stage, method, options, seed)`` of every search, validation and re-evaluation stage
    of ``cc`` (a re-evaluation's options without ``samples``, which its source decides)."""
    opts = {s.name: (s.method, s.options, cc.search_seeds[s.name]) for s in cc.searches}
    opts["validation"] = ("validation", {"samples": cc.validation}, cc.validation_seed)
    stages = []
    for name, method, _crit in cc.stage_plan():
        if method == "reevaluation":
            stages.append((name, method, cc.reeval_options(), 0))
        else:
            stages.append((name, *opts[name]))
    return stages


def _check_stages(view: Any, cc: Any, ck: _Checks, pre: str) -> dict[str, np.ndarray] | None:
    """Check 2 and the stage half of check 3 for every stage of criterion ``cc``: the stored
    rows of each stage, or None when one of them fails."""
    from clearance.search.stage import stage_best, stage_problems, stage_rows

    c = cc.criterion
    cg = layout.criterion_group(c.name)
    rows_of: dict[str, np.ndarray] = {}
    stages = _planned_stages(cc)
    for sname, method, opts, seed in stages:
        g = f"{cg}/{sname}"
        where = f"{pre}{c.name}/{sname}"
        if not view.has(g) or view.read_attrs(g).get("status") != "complete":
            ck.add(where, False, f"{where}: stage not complete")
            continue
        sa = view.read_attrs(g)
        stored_opts = json.loads(sa.get("options_json", "{}")) if method != "validation" else {}
        if method == "reevaluation":
            stored_opts.pop("samples", None)
        if str(sa.get("method")) != method or int(sa.get("seed", -1)) != int(seed) or (
                method != "validation" and stored_opts != dict(opts)):
            ck.add(where, False, f"{where}: stored method, options or seed are not "
                   "the campaign text's")
            continue
        probs = stage_problems(view, g, c.space)
        if probs:
            ck.add(where, False, f"{where}: stage integrity: {'; '.join(probs)}")
            continue
        rows = stage_rows(view, g)
        if method == "reevaluation" and not _reevaluates_its_source(cc, sname, rows, rows_of):
            ck.add(where, False, f"{where}: its points are not the "
                   f"{cc.reevaluation_points} most critical distinct candidates of stage "
                   f"{sname.rsplit('.', 1)[0]}")
            continue
        b = stage_best(rows, c)
        bv = None if b is None else float(rows["value"][b])
        if b is None or not _same(sa.get("best_value"), bv) or int(
                sa.get("best_index", -1)) != b:
            ck.add(where, False, f"{where}: stored best {sa.get('best_value')!r} "
                   f"(row {sa.get('best_index')}) is not the most critical stored "
                   f"evaluation ({bv!r}, row {b})")
            continue
        ck.add(where, True, f"{len(rows)} points, best {bv!r}")
        rows_of[sname] = rows
    return rows_of if len(rows_of) == len(stages) else None


def _reevaluates_its_source(cc: Any, stage: str, rows: np.ndarray,
                            rows_of: dict[str, np.ndarray]) -> bool:
    """Whether the points of re-evaluation ``stage`` are exactly the
    :func:`~clearance.campaign.runner.reevaluation_points` of its (already checked) source."""
    from clearance.campaign.runner import reevaluation_points
    from clearance.campaign.spec import reeval_source

    src = rows_of.get(str(reeval_source(stage)))
    if src is None:
        return False
    want = reevaluation_points(src, cc.criterion, cc.reevaluation_points)
    have = np.asarray(rows["x"], float).reshape(len(rows), -1)
    return want.shape == have.shape and bool(np.array_equal(want, have))


def _check_bound(cc: Any, ca: Mapping[str, Any], rows_of: dict[str, np.ndarray], ck: _Checks,
                 pre: str) -> float | None:
    """Check 3 of a criterion: its stored value and search bound are the most critical of its
    stages' bests; returns the value, or None when the check fails."""
    from clearance.campaign.spec import reeval_source
    from clearance.search.stage import stage_best

    c = cc.criterion
    stage_vals = []
    for sname, method, _opts, _seed in _planned_stages(cc):
        if cc.reevaluated and method != "reevaluation":
            continue  # a re-evaluated criterion's bound is that of its re-evaluations
        rows = rows_of[sname]
        src = reeval_source(sname) if method == "reevaluation" else sname
        stage_vals.append((src != "validation", float(rows["value"][stage_best(rows, c)])))
    worst = None
    for _is_search, v in stage_vals:
        if worst is None or c.worse(v, worst):
            worst = v
    searched = [v for is_s, v in stage_vals if is_s]
    sb = max(searched) if c.sense > 0 else min(searched)
    if not _same(ca.get("value"), worst) or not _same(ca.get("search_bound"), sb):
        ck.add(f"{pre}{c.name} bound", False,
               f"{pre}{c.name}: stored value {ca.get('value')!r} / search bound "
               f"{ca.get('search_bound')!r} are not those of the stored evaluations "
               f"({worst!r} / {sb!r})")
        return None
    ck.add(f"{pre}{c.name} bound", True, f"value {worst!r}")
    return worst


def _check_worst(view: Any, cc: Any, camp: Any, fdd: Any, rows_of: dict[str, np.ndarray],
                 worst: float, ck: _Checks, pre: str) -> tuple[bool, int]:
    """Check 4: the stored worst case is a row of the stage it names and re-simulates (with
    that stage's criterion) to the stored value and bound; returns (passed, simulations run)."""
    from clearance.simulation.engine import simulate

    c = cc.criterion
    wg = layout.worst_group(c.name)
    if not view.has(wg) or view.read_attrs(wg).get("status") != "complete":
        ck.add(f"{pre}{c.name}/worst", False, f"{pre}{c.name}: worst case not stored")
        return False, 0
    wa = view.read_attrs(wg)
    srows = rows_of.get(str(wa.get("stage")))
    x = np.asarray(wa.get("x"), float)
    idx = int(wa.get("index", -1))
    if srows is None or not (0 <= idx < len(srows)) or not _same(srows["x"][idx], x):
        ck.add(f"{pre}{c.name}/worst", False, f"{pre}{c.name}: the stored worst case "
               f"is not row {idx} of stage {wa.get('stage')}")
        return False, 0
    ns = int(wa.get("noise_seed", -1))
    batch = cc.stage_criterion(str(wa.get("stage"))).batch(x[None, :], [[ns]])
    wfdd = fdd._replace(threshold=float(wa.get("threshold", fdd.threshold)))
    res = simulate(batch, camp.plant, wfdd, history=[0])
    got = float(c.scenario_values(res)[0])
    if not (_same(got, wa.get("value")) and _same(got, worst)):
        ck.add(f"{pre}{c.name}/worst", False,
               f"{pre}{c.name}: the stored worst case re-simulates to {got!r}, "
               f"stored {wa.get('value')!r} (bound {worst!r})")
        return False, 1
    ck.add(f"{pre}{c.name}/worst", True, f"re-simulated: {got!r}")
    return True, 1


def _check_sample(c: Any, camp: Any, fdd: Any, runner: Any, rows_of: dict[str, np.ndarray],
                  sample: int, rng: np.random.Generator, ck: _Checks, pre: str,
                  crit_of: Callable[[str], Any] | None = None) -> int:
    """Check 5: ``sample`` stored evaluations re-simulated (value, per-seed values and worst
    seed bit for bit); returns the number re-simulated."""
    from clearance.search.criteria import CriterionEvaluator

    crit_of = crit_of or (lambda _s: c)
    pool = [(s, i) for s, r in rows_of.items()
            for i in np.flatnonzero((r["simulated"] == 1) & (r["feasible"] == 1))]
    k = min(sample, len(pool))
    pick = [pool[j] for j in sorted(rng.choice(len(pool), k, replace=False))]
    if not pick:
        return 0
    by_crit: dict[int, tuple[Any, list[tuple[str, int]]]] = {}
    for s, i in pick:  # each stage's runs with the noise seeds of its own criterion
        sc = crit_of(s)
        by_crit.setdefault(id(sc), (sc, []))[1].append((s, i))
    for sc, part in by_crit.values():
        X = np.array([rows_of[s]["x"][i] for s, i in part], float)
        ev = CriterionEvaluator(sc, camp.plant, fdd, runner)(X)
        for j, (s, i) in enumerate(part):
            r = rows_of[s][i]
            if not (_same(ev.values[j], r["value"])
                    and _same(ev.seed_values[j], r["seed_values"])
                    and int(ev.worst_seed[j]) == int(r["worst_seed"])):
                ck.add(f"{pre}{c.name} sample", False,
                       f"{pre}{c.name}/{s}: evaluation row {i} re-simulates "
                       f"to {float(ev.values[j])!r}, stored {float(r['value'])!r}")
                return k
    ck.add(f"{pre}{c.name} sample", True, f"{k} stored evaluations re-simulated bit for bit")
    return k


def _check_grow_stages(rf: Any, camp: Any, ck: _Checks) -> None:
    """Integrity of the growth searches of a tuning file (recorded stages of their own)."""
    from clearance.search.stage import stage_problems
    from clearance.tuning.campaign import iteration_numbers

    n = 0
    for it in iteration_numbers(rf):
        base = layout.grow_group(it)
        if not rf.has(base):
            continue
        for gen in rf.list(base):
            for k in rf.list(f"{base}/{gen}"):
                for cc in camp.criteria:
                    g = f"{base}/{gen}/{k}/{cc.name}"
                    if not rf.has(f"{g}/evaluations"):
                        continue
                    if rf.read_attrs(g).get("status") != "complete":
                        continue  # an interrupted growth search: resumed by --resume
                    probs = stage_problems(rf, g, cc.criterion.space)
                    if probs:
                        ck.add(f"growth {g}", False, f"{g}: stage integrity: "
                               f"{'; '.join(probs)}")
                        return
                    n += 1
    ck.add("growth searches", True, f"{n} growth search stages whole")


def _check_results(view: Any, camp: Any, ck: _Checks, pre: str) -> None:
    if not view.has(layout.RESULTS):
        ck.add(f"{pre}results", False, f"{pre}no /results (unfinished run)")
        return
    ra = view.read_attrs(layout.RESULTS)
    vals = {}
    for cc in camp.criteria:
        g = layout.criterion_group(cc.name)
        vals[cc.name] = float(view.read_attrs(g)["value"]) if view.has(g) else None
    for k in ("J_f", "J_d"):
        if k in vals and not _same(ra.get(k), vals[k]):
            ck.add(f"{pre}results {k}", False, f"{pre}/results {k} = {ra.get(k)!r}, the "
                   f"criterion's value is {vals[k]!r}")
            return
    jf, jd = vals.get("J_f"), vals.get("J_d")
    if jf is not None and jd is not None:
        if not _same(ra.get("gap"), jd - jf):
            ck.add(f"{pre}results gap", False, f"{pre}/results gap {ra.get('gap')!r} != "
                   f"J_d - J_f = {jd - jf!r}")
            return
        if ra.get("threshold_mode") == "derived" and not _same(
                ra.get("threshold"), jf + camp.kappa * (jd - jf)):
            ck.add(f"{pre}results J_th", False, f"{pre}/results J_th {ra.get('threshold')!r} "
                   f"!= J_f + kappa (J_d - J_f) = {jf + camp.kappa * (jd - jf)!r}")
            return
    for cc in camp.criteria:
        if cc.criterion.kind != "detection_time":
            continue
        rg = layout.result_group(cc.name)
        if not view.has(rg) or not _same(view.read_attrs(rg).get("theta_det"), vals[cc.name]):
            ck.add(f"{pre}results {cc.name}", False, f"{pre}/results ϑ_det of {cc.name} is "
                   "not the criterion's value")
            return
    ck.add(f"{pre}results", True, "J_f, J_d, gap, J_th and ϑ_det as the stages give them")


def verify_results(path: str | Path, sample: int = 32, seed: int | None = None,
                   say: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Verify a campaign (or tuning campaign) results file (see the module docstring).

    Parameters
    ----------
    path
        The results file.
    sample
        Stored evaluations re-simulated per criterion (besides every worst case).
    seed
        Seed of the random sample (default: fresh entropy; the seed used is returned).
    say
        Progress messages.

    Returns
    -------
    dict
        ``file``, ``ok``, ``first_mismatch`` (text or None), ``checks`` (list of
        ``{check, ok, detail}``), ``resimulated`` (count), ``sample_seed``.
    """
    from clearance.results import open_results

    say = say or (lambda m: None)
    path = Path(path)
    if seed is None:
        seed = int(np.random.SeedSequence().generate_state(1, np.uint32)[0])
    rng = np.random.default_rng(np.random.SeedSequence(int(seed)))
    ck = _Checks()
    n = 0
    with open_results(path) as r, tempfile.TemporaryDirectory() as tmp:
        rf, root = r.file, r.root
        _check_texts(root, ck)
        tuning = r.is_tuning
        views: list[tuple[str, Any, str]] = []
        if tuning:
            from clearance.io.view import SubTree
            from clearance.tuning.campaign import PAPER_VERIFICATION, iteration_numbers

            for it in iteration_numbers(rf):
                p = layout.verification_group(it)
                if rf.has(p):
                    views.append((f"iteration {it} verification", SubTree(rf, p), p))
            if rf.has(PAPER_VERIFICATION):
                views.append(("paper design verification", SubTree(rf, PAPER_VERIFICATION),
                              PAPER_VERIFICATION))
            if not views:
                ck.add("verifications", False, "the tuning file holds no verification "
                       "clearance yet")
        else:
            views.append(("", rf, "/"))
        for k, (label, view, _p) in enumerate(views):
            va = view.read_attrs("/")
            fdd_text = va.get("fdd_toml", root.get("fdd_toml"))
            if not isinstance(fdd_text, str):
                ck.add(f"{label} fdd", False, f"{label}: no FDD text stored")
                continue
            say(f"verifying {label or path}")
            d = Path(tmp) / str(k)
            d.mkdir()
            camp = _campaign_of(root, fdd_text, tuning, d)
            if tuning:  # as clearance.tuning.campaign verifies a design: fresh seeds
                import dataclasses

                from clearance.campaign import with_fresh_seeds

                camp = with_fresh_seeds(dataclasses.replace(camp, threshold="fdd"),
                                        "verification", _p)
            n += _verify_clearance(view, root, camp, ck, label, int(sample), rng, say)
        if tuning and views:
            _check_grow_stages(rf, camp, ck)
    first = ck.first_failure
    return {"file": str(path), "ok": first is None,
            "first_mismatch": None if first is None else first["detail"],
            "checks": ck.items, "resimulated": n, "sample_seed": int(seed)}


def format_verify(out: dict[str, Any]) -> str:
    """The printed outcome of ``clearance verify``."""
    lines = []
    for c in out["checks"]:
        lines.append(f"{'ok  ' if c['ok'] else 'FAIL'}  {c['check']}: {c['detail']}")
    lines.append(f"{out['resimulated']} simulations re-run (sample seed {out['sample_seed']})")
    lines.append("VERIFIED: the file holds what its searches computed" if out["ok"] else
                 f"NOT VERIFIED: {out['first_mismatch']}")
    return "\n".join(lines)
