"""The paper's Table 1 reproduced on our plant, beside the paper's numbers (docs/design.md §8, §9).

Varga & Ossmann, *LPV-model based identification approach of oscillatory failure cases*,
§7, Table 1 "Worst-case analysis results": the worst-case normalised detection time ϑ_det
(eq. 21) of three liquid and three solid OFCs at 0.5, 1.5 and 7 Hz in cruise.  Our rows come
from the ``/results/theta_det/<case>`` groups of a campaign results file (through
:func:`clearance.campaign.inspect_results`).

A row (a :class:`Table1Row` of :func:`table_rows`; its ``to_dict()`` is the JSON of
``clearance table --json``)::

    {"type", "frequency_hz", "t_detec_s", "t_id_minus_tf_s", "theta_det",   # ours
     "paper_theta_det", "paper_t_detec_s", "paper_t_id_minus_tf_s",         # the paper's
     "case", "amplitude_mm", "identified",
     "identified_hz", "right_bin",                       # the worst case's identified bin
     "frequency_error", "frequency_error_hz", "frequency_error_identified_hz"}

``identified_hz`` is the centre frequency of the DFT bin (eq. 19) that named the OFC in the
worst case of ϑ_det (None when not identified) and ``right_bin`` whether that bin contains
the true OFC frequency ``frequency_hz`` (the run's own ``frequency_correct``, read from the
stored worst case; None when the worst case is not at hand).  ``frequency_error`` is the
``[frequency_error]`` criterion of the case when the campaign has one: 0 when every scenario
of its searches was named in the right bin, 1 when one was not (``frequency_error_hz`` and
``frequency_error_identified_hz``: the true and the identified frequency of its worst case).

``t_id_minus_tf_s`` is ``None`` for an OFC that was not identified (ϑ_det is then the
campaign's missed-identification penalty, a violation); the paper's values are ``None`` for a
case the paper does not list.

Golden files (``tests/golden/table1_cruise.json``, ``tests/golden/table1_quick.json``)
-----------------------------------------------------------------------------------
The rows computed from a campaign, the bounds J_f, J_d, J_th, and the :data:`TOLERANCES` with
which :func:`compare_golden` compares a new table to it.

- ``table1_cruise.json``: the **clearance's** Table 1, from the full budgets of
  ``campaigns/cruise-clearance.toml`` (the table of the README).  CI runs that campaign and
  ``tests/report/test_table_cruise.py`` (marker ``cruise``) compares its table with this file.
  Its violations (ϑ_det > 1, missed identifications) are recorded in the file
  (``violations``, written with ``--record-violations``) and compared as verdicts: a row whose
  requirement is met in one table and violated in the other is a difference, whatever the
  tolerance.
- ``table1_quick.json``: the quick campaign's table, a **smoke test, not a clearance** (its
  budgets are far too small to find the worst cases): it checks that the chain runs and
  reproduces itself; it must meet every requirement.

Each is written only by the explicit command::

    clearance table --results results/cruise-clearance.h5 --record-violations \
        --write-golden tests/golden/table1_cruise.json
    clearance table --results results/quick.h5 --write-golden tests/golden/table1_quick.json

never by a test.  The tolerances and why (Ts = 0.01 s is the FDD sample time):

* ``type``, ``frequency_hz``, the set of rows: exact (a missing or extra row fails);
* ``identified``: exact (a missed identification is never "close" to a hit);
* ``t_detec_s`` = 3/f: 1e-9 s (computed, no simulation involved);
* ``t_id_minus_tf_s``: 2 samples = 0.02 s.  t_id and t_f are sample instants, so the value
  moves in steps of Ts; floating-point differences between CPUs (numba ``fastmath``, other
  SIMD widths, other libm) can move a threshold crossing of θ or of |Y(ω)| by a sample or two;
* ``theta_det`` = (t_id − t_f)/t_detec: the same 2 samples over t_detec, i.e.
  2·0.01/0.4286 = 0.047 at 7 Hz, 0.010 at 1.5 Hz, 0.0033 at 0.5 Hz (its resolution is one
  sample over t_detec: 0.023, 0.005, 0.0017);
* ``J_f``, ``J_d``, ``threshold``: 5 % relative.  They are maxima/minima of the continuous
  θ(t), so round-off changes them by far less; 5 % is a change of the model or the search,
  and J_th moves the ϑ_det crossings.

On the machine that wrote the golden file a rerun reproduces it exactly (seeded, and a
scenario's result does not depend on its batch).  A difference beyond these tolerances means
that the plant, the FDD chain or the searches changed (or a search took another path): look
at it, then regenerate the file on purpose with the command above.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import hashlib
import json
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from clearance.config import finite_or_none
from clearance.errors import ConfigError

__all__ = [
    "CRUISE_GOLDEN_COMMAND",
    "GOLDEN_COMMAND",
    "PAPER_CITATION",
    "PAPER_TABLE1",
    "TOLERANCES",
    "FrequencyErrorCell",
    "Table1Row",
    "add_right_bin",
    "bin_text",
    "check_requirements",
    "compare_golden",
    "frequency_error_cell",
    "golden_document",
    "identified_cell",
    "load_golden",
    "markdown_table",
    "not_required_text",
    "paper_design_cell",
    "table_of",
    "table_rows",
    "write_golden",
]

#: Where the paper's numbers come from.
PAPER_CITATION = (
    'A. Varga, D. Ossmann, "LPV-model based identification approach of '
    'oscillatory failure cases", §7, Table 1 (worst-case analysis results, '
    "cruise flight)"
)

#: Table 1 of the paper: (type, OFC frequency [Hz]) -> t_detec [s], t_id − t_f [s], ϑ_det.
PAPER_TABLE1: dict[tuple[str, float], dict[str, float]] = {
    ("liquid", 0.5): {"t_detec_s": 6.0, "t_id_minus_tf_s": 3.72, "theta_det": 0.62},
    ("solid", 0.5): {"t_detec_s": 6.0, "t_id_minus_tf_s": 3.54, "theta_det": 0.59},
    ("liquid", 1.5): {"t_detec_s": 2.0, "t_id_minus_tf_s": 1.36, "theta_det": 0.68},
    ("solid", 1.5): {"t_detec_s": 2.0, "t_id_minus_tf_s": 1.26, "theta_det": 0.63},
    ("liquid", 7.0): {"t_detec_s": 0.42, "t_id_minus_tf_s": 0.34, "theta_det": 0.82},
    ("solid", 7.0): {"t_detec_s": 0.42, "t_id_minus_tf_s": 0.32, "theta_det": 0.75},
}

#: Tolerances of :func:`compare_golden` (see the module docstring for the argument).
TOLERANCES: dict[str, Any] = {
    "ts_s": 0.01,
    "samples": 2,
    "t_detec_s_abs": 1e-9,
    "t_id_minus_tf_s_abs": 0.02,
    "theta_det_abs": "samples * ts_s / t_detec_s (per row)",
    "bounds_rel": 0.05,
    "exact": ["type", "frequency_hz", "identified", "the set of rows"],
}

GOLDEN_COMMAND = (
    "clearance table --results results/quick.h5 --write-golden tests/golden/table1_quick.json"
)
#: The command that writes the clearance's golden table (:mod:`module docstring <.table>`).
CRUISE_GOLDEN_COMMAND = (
    "clearance table --results results/cruise-clearance.h5 --record-violations "
    "--write-golden tests/golden/table1_cruise.json"
)

ROW_KEYS = ("type", "frequency_hz", "t_detec_s", "t_id_minus_tf_s", "theta_det", "paper_theta_det")


_num = finite_or_none


def paper_row(kind: str, frequency_hz: float) -> dict[str, float] | None:
    """The paper's Table 1 entry of an OFC (None if the paper does not list it)."""
    for (k, f), v in PAPER_TABLE1.items():
        if k == str(kind).lower() and abs(f - float(frequency_hz)) < 1e-9:
            return v
    return None


