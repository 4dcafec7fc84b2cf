"""``clearance compare A.h5 B.h5``: two clearances side by side, with deltas.

Typical uses: design against design (the same campaign with another FDD file), a plant change
against the baseline (the same design on a changed plant), a fresh run against an old one.
Both files are read through the typed reader (:func:`clearance.open_results`) and the
report's data (:func:`clearance.report.data.collect_from`): a tuning campaign's file shows
the verification clearance of its final design, as in its report.

What is compared (:func:`compare_results`, the JSON of ``--json``):

``files``       per file: path, campaign, status, smoke test, the FDD design (α, β, γ,
                J_th of its FDD text) and the SHA-256 of its campaign, FDD and plant texts;
``differs``     which configuration texts differ between the two (campaign, FDD, plant);
``bounds``      J_f (eq. 15), J_d (eq. 16), the gap J_d − J_f and J_th: A, B, B − A and
                (B − A)/|A|;
``table1``      per OFC case of either file: ϑ_det (eq. 21), t_id − t_f, identified or not,
                the identified bin and whether it is the right one, with the ϑ_det delta;
``verdicts``    each requirement's PASS / FAIL / NOT ASSESSED in A and in B, and whether it
                changed;
``validation``  per criterion of the Monte Carlo validation in both files: n, min, median,
                max, the exceedances of its bound, and the overlaid histograms of the HTML
                page (``--html DIR``: ``compare.html`` and ``compare_montecarlo.png``).

A file that is not a results file, is missing, or is not a campaign's clearance (an LPV-fit
file; a tuning file without a verification yet), or two files without a criterion in common,
is one line naming the file (:class:`clearance.errors.StorageError`, exit 2).
"""

from __future__ import annotations

import base64
import dataclasses
import hashlib
import html
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from clearance.campaign.inspection import ValidationRecord
from clearance.config import finite_or_none
from clearance.errors import ClearanceError, ConfigError, StorageError
from clearance.report.data import ReportData, Verdict
from clearance.report.table import Table1Row

__all__ = ["BOUND_KEYS", "compare_results", "format_compare", "write_compare_html"]

_num = finite_or_none

#: The bounds compared: (label, key of the inspect record).
BOUND_KEYS = (("J_f", "J_f"), ("J_d", "J_d"), ("gap J_d − J_f", "gap"), ("J_th", "threshold"))

#: The configuration texts whose SHA-256 is compared: (label, root attribute or prefix).
_TEXTS = (("campaign", "campaign_toml"), ("fdd", "fdd_toml"), ("plant", "plant_toml_"))


def _sha(texts: Mapping[str, Any], key: str) -> str | None:
    if key.endswith("_"):
        parts = sorted((k, v) for k, v in texts.items() if k.startswith(key) and isinstance(v, str))
        if not parts:
            return None
        return hashlib.sha256("\0".join(f"{k}\0{v}" for k, v in parts).encode()).hexdigest()
    v = texts.get(key)
    return hashlib.sha256(v.encode()).hexdigest() if isinstance(v, str) else None


def _design(text: Any) -> dict[str, float | None]:
    from clearance.config import tomllib

    try:
        t = tomllib.loads(text)["fdd"] if isinstance(text, str) else {}
    except (tomllib.TOMLDecodeError, KeyError, TypeError):
        t = {}
    t = t if isinstance(t, Mapping) else {}
    return {"alpha": _num(t.get("alpha")), "beta": _num(t.get("beta")),
            "gamma_per_s": _num(t.get("gamma_per_s")), "fdd_threshold": _num(t.get("threshold"))}


@dataclasses.dataclass(frozen=True)
class _Side:
    """One file of a comparison: its path, report data and verdicts, and the ``files`` entry
    of the comparison (campaign, status, design, SHA-256 of the stored texts)."""

    path: str
    data: ReportData
    verdicts: tuple[Verdict, ...]
    file: dict[str, Any]

    def validation_stats(self, name: str) -> dict[str, Any] | None:
        """:func:`_val_stats` of criterion ``name``'s Monte Carlo samples."""
        v = self.data.validation.get(name)
        return _val_stats(None if v is None else np.asarray(v, float),
                          self.data.search_bound(name), self.data.info.validation.get(name))


