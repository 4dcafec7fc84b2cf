"""The typed reader of a results file: ``clearance.open_results(path) -> Results``.

One way to read what a campaign (or a tuning campaign) wrote, in the spirit of a case
reader: the file is opened once, read only, and seen as typed records::

    from clearance import open_results

    with open_results("results/quick.h5") as r:
        r.status                      # "complete" | "running"
        r.bounds.J_f, r.bounds.J_th   # the bounds (Bounds), with their noise quantiles
        r.stages["J_f/de"].budget     # each search stage (StageInfo): method, budget, value
        r.theta_det[0].theta_det      # ϑ_det per fault case (ThetaDet, eq. 21)
        wc = r.worst("J_f")           # the stored worst case (WorstCase): scenario, replay()
        ev = r.evaluations("J_f", "de")   # decoded evaluations (Evaluations):
        ev.array, ev.to_pandas()          # numpy structured array, pandas DataFrame

A tuning campaign's file is read through the verification clearance of its final design
(criteria ``J_f``, ``theta_det/liquid-0.5``, ...) or of the paper design (``paper/J_f``).

This module is also the one place that dispatches on the kind of a file (clearance or
tuning campaign, the root attribute ``campaign_type``): :func:`is_tuning_file`,
:func:`inspect_results`, :func:`criterion_view`.  The group paths are those of
:mod:`clearance.io.layout`; HDF5 itself is :mod:`clearance.io.storage`'s.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from clearance.campaign import (
    Campaign,
    campaign_from_texts,
    export_clearance_fdd,
    format_summary,
    load_campaign,
    run_campaign,
)
from clearance.campaign.inspection import ClearanceInspection, NoiseQuantile, TuningInspection
from clearance.campaign.inspection import ThetaDetRow as ThetaDet
from clearance.campaign.reader import (
    decode_rows,
    inspect_file,
    inspect_record,
    open_read,
    stage_attrs,
)
from clearance.config import did_you_mean, finite_or_none, tomllib
from clearance.errors import ConfigError, StorageError
from clearance.io import layout
from clearance.io.view import SubTree
from clearance.search.stage import check_stage, stage_options
from clearance.tuning.campaign import (
    PAPER_VERIFICATION,
    TuningCampaign,
    export_tuning_fdd,
    final_verification_prefix,
    format_tuning_summary,
    inspect_tuning_record,
    is_tuning_campaign,
    load_tuning_campaign,
    run_tuning,
)

__all__ = [
    "Bounds",
    "Evaluations",
    "NoiseQuantile",
    "Results",
    "StageInfo",
    "ThetaDet",
    "WorstCase",
    "criterion_view",
    "default_campaign",
    "export_fdd",
    "format_results",
    "inspect_results",
    "inspect_typed",
    "is_tuning_file",
    "is_tuning_info",
    "load_campaign_file",
    "open_results",
    "resolve_results",
    "stored_criterion",
    "run_campaign_file",
]

_num = finite_or_none


# ================================================================================ dispatch


def is_tuning_file(root: Mapping[str, Any]) -> bool:
    """Whether root attributes ``root`` are those of a tuning campaign's results file."""
    return layout.is_tuning_root(root)


def load_campaign_file(path: str | Path) -> Campaign | TuningCampaign:
    """The campaign of a campaign file: a :class:`clearance.tuning.campaign.TuningCampaign`
    when it has a ``[tuning]`` table, else a :class:`clearance.campaign.Campaign`."""
    return load_tuning_campaign(path) if is_tuning_campaign(path) else load_campaign(path)


def run_campaign_file(campaign: Campaign | TuningCampaign, output: str | Path | None = None,
                      **kw: Any) -> dict[str, Any]:
    """Run a clearance (:func:`clearance.campaign.run_campaign`) or tuning campaign
    (:func:`clearance.tuning.campaign.run_tuning`); returns the finished file's
    :func:`inspect_results` record."""
    run = run_tuning if isinstance(campaign, TuningCampaign) else run_campaign
    return run(campaign, output, **kw)