@dataclasses.dataclass(frozen=True)
class FrequencyErrorCell:
    """The ``[frequency_error]`` criterion of a Table 1 case: its value (0: every scenario
    named in the right bin, 1: one was not), and its worst case's true and identified
    frequency [Hz] (None where not identified)."""

    value: float | None
    frequency_hz: float | None
    identified_hz: float | None


@dataclasses.dataclass(frozen=True)
class Table1Row:
    """A row of Table 1: ours (type, frequency, t_detec = 3/f, t_id − t_f, ϑ_det of eq. 21,
    amplitude, identified and the identified bin's centre frequency, whether that bin holds
    the true frequency) beside the paper's; the case's frequency error when the campaign has
    one; the paper design's ϑ_det on our plant in a tuning file's report
    (``paper_design``: whether that column is there).  :meth:`to_dict` is the row's JSON
    (``clearance table --json``, ``report.json``), see the module docstring."""

    type: str
    frequency_hz: float
    t_detec_s: float
    t_id_minus_tf_s: float | None
    theta_det: float
    paper_theta_det: float | None
    paper_t_detec_s: float | None
    paper_t_id_minus_tf_s: float | None
    case: str
    amplitude_mm: float | None
    identified: bool
    identified_hz: float | None
    right_bin: bool | None = None
    frequency_error: FrequencyErrorCell | None = None
    paper_design: bool = False
    paper_design_theta_det: float | None = None
    paper_design_identified: bool | None = None
    #: A Table 1 point below its kind's A_req(f): that A_req [mm]; reported beside the
    #: paper's, not a requirement (None: a requirement).
    a_req_mm: float | None = None

    _BASE = ("type", "frequency_hz", "t_detec_s", "t_id_minus_tf_s", "theta_det",
             "paper_theta_det", "paper_t_detec_s", "paper_t_id_minus_tf_s", "case",
             "amplitude_mm", "identified", "identified_hz", "right_bin")

    def to_dict(self) -> dict[str, Any]:
        """The row's JSON: the base keys, the frequency error's where the case has one, the
        paper design's where the row has that column."""
        out = {k: getattr(self, k) for k in self._BASE}
        fe = self.frequency_error
        if fe is not None:
            out.update(frequency_error=fe.value, frequency_error_hz=fe.frequency_hz,
                       frequency_error_identified_hz=fe.identified_hz)
        if self.paper_design:
            out.update(paper_design_theta_det=self.paper_design_theta_det,
                       paper_design_identified=self.paper_design_identified)
        if self.a_req_mm is not None:
            out["a_req_mm"] = self.a_req_mm
        return out

    @property
    def required(self) -> bool:
        """Whether ϑ_det ≤ 1 is required of the row (not a point below A_req(f))."""
        return self.a_req_mm is None

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Table1Row:
        """The row of a :meth:`to_dict` dict (``clearance table --json``)."""
        fe = (FrequencyErrorCell(d["frequency_error"], d.get("frequency_error_hz"),
                                 d.get("frequency_error_identified_hz"))
              if "frequency_error" in d else None)
        return cls(**{k: d.get(k) for k in cls._BASE}, frequency_error=fe,
                   paper_design="paper_design_theta_det" in d,
                   paper_design_theta_det=d.get("paper_design_theta_det"),
                   paper_design_identified=d.get("paper_design_identified"),
                   a_req_mm=d.get("a_req_mm"))

    @property
    def frequency_error_value(self) -> float | None:
        """The frequency error's value (None when the campaign has none)."""
        return None if self.frequency_error is None else _num(self.frequency_error.value)


