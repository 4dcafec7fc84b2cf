"""Tuning campaigns: (α, β, γ, J_th) of the residual evaluation by NSGA-II on a residual
library, verified by a fresh worst-case clearance (paper §5.3, §7; docs/design.md §7, §8).

A tuning campaign file is a clearance campaign file (:mod:`clearance.campaign`: the classes
Π, U, D, F, the criteria J_f, J_d, ϑ_det and their searches) plus a ``[tuning]`` table; see
``campaigns/quick-tuning.toml`` for every key.  ``clearance run FILE`` runs it:

1. **Library** (:mod:`clearance.tuning.library`).  r(t) does not depend on (α, β, γ, J_th), so
   the residuals of a Sobol sample of each criterion's search space (the clearance
   campaign's own :class:`~clearance.search.space.SearchSpace`, points above the Mach limit
   dropped, each point × the criterion's noise seeds) are simulated once.  Each scenario
   counts only for its criterion (J_f, J_d or ϑ_det of its fault case).
2. **Search** (:func:`clearance.tuning.nsga.tune`).  NSGA-II over (w = α/(α + β), log10 γ),
   ``_evaluate`` receiving the whole population, which is evaluated on the library in one
   compiled pass.  Objectives (minimised): ``gap`` −(J_d − J_f)/J_d — the gap normalised by
   J_d, invariant to scaling (α, β) by a common factor (θ, J_f, J_d and J_th all scale by it,
   no decision changes) —, ``theta_det`` the worst ϑ_det over the fault cases (eq. 21) and,
   optionally, ``detection_time`` the worst (t_d − t_f)/t_detec (eq. 17).  Constraint
   J_f ≤ J_d.  Every ``grow_every`` generations, worst-case searches (``grow_search``, the
   clearance machinery, recorded) for ``grow_designs`` designs of the current front add
   their ``grow_points`` worst points per criterion (× noise seeds) to the library, and the
   population is re-evaluated on it.  Optionally (``[tuning.variables]``,
   docs/tuning-variables.md) the DFT identification's own parameters (A_id, the selective
   rule's factors) are further search variables, replayed on the library with each
   candidate's own bank; then a design whose replay names a ϑ_det scenario wrongly is
   infeasible, and the objective ``frequency_error`` is available.
3. **Choice** (:func:`clearance.tuning.nsga.choose`): among the front designs with a
   positive gap and ϑ_det ≤ ``theta_max``, the largest normalised gap; if none meets
   ``theta_max``, the same with the requirement ϑ_det ≤ 1; if none meets that, the largest
   gap among those of the smallest ϑ_det.  J_th = J_f + κ (J_d − J_f) (κ =
   ``[campaign] kappa``), and (α, β) are scaled so that J_th = ``threshold_scale``.  A
   re-tune keeps the previous design when it is still in the same tier of this rule and
   within ``keep_tolerance`` of the new choice's normalised gap (its worst cases are in the
   library now, so its next verification can confirm it).
4. **Verification**: a full, fresh clearance of the chosen design (every criterion, search and
   Monte Carlo validation of the campaign file, at the design's J_th).  It is *verified* when
   the fresh J_f, J_d and every ϑ_det are no worse than the library predicted (up to
   ``tolerance``, round-off only) and the verification's independent searches of each bound
   agree within ``[campaign] spread_tolerance``; each verification draws fresh search and
   validation seeds.  Otherwise the campaign says so, adds the verification's
   worst points to the library and re-tunes (warm start), up to ``max_iterations``
   verifications; the reported bounds are always the worse of library and verification,
   never the optimistic ones.
5. **Paper design** (``[tuning.paper]``, default α = 0.85, β = 0.8, γ = 0.08 s⁻¹, J_th = 0.7):
   evaluated on the final library and by the same verification, shown beside the tuned one.

The speed-up of the library is measured once: evaluating a population of P tunings on the
library against P re-simulations of the library's scenarios (one timed simulation × P).

Results file layout (the campaign results file of :mod:`clearance.campaign`, root attribute
``campaign_type = "tuning"``):

``/tuning`` attrs
    status, objectives, kappa, threshold_scale, iterations, verified, speedup_* (population,
    simulate_s, evaluate_s, ratio, library_size), summary_json (what ``inspect`` shows).
``/tuning/library/<part>``
    the scenarios of one library part (``sample``, ``grow-<it>-<gen>``, ``verify-<it>``):
    ``x`` (candidates × padded search vector of their criterion), ``criterion``,
    ``n_seeds``; per scenario ``scenarios`` (flight point, manoeuvre, wind, fault, noise
    seed, duration, case, role, kept); only with ``store_residuals``: ``residual_values``
    (the kept runs' r_0 .. r_n back to back, appended chunk by chunk as they are simulated)
    and per kept run ``n_steps``, ``n_f``, ``win_steps``, ``t_detec_s``, read back on
    resume; without it a resumed run re-simulates a stored part (bit for bit the same
    residuals).
``/tuning/iterations/<it>``
    ``generations`` (every individual of every generation: X, F, G, J_f, J_d, ...; with
    tuned DFT variables also ``variables``, ``wrong_bins``, ``frequency_error``, X and G
    wider), ``front_X``, ``front_F``, ``front_tunings`` (and ``front_variables`` with tuned
    variables), attrs (chosen design, rule, predictions,
    verification verdict, failed criteria); ``grow/<gen>/<k>/<criterion>`` the growth
    searches (stages as in a clearance); ``verification`` a clearance sub-tree
    (``stages/<criterion>/<stage>``, ``results``) of the chosen design.
``/tuning/front_X``, ``/tuning/front_F`` (``/tuning/front_variables``)
    the final front; ``/tuning/paper/verification`` the paper design's clearance.  With
    tuned variables, ``/tuning`` attrs ``variables`` (names) and ``variable_bounds``, and the
    designs (``chosen_json``, ``summary_json``) a ``variables`` object; a file without them
    has none of these (and reads as before).

A killed run resumes with ``--resume``: the search is replayed (each stored generation is
checked point by point), recorded stages continue from their rows, complete ones are skipped.

The package: :mod:`clearance.tuning.spec` (the file), :mod:`clearance.tuning.runner`
(running), :mod:`clearance.tuning.verification` (does a verification confirm the library),
:mod:`clearance.tuning.reader` (reading), :mod:`clearance.tuning.library` and
:mod:`clearance.tuning.nsga` (the numerics).
"""

from __future__ import annotations

from clearance.tuning import reader, runner, spec
from clearance.tuning.reader import *  # noqa: F403  (the face: each module's __all__)
from clearance.tuning.runner import *  # noqa: F403
from clearance.tuning.spec import *  # noqa: F403

__all__ = sorted({*reader.__all__, *runner.__all__, *spec.__all__})