def is_tuning_info(info: Mapping[str, Any] | ClearanceInspection | TuningInspection) -> bool:
    """Whether an :func:`inspect_results` record (or typed inspection) is a tuning
    campaign's."""
    if isinstance(info, (ClearanceInspection, TuningInspection)):
        return isinstance(info, TuningInspection)
    return "tuning" in info


def format_results(info: Mapping[str, Any] | ClearanceInspection | TuningInspection) -> str:
    """The printed summary of an :func:`inspect_results` record or a typed inspection
    (either kind of file)."""
    return format_tuning_summary(info) if is_tuning_info(info) else format_summary(info)


def inspect_typed(path: str | Path) -> ClearanceInspection | TuningInspection:
    """What a results file holds, as a typed record (:attr:`Results.inspection`); its
    ``to_dict()`` is :func:`inspect_results`."""
    with open_results(path) as r:
        return r.inspection


def export_fdd(path: str | Path, output: str | Path, *, allow_unverified: bool = False,
               command: str | None = None, overwrite: bool = False) -> dict[str, Any]:
    """``clearance export-fdd``: the FDD file of a finished clearance
    (:func:`clearance.campaign.export_clearance_fdd`, its J_th) or of a tuning campaign's
    tuned design (:func:`clearance.tuning.campaign.export_tuning_fdd`).  An existing
    ``output`` is refused unless ``overwrite``, before the file is read."""
    from clearance.config import check_writable

    path = Path(path)
    check_writable([Path(output)], overwrite=overwrite)
    with open_read(path) as rf:
        tuning = is_tuning_file(rf.read_attrs("/"))
    if not tuning:
        return export_clearance_fdd(path, output, command=command, overwrite=overwrite)
    return export_tuning_fdd(path, output, allow_unverified=allow_unverified, command=command,
                             overwrite=overwrite)


def inspect_results(path: str | Path) -> dict[str, Any]:
    """What a results file holds, as one JSON-ready dict (partial files too): the
    :func:`clearance.campaign.reader.inspect_file` record of a clearance file, the
    :func:`clearance.tuning.campaign.inspect_tuning` record of a tuning file."""
    with open_results(path) as r:
        return r.info


def criterion_view(rf: Any, path: Path, which: str) -> tuple[Any, dict[str, Any], str]:
    """The file (or, of a tuning campaign, the verification sub-tree) that holds criterion
    ``which``, its root attributes, and the criterion's name in it.

    Of a tuning campaign: the final design's verification clearance, or the paper design's
    with the prefix ``paper/``.  An unknown criterion is a one-line error with a "did you mean".
    """
    asked = which
    root = rf.read_attrs("/")
    view = rf
    if is_tuning_file(root):
        if which.startswith("paper/"):
            prefix, which = PAPER_VERIFICATION, which[len("paper/"):]
        else:
            prefix = final_verification_prefix(rf)
        if prefix is None or not rf.has(prefix):
            raise StorageError(f"{path}: the tuning campaign has no verification clearance "
                               f"{'of the paper design ' if asked != which else ''}yet")
        view = SubTree(rf, prefix)
        root = {**root, **view.read_attrs("/")}
    names = list(root.get("criteria", []))
    if which not in names:
        pre = asked[:len(asked) - len(which)]
        raise ConfigError(f"{path}: no criterion {asked!r}"
                          f"{did_you_mean(asked, [pre + n for n in names])}")
    return view, root, which


# ================================================================================= records


@dataclasses.dataclass(frozen=True)
class Bounds:
    """The campaign's bounds (``/results``): J_f (eq. 15), J_d (eq. 16), the gap J_d − J_f,
    J_th = J_f + κ (J_d − J_f) (``threshold_mode`` ``derived``) and the noise quantile each
    bound states (None where the file does not hold the criterion yet)."""

    J_f: float | None
    J_d: float | None
    gap: float | None
    J_th: float | None
    kappa: float | None
    threshold_mode: str | None
    negative_gap: bool
    J_f_noise: NoiseQuantile | None
    J_d_noise: NoiseQuantile | None