def table_rows(info: Mapping[str, Any],
               worst: Mapping[str, Mapping[str, Any]] | None = None) -> list[Table1Row]:
    """Table 1 rows of a results file, in the campaign's order.

    Parameters
    ----------
    info
        :func:`clearance.campaign.inspect_results` of the file.
    worst
        Optional: criterion name -> the summary of its stored worst case
        (:meth:`clearance.simulation.result.SimulationResult.summary`), for ``right_bin``
        (see :func:`add_right_bin`).
    """
    fe = {str(r.get("case")): r for r in info.get("frequency_error", []) or []}
    rows = []
    for r in info.get("theta_det", []):
        kind = str(r["type"]).lower()
        f = float(r["frequency_hz"])
        p = paper_row(kind, f)
        ident = bool(r.get("identified", True))
        case = str(r.get("case", f"{kind}-{f:g}"))
        fe_cell = None
        if case in fe:
            fe_cell = FrequencyErrorCell(
                value=_num(fe[case].get("frequency_error")),
                frequency_hz=_num(fe[case].get("frequency_hz")),
                identified_hz=(_num(fe[case].get("identified_hz"))
                               if fe[case].get("identified") else None))
        rows.append(Table1Row(
            type=kind,
            frequency_hz=f,
            t_detec_s=float(r["t_detec_s"]),
            t_id_minus_tf_s=_num(r.get("t_id_minus_tf_s")) if ident else None,
            theta_det=float(r["theta_det"]),
            paper_theta_det=p["theta_det"] if p else None,
            paper_t_detec_s=p["t_detec_s"] if p else None,
            paper_t_id_minus_tf_s=p["t_id_minus_tf_s"] if p else None,
            case=case,
            amplitude_mm=_num(r.get("amplitude_mm")),
            identified=ident,
            identified_hz=_num(r.get("identified_hz")) if ident else None,
            frequency_error=fe_cell,
            a_req_mm=_num(r.get("a_req_mm")),
        ))
    return rows if worst is None else add_right_bin(rows, worst)


