"""Gating: the verdicts of a results file as an exit code and as JUnit XML (issue 13).

:func:`gate` reads a campaign (or tuning) results file and returns its verdicts
(:func:`clearance.report.verdicts`: no false alarm, no missed detection, ϑ_det ≤ 1) and the
*problems* that ``--strict`` turns into exit code 1:

* a requirement whose verdict is FAIL, or NOT ASSESSED (a stage is missing);
* every warning the campaign recorded -- an optimizer beaten by a sampler or the validation,
  validation exceedances ("the searches missed the worst case"), diverged or untrimmable
  simulations, a worst case that does not replay to its stored value, a negative detection
  gap, a tuning verification that failed;
* stages that are not complete.

:func:`junit_xml` writes one JUnit ``testcase`` per requirement (``failure`` for FAIL,
``skipped`` for NOT ASSESSED) plus one ``search evidence`` test case that fails on any of the
warnings, for CI systems that read JUnit reports.
"""

from __future__ import annotations

import dataclasses
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

from clearance.campaign.inspection import TuningInspection

__all__ = ["gate", "junit_xml", "write_junit"]

EVIDENCE = "search evidence (optimizers, validation, integrity)"


def gate(path: str | Path) -> dict[str, Any]:
    """Verdicts and strict-mode problems of a results file.

    Returns
    -------
    dict
        ``campaign``, ``verdicts`` (list of ``{requirement, status, text}``), ``warnings``
        (recorded warnings, deduplicated), ``unfinished`` (stages not complete),
        ``problems`` (one text each) and ``ok`` (no problem).
    """
    from clearance.report.data import collect
    from clearance.report.verdicts import verdicts

    data = collect(path)
    v = verdicts(data)
    warnings: list[str] = []
    ins = data.inspection
    tuning_warnings = ins.tuning.get("warnings", []) if isinstance(ins, TuningInspection) else []
    for w in list(ins.warnings) + list(tuning_warnings) + list(data.info.warnings):
        if w and w not in warnings:
            warnings.append(str(w))
    unfinished = [k for k, s in data.missing.items() if s != "complete"]
    problems = [f"{r.status}: {r.requirement}: {r.text}" for r in v if r.status != "PASS"]
    problems += [f"WARNING: {w}" for w in warnings]
    if unfinished:
        problems.append(f"unfinished stages: {', '.join(unfinished)}")
    smoke = bool(data.root.smoke_test or False)
    return {"campaign": data.info.provenance.campaign or ins.provenance.campaign,
            "smoke_test": smoke,
            "verdicts": [dataclasses.asdict(r) for r in v], "warnings": warnings,
            "unfinished": unfinished,
            "problems": problems, "ok": not problems}


def junit_xml(g: dict[str, Any], name: str | None = None) -> str:
    """JUnit XML of :func:`gate`'s outcome (one test case per requirement + the evidence)."""
    suite_name = name or f"clearance.{g.get('campaign') or 'campaign'}"
    if g.get("smoke_test"):
        suite_name += " (smoke test, not a clearance)"
    cases = []
    for r in g["verdicts"]:
        cases.append((r["requirement"], r["status"], r["text"]))
    ev = g["warnings"] + ([f"unfinished stages: {', '.join(g['unfinished'])}"]
                          if g["unfinished"] else [])
    cases.append((EVIDENCE, "FAIL" if ev else "PASS",
                  "; ".join(ev) if ev else "no optimizer beaten, no validation exceedance, "
                  "no integrity warning"))
    n_fail = sum(1 for _n, s, _t in cases if s == "FAIL")
    n_skip = sum(1 for _n, s, _t in cases if s not in ("FAIL", "PASS"))
    suites = ET.Element("testsuites", name="clearance", tests=str(len(cases)),
                        failures=str(n_fail), errors="0", skipped=str(n_skip))
    suite = ET.SubElement(suites, "testsuite", name=suite_name, tests=str(len(cases)),
                          failures=str(n_fail), errors="0", skipped=str(n_skip))
    for n, s, text in cases:
        tc = ET.SubElement(suite, "testcase", classname=suite_name, name=n, time="0")
        if s == "FAIL":
            f = ET.SubElement(tc, "failure", message=text, type="requirement")
            f.text = text
        elif s != "PASS":
            ET.SubElement(tc, "skipped", message=f"{s}: {text}")
        out = ET.SubElement(tc, "system-out")
        out.text = f"{s}: {text}"
    ET.indent(suites)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(suites, "unicode") + "\n"


def write_junit(g: dict[str, Any], path: str | Path) -> Path:
    """Write :func:`junit_xml` to ``path`` (directories created)."""
    from clearance.errors import ConfigError

    p = Path(path)
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(junit_xml(g), encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"cannot write {p}: {exc.strerror}") from None
    return p
