"""Clearance campaigns: J_f (eq. 15), J_d (eq. 16), the threshold and ϑ_det (eq. 21) by
worst-case search, stored incrementally in an HDF5 results file (docs/design.md §5, §6, §8).

A campaign file (``campaigns/NAME.toml``) says what to search and how; see
``campaigns/quick.toml`` for a commented example of every table.  Tables::

    [campaign]        name, seed, description, plant, fdd, noise_seeds, noise_quantile,
                      noise_confidence, kappa, threshold, missed_penalty, diverged_theta,
                      smoke_test, repeats (independent runs of each seeded search),
                      spread_tolerance, compare_identification, known_cases (a file of
                      known worst cases re-simulated by every run: clearance.campaign.known)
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
``validation`` (with ``known_cases``, a stage ``known`` after the searches: the criterion's
known worst cases simulated again) and the ``worst`` case (the most critical point of all
its stages, simulated again with time histories).  The threshold J_th = J_f + κ (J_d − J_f)
is fixed after J_f and J_d and used for the ϑ_det stages (``threshold = "derived"``; or
``"fdd"``: the FDD file's, or a number).

Results file layout (plain datasets and attributes, readable with h5py alone):

``/`` attrs
    format, schema_version, package_version, created_utc, completed_utc, status, kind
    (``"campaign"``) -- from :mod:`clearance.io.storage` -- and campaign_name, campaign_source,
    campaign_toml, fdd_toml, plant_toml_<part>, campaign_seed, host, python/numpy/numba
    versions, stages (planned), criteria, started_utc, finished_utc, elapsed_s, resumes,
    smoke_test, known_toml (the known cases' text, with ``known_cases``), config_sha256_json
    (SHA-256 of each embedded text, checked by ``clearance verify``).
``/stages/<criterion>`` attrs
    kind, sense, label, variables and their bounds, fixed parameters, noise_seeds,
    noise_quantile, noise_confidence, noise_rank, value (the criterion's worst case),
    search_bound, validation report, warnings, horizon_t_detec (ϑ_det runs), re_search_json
    (:func:`re_search_stats`).
``/stages/<criterion>/<stage>``
    ``evaluations`` (every evaluated point, see :mod:`clearance.search.stage`), ``history``
    (best so far per generation), attrs (method, options, seed, status, best_*, counts).
    With ``reevaluation = { points, noise_seeds }`` each search and the validation have a
    stage ``<stage>.reeval`` (method ``reevaluation``, attr ``source``): their best distinct
    candidates simulated again with the re-evaluation noise seeds; the criterion's value is
    then the most critical re-evaluated one (:func:`~clearance.campaign.runner.run_reevaluation`).
``/stages/<criterion>/worst``
    attrs (value, replay_value, stage, index, noise_seed, x, t_* of the run),
    ``scenario_toml`` (replayable with ``clearance simulate``), ``history/<channel>``.
``/results`` attrs
    J_f, J_d, gap, kappa, threshold, threshold_mode, negative_gap, warnings;
    ``/results/theta_det/<case>`` attrs (type, frequency_hz, amplitude_mm, t_detec_s,
    t_id_minus_tf_s, theta_det, identified).

The package: :mod:`~clearance.campaign.spec` (parsing and validation),
:mod:`~clearance.campaign.runner` (running), :mod:`~clearance.campaign.reader` (reading a
clearance results file), :mod:`~clearance.campaign.cleared` (the cleared domain).  The
typed reader of any results file is :func:`clearance.results.open_results`.
"""

from __future__ import annotations

from clearance.campaign import cleared, reader, runner, spec
from clearance.campaign.cleared import *  # noqa: F403  (the package face: each __all__)
from clearance.campaign.reader import *  # noqa: F403
from clearance.campaign.reader import inspect_clearance as inspect_results  # noqa: F401
from clearance.campaign.runner import *  # noqa: F403
from clearance.campaign.spec import *  # noqa: F403

__all__ = sorted({*cleared.__all__, *reader.__all__, *runner.__all__, *spec.__all__,
                  "inspect_results"})