def _read(path: str | Path) -> _Side:
    """What the comparison reads of one file (one line naming it when it cannot)."""
    from clearance.report.data import collect_from
    from clearance.report.verdicts import verdicts
    from clearance.results import open_results

    p = Path(path)
    if not p.exists():
        raise StorageError(f"{p}: no such results file")
    if p.is_dir():
        raise StorageError(f"{p}: is a directory, expected a results file (HDF5)")
    try:
        with open_results(p) as r:
            kind = r.root.get("kind")
            if "campaign_toml" not in r.root:
                raise StorageError(f"{p}: not a campaign's results file (kind {kind!r}), "
                                   "expected the output of clearance run")
            data = collect_from(r)
            if data.source is not None and data.source.iteration is None:
                raise StorageError(f"{p}: the tuning campaign holds no verification "
                                   "clearance yet, nothing to compare")
    except ClearanceError as exc:
        msg = str(exc)
        raise StorageError(msg if str(p) in msg else f"{p}: {msg}") from None
    texts = dict(data.texts)
    if data.fdd_toml:
        texts["fdd_toml"] = data.fdd_toml
    pv = data.info.provenance
    return _Side(path=str(p), data=data, verdicts=verdicts(data), file={
        "file": str(p),
        "campaign": pv.campaign,
        "status": pv.status,
        "smoke_test": bool(data.root.smoke_test),
        "tuning": data.source is not None,
        "design": _design(data.fdd_toml),
        "sha256": {label: _sha(texts, key) for label, key in _TEXTS},
    })


def _delta(a: float | None, b: float | None) -> tuple[float | None, float | None]:
    if a is None or b is None:
        return None, None
    d = b - a
    return d, (d / abs(a) if a != 0 else None)


def _val_stats(v: np.ndarray | None, bound: float | None,
               record: ValidationRecord | None) -> dict[str, Any] | None:
    """n, min, median, max of the validation samples ``v``; ``bound`` (the criterion's search
    bound) and the file's own validation ``record`` (its exceedances of the bound it states
    and its 3/n text, from ``clearance inspect``)."""
    if v is None:
        return None
    v = v[np.isfinite(v)]
    if not v.size:
        return {"n": 0}
    ex = None if record is None else record.exceedances
    return {"n": int(v.size), "min": float(v.min()), "median": float(np.median(v)),
            "max": float(v.max()), "bound": bound,
            "exceedances": None if ex is None else int(ex),
            "text": None if record is None else record.text}


def compare_results(a: str | Path, b: str | Path) -> dict[str, Any]:
    """The comparison of results files ``a`` and ``b`` (see the module docstring).

    Returns
    -------
    dict
        ``files`` ([A, B]), ``differs``, ``bounds`` (list of ``quantity``, ``a``, ``b``,
        ``delta`` = b − a, ``relative`` = (b − a)/|a|), ``table1`` (per case ``case``,
        ``type``, ``a``, ``b`` (rows or None), ``delta_theta_det``), ``verdicts`` (per
        requirement ``requirement``, ``a``, ``b``, ``changed``), ``validation`` (criterion ->
        ``a``, ``b`` statistics), ``common_criteria``; the validation samples themselves
        stay out of the JSON (``_samples``, for the HTML page).
    """
    A, B = _read(a), _read(b)
    ca = list(A.data.info.criteria)
    cb = list(B.data.info.criteria)
    common = [c for c in ca if c in cb]
    if not common:
        raise StorageError(f"{B.path}: has no criterion in common with {A.path} "
                           f"({', '.join(cb) or 'none'} against {', '.join(ca) or 'none'}), "
                           "expected two clearances of the same kind of campaign")
    bounds = []
    for label, key in BOUND_KEYS:
        va = _num(getattr(A.data.info.bounds, key))
        vb = _num(getattr(B.data.info.bounds, key))
        d, rel = _delta(va, vb)
        bounds.append({"quantity": label, "key": key, "a": va, "b": vb, "delta": d,
                       "relative": rel})
    ra = {r.case: r for r in A.data.rows}
    rb = {r.case: r for r in B.data.rows}
    table = []
    for case in list(ra) + [c for c in rb if c not in ra]:
        x, y = ra.get(case), rb.get(case)
        ref = x or y
        d, _ = _delta(_num(x.theta_det) if x else None, _num(y.theta_det) if y else None)
        table.append({"case": case, "type": ref.type, "a": _kept(x), "b": _kept(y),
                      "delta_theta_det": d, "paper_theta_det": ref.paper_theta_det})
    va = {v.requirement: v for v in A.verdicts}
    vb = {v.requirement: v for v in B.verdicts}
    verd = []
    for req in list(va) + [q for q in vb if q not in va]:
        x, y = va.get(req), vb.get(req)
        sa, sb = (None if x is None else x.status), (None if y is None else y.status)
        verd.append({"requirement": req, "a": sa, "b": sb, "changed": sa != sb,
                     "a_text": None if x is None else x.text,
                     "b_text": None if y is None else y.text})
    val: dict[str, Any] = {}
    samples: dict[str, Any] = {}
    for name in [c for c in common if c in A.data.validation or c in B.data.validation]:
        kind = A.data.kind_of(name) if name in A.data.criterion_attrs else B.data.kind_of(name)
        sa_, sb_ = A.validation_stats(name), B.validation_stats(name)
        val[name] = {"kind": kind, "a": sa_, "b": sb_}
        samples[name] = (_samples(A, name), _samples(B, name), kind,
                         sa_ and sa_.get("bound"), sb_ and sb_.get("bound"))
    fa, fb = A.file, B.file
    differs = {label: fa["sha256"][label] != fb["sha256"][label] for label, _ in _TEXTS}
    return {"files": [fa, fb], "differs": differs, "common_criteria": common,
            "only_a": [c for c in ca if c not in cb], "only_b": [c for c in cb if c not in ca],
            "bounds": bounds, "table1": table, "verdicts": verd, "validation": val,
            "thresholds": [_num(A.data.info.bounds.threshold),
                           _num(B.data.info.bounds.threshold)],
            "_samples": samples}