@dataclasses.dataclass(frozen=True)
class StageInfo:
    """A search or validation stage (``stages/<criterion>/<stage>``).

    ``budget`` is the method's stored options (``population``, ``generations``, ``samples``,
    ...); ``value`` the most critical value among its points (of a partial stage, so far);
    ``evaluations`` every requested point, ``outside_envelope`` of them outside Π (never
    simulated); ``integrity`` the problems :func:`clearance.search.stage.check_stage` finds
    in the stored rows (empty: the rows are what the method and budget imply); ``best_x``
    the search vector of its most critical point (None without a feasible one).
    """

    criterion: str
    name: str
    method: str | None
    status: str
    budget: dict[str, Any]
    seed: int | None
    value: float | None
    evaluations: int
    outside_envelope: int
    elapsed_s: float | None
    integrity: tuple[str, ...]
    best_x: tuple[float, ...] | None = None


@dataclasses.dataclass(frozen=True)
class WorstCase:
    """The stored worst case of a criterion (``stages/<criterion>/worst``).

    ``x`` is its search vector, ``noise_seed`` the noise seed of its worst run, ``threshold``
    the J_th the criterion used; :attr:`scenario` the scenario (as ``export-scenario``
    writes it) and :meth:`replay` simulates it again with the run's plant and FDD texts.
    """

    criterion: str
    stage: str
    value: float
    noise_seed: int
    threshold: float
    x: np.ndarray
    scenario_toml: str
    attrs: dict[str, Any]
    campaign_of: Callable[[], Campaign] = dataclasses.field(repr=False)

    @property
    def campaign(self) -> Campaign:
        """The run's campaign (from the texts stored in the file)."""
        return self.campaign_of()

    @property
    def scenario(self) -> Any:
        """The worst case as a :class:`clearance.simulation.scenario.Scenario`."""
        from clearance.simulation.scenario import parse_scenario

        try:
            return parse_scenario(tomllib.loads(self.scenario_toml),
                                  source=f"{self.criterion} worst case")
        except tomllib.TOMLDecodeError as exc:
            raise StorageError(f"{self.criterion}: the stored worst-case scenario is not "
                               f"valid TOML ({exc})") from None

    def replay(self, history: bool = False) -> tuple[float, Any]:
        """Simulate the worst case again (its x and noise seed, the stored plant and the FDD
        parameters with the criterion's J_th).

        Returns
        -------
        value : float
            The criterion's value of the run (bit for bit the stored :attr:`value`).
        result : clearance.simulation.result.SimulationResult
            The run (one scenario; with its time history when ``history``).
        """
        from clearance.simulation.engine import simulate

        c = self.campaign.criterion(self.criterion).stage_criterion(self.stage)
        batch = c.batch(self.x[None, :], [[self.noise_seed]])
        fdd = self.campaign.fdd._replace(threshold=float(self.threshold))
        res = simulate(batch, self.campaign.plant, fdd, history=[0] if history else ())
        return float(c.scenario_values(res)[0]), res


@dataclasses.dataclass(frozen=True)
class Evaluations:
    """Decoded evaluations of a criterion: one row per evaluated scenario.

    ``columns`` are named and unit-suffixed (``flight_vcas_kt``, ``maneuver_kind`` by name,
    manoeuvre parameters in physical units, ``wind_intensity`` by name, the fault case, the
    value and each noise seed's value; see :func:`clearance.campaign.reader.decode_rows`);
    ``rows`` one dict per row (None for an empty cell).
    """

    criterion: str
    stages: tuple[str, ...]
    columns: tuple[str, ...]
    rows: tuple[dict[str, Any], ...]
    not_simulated: int
    noise_seeds: tuple[int, ...]
    value_unit: str

    def __len__(self) -> int:
        return len(self.rows)

    @property
    def array(self) -> np.ndarray:
        """The rows as a numpy structured array: text columns as strings (``""`` for an
        empty cell), numbers as float64 (NaN for an empty cell)."""
        kinds = {}
        for col in self.columns:
            vals = [r.get(col) for r in self.rows if r.get(col) is not None]
            kinds[col] = "U" if vals and isinstance(vals[0], str) else "f"
        width = {c: max([1] + [len(str(r.get(c) or "")) for r in self.rows])
                 for c, k in kinds.items() if k == "U"}
        dt = np.dtype([(c, f"U{width[c]}" if k == "U" else "<f8") for c, k in kinds.items()])
        out = np.zeros(len(self.rows), dt)
        for col, k in kinds.items():
            if k == "U":
                out[col] = [("" if r.get(col) is None else str(r[col])) for r in self.rows]
            else:
                out[col] = [(math.nan if r.get(col) is None else float(r[col]))
                            for r in self.rows]
        return out

    def to_pandas(self) -> Any:
        """The rows as a pandas DataFrame (needs pandas; empty cells are None/NaN)."""
        try:
            import pandas as pd
        except ImportError:
            raise ConfigError("Evaluations.to_pandas needs pandas, expected it installed "
                              "(or use .array)") from None
        return pd.DataFrame(list(self.rows), columns=list(self.columns))