def add_right_bin(rows: Sequence[Table1Row],
                  worst: Mapping[str, Mapping[str, Any]]) -> list[Table1Row]:
    """The rows with ``right_bin`` from the stored worst case of each one's ϑ_det criterion:
    ``worst`` maps ``theta_det/<case>`` to that run's summary, whose ``frequency_correct``
    says whether the identified bin contains the true OFC frequency (bin edges of the eq. 19
    grid, :func:`clearance.fdd.dft.bin_of_frequency`)."""
    out = []
    for r in rows:
        s = worst.get(f"theta_det/{r.case}")
        fc = None if s is None else s.get("frequency_correct")
        out.append(dataclasses.replace(r, right_bin=None if fc is None else bool(fc)))
    return out


def bin_text(identified: bool, identified_hz: float | None, right_bin: bool | None) -> str:
    """The identified bin against the true frequency: ``1.875 Hz (right bin)``,
    ``0.9375 Hz (WRONG bin)``, ``MISSED``."""
    if not identified or identified_hz is None:
        return "MISSED"
    return (f"{identified_hz:g} Hz"
            + ("" if right_bin is None else (" (right bin)" if right_bin else " (WRONG bin)")))


def identified_cell(r: Table1Row) -> str:
    """The identified bin of a row against the true frequency (:func:`bin_text`)."""
    return bin_text(r.identified, r.identified_hz, r.right_bin)


def frequency_error_cell(r: Table1Row) -> str:
    """The ``[frequency_error]`` criterion of a row's case: ``right bin everywhere`` (0) or
    ``WRONG bin: 0.9375 Hz for 0.5 Hz`` (1, its worst case); ``—`` without one."""
    v = r.frequency_error_value
    if v is None:
        return "—"
    if v == 0.0:
        return "right bin in every scenario"
    idf, f = r.frequency_error.identified_hz, r.frequency_error.frequency_hz
    if idf is None:
        return "WRONG: not identified" + (f" at {f:.4g} Hz" if f is not None else "")
    return f"WRONG bin: {idf:g} Hz" + (f" for {f:.4g} Hz" if f is not None else "")


def planned_cases(stages: Iterable[str]) -> list[str]:
    """The ϑ_det cases the campaign planned, in order, from its stage names (the ``stages``
    of :func:`clearance.campaign.inspect_results`)."""
    out: list[str] = []
    for s in stages:
        parts = s.split("/")
        if len(parts) >= 3 and parts[0] == "theta_det" and parts[1] not in out:
            out.append(parts[1])
    return out


def check_requirements(
    info: Mapping[str, Any], rows: Sequence[Table1Row] | None = None
) -> list[str]:
    """Violations of the clearance requirements shown by the table (empty: all met).

    A ϑ_det > 1 (or a missed identification) of a required case (a Table 1 point below its
    kind's A_req(f) is reported, not required), J_d ≤ J_f (no constant threshold separates
    faulty from fault-free), a missing J_f or J_d, and a planned ϑ_det case without a row.
    """
    rows = table_rows(info) if rows is None else rows
    out = []
    for r in rows:
        if not r.required:
            continue
        if not r.identified:
            out.append(
                f"{r.type} {r.frequency_hz:g} Hz: the OFC was NOT IDENTIFIED in its "
                f"worst case (ϑ_det = {r.theta_det:g})"
            )
        elif r.theta_det > 1.0:
            out.append(
                f"{r.type} {r.frequency_hz:g} Hz: ϑ_det = {r.theta_det:.4g} > 1 "
                "violates the detection-time requirement"
            )
    jf, jd = _num(info.get("J_f")), _num(info.get("J_d"))
    if jf is None or jd is None:
        out.append(f"J_f = {jf}, J_d = {jd}: the detection gap is not known (stage missing)")
    elif jd <= jf:
        out.append(f"J_d = {jd:.6g} <= J_f = {jf:.6g}: negative detection gap")
    have = {r.case for r in rows}
    for c in planned_cases(info.get("stages", {})):
        if c not in have:
            out.append(f"row {c}: missing (its stages did not finish)")
    return out