#: What the comparison keeps of each file's Table 1 row.
_ROW_KEEP = ("theta_det", "t_id_minus_tf_s", "identified", "identified_hz", "right_bin",
             "frequency_hz", "amplitude_mm", "t_detec_s", "frequency_error")


def _kept(r: Table1Row | None) -> dict[str, Any] | None:
    """The :data:`_ROW_KEEP` entries of a Table 1 row's JSON (None without a row)."""
    if r is None:
        return None
    d = r.to_dict()
    return {k: d.get(k) for k in _ROW_KEEP}


def _samples(side: _Side, name: str) -> np.ndarray | None:
    """The Monte Carlo samples of criterion ``name`` of one file (None without)."""
    v = side.data.validation.get(name)
    return None if v is None else np.asarray(v, float)


def jsonable_compare(c: Mapping[str, Any]) -> dict[str, Any]:
    """The comparison without its validation samples (for ``--json``)."""
    return {k: v for k, v in c.items() if not k.startswith("_")}


# ------------------------------------------------------------------------------ text


def _f(v: Any, fmt: str = ".4g") -> str:
    x = _num(v)
    return "—" if x is None else f"{x:{fmt}}"


def _pct(v: Any) -> str:
    x = _num(v)
    return "—" if x is None else f"{100 * x:+.1f} %"


def _theta_cell(r: Mapping[str, Any] | None) -> str:
    if r is None:
        return "—"
    if not r.get("identified", True):
        return "MISSED"
    return f"{r['theta_det']:.3f}"


def _bin_cell(r: Mapping[str, Any] | None) -> str:
    from clearance.report.table import bin_text

    if r is None:
        return "—"
    return bin_text(r.get("identified", True), r.get("identified_hz"), r.get("right_bin"))


