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
    gust_length_m, gust_onset_s,               the 1-cosine gust, of a criterion with a gust
    gust_vertical_frac_uds, ...                class (fractions of U_ds; empty without one)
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
import dataclasses
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from clearance.campaign.reader import unit_suffixed
from clearance.errors import ConfigError, StorageError
from clearance.io import layout

__all__ = ["evaluation_rows", "export_evaluations", "export_known", "export_scenario",
           "unit_suffixed"]

def evaluation_rows(path: str | Path, which: str, *, include_unsimulated: bool = False
                    ) -> tuple[list[str], list[dict[str, Any]], dict[str, Any]]:
    """The evaluations of criterion ``which`` of a results file as rows
    (:meth:`clearance.results.Results.evaluations`).

    Returns
    -------
    columns : the column names, in order.
    rows : one dict per row (``None`` for an empty cell).
    summary : criterion, stages, counts (``rows``, ``not_simulated``), the criterion's unit.
    """
    from clearance.results import open_results

    path = Path(path)
    with open_results(path) as r:
        ev = r.evaluations(which, include_unsimulated=include_unsimulated)
    summary = {"criterion": which, "results": str(path), "stages": list(ev.stages),
               "rows": len(ev.rows), "not_simulated": ev.not_simulated,
               "included_not_simulated": include_unsimulated,
               "value_unit": ev.value_unit, "noise_seeds": list(ev.noise_seeds)}
    return list(ev.columns), list(ev.rows), summary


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


def export_scenario(path: str | Path, which: str, output: str | Path, *,
                    overwrite: bool = False) -> dict[str, Any]:
    """Write the stored worst case ``which`` (``J_f``, ``J_d``, ``theta_det/<case>``) of a
    results file as a scenario TOML file that ``clearance simulate`` replays (and, when the
    run's FDD parameters are not the shipped ones, ``OUTPUT.fdd.toml`` beside it).  Existing
    output files are refused, before anything is written, unless ``overwrite``.

    Returns a dict with the criterion, its stored value, the noise seed and the output path.
    """
    from clearance.config import check_writable, tomllib
    from clearance.simulation.scenario import parse_scenario

    out = Path(output)
    check_writable([out, out.with_name(out.stem + ".fdd.toml"),
                    out.with_name(out.stem + ".plant") / "plant.toml"], overwrite=overwrite)
    from clearance.results import open_results

    asked = which
    with open_results(path) as r:
        wc = r.worst(which)
        root = r.root_of(which)
    g = layout.worst_group(wc.criterion)
    text, a = wc.scenario_toml, wc.attrs
    try:
        scen = parse_scenario(tomllib.loads(text), source=f"{path}:{g}")
    except tomllib.TOMLDecodeError as exc:
        raise StorageError(f"{path}: {g}/scenario_toml is not valid TOML ({exc})") from None
    from clearance.fdd.params import fdd_from_table, fdd_to_toml

    # the FDD parameters of the run (J_th of the criterion) and the plant files, beside the
    # scenario and named in its [files] table: `clearance simulate OUT` replays the run
    fdd_text = root.get("fdd_toml", "")
    try:
        fdd = fdd_from_table(tomllib.loads(fdd_text)["fdd"], source=f"{path}:fdd_toml")
    except (tomllib.TOMLDecodeError, KeyError, TypeError):
        raise StorageError(f"{path}: the stored FDD configuration (fdd_toml) is not readable"
                           ) from None
    fdd = fdd._replace(threshold=float(a.get("threshold", fdd.threshold)))
    fout = out.with_name(out.stem + ".fdd.toml")
    pdir = out.with_name(out.stem + ".plant")
    plant_files = _plant_files(root, path)
    scen = dataclasses.replace(scen, files={"plant": f"{pdir.name}/plant.toml",
                                            "fdd": fout.name})
    header = (f"Worst case {asked} of {path}: value {a.get('value')!r} (noise seed "
              f"{a.get('noise_seed')})\nreplay with: clearance simulate {out.name}\n"
              f"(the run's FDD parameters, J_th = {fdd.threshold!r}, and plant files are "
              f"beside it: {fout.name}, {pdir.name}/)")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        pdir.mkdir(exist_ok=True)
        for name, body in plant_files.items():
            (pdir / name).write_text(body, encoding="utf-8")
        fout.write_text(fdd_to_toml(fdd, header=f"FDD parameters of the worst case {asked} of "
                                                f"{path} (J_th of the run)"), encoding="utf-8")
        out.write_text(scen.to_toml(header=header), encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"cannot write {exc.filename or out}: {exc.strerror}") from None
    return {"criterion": asked, "value": a.get("value"), "noise_seed": a.get("noise_seed"),
            "threshold": a.get("threshold"), "output": str(out), "fdd_output": str(fout),
            "plant_output": str(pdir / "plant.toml"), "notes": []}


