"""Scenario files (TOML) and scenario batches.

A scenario file has these tables (units in the key names; unknown keys are an error)::

    [flight]   vcas_kt, altitude_ft, mass_kg, xcg_frac_mac          (required)
    [errors]   vcas_kt, altitude_ft, mass_kg, xcg_frac_mac            (optional, default 0)
    [maneuver] kind, start_s, kind-specific keys (``clearance maneuvers`` lists them);
               profile: t_s = [...], stick = [...] or file = "trace.csv" (columns
               t_s, stick; relative to the scenario file), 2..10^6 breakpoints
                                                                      (optional, default level)
    [wind]     kind = none|dryden|gust|dryden+gust                        (optional)
               dryden: intensity = light|moderate|severe, seed
               gust (CS-25.341 1-cosine): length_m (H, 9 .. 107), onset_s, vertical,
               longitudinal (signed fractions of U_ds, -1 .. 1), alleviation (F_g, 0 .. 1)
    [fault]    kind = none|liquid|solid, amplitude_mm, frequency_hz, phase_deg, onset_s,
               offset_mm (solid only, optional)                       (optional, default none)
    [run]      duration_s, seed (sensor-noise seed)                   (required)
               stop_at_identification = true: end at the OFC's identification (optional)
    [files]    plant, fdd: configuration files the scenario needs, paths relative to the
               scenario file (optional; ``clearance simulate --plant/--fdd`` override them)

The ``[errors]`` are measurement (V_cas, h) and estimation (m, X_cg) errors of the
scheduling parameters seen by the LPV detector (the unmeasured ρ1 of the paper, §4).
A solid OFC without ``offset_mm`` oscillates around the rod command held at the onset.
"""

from __future__ import annotations

import csv
import dataclasses
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from clearance.config import (
    check_keys,
    check_number,
    dict_to_toml,
    did_you_mean,
    load_toml,
)
from clearance.errors import ConfigError, MissingKeyError, RangeError
from clearance.models.turbulence import GUST_H_MAX_M, GUST_H_MIN_M
from clearance.simulation.maneuvers import (
    FAULT_KINDS,
    MANEUVER_KEYS,
    MANEUVER_KINDS,
    MAX_BREAKPOINTS,
    PROFILE,
    FaultBatch,
    GustBatch,
    ManeuverBatch,
    pad_breakpoints,
    to_internal,
)

WIND_KINDS = ("none", "dryden", "gust", "dryden+gust")
#: Keys of the discrete gust ([wind] kind = "gust" or "dryden+gust"): (lo, hi, default, help).
GUST_KEYS = {
    "length_m": (GUST_H_MIN_M, GUST_H_MAX_M, GUST_H_MAX_M,
                 "gust gradient distance H [m] (CS-25.341: 9 .. 107 m)"),
    "onset_s": (0.0, 3600.0, None, "time the gust front reaches the aircraft [s]"),
    "vertical": (-1.0, 1.0, 1.0, "vertical gust as a signed fraction of U_ds (> 0 updraft)"),
    "longitudinal": (-1.0, 1.0, 0.0,
                     "longitudinal gust as a signed fraction of U_ds (> 0 headwind)"),
    "alleviation": (0.0, 1.0, 1.0, "flight-profile alleviation factor F_g (0 < F_g <= 1)"),
}
INTENSITIES = ("light", "moderate", "severe")
TABLES = ("flight", "errors", "maneuver", "wind", "fault", "run")
#: Optional ``[files]`` table: the configuration files a scenario needs, relative to it
#: (``clearance simulate`` uses them unless ``--plant`` / ``--fdd`` say otherwise).
FILE_KEYS = ("plant", "fdd")