def format_compare(c: Mapping[str, Any]) -> str:
    """The text of ``clearance compare`` (the default output)."""
    fa, fb = c["files"]
    L = []
    for tag, f in (("A", fa), ("B", fb)):
        d = f["design"]
        L.append(f"{tag}: {f['file']}  (campaign {f['campaign']}, {f['status']}"
                 + (", smoke test" if f["smoke_test"] else "")
                 + (", tuning: final design's verification" if f["tuning"] else "") + ")")
        L.append(f"   design α {_f(d['alpha'])}, β {_f(d['beta'])}, γ {_f(d['gamma_per_s'])} "
                 f"1/s; FDD file's J_th {_f(d['fdd_threshold'])}")
    diff = [k for k, v in c["differs"].items() if v]
    L.append("texts that differ: " + (", ".join(diff) if diff else "none (same campaign, "
                                      "FDD and plant texts)"))
    if c["only_a"] or c["only_b"]:
        L.append(f"criteria only in A: {', '.join(c['only_a']) or '—'}; only in B: "
                 f"{', '.join(c['only_b']) or '—'}")
    L.append("")
    L.append(f"{'bound':<16}{'A':>12}{'B':>12}{'B − A':>12}{'(B − A)/|A|':>13}")
    for b in c["bounds"]:
        L.append(f"{b['quantity']:<16}{_f(b['a']):>12}{_f(b['b']):>12}"
                 f"{(_f(b['delta'], '+.4g')):>12}{_pct(b['relative']):>13}")
    if c["table1"]:
        L.append("")
        L.append(f"{'Table 1 case':<20}{'ϑ_det A':>9}{'ϑ_det B':>9}{'B − A':>9}   "
                 f"{'identified bin A':<26}{'identified bin B':<26}")
        for r in c["table1"]:
            L.append(f"{r['case']:<20}{_theta_cell(r['a']):>9}{_theta_cell(r['b']):>9}"
                     f"{_f(r['delta_theta_det'], '+.3f'):>9}   {_bin_cell(r['a']):<26}"
                     f"{_bin_cell(r['b']):<26}")
    L.append("")
    L.append(f"{'requirement':<22}{'A':<14}{'B':<14}")
    for v in c["verdicts"]:
        L.append(f"{v['requirement']:<22}{v['a'] or '—':<14}{v['b'] or '—':<14}"
                 + ("CHANGED" if v["changed"] else ""))
    if c["validation"]:
        L.append("")
        L.append("Monte Carlo validation (n, median, most critical sample, exceedances of the "
                 "file's bound):")
        for name, v in c["validation"].items():
            for tag in ("a", "b"):
                s = v[tag]
                if s is None or not s.get("n"):
                    L.append(f"  {name:<28}{tag.upper()}: no samples")
                    continue
                crit = s["min"] if v["kind"] == "detection" else s["max"]
                L.append(f"  {name:<28}{tag.upper()}: n = {s['n']:<6} median {_f(s['median']):<9}"
                         f" {'min' if v['kind'] == 'detection' else 'max'} {_f(crit):<9} "
                         f"exceedances {s['exceedances'] if s['exceedances'] is not None else '—'}")
    return "\n".join(L) + "\n"


# ------------------------------------------------------------------------------ HTML


def compare_figure(samples: Mapping[str, Any], thresholds: Sequence[float | None],
                   labels: Sequence[str], path: str | Path) -> Path:
    """Overlaid Monte Carlo histograms of the two files, one panel per criterion validated in
    both (``samples``: criterion -> (values A, values B, kind, bound A, bound B)), with each
    file's search bound (solid) and J_th (dashed, J_f and J_d panels)."""
    from clearance.report.figures import _pyplot, _save

    plt = _pyplot()
    names = [n for n, s in samples.items() if s[0] is not None and s[1] is not None]
    if not names:
        raise ConfigError("no criterion has Monte Carlo samples in both files")
    cols = 2 if len(names) > 1 else 1
    rows = math.ceil(len(names) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(10 if cols == 2 else 8, 3.2 * rows),
                             constrained_layout=True, squeeze=False)
    for k, ax in enumerate(axes.ravel()):
        if k >= len(names):
            ax.set_visible(False)
            continue
        name = names[k]
        va, vb, kind, ba, bb = samples[name]
        va, vb = np.asarray(va, float), np.asarray(vb, float)
        va, vb = va[np.isfinite(va)], vb[np.isfinite(vb)]
        allv = np.concatenate([va, vb])
        marks = [m for m in (ba, bb) if m is not None]
        if kind in ("false_alarm", "detection"):
            marks += [t for t in thresholds if t is not None]
        lo, hi = float(min(allv.min(), *marks)), float(max(allv.max(), *marks))
        log = lo > 0 and hi / lo > 20
        bins = np.geomspace(lo, hi, 41) if log else np.linspace(lo, hi if hi > lo else lo + 1, 41)
        for v, lab, color, bd in ((va, labels[0], "C0", ba), (vb, labels[1], "C1", bb)):
            ax.hist(v, bins=bins, histtype="stepfilled", alpha=0.35, color=color,
                    label=f"{lab}: n = {v.size}")
            ax.hist(v, bins=bins, histtype="step", lw=1.2, color=color)
            if bd is not None:
                ax.axvline(bd, color=color, lw=1.6, label=f"{lab} search bound {bd:.4g}")
        if kind in ("false_alarm", "detection"):
            for t, lab, color in zip(thresholds, labels, ("C0", "C1")):
                if t is not None:
                    ax.axvline(t, color=color, ls="--", lw=1.2, label=f"{lab} J_th {t:.4g}")
        if log:
            ax.set_xscale("log")
        ax.set_title(name, fontsize=10)
        ax.set_xlabel({"false_alarm": "max θ over the run [mm]",
                       "detection": "max θ over [t_f, t_f + t_detec] [mm]"}.get(
                           kind, "ϑ = (t_id − t_f)/t_detec [-]"))
        ax.set_ylabel("samples [count]")
        ax.legend(loc="best", fontsize=7)
        ax.grid(True, lw=0.3, alpha=0.6)
    fig.suptitle("Monte Carlo validation: A against B", fontsize=10)
    return _save(fig, path)