# ------------------------------------------------------------------------------ formatting


def _f(v: Any, fmt: str, unit: str = "") -> str:
    x = _num(v)
    return "—" if x is None else f"{x:{fmt}}{unit}"


def paper_design_cell(r: Table1Row) -> str:
    """The paper design's ϑ_det cell of a row (MISSED when it did not identify the OFC)."""
    if r.paper_design_identified is False:
        return "MISSED"
    return _f(r.paper_design_theta_det, ".3f")


#: Characters of free text that Markdown (or the raw HTML a Markdown viewer may render)
#: would interpret: HTML as entities, the Markdown punctuation that makes links, code, table
#: cells and escapes backslash-escaped.
_MD_ESCAPES = {"&": "&amp;", "<": "&lt;", ">": "&gt;", "\\": "\\\\", "`": "\\`",
               "[": "\\[", "]": "\\]", "|": "\\|", "\n": " ", "\r": " "}


def md_text(v: Any) -> str:
    """Free text (from a results file: names, descriptions, warnings) for Markdown: shown as
    text, never interpreted as HTML or Markdown markup (``<script>`` stays text)."""
    return "".join(_MD_ESCAPES.get(ch, ch) for ch in str("" if v is None else v))


def md_code(v: Any) -> str:
    """Free text for inside a Markdown code span (`...`), where HTML is not interpreted and
    escapes are literal: a backtick (which would end the span) becomes ', a newline a space,
    a | (a table cell) ¦."""
    return (str("" if v is None else v).replace("`", "'").replace("\n", " ")
            .replace("\r", " ").replace("|", "¦"))


def markdown_table(
    rows: Sequence[Table1Row],
    info: Mapping[str, Any] | None = None,
    *,
    title: bool = True,
    paper_design: bool | None = None,
) -> str:
    """Table 1 as Markdown: our values and the paper's side by side, with a header naming the
    results file, the bounds and the paper.

    ``paper_design`` adds the column "ϑ_det paper design (our plant)" (the report of a tuning
    file: the paper's design verified on our plant, ``paper_design_theta_det`` of the rows)
    before the paper's own numbers; None: when a row has that key.
    """
    pd = any(r.paper_design for r in rows) if paper_design is None else bool(paper_design)
    fe = any(r.frequency_error_value is not None for r in rows)
    lines = []
    if title:
        lines.append("# Table 1 — worst-case analysis results, ours beside the paper's")
        lines.append("")
    if info is not None:
        lines.append(
            f"Results file `{md_code(info.get('file'))}` (campaign "
            f"{md_text(info.get('campaign'))}, status {md_text(info.get('status'))}, clearance "
            f"{md_text(info.get('package_version'))}).  "
            f"J_f = {_f(info.get('J_f'), '.4g')}, J_d = {_f(info.get('J_d'), '.4g')}, "
            f"gap = {_f(info.get('gap'), '.4g')}, J_th = "
            f"{_f(info.get('threshold'), '.4g')}."
        )
        lines.append("")
        if info.get("smoke_test"):
            from clearance.campaign import SMOKE_NOTE

            lines.append(f"**{SMOKE_NOTE}.**")
            lines.append("")
    lines.append(f"Paper: {PAPER_CITATION}.")
    lines.append("")
    lines.append(
        "| OFC type | frequency | amplitude (ours) | t_detec ours | t_detec paper "
        "| t_id − t_f ours | t_id − t_f paper | identified bin (ours) | ϑ_det ours "
        + ("| ϑ_det paper design (our plant) " if pd else "")
        + "| ϑ_det paper | ϑ_det ≤ 1 |" + (" frequency error (all scenarios) |" if fe else "")
    )
    lines.append(
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|" + ("---:|" if pd else "") + "---:|:---:|"
        + (":---|" if fe else "")
    )
    lines += [_markdown_row(r, pd, fe) for r in rows]
    if info is not None:
        lines += _markdown_missing(rows, info, pd, fe)
    lines.append("")
    lines.append(
        "t_detec = 3/f (three periods of the OFC); ϑ_det = sup (t_id − t_f)/t_detec "
        "(eq. 21) over the searched envelope, manoeuvres, wind, OFC phase and onset; "
        "ϑ_det > 1 violates the requirement.  The OFC amplitudes are ours (the paper "
        "does not give them).  Identified bin: the centre frequency of the DFT bin (eq. 19) "
        "that named the OFC in the worst case, and whether that bin contains the true "
        "frequency (the paper does not list it)."
        + ("  Frequency error: the worst case over the same class of whether the OFC is "
           "named in the bin that contains its frequency (within the campaign's "
           "`edge_tolerance` of the bin's edges)." if fe else "")
        + ("  A point below its kind's A_req(f) (the band's requirement curve) is reported "
           "beside the paper's, not required." if any(not r.required for r in rows) else "")
    )
    return "\n".join(lines) + "\n"


