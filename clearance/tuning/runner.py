"""Running a tuning campaign (:func:`run_tuning`): the residual library, the NSGA-II tuning
iterations, the verification clearances (through the public pieces of
:mod:`clearance.campaign.runner`) and the paper design's, into one results file.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from clearance import campaign as C
from clearance.campaign.baseline import run_baseline
from clearance.campaign.reader import stage_attrs
from clearance.config import (
    finite_or_none,
    jsonable,
)
from clearance.errors import ConfigError, StorageError
from clearance.io import layout
from clearance.io.view import SubTree
from clearance.search.optimizers import expected_evaluations, run_search
from clearance.tuning.library import (
    ROLE_J_D,
    ROLE_J_F,
    ROLE_THETA,
    LibraryBuilder,
    ResidualLibrary,
    evaluate_tunings,
    needs_id,
)
from clearance.tuning.nsga import (
    decode,
    decode_variables,
    design,
    encode,
    tune,
    with_variables,
)
from clearance.tuning.reader import (
    PAPER_VERIFICATION,
    design_prediction,
    inspect_tuning_file,
    read_verification,
)
from clearance.tuning.spec import CAMPAIGN_TYPE, KIND_KEY, TuningCampaign
from clearance.tuning.verification import (
    compare_to_library,
    fail_text,
    search_disagreements,
    unachievable_cases,
)

_num = finite_or_none

__all__ = [
    "TuningRun",
    "run_tuning",
]


def _scenario_table(batch: Any, case: np.ndarray, role: np.ndarray,
                    kept: np.ndarray) -> np.ndarray:
    """The scenarios of a library part as plain numeric rows (for the record)."""
    cols = {
        "vcas_kt": batch.vcas_kt, "altitude_ft": batch.altitude_ft, "mass_kg": batch.mass_kg,
        "xcg_frac_mac": batch.xcg_frac_mac, "err_vcas_kt": batch.err_vcas_kt,
        "err_altitude_ft": batch.err_altitude_ft, "err_mass_kg": batch.err_mass_kg,
        "err_xcg_frac_mac": batch.err_xcg_frac_mac,
        "maneuver_kind": batch.maneuver.kind, "maneuver_start_s": batch.maneuver.start_s,
        "maneuver_p1": batch.maneuver.p1, "maneuver_p2": batch.maneuver.p2,
        "maneuver_p3": batch.maneuver.p3, "wind_intensity": batch.wind_intensity,
        "wind_seed": batch.wind_seed, "fault_kind": batch.fault.kind,
        "fault_amplitude_mm": batch.fault.amplitude_mm,
        "fault_frequency_hz": batch.fault.frequency_hz,
        "fault_phase_rad": batch.fault.phase_rad, "fault_onset_s": batch.fault.onset_s,
        "noise_seed": batch.noise_seed, "duration_s": batch.duration_s,
        "case": case, "role": role, "kept": kept.astype(np.int64),
    }
    dt = np.dtype([(k, "<i8" if np.asarray(v).dtype.kind in "biu" else "<f8")
                   for k, v in cols.items()])
    out = np.zeros(batch.size, dt)
    for k, v in cols.items():
        out[k] = v
    return out


def _gen_dtype(n_obj: int, n_cases: int, n_variables: int = 0) -> np.dtype:
    """The rows of a generation; with ``n_variables`` tuned DFT variables, ``x`` holds them
    after (w, log10 γ), ``variables`` their values as evaluated, ``G`` both constraints and
    ``wrong_bins``, ``frequency_error`` the library's wrong identifications (files of runs
    without tuned variables have none of these columns)."""
    fields = [
        ("generation", "<i8"), ("library_size", "<i8"), ("x", "<f8", (2 + n_variables,)),
        ("alpha", "<f8"), ("beta", "<f8"), ("gamma_per_s", "<f8"), ("F", "<f8", (n_obj,)),
        ("G", "<f8", (2,)) if n_variables else ("G", "<f8"), ("J_f", "<f8"), ("J_d", "<f8"),
        ("gap_normalized", "<f8"),
        ("threshold", "<f8"), ("theta_det_worst", "<f8"), ("tdn_worst", "<f8"),
        ("theta_det", "<f8", (max(n_cases, 1),)),
    ]
    if n_variables:
        fields += [("variables", "<f8", (n_variables,)), ("wrong_bins", "<i8"),
                   ("frequency_error", "<f8")]
    return np.dtype(fields)


#: Bound on the residuals the kernel records for one simulated chunk of a library part
#: (its (B, T+1) float64 array, T the chunk's longest run): 64 MiB.
CHUNK_BYTES = 64 * 2**20
#: Most scenarios in one simulated chunk.
CHUNK_MAX = 2048


def chunk_bounds(n_steps: np.ndarray, max_bytes: int = CHUNK_BYTES,
                 max_rows: int = CHUNK_MAX) -> list[tuple[int, int]]:
    """Consecutive chunks [a, e) of scenarios with steps ``n_steps`` (B,) whose recorded
    residuals (rows x (longest + 1) float64) stay within ``max_bytes`` (one scenario at
    least) and at most ``max_rows`` rows.  Per-scenario results do not depend on the chunk
    (the kernel's results are the same for every batch size)."""
    out: list[tuple[int, int]] = []
    a, top = 0, 0
    for i, n in enumerate(np.asarray(n_steps, np.int64).tolist()):
        t = max(top, n + 1)
        if i > a and ((i - a + 1) * t * 8 > max_bytes or i - a >= max_rows):
            out.append((a, i))
            a, t = i, n + 1
        top = t
    if len(n_steps):
        out.append((a, len(n_steps)))
    return out


class TuningRun:
    """One run (or resumption) of a tuning campaign into an open results file."""

    def __init__(self, rf: Any, tc: TuningCampaign, runner: Any, say, bar):
        self.rf = rf
        self.tc = tc
        self.camp = tc.campaign
        self.cfg = tc.tuning
        self.runner = runner
        self.say = say
        self.bar = bar
        self.fdd0 = self.camp.fdd
        self.crits = list(self.camp.criteria)
        self.case_index = {n: i for i, n in enumerate(tc.case_names)}
        self.n_cases = len(tc.case_names)
        #: (C,) the cases that are requirements (the others: points below A_req(f))
        self.required = tc.required_mask
        self.nv_max = max(cc.criterion.space.n_var for cc in self.crits)
        self.parts: list[str] = []
        self.lib: ResidualLibrary | None = None
        self.warnings: list[str] = []

    # ------------------------------------------------------------------ library parts

    def _expand(self, crit: np.ndarray, X: np.ndarray, n_seeds: np.ndarray):
        """Scenarios (batch, case, role) of candidates (criterion index, x, noise seeds)."""
        from clearance.simulation.scenario import ScenarioBatch

        batches, case, role = [], [], []
        for ci in np.unique(crit):
            sel = np.flatnonzero(crit == ci)
            cc = self.crits[int(ci)]
            c = cc.criterion
            sp = c.space
            for ns in np.unique(n_seeds[sel]):
                s2 = sel[n_seeds[sel] == ns]
                Xc = X[s2][:, :sp.n_var]
                # the criterion's own noise draws of each point (fresh per candidate), so a
                # library scenario is the run the clearance evaluated
                seeds = c.seeds_of(Xc)[:, :int(ns)]
                b = c.batch(Xc, seeds)
                S = seeds.shape[1]
                if c.kind == "false_alarm":
                    cs = np.full(len(s2), -1)
                    rl = ROLE_J_F
                else:
                    names = [f.name for f in sp.spec.faults]
                    j = (Xc[:, sp.names.index("fault.case")].astype(int)
                         if "fault.case" in sp.names else np.zeros(len(s2), int))
                    cs = np.array([self.case_index[names[k]] for k in j])
                    rl = ROLE_J_D if c.kind == "detection" else ROLE_THETA
                batches.append(b)
                case.append(np.repeat(cs, S))
                role.append(np.full(len(s2) * S, rl))
        return (ScenarioBatch.concatenate(batches), np.concatenate(case).astype(np.int64),
                np.concatenate(role).astype(np.int64))

    def _simulate(self, batch, case, role, *, spare: float = 0.0, stream=None):
        """Residual library of a batch (diverged scenarios dropped), the kept mask and the
        time taken.

        The batch is simulated in chunks of at most :data:`CHUNK_BYTES` of recorded
        residuals (the kernel's two (B, T+1) arrays of a chunk, r and r_id, and a third, the
        rod position y, for the ``residual_or_rod`` dominance test; :func:`chunk_bounds`), each
        chunk's runs are copied into the library's ragged buffer (r, and r_id (and y) of the
        ϑ_det scenarios; sized for the whole batch plus ``spare`` times as
        much to grow into, see :class:`LibraryBuilder`) and handed to ``stream(flat, n_steps,
        n_f, win_steps, t_detec_s, has_id)`` (the chunk's kept runs, back to back) as they
        come; only one chunk's dense arrays exist at a time.
        """
        from clearance.simulation.engine import prepare, simulate, step_counts

        ts = float(self.fdd0.ts_s)
        n_all = step_counts(batch.duration_s, ts)
        # the residual_or_rod dominance test reads the rod position too: keep it with r_id
        rod = getattr(self.fdd0, "dft_dominance_signal", "residual") == "residual_or_rod"
        hid_all = needs_id(case, role, rod=rod)
        lb = LibraryBuilder(ts, capacity=int((1.0 + spare) * float(((n_all + 1)
                                                                     * (1 + hid_all)).sum())))
        kept_all, dt = [], 0.0
        for a, e in chunk_bounds(n_all, CHUNK_BYTES // (3 if rod else 2)):
            idx = np.arange(a, e)
            b = batch.take(idx)
            t = time.perf_counter()
            res = simulate(b.whole_runs(), self.camp.plant, self.fdd0, record_residuals=True,
                           record_rod=rod)
            dt += time.perf_counter() - t
            S = prepare(b, self.camp.plant, self.fdd0, 0)
            kept = ~np.asarray(res.diverged, bool)
            kept_all.append(kept)
            k = np.flatnonzero(kept)
            cols = (S.n_steps[k], S.n_f[k], S.win_steps[k], np.asarray(S.t_detec, float)[k])
            flat = lb.add_dense(res.residuals, *cols, case=case[idx][k], role=role[idx][k],
                                rows=k, residuals_id=res.residuals_id,
                                rod_measured=res.rod_measured)
            del res
            if stream is not None:
                stream(flat, *cols, needs_id(case[idx][k], role[idx][k], rod=rod))
        kept = np.concatenate(kept_all) if kept_all else np.zeros(0, bool)
        return lb.build(), kept, dt

    def part(self, name: str, candidates) -> ResidualLibrary:
        """Library part ``name`` from ``candidates`` (callable returning (crit, X, n_seeds));
        a complete stored part is re-simulated from its stored scenarios (or read)."""
        g = layout.library_group(name)
        done = stage_attrs(self.rf, g).get("status") == "complete"
        if done:
            crit = np.asarray(self.rf.read_array(g, "criterion"), np.int64)
            X = np.asarray(self.rf.read_array(g, "x"), float)
            ns = np.asarray(self.rf.read_array(g, "n_seeds"), np.int64)
        else:
            crit, X, ns = candidates()
            self.rf.write_attrs(g, {"status": "partial",
                                    "criteria": [cc.name for cc in self.crits]})
            self.rf.write_array(g, "criterion", crit, replace=True)
            self.rf.write_array(g, "x", X, replace=True)
            self.rf.write_array(g, "n_seeds", ns, replace=True)
            self.rf.flush()
        lib = None
        if len(crit) and done and (self.rf.has(f"{g}/{layout.LIBRARY_VALUES}")
                                   or self.rf.has(f"{g}/residuals")):
            tab = self.rf.read_array(g, "scenarios")
            lib = self._stored_residuals(g, tab, tab["kept"] == 1)
            self.say(f"library part {name}: {len(crit)} points (stored residuals read)")
        elif len(crit):
            batch, case, role = self._expand(crit, X, ns)
            stream = None
            if not done and self.cfg.store_residuals:
                stream = self._residual_stream(g)
            # the first part becomes the library: room to grow into (address space only)
            lib, kept, dt = self._simulate(batch, case, role, stream=stream,
                                           spare=1.0 if self.lib is None else 0.0)
            if done:
                tab = self.rf.read_array(g, "scenarios")
                if not np.array_equal(tab["kept"] == 1, kept):
                    raise StorageError(f"{self.rf.path}: library part {name} does not replay "
                                       "(another version?); start again with --overwrite")
                self.say(f"library part {name}: {len(crit)} points (stored; re-simulated in "
                         f"{dt:.1f} s)")
            else:
                self.rf.write_array(g, "scenarios", _scenario_table(batch, case, role, kept),
                                    replace=True)
                n_drop = int((~kept).sum())
                if n_drop:
                    self.warnings.append(f"library part {name}: {n_drop} scenarios DIVERGED "
                                         "and were left out")
                self.rf.write_attrs(g, {"n_candidates": int(len(crit)),
                                        "n_scenarios": int(batch.size),
                                        "n_kept": int(kept.sum()), "simulate_s": float(dt),
                                        "scenario_steps": int(lib.n_steps.sum())})
                self.say(f"library part {name}: {len(crit)} points, {int(kept.sum())} "
                         f"scenarios simulated in {dt:.1f} s")
        if not done:
            self.rf.write_attrs(g, {"status": "complete"})
        if name not in self.parts:
            self.parts.append(name)
        if lib is not None:
            self.lib = lib if self.lib is None else ResidualLibrary.concatenate([self.lib, lib])
        self.rf.write_attrs(layout.LIBRARY, {"parts": self.parts,
                                               "size": int(self.lib.size if self.lib else 0)})
        self.rf.flush()
        return self.lib

    def _residual_stream(self, g: str):
        """A ``stream`` for :meth:`_simulate` appending each chunk's residuals (ragged: r_0 ..
        r_n of each kept run back to back, ``layout.LIBRARY_VALUES``) and its per-run
        columns to the datasets of library part ``g`` (emptied first: a part left partial
        by an interrupted run is simulated again)."""
        cols = ("n_steps", "n_f", "win_steps", "t_detec_s", "has_id")
        for name in (layout.LIBRARY_VALUES, *cols):
            if self.rf.has(f"{g}/{name}"):
                self.rf.truncate_rows(g, name, 0)

        def stream(flat, *per_run):
            self.rf.append_rows(g, layout.LIBRARY_VALUES, np.asarray(flat, np.float64))
            for name, v in zip(cols, per_run):
                self.rf.append_rows(g, name, np.asarray(v, np.float64 if name == "t_detec_s"
                                                        else np.int64))
        return stream

    def _stored_residuals(self, g: str, tab: np.ndarray, kept: np.ndarray) -> ResidualLibrary:
        """The library part stored in ``g`` (``store_residuals``): ragged values read straight
        into the library's buffer, or the dense ``residuals`` of files written before."""
        rd = self.rf.read_array
        n_steps = np.asarray(rd(g, "n_steps"), np.int64)
        cols = dict(n_f=np.asarray(rd(g, "n_f"), np.int64),
                    win_steps=np.asarray(rd(g, "win_steps"), np.int64),
                    t_detec_s=np.asarray(rd(g, "t_detec_s"), float),
                    case=np.asarray(tab["case"][kept], np.int64),
                    role=np.asarray(tab["role"][kept], np.int64))
        ts = float(self.fdd0.ts_s)
        spare = 1.0 if self.lib is None else 0.0
        # a part stored before r_id was recorded has no has_id: its bank replays on r
        hid = (np.asarray(rd(g, "has_id"), np.int64) if self.rf.has(f"{g}/has_id")
               else np.zeros(n_steps.size, np.int64))
        rod = getattr(self.fdd0, "dft_dominance_signal", "residual") == "residual_or_rod"
        if rod and np.any(hid[needs_id(cols["case"], cols["role"]) > 0] < 2):
            raise StorageError(f"{self.rf.path}: library part {g} holds no rod positions, "
                               "which dft_dominance_signal = \"residual_or_rod\" reads (stored "
                               "by another version); start again with --overwrite")
        lb = LibraryBuilder(ts, capacity=int((1.0 + spare)
                                             * float(((n_steps + 1) * (1 + hid)).sum())))
        if self.rf.has(f"{g}/{layout.LIBRARY_VALUES}"):
            flat = lb.add_ragged(n_steps, **cols, has_id=hid)
            self.rf.read_into(g, layout.LIBRARY_VALUES, flat)
        else:  # the dense (n, T+1) array of a file written before the ragged layout
            lb.add_dense(np.asarray(rd(g, "residuals"), float), n_steps, **cols)
        return lb.build()

    def _pad(self, X: np.ndarray) -> np.ndarray:
        out = np.full((X.shape[0], self.nv_max), np.nan)
        out[:, :X.shape[1]] = X
        return out

    def sample_candidates(self):
        """The space-filling sample: ``samples`` points per criterion (Sobol by default) in
        its search space, those above the Mach limit dropped."""
        from clearance.search.optimizers import sample_unit

        crit, X, ns = [], [], []
        for ci, cc in enumerate(self.crits):
            c = cc.criterion
            n = self.cfg.samples[KIND_KEY[c.kind]]
            if n <= 0:
                continue
            sp = c.space
            seed = C.seed32(self.camp.seed, "tuning", "library", c.name)
            m = n
            while True:  # the first n points of the sequence that lie inside Π
                Xc = sp.from_unit(sample_unit(self.cfg.sampler, sp.n_var, m, seed))
                Xc = Xc[sp.margin(Xc) <= 0.0]
                if len(Xc) >= n or m >= 64 * n:
                    break
                m *= 2
            Xc = Xc[:n]
            S = len(c.noise_seeds) if self.cfg.library_noise_seeds is None else \
                min(self.cfg.library_noise_seeds, len(c.noise_seeds))
            crit.append(np.full(len(Xc), ci))
            X.append(self._pad(Xc))
            ns.append(np.full(len(Xc), S))
        return (np.concatenate(crit).astype(np.int64), np.concatenate(X),
                np.concatenate(ns).astype(np.int64))

    def _top_points(self, rf: Any, groups: list[str], k: int, nv: int) -> np.ndarray:
        """The ``k`` worst distinct feasible points over the stages ``groups``."""
        from clearance.search.stage import stage_rows

        xs, fs = [], []
        for g in groups:
            rows = stage_rows(rf, g) if rf.has(g) else None
            if rows is None or len(rows) == 0:
                continue
            ok = rows["feasible"] == 1
            xs.append(np.asarray(rows["x"][ok], float).reshape(-1, nv))
            fs.append(np.asarray(rows["objective"][ok], float))
        if not xs:
            return np.zeros((0, nv))
        X = np.concatenate(xs)
        F = np.concatenate(fs)
        out, seen = [], set()
        for i in np.argsort(F, kind="stable"):
            key = X[i].tobytes()
            if key in seen:
                continue
            seen.add(key)
            out.append(X[i])
            if len(out) >= k:
                break
        return np.array(out).reshape(-1, nv)

    # ------------------------------------------------------------------ designs

    def fdd_of(self, d: Mapping[str, Any]):
        """The FDD parameters of design ``d``: the campaign's, with its (α, β, γ, J_th) and
        its tuned DFT variables (``d["variables"]``, when tuned)."""
        return self.fdd0._replace(alpha=float(d["alpha"]), beta=float(d["beta"]),
                                  gamma_per_s=float(d["gamma_per_s"]),
                                  threshold=float(d["threshold"]),
                                  **{k: float(v) for k, v in d.get("variables", {}).items()})

    def variables_of(self, X: np.ndarray) -> dict[str, np.ndarray] | None:
        """The tuned DFT variables of search vectors X (:func:`decode_variables`), None when
        none are tuned (every candidate has the FDD file's)."""
        if not self.cfg.variables:
            return None
        return decode_variables(X, self.cfg.variables)

    def variables_matrix(self, X: np.ndarray) -> np.ndarray:
        """(n, k) the tuned DFT variables of search vectors X, in the campaign's order."""
        v = decode_variables(X, self.cfg.variables)
        return np.column_stack([v[n] for n, _, _ in self.cfg.variables])

    def grow(self, it: int, gen: int, designs: list[dict]) -> ResidualLibrary:
        """Worst-case searches for ``designs`` (recorded stages) and their worst points as a
        new library part."""
        from clearance.search.criteria import CriterionEvaluator
        from clearance.search.stage import RecordedProblem

        s = self.cfg.grow_search
        found: dict[int, list[np.ndarray]] = {}
        for k, d in enumerate(designs):
            fdd = self.fdd_of(d)
            for ci, cc in enumerate(self.crits):
                c = cc.criterion
                g = layout.grow_group(it, gen, k, c.name)
                if stage_attrs(self.rf, g).get("status") != "complete":
                    seed = C.seed32(self.camp.seed, "tuning", "grow", str(it), str(gen),
                                     str(k), c.name)
                    ev = CriterionEvaluator(c, self.camp.plant, fdd, self.runner)
                    pb = self.bar(f"grow {it}/{gen}/{k} {c.name}",
                                  expected_evaluations(s.method, s.method_options, c.space))
                    prob = RecordedProblem(c, ev, self.rf, g, progress=pb, attrs={
                        "method": s.method, "options_json": json.dumps(s.options,
                                                                       sort_keys=True),
                        "seed": int(seed), "design_json": json.dumps(jsonable(d))})
                    out = run_search(s.method, prob, s.method_options, seed)
                    a = prob.finish(out)
                    pb.close(C.best_note(a))
                found.setdefault(ci, []).append(
                    self._top_points(self.rf, [g], self.cfg.grow_points, c.space.n_var))
        return self.part(f"grow-{it}-{gen}", lambda: self._candidates(found))

    def _candidates(self, found: dict[int, list[np.ndarray]]):
        crit, X, ns = [], [], []
        for ci, lst in found.items():
            Xc = np.concatenate(lst) if lst else np.zeros((0, 1))
            if len(Xc) == 0:
                continue
            _, first = np.unique(Xc, axis=0, return_index=True)
            Xc = Xc[np.sort(first)]
            crit.append(np.full(len(Xc), ci))
            X.append(self._pad(Xc))
            ns.append(np.full(len(Xc), len(self.crits[ci].criterion.noise_seeds)))
        if not crit:
            return np.zeros(0, np.int64), np.zeros((0, self.nv_max)), np.zeros(0, np.int64)
        return (np.concatenate(crit).astype(np.int64), np.concatenate(X),
                np.concatenate(ns).astype(np.int64))

    # ------------------------------------------------------------------ verification

    def verify(self, prefix: str, fdd: Any, label: str) -> dict[str, Any]:
        """A full fresh clearance of ``fdd`` (threshold = its J_th) under ``prefix``."""
        from clearance.fdd.params import fdd_to_toml

        sub = SubTree(self.rf, prefix)
        camp = dataclasses.replace(self.camp, fdd=fdd, fdd_text=fdd_to_toml(fdd),
                                   threshold="fdd", name=f"{self.camp.name}.{label}")
        # an independent clearance: fresh search and validation seeds for every verification
        camp = C.with_fresh_seeds(camp, "verification", prefix)
        a = stage_attrs(self.rf, prefix)
        if a.get("status") != "complete":
            self.say(f"verification of {label}: alpha = {fdd.alpha:.6g}, beta = "
                     f"{fdd.beta:.6g}, gamma = {fdd.gamma_per_s:.6g} 1/s, J_th = "
                     f"{fdd.threshold:.6g}" + _variables_text(
                         {n: getattr(fdd, n) for n, _, _ in self.cfg.variables}))
            t0 = time.perf_counter()
            sub.write_attrs("/", {"status": "running", "campaign_name": camp.name,
                                  "stages": camp.stage_names(),
                                  "criteria": [cc.name for cc in camp.criteria],
                                  "fdd_toml": camp.fdd_text, "label": label})
            warnings: list[str] = []
            for cc in camp.criteria:
                warnings += C.run_criterion(sub, camp, cc, fdd, self.runner, self.bar,
                                             self.say)
            thr = C.derive_threshold(sub, camp, self.say, final=True)
            C.write_results(sub, camp, thr, warnings)
            sub.write_attrs("/", {"status": "complete",
                                  "elapsed_s": float(time.perf_counter() - t0)})
            self.rf.flush()
        return self.read_verification(prefix)

    def read_verification(self, prefix: str) -> dict[str, Any]:
        return read_verification(self.rf, prefix, self.tc.case_names)

    def compare(self, pred: Mapping[str, Any], ver: Mapping[str, Any]) -> list[str]:
        """:func:`clearance.tuning.verification.compare_to_library` of this campaign."""
        return compare_to_library(pred, ver, self.tc.case_names, self.cfg.tolerance,
                                  required=self.required)

    def disagreements(self, prefix: str, pred: Mapping[str, Any]) -> list[str]:
        """:func:`clearance.tuning.verification.search_disagreements` of this campaign."""
        return search_disagreements(self.rf, prefix, [cc.name for cc in self.camp.criteria],
                                    self.tc.case_names, pred, required=self.required)

    def unachievable(self, pred: Mapping[str, Any], ver: Mapping[str, Any]) -> list[str]:
        """:func:`clearance.tuning.verification.unachievable_cases` of this campaign."""
        return unachievable_cases(pred, ver, self.tc.case_names, required=self.required)


    def verification_points(self, prefix: str):
        """The worst points of every criterion of a verification (all its stages)."""
        found: dict[int, list[np.ndarray]] = {}
        sub = SubTree(self.rf, prefix)
        for ci, cc in enumerate(self.crits):
            c = cc.criterion
            groups = [layout.stage_group(c.name, s.name) for s in cc.searches]
            if cc.validation > 0:
                groups.append(layout.stage_group(c.name, layout.VALIDATION))
            found[ci] = [self._top_points(sub, groups, self.cfg.grow_points, c.space.n_var)]
        return found

    # ------------------------------------------------------------------ speed-up

    def speedup(self, X: np.ndarray) -> None:
        """Evaluate P tunings on the library vs re-simulate the library's scenarios P times
        (one timed simulation of them × P)."""
        if "speedup_ratio" in stage_attrs(self.rf, "tuning") or not self.cfg.speedup:
            return
        from clearance.simulation.engine import simulate

        g = layout.library_group("sample")
        crit = np.asarray(self.rf.read_array(g, "criterion"), np.int64)
        Xs = np.asarray(self.rf.read_array(g, "x"), float)
        ns = np.asarray(self.rf.read_array(g, "n_seeds"), np.int64)
        batch, _, _ = self._expand(crit, Xs, ns)
        lib = self.lib
        T = decode(X)
        var = self.variables_of(X)
        evaluate_tunings(lib, T[:2], self.fdd0, kappa=self.camp.kappa,
                         n_cases=self.n_cases, variables=self.variables_of(X[:2]),
                         required=self.required)  # compile / warm up
        t = time.perf_counter()
        evaluate_tunings(lib, T, self.fdd0, kappa=self.camp.kappa, n_cases=self.n_cases,
                         variables=var, required=self.required)
        t_eval = time.perf_counter() - t
        fdd = self.fdd0._replace(alpha=float(T[0, 0]), beta=float(T[0, 1]),
                                 gamma_per_s=float(T[0, 2]),
                                 **{k: float(v[0]) for k, v in (var or {}).items()})
        t = time.perf_counter()
        simulate(batch, self.camp.plant, fdd)
        t_sim = time.perf_counter() - t
        P = T.shape[0]
        ratio = P * t_sim / t_eval
        self.rf.write_attrs("tuning", {
            "speedup_population": int(P), "speedup_evaluate_s": float(t_eval),
            "speedup_simulate_s": float(t_sim), "speedup_ratio": float(ratio),
            "speedup_library_size": int(lib.size),
            "speedup_scenario_steps": int(lib.n_steps.sum())})
        self.rf.flush()
        self.say(f"library speed-up: {P} tunings on {lib.size} scenarios evaluated in "
                 f"{t_eval:.3f} s; re-simulating them would take {P} x {t_sim:.2f} s = "
                 f"{P * t_sim:.1f} s: {ratio:.0f}x")

    # ------------------------------------------------------------------ the campaign

    def run(self) -> None:
        cfg = self.cfg
        self.rf.write_attrs("tuning", {"status": "running", "objectives": list(cfg.objectives),
                                       "kappa": float(self.camp.kappa),
                                       "threshold_scale": float(cfg.threshold_scale),
                                       "case_names": list(self.tc.case_names) or [""],
                                       "max_iterations": int(cfg.max_iterations)})
        if cfg.variables:  # only a run with tuned DFT variables has these attributes
            self.rf.write_attrs("tuning", {
                "variables": [n for n, _, _ in cfg.variables],
                "variable_bounds": np.array([[lo, hi] for _, lo, hi in cfg.variables])})
        self.part("sample", self.sample_candidates)
        if self.lib is None:
            raise ConfigError("the library is empty: give [tuning.library] samples > 0")
        paper_x = None
        if cfg.paper is not None:
            p = cfg.paper
            paper_x = encode(p["alpha"], p["beta"], p["gamma_per_s"])[None, :]
            if cfg.variables:  # the paper's design has the FDD file's DFT parameters
                paper_x = with_variables(paper_x, self.fdd0, cfg.variables)
        initial = paper_x
        chosen = None
        verified = False
        history: list[dict] = []
        it = 0
        for it in range(cfg.max_iterations):
            res, chosen = self.tune_iteration(it, initial, chosen)
            ig = layout.iteration_group(it)
            fdd = self.fdd_of(chosen)
            ver = self.verify(f"{ig}/verification", fdd, f"iteration-{it}")
            fails = (self.compare(chosen, ver)
                     + self.disagreements(f"{ig}/verification", chosen))
            verified = not fails
            rec = {"iteration": it, "design": chosen, "verification": ver, "fails": fails,
                   "verified": verified, "library_size": int(res.library.size)}
            history.append(rec)
            self.rf.write_attrs(ig, {"verified": verified, "fails": fails or [""],
                                     "verification_json": json.dumps(jsonable(ver)),
                                     "status": "complete"})
            self.rf.flush()
            if verified:
                self.say(f"iteration {it}: VERIFIED: the fresh clearance confirms the "
                         f"library's bounds (J_f {ver['J_f']:.6g} <= {chosen['J_f']:.6g}, "
                         f"J_d {ver['J_d']:.6g} >= {chosen['J_d']:.6g})")
                for w in self.unachievable(chosen, ver):
                    self.warnings.append(w)
                break
            msg = "; ".join(fail_text(f, chosen, ver, self.tc.case_names) for f in fails)
            optimistic = any(not f.startswith("spread:") for f in fails)
            self.say(f"iteration {it}: "
                     + ("the library was OPTIMISTIC" if optimistic else "NOT VERIFIED")
                     + f": {msg}")
            if it + 1 < cfg.max_iterations:
                self.say(f"iteration {it}: adding the verification's worst cases to the "
                         "library and tuning again")
                vg = f"{ig}/verification"
                self.part(f"verify-{it}",
                          lambda vg=vg: self._candidates(self.verification_points(vg)))
            else:
                self.warnings.append(
                    f"NOT VERIFIED after {cfg.max_iterations} iterations: the fresh clearance "
                    f"found worse bounds than the library or its independent searches "
                    f"disagree ({msg}); the reported bounds are the worse of library and "
                    "verification")
            initial = np.vstack([x for x in (paper_x, res.front_X, res.population_X)
                                 if x is not None])
        self.rf.write_array("tuning", "front_X", res.front_X, replace=True)
        self.rf.write_array("tuning", "front_F", res.front_F, replace=True)
        if cfg.variables:
            self.rf.write_array("tuning", "front_variables",
                                self.variables_matrix(res.front_X), replace=True)
        if cfg.variables:
            self.warnings.append(
                "DFT variables tuned (" + ", ".join(n for n, _, _ in cfg.variables) + "): the "
                "verification clearance bounds theta_det, not the frequency error of its fresh "
                "runs; clear the exported design with a clearance campaign that has "
                "[frequency_error]")
        paper = None
        if cfg.paper is not None:
            paper = self.paper_design()
        summary = self.summary(chosen, history, verified, paper)
        if self.camp.baseline is not None:  # of the final design's verification clearance
            run_baseline(self.rf, self.camp.baseline, self.say, layout.verification_group(it))
        for w in self.warnings:
            self.say(f"WARNING: {w}")
        self.rf.write_attrs("tuning", {"status": "complete", "iterations": len(history),
                                       "verified": bool(verified),
                                       "summary_json": json.dumps(jsonable(summary)),
                                       "warnings": self.warnings or [""]})
        self.rf.flush()

    def tune_iteration(self, it: int, initial: np.ndarray | None,
                       previous: Mapping[str, Any] | None = None):
        cfg = self.cfg
        ig = layout.iteration_group(it)
        lib0 = self.lib.size
        dt = _gen_dtype(len(cfg.objectives), self.n_cases, len(cfg.variables))
        stored = None
        if self.rf.has(f"{ig}/generations"):
            n = int(stage_attrs(self.rf, ig).get("n_committed", 0))
            self.rf.truncate_rows(ig, "generations", n)
            stored = self.rf.read_array(ig, "generations")[:n]
        self.rf.write_attrs(ig, {"status": "partial", "library_size_start": int(lib0)})
        pb = self.bar(f"tuning {it}: NSGA-II", cfg.generations)

        def on_generation(gen, X, F, G, ev, lib):
            rows = _generation_rows(dt, gen, X, F, G, ev, lib.size, self.n_cases,
                                    cfg.variables)
            if stored is not None and np.any(stored["generation"] == gen):
                old = stored[stored["generation"] == gen]
                if old["x"].tobytes() != rows["x"].tobytes():
                    raise StorageError(f"{self.rf.path}: resuming {ig}: generation {gen} "
                                       "differs from the stored one (another version?); "
                                       "start again with --overwrite")
            else:
                total = self.rf.append_rows(ig, "generations", rows)
                self.rf.write_attrs(ig, {"n_committed": int(total)})
                self.rf.flush()
            pb.update(1)
            if gen == 1 and it == 0:
                self.speedup(X)

        def grow(designs, gen):
            return self.grow(it, gen, designs)

        seed = C.seed32(cfg.seed, "nsga", str(it))
        res = tune(self.lib, self.fdd0, kappa=self.camp.kappa, n_cases=self.n_cases,
                   pop_size=cfg.population, generations=cfg.generations, seed=seed,
                   threshold_scale=cfg.threshold_scale, initial=initial,
                   objectives=cfg.objectives, theta_max=cfg.theta_max,
                   grow_every=cfg.grow_every if cfg.grow_search else 0, grow=grow,
                   grow_designs=cfg.grow_designs, on_generation=on_generation,
                   gamma_range=cfg.gamma_range, variables=cfg.variables,
                   required=self.required)
        pb.close(f"front of {len(res.front_X)}")
        self.lib = res.library
        ch = res.chosen
        rule = res.rule
        if previous is not None:
            ch, rule = self.keep_previous(previous, ch, rule)
        exc = [int(i) for i in ch.get("excluded_cases", []) if self.required[int(i)]]
        if exc:
            rule = rule.replace(f"fault cases {exc}",
                                "fault cases " + ", ".join(self.tc.case_names[i] for i in exc))
        self.write_front(ig, res, ch, rule, seed)
        if ch.get("wrong_bins"):
            self.warnings.append(
                f"tuning {it}: no design of the front names every theta_det scenario of the "
                f"library in its bin: the chosen one names {ch['wrong_bins']} wrongly "
                f"(frequency error {ch['frequency_error']:.3g}); widen [tuning.variables]")
        self.say(f"tuning {it}: {rule}: alpha = {ch['alpha']:.6g}, beta = "
                 f"{ch['beta']:.6g}, gamma = {ch['gamma_per_s']:.6g} 1/s, J_th = "
                 f"{ch['threshold']:.6g}{_variables_text(ch.get('variables'))}; library "
                 f"J_f = {ch['J_f']:.6g}, J_d = "
                 f"{ch['J_d']:.6g}, normalised gap {ch['gap_normalized']:.4f}, "
                 f"theta_det {ch['theta_det_worst']:.3f} ({self.lib.size} scenarios)")
        return res, ch

    def write_front(self, ig: str, res: Any, ch: Mapping[str, Any], rule: str,
                    seed: int) -> None:
        """An iteration's Pareto front (search vectors, objectives, the designs' tunings with
        (alpha, beta) scaled to their J_th) and its choice into group ``ig``."""
        ev = res.front_ev
        tun = decode(res.front_X)  # (alpha, beta) of each front design scaled to its J_th
        tun[:, :2] *= np.where(ev.threshold > 0, self.cfg.threshold_scale / ev.threshold,
                               1.0)[:, None]
        self.rf.write_array(ig, "front_X", res.front_X, replace=True)
        self.rf.write_array(ig, "front_F", res.front_F, replace=True)
        self.rf.write_array(ig, "front_tunings", tun, replace=True)
        if self.cfg.variables:  # the tuned DFT variables of each front design, as evaluated
            self.rf.write_array(ig, "front_variables", self.variables_matrix(res.front_X),
                                replace=True)
        self.rf.write_attrs(ig, {"chosen_json": json.dumps(jsonable(ch)), "rule": rule,
                                 "library_size": int(self.lib.size),
                                 "evaluations": int(res.evaluations),
                                 "evaluate_s": float(res.eval_seconds),
                                 "grown_at": list(res.grown_at) or [0],
                                 "seed": int(seed)})
        self.rf.flush()

    def keep_previous(self, prev: Mapping[str, Any], ch: dict, rule: str) -> tuple[dict, str]:
        """The re-tune's choice, or the previous (unverified) design when, on the grown
        library, it is in the same tier of the choice rule as the new choice (ϑ_det ≤
        ``theta_max``, ≤ 1, or neither: then its ϑ_det within ``keep_tolerance`` of the
        new choice's) and its normalised gap within ``keep_tolerance`` of the new choice's:
        its worst cases are now in the library, so its next verification repeats the same
        searches (the same seeds) and can confirm it, instead of chasing a neighbour with
        marginally more gap and new worst cases."""
        from clearance.tuning.nsga import effective_theta, rule_tier

        cfg = self.cfg
        names = [n for n, _, _ in cfg.variables]
        x = np.array([[prev["w"], prev["log10_gamma"], *[prev["variables"][n] for n in names]],
                      [ch["w"], ch["log10_gamma"], *[ch["variables"][n] for n in names]]])
        ev = evaluate_tunings(self.lib, decode(x), self.fdd0, kappa=self.camp.kappa,
                              n_cases=self.n_cases, variables=self.variables_of(x),
                              required=self.required)
        cases = np.array(self.required, bool)
        cases[list(ch.get("excluded_cases", []))] = False
        tier = rule_tier(ev, cfg.theta_max, cases)
        th = effective_theta(ev, cases)
        ok = tier[0] <= tier[1] and ev.gap_normalized[0] >= ev.gap_normalized[1] - \
            cfg.keep_tolerance
        if ok and tier[1] == 2:
            ok = bool(th[0] <= th[1] + cfg.keep_tolerance)
        if ok and cfg.variables:  # no more wrong identifications than the new choice
            ok = bool(ev.wrong_bins[0] <= ev.wrong_bins[1])
        if ok:
            d = design(x, ev, 0, cfg.threshold_scale, cfg.variables)
            d["excluded_cases"] = list(ch.get("excluded_cases", []))
            return d, (f"{rule}; the previous design kept (normalised gap "
                       f"{ev.gap_normalized[0]:.4f}, theta_det {th[0]:.3f}, against the new "
                       f"choice's {ev.gap_normalized[1]:.4f}, {th[1]:.3f}: within "
                       f"keep_tolerance = {cfg.keep_tolerance:g})")
        return ch, rule

    def paper_design(self) -> dict[str, Any]:
        p = self.cfg.paper
        ev = evaluate_tunings(self.lib, np.array([[p["alpha"], p["beta"], p["gamma_per_s"]]]),
                              self.fdd0, kappa=self.camp.kappa, n_cases=self.n_cases,
                              thresholds=np.array([p["threshold"]]), required=self.required)
        pred = ev.row(0)
        fdd = self.fdd0._replace(alpha=p["alpha"], beta=p["beta"],
                                 gamma_per_s=p["gamma_per_s"], threshold=p["threshold"])
        ver = self.verify(PAPER_VERIFICATION, fdd, "paper")
        fails = (self.compare(pred, ver)
                 + self.disagreements(PAPER_VERIFICATION, pred))
        self.rf.write_attrs(layout.PAPER, {"prediction_json": json.dumps(jsonable(pred)),
                                             "fails": fails or [""],
                                             "verified": not fails})
        self.rf.flush()
        return {"design": {**p, "J_f": pred["J_f"], "J_d": pred["J_d"],
                           "gap_normalized": pred["gap_normalized"],
                           "theta_det": pred["theta_det"],
                           "theta_det_worst": pred["theta_det_worst"]},
                "verification": ver, "fails": fails, "verified": not fails,
                "library_size": int(self.lib.size)}

    def summary(self, chosen, history, verified, paper) -> dict[str, Any]:
        a = stage_attrs(self.rf, "tuning")
        last = history[-1]
        out = _design_summary(chosen, last["verification"], verified, len(history),
                              int(self.lib.size), self.tc.case_names, self.required)
        out["history"] = [{"iteration": h["iteration"], "verified": h["verified"],
                           "fails": h["fails"], "library_size": h["library_size"],
                           "alpha": h["design"]["alpha"], "beta": h["design"]["beta"],
                           "gamma": h["design"]["gamma_per_s"],
                           "library": design_prediction(h["design"], self.tc.case_names),
                           "verification": _ver_short(h["verification"]),
                           **({"variables": h["design"]["variables"]}
                              if "variables" in h["design"] else {})}
                          for h in history]
        out["objectives"] = list(self.cfg.objectives)
        out["rule"] = stage_attrs(self.rf, layout.iteration_group(last['iteration'])).get("rule")
        out["kappa"] = float(self.camp.kappa)
        out["parts"] = list(self.parts)
        out["speedup"] = ({"population": a["speedup_population"],
                           "library_size": a["speedup_library_size"],
                           "scenario_steps": a["speedup_scenario_steps"],
                           "evaluate_s": a["speedup_evaluate_s"],
                           "simulate_s": a["speedup_simulate_s"],
                           "ratio": a["speedup_ratio"]} if "speedup_ratio" in a else None)
        if paper is not None:
            out["paper_design"] = _design_summary(paper["design"], paper["verification"],
                                                  paper["verified"], 1,
                                                  paper["library_size"], self.tc.case_names,
                                                  self.required)
        out["warnings"] = list(self.warnings)
        return out


def _variables_text(v: Mapping[str, float] | None) -> str:
    """", a_id_mm = 0.7, ..." of tuned DFT variables ("" without)."""
    return "".join(f", {k} = {float(x):.6g}" for k, x in (v or {}).items())


def _ver_short(v: Mapping) -> dict[str, Any]:
    return {k: v.get(k) for k in ("J_f", "J_d", "gap_normalized", "theta_det_worst",
                                  "theta_det", "threshold", "requirements_met")}


def _design_summary(d: Mapping, ver: Mapping, verified: bool, iterations: int,
                    library_size: int, names, required=None) -> dict[str, Any]:
    """The reported numbers of a design: the worse of library and verification
    (``theta_det_worst`` and ``requirements_met`` over the ``required`` cases, (C,) bool;
    None: all; ``theta_det`` lists every case)."""
    pred = design_prediction(d, names)
    jf = max(pred["J_f"], ver["J_f"])
    jd = min(pred["J_d"], ver["J_d"])
    ths = {}
    for n in names:
        vals = [v for v in (pred["theta_det"].get(n), ver["theta_det"].get(n))
                if v is not None and math.isfinite(v)]
        ths[n] = max(vals) if vals else None
    req = dict(zip(names, [True] * len(names) if required is None else
                   [bool(r) for r in required]))
    tw = [v for n, v in ths.items() if v is not None and req.get(n, True)]
    thr = float(d["threshold"])
    out = {
        "alpha": float(d["alpha"]), "beta": float(d["beta"]), "gamma": float(d["gamma_per_s"]),
        "J_th": thr, "gap_normalized": (jd - jf) / jd if jd > 0 else None,
        "verified": bool(verified), "iterations": int(iterations),
        "library_size": int(library_size), "J_f": jf, "J_d": jd,
        "gap": jd - jf, "theta_det_worst": max(tw) if tw else None, "theta_det": ths,
        "kappa_effective": (thr - jf) / (jd - jf) if jd != jf else None,
        "requirements_met": bool(jf < thr < jd and (not tw or max(tw) <= 1.0)),
        "excluded_cases": [list(names)[i] for i in d.get("excluded_cases", [])],
        "library": pred, "verification": _ver_short(ver),
    }
    if "variables" in d:  # tuned DFT variables: their values and the library's wrong names
        out.update({"variables": dict(d["variables"]), "wrong_bins": d.get("wrong_bins"),
                    "frequency_error": d.get("frequency_error")})
        if d.get("wrong_bins"):  # the library names a ϑ_det scenario wrongly
            out["requirements_met"] = False
    return out


def run_tuning(tc: TuningCampaign, output: str | Path | None = None, *, resume: bool = False,
               overwrite: bool = False, scheduler: str | None = None, quiet: bool = False,
               stream: Any = None, allow_scheduler_from_file: bool = False) -> dict[str, Any]:
    """Run (or resume) a tuning campaign into ``output`` (default ``results/<name>.h5``);
    returns :func:`inspect_tuning` of the file (see :func:`clearance.campaign.run_campaign`
    for the parameters)."""
    from clearance.search.parallel import BatchRunner
    from clearance.search.progress import ProgressBar

    stream = stream if stream is not None else sys.stderr
    camp = tc.campaign
    path = Path(output) if output is not None else Path("results") / f"{camp.name}.h5"

    def say(msg: str) -> None:
        print(msg, file=stream, flush=True)

    def bar(label: str, total: int):
        if quiet:
            return C.NullBar()
        return ProgressBar(label, total, stream=stream)

    par = camp.parallel  # checked before the output file is touched
    backend, sched = C.resolve_parallel(camp, scheduler,
                                        allow_scheduler_from_file=allow_scheduler_from_file)
    rf = C.open_for_run(path, camp, resume, overwrite, say)
    if rf is None:
        return inspect_tuning_file(path)
    rf.write_attrs("/", {layout.CAMPAIGN_TYPE_ATTR: CAMPAIGN_TYPE})
    rf.flush()
    t0 = time.perf_counter()
    say(f"tuning campaign {camp.name}: library of {tc.tuning.samples} points per criterion, "
        f"NSGA-II {tc.tuning.population} x {tc.tuning.generations}, up to "
        f"{tc.tuning.max_iterations} verifications ({camp.source})")
    try:
        C.warm_up(camp, say)
        with BatchRunner(camp.plant, backend=backend, n_jobs=par.n_jobs, scheduler=sched,
                         min_chunk=par.min_chunk) as runner:
            rf.write_attrs("/", {"parallel_backend": backend,
                                 "parallel_workers": int(runner.n_workers)})
            TuningRun(rf, tc, runner, say, bar).run()
            rf.write_attrs("/", {"finished_utc": C.now_utc(),
                                 "elapsed_s": float(time.perf_counter() - t0)})
            rf.mark_complete()
    finally:
        rf.close()
    return inspect_tuning_file(path)


def _generation_rows(dt: np.dtype, gen: int, X: np.ndarray, F: np.ndarray, G: np.ndarray,
                     ev: Any, library_size: int, n_cases: int,
                     variables: tuple = ()) -> np.ndarray:
    """The rows (dtype ``dt``) of one NSGA-II generation: search vectors, tunings, objectives,
    constraint and the library evaluation of every design."""
    T = decode(X)
    rows = np.zeros(X.shape[0], dt)
    rows["generation"] = gen
    rows["library_size"] = library_size
    rows["x"] = X
    rows["alpha"], rows["beta"], rows["gamma_per_s"] = T[:, 0], T[:, 1], T[:, 2]
    rows["F"] = F
    rows["G"] = G if variables else G[:, 0]
    if variables:
        vals = decode_variables(X, variables)
        rows["variables"] = np.column_stack([vals[n] for n, _, _ in variables])
        rows["wrong_bins"] = ev.wrong_bins
        rows["frequency_error"] = ev.frequency_error
    rows["J_f"], rows["J_d"] = ev.J_f, ev.J_d
    rows["gap_normalized"] = ev.gap_normalized
    rows["threshold"] = ev.threshold
    rows["theta_det_worst"] = ev.theta_det_worst
    rows["tdn_worst"] = ev.tdn_worst
    if n_cases:
        rows["theta_det"] = ev.theta_det
    return rows
