"""The cleared domain of a finished clearance: the ``[cleared]`` record of an FDD file
(:func:`cleared_record`), whether a scenario lies inside it (:func:`in_cleared_domain`), and
``clearance export-fdd`` of a clearance file (:func:`export_clearance_fdd`).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from clearance.campaign.reader import (
    open_read,
)
from clearance.config import (
    finite_or_none,
)
from clearance.errors import StorageError
from clearance.io import layout
from clearance.simulation.scenario import (
    FLIGHT_KEYS,
)

_num = finite_or_none

__all__ = [
    "cleared_record",
    "export_clearance_fdd",
    "in_cleared_domain",
]


def cleared_record(rf: Any, path: Path, campaign_name: str) -> dict[str, Any]:
    """What a finished clearance (in ``rf``, a results file or a
    :class:`clearance.io.view.SubTree` of a tuning's verification) cleared the design
    for, as the ``[cleared]`` table of an FDD file.

    Keys: ``campaign``, ``results_file``, ``results_sha256`` (of the whole file), the
    envelope box of J_f (``vcas_kt``, ``altitude_ft``, ``mass_kg``, ``xcg_frac_mac`` as
    ``[lo, hi]``; the envelope's Mach limit applies too), ``maneuvers`` and ``wind`` (the J_f
    classes U and D),
    ``gust`` (the discrete-gust class, when there is one), ``faults`` (kind, frequency and
    amplitude ranges of J_d's fault class), ``J_f``, ``J_d``, ``J_th``, ``noise_quantile``,
    ``noise_confidence``, ``violations`` (the ϑ_det and frequency-error cases that failed),
    ``not_required`` (when there are any: the Table 1 points below A_req(f), with their
    ϑ_det; reported, not required) and ``requirements_met``.  Read back by
    :func:`in_cleared_domain`.
    """
    import hashlib

    from clearance.simulation.scenario import INTENSITIES

    res = rf.read_attrs(layout.RESULTS) if rf.has(layout.RESULTS) else {}
    if res.get("status") != "complete":
        raise StorageError(f"{path}: the clearance is not finished")
    jf = layout.criterion_group("J_f")
    ca = rf.read_attrs(jf) if rf.has(jf) else None
    if ca is None:
        raise StorageError(f"{path}: no false-alarm criterion J_f: nothing was cleared")
    sp = json.loads(ca["space_json"])
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    rec: dict[str, Any] = {"campaign": campaign_name, "results_file": str(path),
                           "results_sha256": h.hexdigest()}
    for k in FLIGHT_KEYS:
        rec[k] = [float(v) for v in sp["flight"][k]]
    rec["maneuvers"] = list(sp["maneuvers"])
    rec["wind"] = ("none",) + INTENSITIES
    rec["wind"] = rec["wind"][int(sp["wind_max"])]
    if sp.get("gust"):
        rec["gust"] = {k: [float(v) for v in b] for k, b in sp["gust"].items()}
        rec["gust"]["alleviation"] = float(sp.get("gust_alleviation", 1.0))
    if rf.has(layout.criterion_group("J_d")):
        dsp = json.loads(rf.read_attrs(layout.criterion_group("J_d"))["space_json"])
        rec["faults"] = [_fault_record(f) for f in dsp["faults"]]
    for k, key in (("J_f", "J_f"), ("J_d", "J_d"), ("J_th", "threshold")):
        v = _num(res.get(key))
        if v is not None:
            rec[k] = float(v)
    q, c = _num(ca.get("noise_quantile")), _num(ca.get("noise_confidence"))
    if q is not None:
        rec["noise_quantile"], rec["noise_confidence"] = float(q), float(c)
    # what did not clear: the detection-time and frequency-error cases that failed
    bad, extra = [], []
    for name in rf.read_attrs("/").get("criteria", []):
        if (name.startswith(("theta_det/", "frequency_error/"))
                and rf.has(layout.result_group(name))):
            ra = rf.read_attrs(layout.result_group(name))
            if name.startswith("theta_det/") and not bool(ra.get("required", True)):
                # a Table 1 point below A_req(f): reported, not required
                v = _num(ra.get("theta_det"))
                extra.append(name + (f" = {v:.4g}" if v is not None else ""))
            if bool(ra.get("violation")):
                v = _num(ra.get("theta_det"))
                bad.append(name + (f" = {v:.4g}" if v is not None and name.startswith("theta")
                                   else ""))
    rec["violations"] = bad
    if extra:
        rec["not_required"] = extra
    rec["requirements_met"] = bool(not bad and rec.get("J_f", np.inf) < rec.get("J_th", 0.0)
                                   < rec.get("J_d", -np.inf))
    return rec


def in_cleared_domain(cleared: Mapping[str, Any] | None, scen: Any, envelope: Any
                      ) -> tuple[bool | None, list[str]]:
    """Whether a scenario lies in the domain an FDD file was cleared for.

    Returns ``(None, [])`` when the FDD file has no ``[cleared]`` record, else the verdict and
    the reasons it is outside (flight point outside the box or above the Mach limit,
    manoeuvre kind, wind intensity or gust outside the classes, an OFC outside the fault
    class).
    """
    from clearance.models.aircraft import envelope_margin
    from clearance.simulation.scenario import INTENSITIES

    if not cleared:
        return None, []
    why: list[str] = []
    fl = scen.flight
    for k in FLIGHT_KEYS:
        lo, hi = cleared.get(k, (-np.inf, np.inf))
        if not lo - 1e-9 <= fl[k] <= hi + 1e-9:
            why.append(f"flight.{k} = {fl[k]:g} outside the cleared [{lo:g}, {hi:g}]")
    m = float(np.asarray(envelope_margin(envelope, fl["vcas_kt"], fl["altitude_ft"],
                                         fl["mass_kg"], fl["xcg_frac_mac"])).reshape(-1)[0])
    if m > 0.0:
        why.append("flight point outside the envelope (Mach limit)")
    kind = scen.maneuver["kind"]
    if kind not in cleared.get("maneuvers", []):
        why.append(f"manoeuvre {kind!r} not in the cleared class {cleared.get('maneuvers')}")
    w = scen.wind
    levels = ("none",) + INTENSITIES
    if "intensity" in w and levels.index(w["intensity"]) > levels.index(cleared.get("wind",
                                                                                    "none")):
        why.append(f"turbulence {w['intensity']!r} beyond the cleared {cleared.get('wind')!r}")
    if "onset_s" in w:
        g = cleared.get("gust")
        if not g:
            why.append("a discrete gust, but no gust class was cleared")
        else:
            for k in ("length_m", "onset_s", "vertical", "longitudinal"):
                lo, hi = g[k]
                if not lo - 1e-9 <= w[k] <= hi + 1e-9:
                    why.append(f"wind.{k} = {w[k]:g} outside the cleared gust class "
                               f"[{lo:g}, {hi:g}]")
    f = scen.fault
    if f.get("kind", "none") != "none":
        ok = any(c["kind"] == f["kind"]
                 and c["frequency_hz"][0] - 1e-9 <= f["frequency_hz"] <= c["frequency_hz"][1]
                 + 1e-9 and f["amplitude_mm"] >= _least_amplitude(c, f["frequency_hz"]) - 1e-9
                 for c in cleared.get("faults", []))
        if not ok:
            why.append(f"{f['kind']} OFC of {f['amplitude_mm']:g} mm at {f['frequency_hz']:g} Hz "
                       "is outside the cleared fault class")
    return not why, why


def _fault_record(f: Mapping[str, Any]) -> dict[str, Any]:
    """One fault case of J_d's class for ``[cleared]``: kind, frequency and amplitude ranges,
    and for a band case its requirement curve A_req(f) (``a_req_hz``, ``a_req_mm``): the
    cleared amplitudes at f start at max(amplitude_mm[0], A_req(f))."""
    out = {"kind": f["kind"], "frequency_hz": [float(v) for v in f["frequency_hz"]],
           "amplitude_mm": [float(v) for v in f["amplitude_mm"]]}
    if f.get("a_req_hz"):
        out["a_req_hz"] = [float(v) for v in f["a_req_hz"]]
        out["a_req_mm"] = [float(v) for v in f["a_req_mm"]]
    return out


def _least_amplitude(c: Mapping[str, Any], f_hz: float) -> float:
    """The smallest cleared amplitude [mm] of fault case ``c`` of ``[cleared]`` at ``f_hz``."""
    lo = float(c["amplitude_mm"][0])
    if c.get("a_req_hz"):
        lo = max(lo, float(np.interp(f_hz, c["a_req_hz"], c["a_req_mm"])))
    return lo


def export_clearance_fdd(path: str | Path, output: str | Path, *, command: str | None = None,
                         overwrite: bool = False) -> dict[str, Any]:
    """The FDD file of a finished clearance: the campaign's FDD parameters with the
    threshold the clearance used (J_th, derived or given) and the ``[cleared]`` record
    (:func:`cleared_record`), so that the design carries the domain it was cleared for."""
    from clearance.config import check_writable, tomllib
    from clearance.fdd.params import fdd_from_table, fdd_to_toml

    path = Path(path)
    check_writable([Path(output)], overwrite=overwrite)
    with open_read(path) as rf:
        root = rf.read_attrs("/")
        rec = cleared_record(rf, path, str(root.get("campaign_name")))
        fdd_text = root.get("fdd_toml", "")
        res = rf.read_attrs(layout.RESULTS)
    try:
        base = fdd_from_table(tomllib.loads(fdd_text)["fdd"], source=f"{path}:fdd_toml")
    except (tomllib.TOMLDecodeError, KeyError, TypeError):
        raise StorageError(f"{path}: the stored FDD configuration is not readable") from None
    thr = _num(res.get("threshold"))
    fdd = base._replace(threshold=float(thr)) if thr is not None else base
    cmd = command or f"clearance export-fdd {path} -o {output}"
    header = "\n".join([
        "FDD chain parameters (residual generator eq. 7/11, Narendra eq. 12/13, decision eq. 14,",
        "recursive DFT bank eq. 18-20), read by clearance.fdd.params.load_fdd.",
        f"Written by: {cmd}",
        f"from the clearance campaign {root.get('campaign_name')} "
        f"({root.get('campaign_source')}), finished {root.get('completed_utc')}.",
        "threshold is the J_th the clearance used; [cleared] records the domain it was cleared",
        "for (clearance simulate --json reports in_cleared_domain against it).",
    ])
    text = fdd_to_toml(fdd, header=header, cleared=rec)
    from clearance.config import write_text_file

    out = write_text_file(output, text, overwrite=overwrite)
    return {"output": str(out), "alpha": fdd.alpha, "beta": fdd.beta,
            "gamma_per_s": fdd.gamma_per_s, "threshold": fdd.threshold, "verified": True,
            "cleared": rec}
