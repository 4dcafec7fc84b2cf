"""Both identification rules on the same campaign (``[campaign] compare_identification``).

The FDD file names one identification rule (``identification = "selective"``, the default, or
the paper's ``"paper"``, :mod:`clearance.fdd.dft`).  With ``compare_identification`` set to the
other rule, every ϑ_det and frequency-error criterion that has a validation stage re-simulates
*the same* validation runs -- the same points and the same wind and noise realisations (the
seeds follow from the point, :meth:`clearance.search.criteria.Criterion.seeds_of`) -- with only
the identification rule switched; every other FDD parameter, the decision (eq. 14) and so the
start of the bank are the FDD file's.  The residuals are therefore identical, and the two
rules differ only in what the DFT bank makes of them.

Per rule, over the runs (point x noise seed) of the validation:

- ``late``: runs with ϑ_det > 1 (a miss counts, at the campaign's ``missed_penalty``), with
  the Clopper-Pearson 95 % interval, for ϑ_det criteria;
- ``wrong_bin``: runs whose OFC is not named in its own bin (or not identified, or
  identified before the onset), for frequency-error criteria;
- ``worst`` and ``median``: the largest and the median run value (ϑ_det: the delay the rule
  costs; frequency error: 0 or 1).

The figures are stored as JSON in the criterion's result group
(``results/<criterion>`` attribute ``rule_comparison_json``) by :func:`compare_rules`, shown
by ``inspect`` and the report, and recomputed on ``--resume`` when missing or when a stage of
the criterion ran again.  They are a comparison, not a bound: the criterion's own bound and
verdict are the FDD file's rule's.
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np

from clearance.campaign.spec import Campaign, CriterionConfig
from clearance.io import layout
from clearance.search.criteria import CriterionEvaluator
from clearance.search.noise import clopper_pearson
from clearance.search.stage import stage_rows

__all__ = ["IDENTIFICATION_KINDS", "compare_rules", "rule_statistics"]

#: Criterion kinds whose value depends on the identification rule.
IDENTIFICATION_KINDS = ("detection_time", "frequency_error")
_ATTR = "rule_comparison_json"


def rule_statistics(seed_values: np.ndarray, kind: str) -> dict[str, Any]:
    """Per-run figures of one rule over validation runs.

    Parameters
    ----------
    seed_values : ndarray, shape (n, S)
        The criterion value of every run: ϑ_det (eq. 21, a miss at the penalty) or the
        frequency error (0: named in the OFC's bin, 1: not).
    kind : {"detection_time", "frequency_error"}

    Returns
    -------
    dict with ``runs``, ``violations`` (count, fraction, ci95: ϑ_det > 1 or a wrong bin),
    ``worst`` and ``median``.
    """
    v = np.asarray(seed_values, float).reshape(-1)
    v = v[np.isfinite(v)]
    n = int(v.size)
    k = int((v > 1.0).sum()) if kind == "detection_time" else int((v > 0.5).sum())
    lo, hi = clopper_pearson(k, n)
    return {"runs": n, "violations": {"count": k, "runs": n,
                                      "fraction": (k / n) if n else None, "ci95": [lo, hi]},
            "worst": float(v.max()) if n else None,
            "median": float(np.median(v)) if n else None}


def compare_rules(rf: Any, campaign: Campaign, cc: CriterionConfig, fdd: Any, runner: Any,
                  say, recompute: bool = False) -> dict[str, Any] | None:
    """Re-simulate the validation runs of ``cc`` with the other identification rule.

    Parameters
    ----------
    rf
        The open results file (its validation stage of ``cc`` complete).
    campaign, cc
        The campaign (``compare_identification``) and the criterion.
    fdd
        The FDD parameters the criterion ran with (its J_th).
    runner
        The batch runner of the campaign.
    say
        Progress printer.
    recompute
        Simulate again even when a comparison with this rule is stored (a stage of the
        criterion was recomputed in this run).

    Returns
    -------
    The stored comparison (module docstring), or None when the campaign asks for none or the
    criterion has no validation runs.
    """
    rule = campaign.compare_identification
    c = cc.criterion
    if rule is None or c.kind not in IDENTIFICATION_KINDS or cc.validation <= 0:
        return None
    rg = layout.result_group(c.name)
    if rf.has(rg) and not recompute:
        old = rf.read_attrs(rg).get(_ATTR)
        if old:
            got = json.loads(old)
            if got.get("rule") == rule:
                return got
    rows = stage_rows(rf, layout.stage_group(c.name, layout.VALIDATION))
    if rows is None:
        return None
    ok = rows["feasible"] == 1
    X = np.asarray(rows["x"][ok], float).reshape(int(ok.sum()), -1)
    other = fdd._replace(identification=rule)
    ev = CriterionEvaluator(c, campaign.plant, other, runner)
    chunk = max(1, int(cc.validation_batch))
    parts = [ev(X[i:i + chunk]).seed_values for i in range(0, X.shape[0], chunk)]
    sv_other = np.concatenate(parts) if parts else np.zeros((0, len(c.noise_seeds)))
    out = {"rule": rule, "own_rule": fdd.identification, "points": int(X.shape[0]),
           "noise_seeds": len(c.noise_seeds),
           "violation": "theta_det > 1" if c.kind == "detection_time" else "wrong bin",
           "rules": {fdd.identification: rule_statistics(rows["seed_values"][ok], c.kind),
                     rule: rule_statistics(sv_other, c.kind)}}
    rf.write_attrs(rg, {_ATTR: json.dumps(out)})
    rf.flush()
    a, b = out["rules"][fdd.identification], out["rules"][rule]
    say(f"{c.name}: {out['violation']} in {a['violations']['count']} of {a['runs']} validation "
        f"runs ({fdd.identification} rule), {b['violations']['count']} with the {rule} rule")
    return out
