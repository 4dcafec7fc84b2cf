"""Units and descriptions of what the results files hold (self-describing HDF5).

:mod:`clearance.io.storage` attaches, to every dataset it creates, the attributes

``units``         the unit (``"mm"``, ``"s"``, ``"1"`` for dimensionless, ``"text"``); for a
                  structured dataset, ``"field: unit; ..."`` for every field
``description``   one sentence on what the dataset holds
``field_names``, ``field_units``, ``field_descriptions``
                  (structured datasets) the same per field, as aligned string lists
``<field>_names`` (integer code fields) the name of each code: ``maneuver_kind_names``
                  (``level``, ``pitch_doublet``, ...), ``wind_intensity_names``
                  (``none``, ``light``, ``moderate``, ``severe``), ``fault_kind_names``

and, to every group or dataset whose attributes it writes, ``attribute_units``: a JSON object
giving the unit of each of its numeric attributes whose unit is known (from the tables below
or the unit suffix of the name: ``_s``, ``_hz``, ``_mm``, ``_kt``, ...).

The tables here are the single place where a new dataset is described; a dataset without an
entry gets no ``units`` attribute, which ``tests/io/test_schema.py`` catches for everything a
campaign, a tuning campaign and an LPV fit write.  ``h5dump -A FILE`` shows it all.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from typing import Any

import numpy as np

__all__ = ["attribute_units", "dataset_attrs", "unit_of_name"]

#: θ, the Narendra evaluation (eq. 12/13): α|r| + β ∫ e^{-γ(t-τ)} |r| dτ, in mm of rod.
THETA_UNIT = "mm"

#: History channels of a time history (``.../history/<channel>``), (T,) unless stated.
HISTORY_CHANNELS: dict[str, tuple[str, str]] = {
    "t_s": ("s", "sample times t_n = n Ts"),
    "stick": ("1", "pilot stick input (-1 .. 1); sample n is the input of step n"),
    "u_mm": ("mm", "rod command of the control law (what the monitor sees)"),
    "u_eff_mm": ("mm", "effective rod command inside the positioning loop (with the OFC)"),
    "x_mm": ("mm", "rod position"),
    "y_mm": ("mm", "measured rod position (sensor noise and quantisation)"),
    "fault_mm": ("mm", "OFC signal f(t)"),
    "r_mm": ("mm", "residual r of the LPV residual generator (eq. 7/10/11)"),
    "theta": (THETA_UNIT, "Narendra evaluation signal θ (eq. 12/13)"),
    "abs_y": ("mm", "DFT magnitudes |Y(ω_l)| of the identification bank (eq. 18-20), shape "
                    "(T, M), one column per bin, highest frequency first (the bin_hz "
                    "attribute, when present, names them); 0 before the bank starts"),
    "k_lpv": ("1/s", "LPV detector gain k(ρ2) of eq. (3)"),
    "v_tas_ms": ("m/s", "true airspeed"),
    "alpha_rad": ("rad", "angle of attack"),
    "q_rad_s": ("rad/s", "pitch rate"),
    "pitch_rad": ("rad", "pitch attitude θ_pitch"),
    "h_m": ("m", "altitude"),
    "nz": ("1", "load factor n_z (g)"),
    "ug_ms": ("m/s", "longitudinal gust velocity (Dryden)"),
    "wg_ms": ("m/s", "vertical gust velocity (Dryden)"),
}

#: Fields of structured datasets, by field name: (unit, description).
FIELDS: dict[str, tuple[str, str]] = {
    # evaluations of a stage (clearance.search.stage.row_dtype)
    "generation": ("1", "generation (or batch) of the search that asked for the point"),
    "x": ("1", "the search vector, one column per variable named in the group's "
               "'variables' attribute (manoeuvre parameters p1..p3 normalised to [0, 1] of "
               "their kind's bounds, integer codes for the manoeuvre kind, wind intensity, "
               "seed index and fault case; 'clearance export-evaluations' decodes them)"),
    "value": ("mm or 1", "criterion value, worst over the noise seeds (θ in mm for J_f/J_d, "
                         "normalised time for theta_det); NaN for a point never simulated"),
    "objective": ("mm or 1", "value as minimised by the search (sign per the criterion's "
                             "'sense' attribute)"),
    "margin": ("1", "envelope constraint (Mach limit), <= 0 inside Π"),
    "feasible": ("1", "1 if the point lies inside Π (margin <= 0)"),
    "simulated": ("1", "1 if the point was simulated; 0 for a point outside Π (never "
                       "simulated) or a repeat of an earlier point"),
    "diverged": ("1", "number of noise seeds whose run diverged"),
    "worst_seed": ("1", "index of the worst noise seed into the criterion's noise_seeds; "
                        "-1 outside Π, -2 not trimmable"),
    "seed_values": ("mm or 1", "value per noise seed (same unit as value)"),
    # convergence history of a stage
    "evaluations": ("1", "evaluations so far"),
    "best_objective": ("mm or 1", "best objective so far"),
    "best_value": ("mm or 1", "best criterion value so far"),
    # tuning generations
    "library_size": ("1", "scenarios in the residual library"),
    "alpha": ("1", "Narendra weight α of |r| (eq. 12)"),
    "beta": ("1/s", "Narendra weight β of the filtered |r| (eq. 12)"),
    "gamma_per_s": ("1/s", "Narendra forgetting factor γ (eq. 13)"),
    "F": ("1", "NSGA-II objectives (see the tuning group's 'objectives' attribute)"),
    "G": ("mm", "NSGA-II constraint J_f - J_d (<= 0 feasible)"),
    "J_f": (THETA_UNIT, "false-alarm bound J_f (eq. 15) on the library"),
    "J_d": (THETA_UNIT, "detection bound J_d (eq. 16) on the library"),
    "gap_normalized": ("1", "normalised gap (J_d - J_f)/J_d"),
    "threshold": (THETA_UNIT, "threshold J_th = J_f + κ (J_d - J_f)"),
    "theta_det_worst": ("1", "worst normalised detection time ϑ_det (eq. 21) over the cases"),
    "tdn_worst": ("1", "worst (t_d - t_f)/t_detec over the cases"),
    "theta_det": ("1", "ϑ_det (eq. 21) per fault case"),
    # residual-library scenarios (tuning._scenario_table)
    "vcas_kt": ("kt", "calibrated airspeed of the flight point"),
    "altitude_ft": ("ft", "altitude of the flight point"),
    "mass_kg": ("kg", "mass"),
    "xcg_frac_mac": ("1", "centre of gravity, fraction of the mean aerodynamic chord"),
    "err_vcas_kt": ("kt", "V_cas measurement error seen by the detector"),
    "err_altitude_ft": ("ft", "altitude measurement error seen by the detector"),
    "err_mass_kg": ("kg", "mass estimation error"),
    "err_xcg_frac_mac": ("1", "X_cg estimation error (fraction of MAC)"),
    "maneuver_kind": ("1", "manoeuvre kind code (maneuver_kind_names)"),
    "maneuver_start_s": ("s", "manoeuvre start time"),
    "maneuver_p1": ("internal", "first manoeuvre parameter in internal units (stick, rad or "
                                "m/s, per kind: clearance maneuvers lists the keys)"),
    "maneuver_p2": ("internal", "second manoeuvre parameter in internal units (s or m/s^2)"),
    "maneuver_p3": ("internal", "third manoeuvre parameter in internal units (s or rad/s)"),
    "wind_intensity": ("1", "turbulence intensity code (wind_intensity_names)"),
    "wind_seed": ("1", "turbulence seed"),
    "fault_kind": ("1", "OFC kind code (fault_kind_names)"),
    "fault_amplitude_mm": ("mm", "OFC amplitude"),
    "fault_frequency_hz": ("Hz", "OFC frequency"),
    "fault_phase_rad": ("rad", "OFC phase"),
    "fault_onset_s": ("s", "OFC onset t_f"),
    "noise_seed": ("1", "sensor-noise seed"),
    "duration_s": ("s", "run length"),
    "case": ("1", "fault case index into the campaign's theta_det criteria (-1 none)"),
    "role": ("1", "criterion the scenario counts for (index into the part's 'criteria')"),
    "kept": ("1", "1 if kept in the library (0: the run diverged)"),
}

#: Plain datasets by name: (unit, description).
DATASETS: dict[str, tuple[str, str]] = {
    "scenario_toml": ("text", "the worst-case scenario as a TOML scenario file "
                              "(clearance simulate replays it)"),
    "criterion": ("1", "criterion index of each library candidate (into 'criteria')"),
    "x": ("1", "search vector of each library candidate (the criterion's 'variables')"),
    "n_seeds": ("1", "noise seeds simulated per library candidate"),
    "residuals": ("mm", "residual r(t) of every library scenario, shape (n, T+1)"),
    "residual_values": ("mm", "residuals r_0 .. r_n of every kept library scenario back to "
                        "back, each followed by its identification residual r_id,0 .. r_id,n "
                        "where has_id is 1 or 2 and then by its measured rod position "
                        "y_0 .. y_n where has_id is 2"),
    "has_id": ("1", "segments after the library scenario's r in residual_values: 1 for its "
               "identification residual r_id (the DFT bank's input), 2 for r_id and the "
               "measured rod position y (read by dft_dominance_signal = \"residual_or_rod\")"),
    "n_steps": ("1", "simulated steps per library scenario"),
    "n_f": ("1", "step of the OFC onset per library scenario"),
    "win_steps": ("1", "steps of the J_d window per library scenario"),
    "t_detec_s": ("s", "t_detec = three OFC periods per library scenario"),
    "front_X": ("1", "Pareto front designs in the NSGA-II variables (w, log10 γ)"),
    "front_F": ("1", "Pareto front objectives"),
    "front_tunings": ("1, 1/s, 1/s, mm", "Pareto front tunings (α, β, γ, J_th) per row"),
    # LPV fit (clearance.lpv.fit)
    "theta_std": ("1", "standard deviation of each fitted LPV coefficient (eq. 3)"),
    "flight": ("kt, ft, kg, 1", "flight point of each trajectory (columns attribute)"),
    "point": ("1", "flight-point index of each trajectory"),
    "kind": ("1", "excitation input kind of each trajectory (input_kinds attribute)"),
    "u_mm": ("mm", "rod command of each trajectory, (R, T)"),
    "x_nl_mm": ("mm", "rod position of the nonlinear actuator (eq. 2), (R, T+1)"),
    "qbar_pa": ("Pa", "dynamic pressure of each trajectory"),
    "alpha_tail_rad": ("rad", "tail angle of attack of each trajectory"),
    "x0_mm": ("mm", "initial rod position of each trajectory"),
    "rms_mm": ("mm", "RMS of y_nl - y_model per trajectory"),
    "max_mm": ("mm", "max |y_nl - y_model| per trajectory"),
    "residual_rms_mm": ("mm", "fault-free residual RMS per trajectory"),
    "actuator": ("text", "the plant's actuator config (TOML)"),
    "aircraft": ("text", "the plant's aircraft config (TOML)"),
    "envelope": ("text", "the plant's envelope config (TOML)"),
    "lpv": ("text", "the plant's LPV config (TOML)"),
    "plant": ("text", "the plant config (TOML)"),
    "sensor": ("text", "the plant's sensor config (TOML)"),
}
#: Structured datasets by name: one-sentence description (the fields say the rest).
STRUCTURED: dict[str, str] = {
    "evaluations": "every point the stage evaluated, one row each, in the order asked",
    "history": "convergence: the best value after each generation",
    "generations": "every individual of every NSGA-II generation of the tuning",
    "scenarios": "the residual library's scenarios as plain numeric rows",
}
#: Datasets by name whose meaning is that of a history channel elsewhere.
_CONVERGENCE_HISTORY_FIT = ("1", "IPOPT iterations of the output-error fit: normalised "
                                 "objective, dual infeasibility, step (columns attribute)")

#: Attribute units by name (others from the name's unit suffix).
ATTRIBUTES: dict[str, str] = {
    "value": THETA_UNIT, "J_f": THETA_UNIT, "J_d": THETA_UNIT, "gap": THETA_UNIT,
    "threshold": THETA_UNIT, "threshold_used": THETA_UNIT, "search_bound": THETA_UNIT,
    "best_value": THETA_UNIT, "best_objective": THETA_UNIT, "replay_value": THETA_UNIT,
    "max_theta": THETA_UNIT, "validation_worst": THETA_UNIT, "kappa": "1",
    "theta_det": "1", "missed_penalty": "1", "diverged_theta": THETA_UNIT,
    "alpha": "1", "beta": "1/s", "gamma": "1/s",
}
_SUFFIX_UNITS = (("_per_s", "1/s"), ("_mm2", "mm^2"), ("_mm", "mm"), ("_hz", "Hz"),
                 ("_utc", "ISO 8601 UTC"), ("_kt", "kt"), ("_ft", "ft"), ("_kg", "kg"),
                 ("_pa", "Pa"), ("_rad", "rad"), ("_deg", "deg"), ("_ms", "m/s"),
                 ("_frac_mac", "1"), ("_s", "s"))


def _codes() -> dict[str, list[str]]:
    from clearance.simulation.maneuvers import FAULT_KINDS, MANEUVER_KINDS
    from clearance.simulation.scenario import INTENSITIES

    return {"maneuver_kind": list(MANEUVER_KINDS), "fault_kind": list(FAULT_KINDS),
            "wind_intensity": ["none", *INTENSITIES]}


def unit_of_name(name: str, *, group: str = "") -> str | None:
    """Unit of a numeric attribute ``name`` (of group ``group``), or None if not known."""
    if name in ATTRIBUTES:
        if group.startswith("stages/theta_det/") or "/stages/theta_det/" in group:
            if name in ("value", "search_bound", "best_value", "best_objective",
                        "replay_value", "validation_worst"):
                return "1"
        return ATTRIBUTES[name]
    for suf, unit in _SUFFIX_UNITS:
        if name.endswith(suf):
            return unit
    return None


def attribute_units(group: str, attrs: Iterable[tuple[str, Any]]) -> str:
    """The ``attribute_units`` JSON of a group's numeric attributes with a known unit."""
    out = {}
    for k, v in attrs:
        if k == "attribute_units" or isinstance(v, (str, bytes)):
            continue
        a = np.asarray(v)
        if a.dtype.kind not in "biuf":
            continue
        u = unit_of_name(k, group=group)
        if u is not None:
            out[k] = u
    return json.dumps(out, sort_keys=True)