FLIGHT_KEYS = ("vcas_kt", "altitude_ft", "mass_kg", "xcg_frac_mac")
ERROR_BOUNDS = {
    "vcas_kt": (-50.0, 50.0),
    "altitude_ft": (-5000.0, 5000.0),
    "mass_kg": (-50000.0, 50000.0),
    "xcg_frac_mac": (-0.2, 0.2),
}
FLIGHT_BOUNDS = {
    "vcas_kt": (50.0, 500.0),
    "altitude_ft": (-2000.0, 60000.0),
    "mass_kg": (10000.0, 1.0e6),
    "xcg_frac_mac": (-0.5, 1.5),
}
FAULT_BOUNDS = {
    "amplitude_mm": (0.0, 50.0),
    "frequency_hz": (0.01, 25.0),
    "phase_deg": (-360.0, 360.0),
    "onset_s": (0.0, 3600.0),
    "offset_mm": (-100.0, 100.0),
}


@dataclasses.dataclass(frozen=True)
class Scenario:
    """One flight scenario, values in the file's units (see module docstring)."""

    flight: Mapping[str, float]
    errors: Mapping[str, float]
    maneuver: Mapping[str, Any]
    wind: Mapping[str, Any]
    fault: Mapping[str, Any]
    run: Mapping[str, Any]
    source: str = "<scenario>"
    files: Mapping[str, str] = dataclasses.field(default_factory=dict)

    def to_dict(self) -> dict[str, dict[str, Any]]:
        """Plain nested dict, as in the TOML file."""
        out = {name: dict(getattr(self, name)) for name in TABLES}
        if self.files:
            out["files"] = dict(self.files)
        return out

    def config_path(self, key: str) -> Path | None:
        """The ``[files]`` entry ``key`` (``plant`` or ``fdd``) resolved against the
        directory of the scenario file, or None."""
        v = self.files.get(key)
        if v is None:
            return None
        base = Path(self.source).parent if self.source and not self.source.startswith("<") \
            else Path(".")
        return base / v

    def to_toml(self, header: str = "") -> str:
        """TOML text; :func:`parse_scenario` of it gives an equal scenario."""
        return dict_to_toml(self.to_dict(), header=header)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Scenario) and self.to_dict() == other.to_dict()

    __hash__ = None  # type: ignore[assignment]


def _table(data: Mapping[str, Any], name: str, source: str) -> Mapping[str, Any]:
    t = data.get(name, {})
    if not isinstance(t, Mapping):
        raise ConfigError(f"[{name}] must be a table", source=source, key=name)
    return t


def parse_scenario(data: Mapping[str, Any], source: str = "<scenario>",
                   base_dir: Path | None = None) -> Scenario:
    """Validate a scenario given as nested dict (from TOML) and return a :class:`Scenario`.

    A profile's ``file`` is read relative to ``base_dir`` (default: the folder of
    ``source`` when it is a path, else the working directory); the parsed scenario holds its
    breakpoints inline (``t_s``, ``stick``), so :meth:`Scenario.to_toml` is self-contained.

    Raises
    ------
    UnknownKeyError, MissingKeyError, RangeError, ConfigError
        With the file and dotted key named in the message.
    """
    check_keys(data, TABLES + ("files",), required=("flight", "run"), source=source)
    files_t = _table(data, "files", source)
    check_keys(files_t, FILE_KEYS, source=source, prefix="files.")
    for k, v in files_t.items():
        if not isinstance(v, str) or not v:
            raise ConfigError("expected a path (relative to the scenario file)", source=source,
                              key=f"files.{k}")

    fl = _table(data, "flight", source)
    check_keys(fl, FLIGHT_KEYS, required=FLIGHT_KEYS, source=source, prefix="flight.")
    flight = {
        k: check_number(fl[k], key=f"flight.{k}", source=source, lo=lo, hi=hi)
        for k, (lo, hi) in FLIGHT_BOUNDS.items()
    }

    er = _table(data, "errors", source)
    check_keys(er, FLIGHT_KEYS, source=source, prefix="errors.")
    errors = {
        k: check_number(er.get(k, 0.0), key=f"errors.{k}", source=source, lo=lo, hi=hi)
        for k, (lo, hi) in ERROR_BOUNDS.items()
    }

    run_t = _table(data, "run", source)
    check_keys(run_t, ("duration_s", "seed", "stop_at_identification"), required=("duration_s",),
               source=source, prefix="run.")
    run = {
        "duration_s": check_number(run_t["duration_s"], key="run.duration_s", source=source,
                                   lo=0.1, hi=3600.0),
        "seed": check_number(run_t.get("seed", 0), key="run.seed", source=source, lo=0,
                             hi=2**63 - 1, integer=True),
    }
    if "stop_at_identification" in run_t:
        stop = run_t["stop_at_identification"]
        if not isinstance(stop, bool):
            raise ConfigError(f"{stop!r} is not a boolean, expected true or false (end the run "
                              "at the OFC's identification)", source=source,
                              key="run.stop_at_identification")
        if stop:
            run["stop_at_identification"] = True

    if base_dir is None and not source.startswith("<"):
        base_dir = Path(source).parent
    man_t = _table(data, "maneuver", source)
    maneuver = _parse_maneuver(man_t, source, base_dir)
    if (("start_s" in man_t or maneuver["kind"] != "level")
            and maneuver["start_s"] >= run["duration_s"]):
        raise RangeError(f"start_s = {maneuver['start_s']:g} s must lie before run.duration_s = "
                         f"{run['duration_s']:g} s (the manoeuvre would never begin)",
                         source=source, key="maneuver.start_s")
    wind = _parse_wind(_table(data, "wind", source), source, run["duration_s"])
    fault = _parse_fault(_table(data, "fault", source), source, run["duration_s"])
    return Scenario(flight, errors, maneuver, wind, fault, run, source, dict(files_t))