def _markdown_row(r: Table1Row, pd: bool, fe: bool) -> str:
    """A row of :func:`markdown_table` (``pd``: with the paper design's column, ``fe``:
    with the frequency error's)."""
    ok = r.identified and r.theta_det <= 1.0
    tid = "MISSED" if not r.identified else _f(r.t_id_minus_tf_s, ".2f", " s")
    return (
        f"| {str(r.type).capitalize()} | {r.frequency_hz:g} Hz "
        f"| {_f(r.amplitude_mm, 'g', ' mm')} "
        f"| {_f(r.t_detec_s, '.3g', ' s')} | {_f(r.paper_t_detec_s, 'g', ' s')} "
        f"| {tid} | {_f(r.paper_t_id_minus_tf_s, '.2f', ' s')} "
        f"| {identified_cell(r)} "
        f"| {_f(r.theta_det, '.3f')} "
        + (f"| {paper_design_cell(r)} " if pd else "")
        + f"| {_f(r.paper_theta_det, '.2f')} "
        f"| {_requirement_cell(r, ok)} |"
        + (f" {frequency_error_cell(r)} |" if fe else "")
    )


def not_required_text(r: Table1Row) -> str:
    """``below A_req = 1.54 mm: not required`` for a point below its kind's A_req(f)."""
    return f"below A_req = {r.a_req_mm:.3g} mm: not required"


def _requirement_cell(r: Table1Row, ok: bool) -> str:
    """The ϑ_det ≤ 1 cell: ``yes``, ``**NO**``, or for a point below A_req(f) ``no (below
    A_req = 1.54 mm: not required)``."""
    if ok:
        return "yes"
    if r.required:
        return "**NO**"
    return f"no ({not_required_text(r)})"


def _markdown_missing(rows: Sequence[Table1Row], info: Mapping[str, Any], pd: bool,
                      fe: bool) -> list[str]:
    """The lines of :func:`markdown_table` for planned cases without a row and the paper's
    rows the campaign does not have."""
    lines = []
    have = {(r.type, r.frequency_hz) for r in rows}
    miss = [c for c in planned_cases(info.get("stages", {})) if c not in {r.case for r in rows}]
    for c in miss:
        lines.append(
            f"| {c} | | | | | not computed (stage missing) | | | |"
            + (" |" if pd else "")
            + " | |" + (" |" if fe else "")
        )
    absent = [k for k in PAPER_TABLE1 if k not in have]
    if absent:
        lines.append("")
        lines.append(
            "Paper rows not in this campaign: "
            + ", ".join(f"{k} {f:g} Hz" for k, f in absent)
            + "."
        )
    return lines


# ------------------------------------------------------------------------------ golden file


