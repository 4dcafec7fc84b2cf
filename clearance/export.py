"""Evaluations of a criterion as a table (``clearance export-evaluations``).

One row per evaluated scenario of every stage of a criterion (its searches and its
validation), with named, unit-suffixed columns in the scenario files' units, so that the
table opens in pandas, a spreadsheet or any CSV reader without this package::

    stage, method, generation, row             where the point comes from
    value, objective, feasible, diverged,      the criterion's value (the worst over the noise
    worst_noise_seed, value_seed_<seed>...     seeds) and each noise seed's value
    flight_vcas_kt ... flight_xcg_frac_mac     the flight point of Π
    errors_vcas_kt ... errors_xcg_frac_mac     scheduling errors seen by the detector
    maneuver_kind, maneuver_start_s,           the manoeuvre by name, its parameters in
    maneuver_amplitude_stick, ...              physical units (empty where the kind has none)
    wind_kind, wind_intensity, wind_seed       "none" / "dryden", "light" | "moderate" | ...
    fault_case, fault_kind, fault_amplitude_mm,
    fault_frequency_hz, fault_phase_deg,       the OFC (empty for the false-alarm criterion)
    fault_onset_s, t_detec_s

Points that were never simulated (outside the envelope Π: the Mach limit is a constraint)
are not evaluations: they are left out, and counted in the returned summary
(``not_simulated``); ``include_unsimulated=True`` adds them with ``simulated`` = 0 and an
empty value.  The scenario columns are computed by the criterion's own search space
(:meth:`clearance.search.space.SearchSpace.scenario`), so a row replays with
``clearance simulate`` exactly as ``clearance export-scenario`` writes it.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

import numpy as np

from clearance.errors import ConfigError
from clearance.io import layout

__all__ = ["evaluation_rows", "export_evaluations", "unit_suffixed"]

_UNIT_SUFFIX = {"s": "_s", "deg": "_deg", "kt": "_kt", "kt/s": "_kt_per_s",
                "deg/s": "_deg_s", "stick": "_stick", "mm": "_mm", "Hz": "_hz"}
FLIGHT = ("vcas_kt", "altitude_ft", "mass_kg", "xcg_frac_mac")


def unit_suffixed(key: str, unit: str) -> str:
    """``key`` with its unit as a suffix unless it already ends with it
    (``("amplitude", "stick")`` → ``amplitude_stick``, ``("gamma_deg", "deg")`` unchanged)."""
    suf = _UNIT_SUFFIX.get(unit, "_" + unit.replace("/", "_per_") if unit else "")
    return key if not suf or key.endswith(suf) else key + suf


def evaluation_rows(path: str | Path, which: str, *, include_unsimulated: bool = False
                    ) -> tuple[list[str], list[dict[str, Any]], dict[str, Any]]:
    """The evaluations of criterion ``which`` of a results file as rows.

    Returns
    -------
    columns : the column names, in order.
    rows : one dict per row (``None`` for an empty cell).
    summary : criterion, stages, counts (``rows``, ``not_simulated``), the criterion's unit.
    """
    from clearance.campaign import _open_read, criterion_view
    from clearance.report.baseline import campaign_of_file
    from clearance.simulation.maneuvers import MANEUVER_KEYS

    path = Path(path)
    with _open_read(path) as rf:
        view, root, name = criterion_view(rf, path, which)
        camp = campaign_of_file(root)
        c = camp.criterion(name)
        space, seeds = c.criterion.space, tuple(int(s) for s in c.criterion.noise_seeds)
        g = layout.criterion_group(name)
        stages = []
        for s in view.list(g):
            if view.has(f"{g}/{s}/evaluations"):
                stages.append((s, view.read_attrs(f"{g}/{s}").get("method", s),
                               view.read_array(f"{g}/{s}", "evaluations")))
    man_cols: dict[str, tuple[str, str]] = {}
    for kind in space.spec.maneuvers:
        for k in MANEUVER_KEYS[kind]:
            man_cols.setdefault(k.name, (unit_suffixed(f"maneuver_{k.name}", k.unit), k.unit))
    columns = (["criterion", "stage", "method", "generation", "row", "simulated", "feasible",
                "diverged", "value", "objective", "worst_noise_seed"]
               + [f"value_seed_{s}" for s in seeds]
               + [f"flight_{k}" for k in FLIGHT] + [f"errors_{k}" for k in FLIGHT]
               + ["maneuver_kind"] + [col for col, _ in man_cols.values()]
               + ["wind_kind", "wind_intensity", "wind_seed", "fault_case", "fault_kind",
                  "fault_amplitude_mm", "fault_frequency_hz", "fault_phase_deg",
                  "fault_onset_s", "t_detec_s"])
    rows: list[dict[str, Any]] = []
    skipped = 0
    for stage, method, ev in stages:
        if ev is None or len(ev) == 0:
            continue
        sim = np.asarray(ev["simulated"]).astype(bool)
        for i in range(len(ev)):
            if not sim[i] and not include_unsimulated:
                skipped += 1
                continue
            rows.append(_row(name, stage, str(method), ev[i], i, bool(sim[i]), space, seeds,
                             man_cols))
    summary = {"criterion": which, "results": str(path), "stages": [s for s, _, _ in stages],
               "rows": len(rows), "not_simulated": skipped,
               "included_not_simulated": include_unsimulated,
               "value_unit": "1 (normalised time)" if name.startswith("theta_det/")
               else "mm (θ of eq. 12/13)", "noise_seeds": list(seeds)}
    return columns, rows, summary


def _num(v: Any) -> float | None:
    f = float(v)
    return f if math.isfinite(f) else None


def _row(name: str, stage: str, method: str, r: Any, i: int, simulated: bool, space: Any,
         seeds: tuple[int, ...], man_cols: dict[str, tuple[str, str]]) -> dict[str, Any]:
    ws = int(r["worst_seed"])
    out: dict[str, Any] = {
        "criterion": name, "stage": stage, "method": method, "generation": int(r["generation"]),
        "row": i, "simulated": int(simulated), "feasible": int(r["feasible"]),
        "diverged": int(r["diverged"]),
        "value": _num(r["value"]) if simulated else None,
        "objective": _num(r["objective"]) if simulated else None,
        "worst_noise_seed": seeds[ws] if simulated and 0 <= ws < len(seeds) else None,
    }
    sv = np.atleast_1d(r["seed_values"])
    for k, s in enumerate(seeds):
        out[f"value_seed_{s}"] = _num(sv[k]) if simulated and k < sv.size else None
    scen = space.scenario(np.asarray(r["x"], float), seeds[0] if seeds else 0)
    for k in FLIGHT:
        out[f"flight_{k}"] = scen.flight[k]
        out[f"errors_{k}"] = scen.errors[k]
    m = scen.maneuver
    out["maneuver_kind"] = m["kind"]
    for key, (col, _unit) in man_cols.items():
        out[col] = m.get(key)
    w = scen.wind
    out["wind_kind"] = w["kind"]
    out["wind_intensity"] = w.get("intensity", "none")
    out["wind_seed"] = int(w["seed"])
    f = scen.fault
    out["fault_kind"] = f["kind"]
    if f["kind"] == "none":
        out.update(fault_case=None, fault_amplitude_mm=None, fault_frequency_hz=None,
                   fault_phase_deg=None, fault_onset_s=None, t_detec_s=None)
    else:
        freq = float(f["frequency_hz"])
        out.update(fault_case=_case_name(space, r), fault_amplitude_mm=f["amplitude_mm"],
                   fault_frequency_hz=freq, fault_phase_deg=f.get("phase_deg", 0.0),
                   fault_onset_s=f["onset_s"], t_detec_s=3.0 / freq)
    return out


def _case_name(space: Any, r: Any) -> str | None:
    """The fault case of a row by name (``liquid-0.5``), from its ``fault.case`` variable."""
    cases = space.spec.faults
    if len(cases) == 1:
        return cases[0].name
    idx = space._choice(np.asarray(r["x"], float)[None, :], "fault.case")
    return cases[int(idx[0])].name


def export_evaluations(path: str | Path, which: str, output: str | Path | None = None, *,
                       include_unsimulated: bool = False) -> dict[str, Any]:
    """Write the evaluations of ``which`` to ``output`` (``.csv``, or ``.parquet`` when pandas
    and pyarrow are installed; default ``<results stem>-<criterion>.csv`` next to the
    results file); returns :func:`evaluation_rows`'s summary with the output path."""
    columns, rows, summary = evaluation_rows(path, which,
                                             include_unsimulated=include_unsimulated)
    if output is None:
        safe = which.replace("/", "-")
        output = Path(path).with_name(f"{Path(path).stem}-{safe}.csv")
    out = Path(output)
    if out.suffix.lower() not in (".csv", ".parquet"):
        raise ConfigError(f"{out}: unknown table format {out.suffix!r}, expected .csv or "
                          f".parquet")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        if out.suffix.lower() == ".parquet":
            _write_parquet(out, columns, rows)
        else:
            with open(out, "w", newline="", encoding="utf-8") as fh:
                wr = csv.DictWriter(fh, fieldnames=columns)
                wr.writeheader()
                for r in rows:
                    wr.writerow({k: ("" if r.get(k) is None else
                                     repr(r[k]) if isinstance(r[k], float) else r[k])
                                 for k in columns})
    except OSError as exc:
        raise ConfigError(f"{out}: cannot write the table ({exc.strerror or exc})") from None
    summary["output"] = str(out)
    summary["columns"] = columns
    return summary


def _write_parquet(out: Path, columns: list[str], rows: list[dict[str, Any]]) -> None:
    try:
        import pandas as pd
        import pyarrow  # noqa: F401
    except ImportError:
        raise ConfigError(f"{out}: writing Parquet needs pandas and pyarrow, expected them "
                          f"installed (or write a .csv)") from None
    pd.DataFrame(rows, columns=columns).to_parquet(out, index=False)