def _parse_maneuver(m: Mapping[str, Any], source: str,
                    base_dir: Path | None = None) -> dict[str, Any]:
    kind = m.get("kind", "level")
    if kind not in MANEUVER_KINDS:
        hint = did_you_mean(str(kind), MANEUVER_KINDS)
        raise ConfigError(f"unknown manoeuvre kind {kind!r}{hint}",
                          source=source, key="maneuver.kind")
    keys = MANEUVER_KEYS[kind]
    allowed = ["kind"] + [k.name for k in keys]
    if kind == "profile":
        allowed += ["t_s", "stick", "file"]
    required = [k.name for k in keys if k.default is None]
    check_keys(m, allowed, required=required, source=source, prefix="maneuver.")
    out: dict[str, Any] = {"kind": kind}
    for k in keys:
        out[k.name] = check_number(m.get(k.name, k.default), key=f"maneuver.{k.name}",
                                   source=source, lo=k.lo, hi=k.hi)
    if kind == "profile":
        out["t_s"], out["stick"] = _parse_profile(m, source, base_dir)
    return out


def _parse_profile(m: Mapping[str, Any], source: str,
                   base_dir: Path | None) -> tuple[list[float], list[float]]:
    """The breakpoints of a ``profile`` manoeuvre: inline ``t_s``/``stick`` or ``file``."""
    has_file, has_lists = "file" in m, ("t_s" in m or "stick" in m)
    if has_file and has_lists:
        raise ConfigError("give either file or t_s and stick, not both", source=source,
                          key="maneuver.file")
    if has_file:
        t, v, where = _read_trace(m["file"], source, base_dir)
    else:
        for name in ("t_s", "stick"):
            if name not in m:
                raise MissingKeyError(f"missing required key {name!r} (or give file = "
                                      f"\"trace.csv\" with columns t_s, stick)",
                                      source=source, key=f"maneuver.{name}")
        t, v = m["t_s"], m["stick"]
        for name, arr in (("t_s", t), ("stick", v)):
            if not isinstance(arr, list) or not arr:
                raise ConfigError("expected a non-empty list of numbers", source=source,
                                  key=f"maneuver.{name}")
        if len(t) != len(v):
            raise ConfigError(f"t_s has {len(t)} breakpoints but stick has {len(v)}",
                              source=source, key="maneuver.stick")
        where = None
    if not 2 <= len(t) <= MAX_BREAKPOINTS:
        raise RangeError(f"expected 2..{MAX_BREAKPOINTS} breakpoints, got {len(t)}",
                         source=source, key="maneuver.file" if where else "maneuver.t_s")

    def at(name: str, i: int) -> str:
        return f"maneuver.{name}[{i}]" if where is None else f"maneuver.file {where[i]}"

    tt = [check_number(x, key=at("t_s", i), source=source, lo=0.0, hi=3600.0)
          for i, x in enumerate(t)]
    vv = [check_number(x, key=at("stick", i), source=source, lo=-1.0, hi=1.0)
          for i, x in enumerate(v)]
    for i in range(1, len(tt)):
        if not tt[i] > tt[i - 1]:
            raise ConfigError(
                f"breakpoints must be strictly increasing: t_s[{i}] = {tt[i]:g} "
                f"follows t_s[{i - 1}] = {tt[i - 1]:g}",
                source=source, key=at("t_s", i) if where else "maneuver.t_s")
    return tt, vv