def dataset_attrs(path: str, dtype: np.dtype) -> dict[str, Any]:
    """``units``, ``description`` (and per-field lists for a structured dtype) of dataset
    ``path``; ``{}`` for a dataset the tables do not describe."""
    parts = [p for p in path.split("/") if p]
    name = parts[-1] if parts else ""
    parent = parts[-2] if len(parts) > 1 else ""
    if dtype.names:
        desc = STRUCTURED.get(name)
        if desc is None:
            return {}
        names = list(dtype.names)
        units = [FIELDS.get(f, ("?", ""))[0] for f in names]
        descs = [FIELDS.get(f, ("", "not described"))[1] for f in names]
        out: dict[str, Any] = {
            "units": "; ".join(f"{f}: {u}" for f, u in zip(names, units)),
            "description": desc, "field_names": names, "field_units": units,
            "field_descriptions": descs,
        }
        for f, codes in _codes().items():
            if f in names:
                out[f"{f}_names"] = codes
        return out
    if parent == "history" and name in HISTORY_CHANNELS:
        unit, desc = HISTORY_CHANNELS[name]
    elif name == "history" and parent == "fit":
        unit, desc = _CONVERGENCE_HISTORY_FIT
    elif name in DATASETS:
        unit, desc = DATASETS[name]
    else:
        return {}
    return {"units": unit, "description": desc}
