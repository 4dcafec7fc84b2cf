"""The group layout of a results file: every group path the package writes or reads.

A results file (:mod:`clearance.io.storage`) of a clearance campaign holds::

    /                                  root attributes: format, status, campaign, plant and
                                       FDD texts, seeds, provenance (``stages``, ``criteria``)
    stages/<criterion>                 a criterion: value, worst stage, search bound, noise
                                       quantile, validation counts, re-search statistics
    stages/<criterion>/<stage>         a search or validation stage (``evaluations``,
                                       ``history``); ``<stage>`` is ``worst`` for the worst
                                       case (``scenario_toml``, ``history/<channel>``) and
                                       ``noise_check`` for its fresh-noise check
    results                            J_f, J_d, gap, J_th, warnings
    results/<criterion>                per criterion: ϑ_det, frequency error, run statistics
    baseline                           the baseline monitor's comparison (``json``), when
                                       the campaign has a ``[baseline]`` table

A tuning campaign's file adds ``tuning/...`` (the residual library, the iterations with their
growth searches and verification clearances, the paper design's verification); each
verification is a complete clearance tree (the layout above) below its group.

This module is the one place those paths are spelled; it needs no HDF5 library.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

__all__ = [
    "BASELINE",
    "CAMPAIGN_TYPE_ATTR",
    "TUNING_TYPE",
    "is_tuning_root",
    "EVALUATIONS",
    "HISTORY",
    "NOISE_CHECK",
    "ITERATIONS",
    "LIBRARY",
    "LIBRARY_VALUES",
    "PAPER",
    "PAPER_VERIFICATION",
    "RESULTS",
    "STAGES",
    "TUNING",
    "TUNING_FRONT_F",
    "VALIDATION",
    "WORST",
    "baseline_group",
    "criterion_group",
    "grow_group",
    "iteration_group",
    "library_group",
    "result_group",
    "stage_group",
    "verification_group",
    "worst_group",
]

#: Group of the criteria and their stages.
STAGES = "stages"
#: Group of the campaign's results (J_f, J_d, gap, J_th, warnings).
RESULTS = "results"
#: Group of the stored baseline comparison (:mod:`clearance.campaign.baseline`).
BASELINE = "baseline"
#: Dataset of a stage's evaluated points (:func:`clearance.search.stage.row_dtype`).
EVALUATIONS = "evaluations"
#: Dataset of a stage's best value per generation.
HISTORY = "history"
#: Stage name of a criterion's worst case.
WORST = "worst"
#: Stage name of the worst case's fresh-noise check.
NOISE_CHECK = "noise_check"
#: Stage name of a criterion's Monte Carlo validation.
VALIDATION = "validation"

#: Group of a tuning campaign's own data.
TUNING = "tuning"
#: Group of the tuning iterations (``tuning/iterations/<it>``).
ITERATIONS = f"{TUNING}/iterations"
#: Group of the residual library (``tuning/library/<part>``).
LIBRARY = f"{TUNING}/library"
#: Dataset of a library part's residuals (``store_residuals``), ragged: r_0 .. r_n of every
#: kept scenario back to back (its ``n_steps`` dataset gives each n), appended chunk by chunk.
LIBRARY_VALUES = "residual_values"
#: Group of the paper design's prediction.
PAPER = f"{TUNING}/paper"
#: Group of the paper design's verification clearance (a clearance tree).
PAPER_VERIFICATION = f"{PAPER}/verification"
#: Dataset of the final Pareto front's objectives of a finished tuning campaign.
TUNING_FRONT_F = f"{TUNING}/front_F"


#: Root attribute naming the kind of campaign that wrote the file, and its value for a tuning
#: campaign's file (a clearance campaign's file has no such attribute).
CAMPAIGN_TYPE_ATTR = "campaign_type"
TUNING_TYPE = "tuning"


def is_tuning_root(root: Mapping[str, Any]) -> bool:
    """Whether ``root`` (the root attributes of a results file) is a tuning campaign's."""
    return root.get(CAMPAIGN_TYPE_ATTR) == TUNING_TYPE


def criterion_group(criterion: str) -> str:
    """``stages/<criterion>``: the group of a criterion (``J_f``, ``theta_det/liquid-0.5``)."""
    return f"{STAGES}/{criterion}"


def stage_group(criterion: str, stage: str) -> str:
    """``stages/<criterion>/<stage>``: a search, validation, worst-case or noise-check stage."""
    return f"{STAGES}/{criterion}/{stage}"


def worst_group(criterion: str) -> str:
    """``stages/<criterion>/worst``: the stored worst case of a criterion."""
    return stage_group(criterion, WORST)


def baseline_group(prefix: str = "") -> str:
    """``baseline`` of the clearance at ``prefix`` (the file's root clearance when empty, or a
    tuning verification's group)."""
    return f"{prefix}/{BASELINE}" if prefix else BASELINE


def result_group(criterion: str) -> str:
    """``results/<criterion>``: the per-criterion results (ϑ_det, frequency error, run
    statistics)."""
    return f"{RESULTS}/{criterion}"


def iteration_group(iteration: int | str) -> str:
    """``tuning/iterations/<it>``: a tuning iteration."""
    return f"{ITERATIONS}/{iteration}"


def verification_group(iteration: int | str) -> str:
    """``tuning/iterations/<it>/verification``: the verification clearance of an iteration's
    chosen design (a clearance tree)."""
    return f"{iteration_group(iteration)}/verification"


def grow_group(iteration: int | str, generation: int | str | None = None,
               design: int | str | None = None, criterion: str | None = None) -> str:
    """``tuning/iterations/<it>/grow[/<gen>[/<design>/<criterion>]]``: the library-growth
    searches of an iteration."""
    g = f"{iteration_group(iteration)}/grow"
    if generation is not None:
        g += f"/{generation}"
    if design is not None:
        g += f"/{design}"
    if criterion is not None:
        g += f"/{criterion}"
    return g


def library_group(part: str | None = None) -> str:
    """``tuning/library[/<part>]``: the residual library or one of its parts."""
    return LIBRARY if part is None else f"{LIBRARY}/{part}"