def _read_trace(name: Any, source: str,
                base_dir: Path | None) -> tuple[list[Any], list[Any], list[str]]:
    """Read a recorded stick trace: CSV with a header naming the columns ``t_s`` and
    ``stick`` (others ignored; ``#`` lines are comments), relative to the scenario file.

    Returns the raw cells (validated by the caller) and, per row, ``"FILE line N"``.
    """
    if not isinstance(name, str) or not name:
        raise ConfigError(f"expected a file name, got {name!r}", source=source,
                          key="maneuver.file")
    path = Path(name)
    if not path.is_absolute() and base_dir is not None:
        path = base_dir / path
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"cannot read the trace {path}: {exc.strerror or exc}",
                          source=source, key="maneuver.file") from None
    except UnicodeDecodeError:
        raise ConfigError(f"the trace {path} is not UTF-8 text", source=source,
                          key="maneuver.file") from None
    rows = [(n, line) for n, line in enumerate(text.splitlines(), 1)
            if line.strip() and not line.lstrip().startswith("#")]
    if not rows:
        raise ConfigError(f"the trace {path} is empty, expected a header 't_s,stick' and "
                          f"rows of numbers", source=source, key="maneuver.file")
    header = [c.strip() for c in next(csv.reader([rows[0][1]]))]
    for col in ("t_s", "stick"):
        if col not in header:
            raise ConfigError(f"{path} line {rows[0][0]}: no column {col!r} in the header "
                              f"{rows[0][1].strip()!r}, expected columns t_s, stick",
                              source=source, key="maneuver.file")
    it, iv = header.index("t_s"), header.index("stick")
    t: list[Any] = []
    v: list[Any] = []
    where: list[str] = []
    for n, line in rows[1:]:
        cells = [c.strip() for c in next(csv.reader([line]))]
        if len(cells) != len(header):
            raise ConfigError(f"{path} line {n}: {len(cells)} columns, expected "
                              f"{len(header)} as in the header", source=source,
                              key="maneuver.file")
        pair = []
        for c in (cells[it], cells[iv]):
            try:
                pair.append(float(c))
            except ValueError:
                raise ConfigError(f"{path} line {n}: expected a number, got {c!r}",
                                  source=source, key="maneuver.file") from None
        t.append(pair[0])
        v.append(pair[1])
        where.append(f"{path.name} line {n}")
    return t, v, where