# ================================================================================== reader


class Results:
    """A results file open for reading (see the module docstring); from
    :func:`open_results`.  Use it as a context manager, or :meth:`close` it."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self._rf = open_read(self.path)
        self.root: dict[str, Any] = self._rf.read_attrs("/")
        self._info: dict[str, Any] | None = None
        self._inspection: ClearanceInspection | TuningInspection | None = None
        self._campaigns: dict[str, Campaign] = {}

    # -- file ---------------------------------------------------------------------------

    def __enter__(self) -> Results:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Close the file."""
        self._rf.close()

    @property
    def file(self) -> Any:
        """The open :class:`clearance.io.storage.ResultsFile` (read only)."""
        return self._rf

    @property
    def is_tuning(self) -> bool:
        """Whether the file is a tuning campaign's."""
        return is_tuning_file(self.root)

    @property
    def status(self) -> str:
        """``complete`` once the run finished, else ``running`` (an interrupted run too)."""
        return str(self.root.get("status"))

    @property
    def inspection(self) -> ClearanceInspection | TuningInspection:
        """The typed record of ``clearance inspect``
        (:class:`~clearance.campaign.inspection.ClearanceInspection`, of a tuning file
        :class:`~clearance.campaign.inspection.TuningInspection`)."""
        if self._inspection is None:
            self._inspection = (inspect_tuning_record(self._rf, self.path) if self.is_tuning
                                else inspect_record(self._rf, self.path))
        return self._inspection

    @property
    def info(self) -> dict[str, Any]:
        """The JSON-ready record of ``clearance inspect --json`` (the :attr:`inspection`'s
        ``to_dict()``)."""
        if self._info is None:
            self._info = self.inspection.to_dict()
        return self._info

    @property
    def clearance_info(self) -> dict[str, Any]:
        """The :func:`clearance.campaign.reader.inspect_file` record of the clearance shown:
        the file's own, or the final design's verification of a tuning file."""
        if not self.is_tuning:
            return self.info
        prefix = final_verification_prefix(self._rf)
        if prefix is None:
            raise StorageError(f"{self.path}: the tuning campaign has no verification "
                               "clearance yet")
        return inspect_file(SubTree(self._rf, prefix, merged_root=True), self.path)

    @property
    def criteria(self) -> list[str]:
        """The criteria of the clearance shown (``J_f``, ``J_d``, ``theta_det/<case>``, ...)."""
        return list(self.clearance_info.get("criteria", {}))

    # -- typed records ------------------------------------------------------------------

    @property
    def bounds(self) -> Bounds:
        """J_f, J_d, the gap and J_th of the clearance shown, with their noise quantiles."""
        info = self.clearance_info

        def noise(name: str) -> NoiseQuantile | None:
            n = info.get("criteria", {}).get(name, {}).get("noise")
            return None if n is None else NoiseQuantile(int(n["seeds"]), n["quantile"],
                                                        n["confidence"], int(n["rank"]))

        return Bounds(J_f=info.get("J_f"), J_d=info.get("J_d"), gap=info.get("gap"),
                      J_th=info.get("threshold"), kappa=info.get("kappa"),
                      threshold_mode=info.get("threshold_mode"),
                      negative_gap=bool(info.get("negative_gap")),
                      J_f_noise=noise("J_f"), J_d_noise=noise("J_d"))

    @property
    def theta_det(self) -> list[ThetaDet]:
        """ϑ_det per fault case of the clearance shown, in the campaign's order."""
        return [ThetaDet.from_dict(r) for r in self.clearance_info.get("theta_det", [])]

    @property
    def stages(self) -> dict[str, StageInfo]:
        """Every search and validation stage stored (``<criterion>/<stage>``), with its
        integrity checked against the campaign's search space."""
        out: dict[str, StageInfo] = {}
        view, _root, _n = self._view(None)
        for name, c in self.clearance_info.get("criteria", {}).items():
            space = self.campaign().criterion(name).criterion.space
            for s, d in c["stages"].items():
                g = layout.stage_group(name, s)
                a = stage_attrs(view, g)
                rows = (view.read_array(g, layout.EVALUATIONS)[:int(a.get("n_committed", 0))]
                        if view.has(f"{g}/{layout.EVALUATIONS}") else None)
                problems = (tuple(check_stage(rows, str(a.get("method", "")),
                                              stage_options(a), space))
                            if rows is not None else ("no evaluations stored",))
                out[f"{name}/{s}"] = StageInfo(
                    criterion=name, name=s, method=d["method"], status=str(d["status"]),
                    budget=stage_options(a), seed=(int(a["seed"]) if "seed" in a else None),
                    value=d["worst"], evaluations=int(d["evaluations"]),
                    outside_envelope=int(d["outside_envelope"]), elapsed_s=d["elapsed_s"],
                    integrity=problems,
                    best_x=(tuple(float(v) for v in np.asarray(a["best_x"], float))
                            if int(a.get("best_index", -1)) >= 0 and "best_x" in a else None))
        return out

    def campaign(self, which: str | None = None) -> Campaign:
        """The campaign of the clearance shown (or of criterion ``which``'s clearance), parsed
        from the texts stored in the file (not from the files on disk now)."""
        _view, root, _n = self._view(which)
        key = str(root.get("fdd_toml"))
        if key not in self._campaigns:
            self._campaigns[key] = campaign_from_texts(root)
        return self._campaigns[key]

    def worst(self, criterion: str) -> WorstCase:
        """The stored worst case of ``criterion`` (of a tuning file: ``paper/<criterion>``
        for the paper design's verification)."""
        view, root, name = self._view(criterion)
        g = layout.worst_group(name)
        a = stage_attrs(view, g)
        if a.get("status") != "complete":
            raise StorageError(f"{self.path}: the worst case of {criterion} is not in the file "
                               "yet (the run stopped before it)")
        text = view.read_array(g, "scenario_toml")
        if not isinstance(text, str):
            raise StorageError(f"{self.path}: {g}/scenario_toml is not a text")
        try:
            return WorstCase(criterion=name, stage=str(a.get("stage")),
                             value=float(a["value"]), noise_seed=int(a["noise_seed"]),
                             threshold=float(a["threshold"]), x=np.asarray(a["x"], float),
                             scenario_toml=text, attrs=dict(a),
                             campaign_of=lambda: self.campaign(criterion))
        except (KeyError, TypeError, ValueError) as exc:
            raise StorageError(f"{self.path}: the worst case of {criterion} is damaged "
                               f"({exc})") from None

    def evaluations(self, criterion: str, stage: str | None = None, *,
                    include_unsimulated: bool = False) -> Evaluations:
        """The decoded evaluations of ``criterion`` (every stage, or ``stage`` alone): see
        :class:`Evaluations` and :func:`clearance.campaign.reader.decode_rows`."""
        view, _root, name = self._view(criterion)
        g = layout.criterion_group(name)
        stages = []
        for s in view.list(g):
            if stage is not None and s != stage:
                continue
            if view.has(f"{g}/{s}/{layout.EVALUATIONS}"):
                stages.append((s, view.read_attrs(f"{g}/{s}").get("method", s),
                               view.read_array(f"{g}/{s}", layout.EVALUATIONS)))
        if stage is not None and not stages:
            raise ConfigError(f"{self.path}: criterion {criterion!r} has no stage {stage!r} "
                              "with evaluations")
        cc = self.campaign(criterion).criterion(name)
        columns, rows, skipped = decode_rows(name, stages, cc.criterion,
                                             include_unsimulated=include_unsimulated,
                                             reeval_seeds=tuple(cc.reeval_noise_seeds),
                                             reeval_fresh_wind=cc.reeval_fresh_wind)
        return Evaluations(criterion=criterion, stages=tuple(s for s, _, _ in stages),
                           columns=tuple(columns), rows=tuple(rows), not_simulated=skipped,
                           noise_seeds=tuple(int(s) for s in cc.criterion.noise_seeds),
                           value_unit=("1 (normalised time)" if name.startswith("theta_det/")
                                       else "mm (θ of eq. 12/13)"))

    def root_of(self, criterion: str) -> dict[str, Any]:
        """The root attributes of the clearance that holds ``criterion`` (of a tuning file:
        the file root's updated with its verification's: the design's ``fdd_toml``)."""
        return self._view(criterion)[1]

    # -- internals ----------------------------------------------------------------------

    def _view(self, which: str | None) -> tuple[Any, dict[str, Any], str | None]:
        if which is None:
            if not self.is_tuning:
                return self._rf, self.root, None
            which = next(iter(self.clearance_info.get("criteria", {})), None)
            if which is None:
                raise StorageError(f"{self.path}: the verification clearance holds no "
                                   "criterion yet")
        return criterion_view(self._rf, self.path, which)