def _e(v: Any) -> str:
    return html.escape("" if v is None else str(v), quote=True)


def _table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    h = "".join(f"<th>{_e(c)}</th>" for c in header)
    b = "".join("<tr>" + "".join(f"<td>{_e(c)}</td>" for c in r) + "</tr>" for r in rows)
    return f"<table><thead><tr>{h}</tr></thead><tbody>{b}</tbody></table>"


def write_compare_html(c: Mapping[str, Any], out_dir: str | Path) -> dict[str, str]:
    """Write ``compare.html`` (self-contained: the figure embedded) and
    ``compare_montecarlo.png`` into ``out_dir``; returns their paths."""
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"{out}: exists and is not a directory, expected a directory for "
                          "--html")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"cannot create {out}: {exc.strerror}") from None
    fa, fb = c["files"]
    fig_html = ""
    png = out / "compare_montecarlo.png"
    try:
        compare_figure(c["_samples"], c["thresholds"], ("A", "B"), png)
        data = base64.b64encode(png.read_bytes()).decode("ascii")
        fig_html = (f'<figure><img src="data:image/png;base64,{data}" alt="Monte Carlo '
                    'validation, A against B" style="max-width:100%"><figcaption>Overlaid '
                    "Monte Carlo validation samples of A (blue) and B (orange) per criterion "
                    "validated in both, with each file's search bound (solid) and J_th "
                    "(dashed).</figcaption></figure>")
    except ConfigError as exc:
        fig_html = f"<p>No overlaid histograms: {_e(exc)}.</p>"
        png = None
    text = format_compare(c)
    bounds = [(b["quantity"], _f(b["a"]), _f(b["b"]), _f(b["delta"], "+.4g"),
               _pct(b["relative"])) for b in c["bounds"]]
    t1 = [(r["case"], _theta_cell(r["a"]), _theta_cell(r["b"]), _f(r["delta_theta_det"], "+.3f"),
           _bin_cell(r["a"]), _bin_cell(r["b"]), _f(r.get("paper_theta_det"), ".2f"))
          for r in c["table1"]]
    ver = [(v["requirement"], v["a"] or "—", v["b"] or "—", "CHANGED" if v["changed"] else "")
           for v in c["verdicts"]]
    css = ("body{font-family:sans-serif;max-width:1050px;margin:1em auto;padding:0 1em}"
           "table{border-collapse:collapse;margin:.5em 0}td,th{border:1px solid #ccc;"
           "padding:.2em .5em;text-align:right}td:first-child,th:first-child{text-align:left}"
           "pre{background:#f6f6f6;padding:.5em;overflow-x:auto;font-size:.85em}")
    page = (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8"><title>clearance '
        f"compare</title><style>{css}</style></head><body><h1>Comparison of two clearances</h1>"
        f"<p><b>A</b>: <code>{_e(fa['file'])}</code> (campaign {_e(fa['campaign'])}, "
        f"{_e(fa['status'])}{', smoke test' if fa['smoke_test'] else ''})<br>"
        f"<b>B</b>: <code>{_e(fb['file'])}</code> (campaign {_e(fb['campaign'])}, "
        f"{_e(fb['status'])}{', smoke test' if fb['smoke_test'] else ''})<br>Texts that "
        f"differ: {_e(', '.join(k for k, v in c['differs'].items() if v) or 'none')}.</p>"
        "<h2>Bounds</h2>" + _table(["bound", "A", "B", "B − A", "(B − A)/|A|"], bounds)
        + ("<h2>Table 1</h2>" + _table(["case", "ϑ_det A", "ϑ_det B", "B − A",
                                        "identified bin A", "identified bin B", "ϑ_det paper"],
                                       t1) if t1 else "")
        + "<h2>Verdicts</h2>" + _table(["requirement", "A", "B", ""], ver)
        + "<h2>Monte Carlo validation</h2>" + fig_html
        + f"<h2>As text</h2><pre>{_e(text)}</pre></body></html>\n"
    )
    path = out / "compare.html"
    try:
        path.write_text(page, encoding="utf-8")
        (out / "compare.json").write_text(
            json.dumps(jsonable_compare(c), indent=2, ensure_ascii=False) + "\n",
            encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"cannot write into {out}: {exc.strerror}") from None
    return {"html": str(path), "figure": str(png) if png else None,
            "json": str(out / "compare.json")}