def _parse_wind(w: Mapping[str, Any], source: str, duration_s: float) -> dict[str, Any]:
    kind = w.get("kind", "none")
    if kind not in WIND_KINDS:
        raise ConfigError(f"unknown wind kind {kind!r}{did_you_mean(str(kind), WIND_KINDS)}",
                          source=source, key="wind.kind")
    dryden = kind in ("dryden", "dryden+gust")
    gust = kind in ("gust", "dryden+gust")
    keys = ["kind", "seed"] + (["intensity"] if dryden else []) + (list(GUST_KEYS) if gust
                                                                   else [])
    required = (("intensity",) if dryden else ()) + (("onset_s",) if gust else ())
    check_keys(w, keys, required=required, source=source, prefix="wind.")
    out: dict[str, Any] = {"kind": kind}
    if dryden:
        inten = w["intensity"]
        if inten not in INTENSITIES:
            raise ConfigError(
                f"unknown intensity {inten!r}{did_you_mean(str(inten), INTENSITIES)}",
                source=source, key="wind.intensity")
        out["intensity"] = inten
    out["seed"] = check_number(w.get("seed", 0), key="wind.seed", source=source, lo=0,
                               hi=2**63 - 1, integer=True)
    if gust:
        for k, (lo, hi, dflt, _) in GUST_KEYS.items():
            out[k] = check_number(w.get(k, dflt), key=f"wind.{k}", source=source, lo=lo, hi=hi)
        if not out["alleviation"] > 0.0:
            raise RangeError("alleviation must be > 0 (F_g of CS-25.341, 0 < F_g <= 1)",
                             source=source, key="wind.alleviation")
        if out["vertical"] == 0.0 and out["longitudinal"] == 0.0:
            raise RangeError("a gust needs vertical or longitudinal != 0 (fractions of U_ds)",
                             source=source, key="wind.vertical")
        if out["onset_s"] >= duration_s:
            raise RangeError(f"onset_s = {out['onset_s']:g} s must lie before run.duration_s = "
                             f"{duration_s:g} s", source=source, key="wind.onset_s")
    return out