def open_results(path: str | Path) -> Results:
    """Open the results file ``path`` for reading (a partial one too): a :class:`Results`.

    A file that is not a results file, a corrupt one, or one a live process is writing is a
    one-line :class:`clearance.errors.StorageError`.
    """
    return Results(path)


def stored_criterion(path: str | Path, criterion: str
                     ) -> tuple[WorstCase, Campaign, Any, dict[str, StageInfo]]:
    """A finished criterion of a results file, for tools that simulate around it: its stored
    worst case, the run's campaign (from the stored texts), the criterion's configuration
    (:class:`clearance.campaign.CriterionConfig`) and its stages by name.

    A missing file, an unfinished worst case or an unknown criterion is a one-line
    :class:`clearance.errors.ClearanceError`.
    """
    with open_results(path) as res:
        w = res.worst(criterion)
        camp = w.campaign
        stages = {s.name: s for s in res.stages.values() if s.criterion == w.criterion}
    try:
        cc = camp.criterion(w.criterion)
    except KeyError:
        raise StorageError(f"{path}: the campaign has no criterion {criterion!r}") from None
    return w, camp, cc, stages


# ================================================================================ running


def default_campaign() -> Path:
    """``campaigns/quick.toml`` of the working directory, else of the repository."""
    p = Path("campaigns") / "quick.toml"
    if p.exists():
        return p
    from clearance.config import CONFIG_DIR

    return CONFIG_DIR.parent / "campaigns" / "quick.toml"


def resolve_results(
    campaign: str | Path | None = None,
    results: str | Path | None = None,
    *,
    quiet: bool = False,
    stream: Any = None,
) -> Path:
    """The results file of ``clearance table``: ``results`` if given (it must exist), else the
    campaign's ``results/<name>.h5`` (default campaign: :func:`default_campaign`), run now if
    absent, resumed if unfinished, reused as it is when complete (a file of another campaign
    text is refused, not overwritten)."""
    if results is not None:
        p = Path(results)
        if not p.exists():
            raise StorageError(f"{p}: no such results file")
        return p
    camp = load_campaign(campaign if campaign is not None else default_campaign())
    out = Path("results") / f"{camp.name}.h5"
    run_campaign(camp, out, resume=out.exists(), quiet=quiet, stream=stream)
    return out