def _sha256(text: Any) -> str | None:
    if not isinstance(text, str):
        return None
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def golden_document(
    rows: Sequence[Table1Row],
    info: Mapping[str, Any],
    campaign_toml: str | None = None,
    *,
    record_violations: bool = False,
    regenerate: str | None = None,
) -> dict[str, Any]:
    """What a golden file holds: rows, bounds, tolerances and where they came from.

    Parameters
    ----------
    rows, info
        The table (:func:`table_rows`) and :func:`clearance.campaign.inspect_results` of the
        results file.
    campaign_toml
        The campaign file's text stored in the results (its SHA-256 goes into the file).
    record_violations
        False (default): refuse a table that violates a requirement (a smoke-test golden must
        meet them).  True: record the violations (``violations``, the strings of
        :func:`check_requirements`) -- a clearance's table shows its violations, and the
        golden file must hold what the clearance found.
    regenerate
        The command to print in the file (default: the quick campaign's, or the cruise
        clearance's with ``record_violations``).
    """
    problems = check_requirements(info, rows)
    if problems and not record_violations:
        raise ConfigError(
            "refusing to write a golden table that violates the requirements: "
            + "; ".join(problems)
            + " (--record-violations writes them into the golden file)"
        )
    if regenerate is None:
        regenerate = CRUISE_GOLDEN_COMMAND if record_violations else GOLDEN_COMMAND
    camp = info.get("campaign")
    return {
        "description": f"Table 1 reproduced by the campaign {camp!r} (clearance table); "
        "compared by the tests of tests/report/ with the tolerances below (argued in "
        "clearance/report/table.py).  Regenerate ONLY on purpose with the "
        "command below, never from a test.",
        "regenerate": regenerate,
        "written_utc": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "source_file": str(info.get("file")),
        "campaign": camp,
        "campaign_toml_sha256": _sha256(campaign_toml),
        "package_version": info.get("package_version"),
        "host": info.get("host"),
        "tolerances": dict(TOLERANCES),
        "bounds": {
            "J_f": info.get("J_f"),
            "J_d": info.get("J_d"),
            "threshold": info.get("threshold"),
        },
        "violations": list(problems),
        "rows": [{**{k: getattr(r, k) for k in ROW_KEYS + ("case", "identified")},
                  **({} if r.a_req_mm is None else {"a_req_mm": r.a_req_mm})} for r in rows],
    }


def write_golden(path: str | Path, document: Mapping[str, Any]) -> Path:
    """Write a golden file (JSON, sorted rows as given)."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(document, indent=2, ensure_ascii=False) + "\n", encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"cannot write {path}: {exc.strerror}") from None
    return path


def load_golden(path: str | Path) -> dict[str, Any]:
    """Read a golden file written by :func:`write_golden`."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ConfigError(f"cannot read {path}: {exc.strerror}") from None
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{path}: not valid JSON ({exc.msg}, line {exc.lineno})") from None
    if (
        not isinstance(doc, dict)
        or not isinstance(doc.get("rows"), list)
        or not isinstance(doc.get("tolerances"), dict)
    ):
        raise ConfigError(f"{path}: not a golden table (expected 'rows' and 'tolerances')")
    return doc