def _plant_files(root: Mapping[str, Any], path: Any) -> dict[str, str]:
    """The stored plant texts as files of one directory: ``plant.toml`` (its part paths
    reduced to file names when they were not) and each part."""
    from clearance.config import dict_to_toml, tomllib
    from clearance.simulation.plant import PLANT_PARTS

    text = root.get("plant_toml_plant")
    try:
        table = tomllib.loads(text)["plant"]
    except (tomllib.TOMLDecodeError, KeyError, TypeError):
        raise StorageError(f"{path}: the stored plant configuration (plant_toml_plant) is not "
                           "readable") from None
    files: dict[str, str] = {}
    names = {}
    for part in PLANT_PARTS:
        body = root.get(f"plant_toml_{part}")
        if not isinstance(body, str) or part not in table:
            raise StorageError(f"{path}: the stored plant lacks its {part} text "
                               f"(plant_toml_{part})")
        names[part] = Path(str(table[part])).name
        files[names[part]] = body
    if all(str(table[p]) == names[p] for p in PLANT_PARTS):
        files["plant.toml"] = text
    else:
        files["plant.toml"] = dict_to_toml({"plant": names}, header=(
            f"plant of {path} (the stored part files, beside this one)"))
    return files


def export_known(path: str | Path, output: str | Path, *, merge: bool = False,
                 overwrite: bool = False, criteria: list[str] | None = None
                 ) -> dict[str, Any]:
    """Write the stored worst case of every criterion of a results file (or of those whose
    name starts with one of ``criteria``) as the ``[[case]]`` tables of a known-cases file
    (:mod:`clearance.campaign.known`), for a campaign's ``known_cases``.

    ``merge``: ``output`` exists and its cases are kept, the new ones appended unless the
    same criterion and scenario is there already; otherwise an existing ``output`` is refused
    unless ``overwrite``.  Returns the output, the criteria exported and the counts.
    """
    import datetime as dt

    from clearance.campaign.known import case_table, load_known, write_known
    from clearance.config import check_writable, tomllib
    from clearance.results import open_results

    out = Path(output)
    if merge and out.exists():
        load_known(out)  # validates the file before the results are read
    elif not overwrite:
        check_writable([out], overwrite=False)
    new, names = [], []
    with open_results(path) as r:
        all_names = list(r.criteria)
        if not all_names:
            raise StorageError(f"{path}: holds no criterion yet")
        root = r.root_of(all_names[0])
        when = str(root.get("completed_utc", root.get("started_utc", "")))
        found = (f"{Path(path).name} (campaign {root.get('campaign_name', '?')}, "
                 f"{when}, package {root.get('package_version', '?')})")
        for name in all_names:
            if criteria and not any(name.startswith(c) for c in criteria):
                continue
            try:
                wc = r.worst(name)
            except StorageError:
                continue  # no worst case yet (an unfinished run): nothing known
            space = r.campaign(name).criterion(wc.criterion).criterion.space
            try:
                scen = tomllib.loads(wc.scenario_toml)
            except tomllib.TOMLDecodeError as exc:
                raise StorageError(f"{path}: the worst case of {name} is not valid TOML "
                                   f"({exc})") from None
            new.append(case_table(wc.criterion, space.names, wc.x, scen, wc.value, wc.stage,
                                  found))
            names.append(wc.criterion)
    if criteria and not names:
        raise ConfigError(f"{path}: no worst case of a criterion matching "
                          f"{', '.join(criteria)}")
    counts = write_known(out, new, keep_existing=merge, overwrite=overwrite, note=(
        "Written by clearance export-known on "
        f"{dt.datetime.now(dt.timezone.utc).strftime('%Y-%m-%d')}."))
    return {"output": str(out), "criteria": names, **counts}