def _parse_fault(f: Mapping[str, Any], source: str, duration_s: float) -> dict[str, Any]:
    kind = f.get("kind", "none")
    if kind not in FAULT_KINDS:
        raise ConfigError(f"unknown fault kind {kind!r}{did_you_mean(str(kind), FAULT_KINDS)}",
                          source=source, key="fault.kind")
    if kind == "none":
        check_keys(f, ("kind",), source=source, prefix="fault.")
        return {"kind": "none"}
    keys = ["kind", "amplitude_mm", "frequency_hz", "phase_deg", "onset_s"]
    if kind == "solid":
        keys.append("offset_mm")
    check_keys(f, keys, required=("amplitude_mm", "frequency_hz", "onset_s"), source=source,
               prefix="fault.")
    out: dict[str, Any] = {"kind": kind}
    for k in keys[1:]:
        if k in ("phase_deg",) or k in f:
            lo, hi = FAULT_BOUNDS[k]
            out[k] = check_number(f.get(k, 0.0), key=f"fault.{k}", source=source, lo=lo, hi=hi)
    if out["onset_s"] >= duration_s:
        raise RangeError(f"onset_s = {out['onset_s']:g} s must lie before run.duration_s = "
                         f"{duration_s:g} s", source=source, key="fault.onset_s")
    return out


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario TOML file."""
    return parse_scenario(load_toml(path), source=str(path))


# --------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class ScenarioBatch:
    """B scenarios as arrays with a leading batch axis (what the simulator consumes).

    Attributes
    ----------
    vcas_kt, altitude_ft, mass_kg, xcg_frac_mac : (B,) true flight point.
    err_vcas_kt, err_altitude_ft, err_mass_kg, err_xcg_frac_mac : (B,) scheduling errors.
    maneuver : ManeuverBatch; fault : FaultBatch.
    wind_intensity : (B,) int, 0 none, 1 light, 2 moderate, 3 severe.
    wind_seed, noise_seed : (B,) int64 seeds of the turbulence and the sensor noise.
    duration_s : (B,) run length.
    gust : GustBatch, the discrete gusts (``GustBatch.none(B)`` when not given).
    stop_at_identification : (B,) bool, the run ends at the step its OFC is identified (the
        ``[run] stop_at_identification`` key; all False when not given).  Nothing a ϑ_det or
        frequency-error value reads (eq. 21: t_id, the bin, t_det <= t_id) changes after that
        step, so the criteria of those kinds stop there; the outputs that would (max θ, a
        divergence later in the run) then cover the run up to it, and ``duration_s`` of the
        result is the simulated length.
    """

    vcas_kt: np.ndarray
    altitude_ft: np.ndarray
    mass_kg: np.ndarray
    xcg_frac_mac: np.ndarray
    err_vcas_kt: np.ndarray
    err_altitude_ft: np.ndarray
    err_mass_kg: np.ndarray
    err_xcg_frac_mac: np.ndarray
    maneuver: ManeuverBatch
    fault: FaultBatch
    wind_intensity: np.ndarray
    wind_seed: np.ndarray
    noise_seed: np.ndarray
    duration_s: np.ndarray
    gust: GustBatch | None = None
    stop_at_identification: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.gust is None:
            object.__setattr__(self, "gust", GustBatch.none(int(self.vcas_kt.shape[0])))
        if self.stop_at_identification is None:
            object.__setattr__(self, "stop_at_identification",
                               np.zeros(int(self.vcas_kt.shape[0]), bool))

    @property
    def size(self) -> int:
        return int(self.vcas_kt.shape[0])

    def __len__(self) -> int:
        return self.size

    def whole_runs(self) -> ScenarioBatch:
        """The same scenarios, each run to its ``duration_s`` (no stop at the identification:
        what the residual recordings of the tuning library and the baseline monitor need)."""
        return dataclasses.replace(self, stop_at_identification=np.zeros(self.size, bool))

    def take(self, idx: Sequence[int] | np.ndarray) -> ScenarioBatch:
        """Sub-batch of the given indices (any order, repeats allowed)."""
        idx = np.asarray(idx, dtype=np.int64)
        fields = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, tuple):
                fields[f.name] = type(v)(*(a[idx] for a in v))
            else:
                fields[f.name] = v[idx]
        return ScenarioBatch(**fields)

    @staticmethod
    def concatenate(batches: Sequence[ScenarioBatch]) -> ScenarioBatch:
        """Join batches along the batch axis."""
        fields = {}
        for f in dataclasses.fields(ScenarioBatch):
            vals = [getattr(b, f.name) for b in batches]
            if isinstance(vals[0], ManeuverBatch):
                width = max(v.bp_t_s.shape[1] for v in vals)
                vals = [v._replace(bp_t_s=pad_breakpoints(v.bp_t_s, width),
                                   bp_v=pad_breakpoints(v.bp_v, width)) for v in vals]
            if isinstance(vals[0], tuple):
                fields[f.name] = type(vals[0])(
                    *(np.concatenate(parts) for parts in zip(*vals))
                )
            else:
                fields[f.name] = np.concatenate(vals)
        return ScenarioBatch(**fields)

    @staticmethod
    def from_scenarios(scenarios: Sequence[Scenario]) -> ScenarioBatch:
        """Stack parsed scenarios into a batch."""
        if not scenarios:
            raise ConfigError("a batch needs at least one scenario")
        B = len(scenarios)
        col = {k: np.array([s.flight[k] for s in scenarios], float) for k in FLIGHT_KEYS}
        err = {k: np.array([s.errors[k] for s in scenarios], float) for k in FLIGHT_KEYS}
        mk = np.zeros(B, np.int64)
        mp = np.zeros((4, B))
        width = max([2] + [len(s.maneuver["t_s"]) for s in scenarios
                           if s.maneuver["kind"] == "profile"])
        bp_t = np.zeros((B, width))
        bp_v = np.zeros((B, width))
        for i, s in enumerate(scenarios):
            kind = s.maneuver["kind"]
            mk[i] = MANEUVER_KINDS.index(kind)
            for key in MANEUVER_KEYS[kind]:
                mp[key.slot, i] = to_internal(kind, key.name, s.maneuver[key.name])
            if mk[i] == PROFILE:
                t = np.asarray(s.maneuver["t_s"], float)
                v = np.asarray(s.maneuver["stick"], float)
                n = len(t)
                bp_t[i, :n], bp_v[i, :n] = t, v
                bp_t[i, n:], bp_v[i, n:] = t[-1], v[-1]
        man = ManeuverBatch(mk, mp[0], mp[1], mp[2], mp[3], bp_t, bp_v)
        fk = np.array([FAULT_KINDS.index(s.fault["kind"]) for s in scenarios], np.int64)

        def fget(key, default=0.0):
            return np.array([float(s.fault.get(key, default)) for s in scenarios])

        fault = FaultBatch(
            kind=fk,
            amplitude_mm=fget("amplitude_mm"),
            frequency_hz=fget("frequency_hz", 1.0),
            phase_rad=np.deg2rad(fget("phase_deg")),
            onset_s=fget("onset_s", 1e9),
            offset_mm=fget("offset_mm"),
            offset_hold=np.array([0.0 if "offset_mm" in s.fault else 1.0 for s in scenarios]),
        )
        inten = np.array(
            [1 + INTENSITIES.index(s.wind["intensity"]) if "intensity" in s.wind else 0
             for s in scenarios], np.int64)

        def gget(key):
            return np.array([float(s.wind.get(key, GUST_KEYS[key][2] or 0.0))
                             if "onset_s" in s.wind else float(GUST_KEYS[key][2] or 0.0)
                             for s in scenarios])

        has_gust = np.array(["onset_s" in s.wind for s in scenarios])
        gust = GustBatch(
            length_m=gget("length_m"),
            onset_s=np.where(has_gust, gget("onset_s"), 1e9),
            vertical=np.where(has_gust, gget("vertical"), 0.0),
            longitudinal=np.where(has_gust, gget("longitudinal"), 0.0),
            alleviation=gget("alleviation"),
        )
        return ScenarioBatch(
            col["vcas_kt"], col["altitude_ft"], col["mass_kg"], col["xcg_frac_mac"],
            err["vcas_kt"], err["altitude_ft"], err["mass_kg"], err["xcg_frac_mac"],
            man, fault, inten,
            np.array([s.wind["seed"] for s in scenarios], np.int64),
            np.array([s.run["seed"] for s in scenarios], np.int64),
            np.array([s.run["duration_s"] for s in scenarios], float),
            gust,
            np.array([bool(s.run.get("stop_at_identification", False)) for s in scenarios]),
        )


def check_in_envelope(scen: Scenario, envelope: Any) -> None:
    """Refuse a scenario whose flight point lies outside the plant's envelope Π.

    Each flight key is checked against its interval of ``envelope``
    (:class:`~clearance.models.aircraft.EnvelopeParams`), then the point against the Mach
    limit, so that the error names the scenario file and the key, e.g.
    ``FILE: [flight.vcas_kt] 400 kt outside the envelope, expected 200 <= vcas_kt <= 340``.

    Raises
    ------
    RangeError
        The first key outside its interval, or ``flight.vcas_kt`` above the Mach limit.
    """
    from clearance.models.aircraft import envelope_margin

    box = {"vcas_kt": (envelope.vcas_min_kt, envelope.vcas_max_kt, "kt"),
           "altitude_ft": (envelope.altitude_min_ft, envelope.altitude_max_ft, "ft"),
           "mass_kg": (envelope.mass_min_kg, envelope.mass_max_kg, "kg"),
           "xcg_frac_mac": (envelope.xcg_min_frac_mac, envelope.xcg_max_frac_mac, "MAC")}
    fl = scen.flight
    for k, (lo, hi, unit) in box.items():
        v = float(fl[k])
        if not lo <= v <= hi:
            raise RangeError(f"{v:g} {unit} outside the envelope Π, expected {lo:g} <= {k} <= "
                             f"{hi:g}", source=scen.source, key=f"flight.{k}")
    m = float(np.max(envelope_margin(envelope, fl["vcas_kt"], fl["altitude_ft"], fl["mass_kg"],
                                     fl["xcg_frac_mac"])))
    if m > 0.0:
        raise RangeError(f"vcas {fl['vcas_kt']:g} kt at {fl['altitude_ft']:g} ft is above the "
                         f"Mach limit M_MO {envelope.mach_max:g} of the envelope Π, expected a "
                         "lower speed or altitude", source=scen.source, key="flight.vcas_kt")