def compare_golden(
    rows: Sequence[Table1Row],
    golden: Mapping[str, Any],
    info: Mapping[str, Any] | None = None,
) -> list[str]:
    """Differences between ``rows`` (and the bounds of ``info``) and a golden document beyond
    its tolerances; empty when they agree.  See the module docstring."""
    tol = golden["tolerances"]
    ts = float(tol.get("ts_s", 0.01))
    ns = float(tol.get("samples", 2))
    out = []
    # a row is its fault case (a band's row has its worst case's frequency, found by a search);
    # golden files without case names key on (type, frequency)
    by_case = all(g.get("case") for g in golden["rows"]) and all(r.case for r in rows)

    def _key(kind: str, f: float, case: str | None) -> tuple:
        return (str(case),) if by_case else (str(kind), round(float(f), 9))

    def _label(k: tuple) -> str:
        return f"row {k[0]}" if by_case else f"row {k[0]} {k[1]:g} Hz"

    key = {_key(r.type, r.frequency_hz, r.case): r for r in rows}
    gkey = {_key(g["type"], g["frequency_hz"], g.get("case")): g for g in golden["rows"]}
    for k in gkey:
        if k not in key:
            out.append(f"{_label(k)}: missing")
    for k in key:
        if k not in gkey:
            out.append(f"{_label(k)}: not in the golden file")
    for k, g in gkey.items():
        r = key.get(k)
        if r is None:
            continue
        name = _label(k)
        gf = float(g["frequency_hz"])
        if abs(float(r.frequency_hz) - gf) > 1e-9 * max(1.0, abs(gf)):
            out.append(f"{name}: frequency {float(r.frequency_hz):.9g} Hz != golden {gf:.9g} Hz")
        if bool(r.identified) != bool(g.get("identified", True)):
            out.append(f"{name}: identified {r.identified} != golden {g.get('identified')}")
            continue
        if (r.a_req_mm is None) != (g.get("a_req_mm") is None):
            out.append(f"{name}: {'not ' if r.a_req_mm is not None else ''}required (below "
                       f"A_req) != golden {'not ' if g.get('a_req_mm') is not None else ''}"
                       "required")
        td = float(g["t_detec_s"])
        if abs(float(r.t_detec_s) - td) > float(tol.get("t_detec_s_abs", 1e-9)):
            out.append(f"{name}: t_detec {r.t_detec_s!r} != golden {td!r}")
        a, b = _num(r.t_id_minus_tf_s), _num(g.get("t_id_minus_tf_s"))
        ttol = float(tol.get("t_id_minus_tf_s_abs", ns * ts)) + 1e-9
        if (a is None) != (b is None) or (a is not None and abs(a - b) > ttol):
            out.append(
                f"{name}: t_id - t_f {a!r} s differs from golden {b!r} s by more than {ttol:.3g} s"
            )
        thtol = ns * ts / td + 1e-9
        th, gth = float(r.theta_det), float(g["theta_det"])
        if (th > 1.0) != (gth > 1.0):
            verdict = {True: "violated", False: "met"}
            out.append(
                f"{name}: the detection-time requirement is {verdict[th > 1.0]} (theta_det "
                f"{th:.6g}), in the golden file {verdict[gth > 1.0]} ({gth:.6g})"
            )
        if abs(float(r.theta_det) - float(g["theta_det"])) > thtol:
            out.append(
                f"{name}: theta_det {float(r.theta_det):.6g} differs from golden "
                f"{float(g['theta_det']):.6g} by more than {thtol:.3g} "
                f"({ns:g} samples / t_detec)"
            )
    if info is not None and isinstance(golden.get("bounds"), dict):
        rel = float(tol.get("bounds_rel", 0.05))
        for b, gv in golden["bounds"].items():
            gv, v = _num(gv), _num(info.get(b))
            if gv is None:
                continue
            if v is None:
                out.append(f"{b}: missing (golden {gv:.6g})")
            elif abs(v - gv) > rel * abs(gv):
                out.append(
                    f"{b} = {v:.6g} differs from golden {gv:.6g} by more than {100 * rel:g} %"
                )
    return out


# ------------------------------------------------------------------------------ results


def table_of(path: str | Path) -> dict[str, Any]:
    """What ``clearance table`` shows of the results file ``path``: ``rows``, ``info``,
    ``file``, ``problems`` (:func:`check_requirements`) and ``campaign_toml``
    (:func:`clearance.results.resolve_results` says which file)."""
    from clearance.results import open_results

    with open_results(path) as r:
        info = r.info
        text = r.root.get("campaign_toml")
        worst = _worst_summaries(r, info)
    rows = table_rows(info, worst)
    return {
        "rows": rows,
        "info": info,
        "file": str(path),
        "problems": check_requirements(info, rows),
        "campaign_toml": text if isinstance(text, str) else None,
    }


def _worst_summaries(r: Any, info: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    """The summaries of the stored ϑ_det worst cases of an open
    :class:`clearance.results.Results` (criterion -> summary; cases without one left out)."""
    from clearance.errors import ClearanceError

    out: dict[str, dict[str, Any]] = {}
    for row in info.get("theta_det", []):
        name = f"theta_det/{row.get('case')}"
        try:
            text = r.worst(name).attrs.get("summary_json")
            out[name] = json.loads(text) if isinstance(text, str) else {}
        except (ClearanceError, KeyError, ValueError, TypeError):
            continue
    return out
