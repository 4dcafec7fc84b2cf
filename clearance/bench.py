"""``clearance bench``: throughput of the simulator, with its baselines measured in the same run.

Throughput is counted in *scenario-steps per second*: one 10 ms step of one scenario with all
actuator sub-steps, the FDD chain and the DFT bank.  The benchmark batch mixes the manoeuvre
kinds and OFC cases, with sensor noise and moderate Dryden turbulence on.

* full closed loop, compiled kernel (median of ``repeats`` runs after a warm-up);
* open loop (actuator + FDD with a prescribed rod command), compiled kernel;
* the same two modes on the kernel's fast-math build (``fastmath_*``; the strict build is the
  one campaigns use, tests/simulation/test_fastmath.py shows the two take the same
  decisions);
* a DE population: the first :data:`POPULATION` scenarios of the batch alone, on all
  threads and on one (``population_*``; ``population_fraction`` is its throughput over the
  full batch's): a campaign's optimizer simulates batches this small, and the kernel's cost
  per step does not fall with the lanes of a block;
* the faulty runs of the batch whole and ending at their identification
  (``stop_at_identification_*``, the ϑ_det and frequency-error criteria's runs): the
  speed-up and whether the decisions were the same;
* baselines, same scenarios: the numpy-vectorised-over-the-batch loop (same batch, a shorter
  duration: its cost per step does not depend on the duration) and the per-scenario
  ``solve_ivp`` + Python-FDD path (a few scenarios, a few seconds); the speed-ups are the
  ratios of the throughputs.

Options: :func:`run_profile` (``--profile``) times the phases of a step with the kernel's
profiling build; :func:`run_anchor` (``--anchor``) times the plain-C open loop of
:mod:`clearance.bench_anchor` against the kernel on the same packed inputs;
:func:`run_campaign_utilisation` (``--campaign``) runs a campaign and reports its core
utilisation.
"""

from __future__ import annotations

import platform
import resource
import statistics
import sys
import time
from typing import Any

import numpy as np

from clearance.fdd.params import FddParams, load_fdd
from clearance.simulation.engine import simulate
from clearance.simulation.plant import Plant, load_plant
from clearance.simulation.scenario import ScenarioBatch, parse_scenario

_MANEUVERS = [
    {"kind": "level"},
    {"kind": "pitch_doublet", "start_s": 2.0, "amplitude": 0.3, "half_period_s": 1.5},
    {"kind": "pull_up", "start_s": 2.0, "amplitude": 0.4, "duration_s": 3.0},
    {"kind": "push_over", "start_s": 2.0, "amplitude": 0.3, "duration_s": 3.0},
    {"kind": "fpa_capture", "start_s": 2.0, "gamma_deg": 2.0},
    {"kind": "speed_change", "start_s": 2.0, "delta_vcas_kt": 10.0},
    {"kind": "turn", "start_s": 2.0, "bank_deg": 25.0, "duration_s": 5.0},
    {"kind": "profile", "t_s": [0.0, 2.0, 4.0, 6.0], "stick": [0.0, 0.3, -0.2, 0.0]},
]
_FAULTS = [
    {"kind": "none"}, {"kind": "none"},
    {"kind": "liquid", "amplitude_mm": 1.0, "frequency_hz": 1.5, "onset_s": 5.0},
    {"kind": "solid", "amplitude_mm": 2.0, "frequency_hz": 7.0, "onset_s": 5.0},
]


def bench_batch(n: int, duration_s: float, seed: int = 0) -> ScenarioBatch:
    """A mixed batch of ``n`` scenarios of ``duration_s`` (Sobol-free, deterministic)."""
    rng = np.random.default_rng(seed)
    base = []
    for i in range(64):
        v = float(rng.uniform(220.0, 320.0))
        h = float(rng.uniform(10000.0, 28000.0))
        d = {
            "flight": {"vcas_kt": v, "altitude_ft": h, "mass_kg": float(rng.uniform(1e5, 1.5e5)),
                       "xcg_frac_mac": float(rng.uniform(0.16, 0.34))},
            "maneuver": dict(_MANEUVERS[i % len(_MANEUVERS)]),
            "fault": dict(_FAULTS[i % len(_FAULTS)]),
            "wind": {"kind": "dryden", "intensity": "moderate", "seed": i},
            "run": {"duration_s": float(duration_s), "seed": i},
        }
        if d["fault"]["kind"] != "none":
            d["fault"]["onset_s"] = min(d["fault"]["onset_s"], 0.5 * duration_s)
        if "start_s" in d["maneuver"]:  # a manoeuvre must begin before the run ends
            d["maneuver"]["start_s"] = min(d["maneuver"]["start_s"], 0.5 * duration_s)
        base.append(parse_scenario(d, source="bench"))
    b = ScenarioBatch.from_scenarios(base)
    idx = np.arange(n) % len(base)
    out = b.take(idx)
    # distinct noise per copy
    return out.__class__(**{**out.__dict__, "noise_seed": np.arange(n, dtype=np.int64),
                            "wind_seed": np.arange(n, dtype=np.int64)})


def _time(fn) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


#: Scenarios of the population measurement (the cruise campaign's DE populations: 96).
POPULATION = 96


def run_bench(batch: int = 4096, duration_s: float = 30.0, repeats: int = 5,
              plant: Plant | None = None, fdd: FddParams | None = None,
              baseline_numpy_s: float = 2.0, baseline_ivp_scenarios: int = 2,
              baseline_ivp_s: float = 2.0, progress=None) -> dict[str, Any]:
    """Measure the throughputs and ratios; returns a JSON-ready dict (see module docstring)."""
    import numba

    plant = plant or load_plant()
    fdd = fdd or load_fdd()
    say = progress or (lambda msg: None)
    steps = int(round(duration_s / fdd.ts_s))
    b = bench_batch(batch, duration_s)

    say("compiling (warm-up)")
    tiny = b.take([0, 1])
    compile_s = _time(lambda: simulate(tiny, plant, fdd))
    simulate(tiny, plant, fdd, mode="open_loop")

    def med(mode):
        ts = []
        for k in range(repeats):
            say(f"{mode}: run {k + 1}/{repeats}")
            ts.append(_time(lambda: simulate(b, plant, fdd, mode=mode)))
        return statistics.median(ts), ts

    full_t, full_all = med("closed_loop")
    ol_t, ol_all = med("open_loop")
    full_sps = batch * steps / full_t
    ol_sps = batch * steps / ol_t

    say("fast-math build")
    simulate(tiny, plant, fdd, fastmath=True)
    fm_full = statistics.median(_time(lambda: simulate(b, plant, fdd, fastmath=True))
                                for _ in range(repeats))
    fm_ol = statistics.median(_time(lambda: simulate(b, plant, fdd, mode="open_loop",
                                                     fastmath=True)) for _ in range(repeats))

    say("a DE population")
    pop = b.take(np.arange(min(POPULATION, batch)))
    pop_t = statistics.median(_time(lambda: simulate(pop, plant, fdd)) for _ in range(repeats))
    pop1_t = statistics.median(_time(lambda: simulate(pop, plant, fdd, threads=1))
                               for _ in range(repeats))
    pop_sps = pop.size * steps / pop_t

    say("runs that end at their identification")
    stop = _stop_at_identification(b, plant, fdd, repeats)

    say("baseline: numpy over the batch")
    bn = bench_batch(batch, baseline_numpy_s)
    n_steps_np = int(round(baseline_numpy_s / fdd.ts_s))
    np_t = _time(lambda: simulate(bn, plant, fdd, backend="numpy"))
    np_sps = batch * n_steps_np / np_t

    say("baseline: per-scenario solve_ivp + Python FDD")
    from clearance.simulation.reference import simulate_reference

    bi = bench_batch(baseline_ivp_scenarios, baseline_ivp_s)
    ivp_t = _time(lambda: simulate_reference(bi, plant, fdd))
    ivp_sps = baseline_ivp_scenarios * int(round(baseline_ivp_s / fdd.ts_s)) / ivp_t

    rss_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return {
        "batch": batch,
        "duration_s": duration_s,
        "repeats": repeats,
        "full_steps_per_s": full_sps,
        "open_loop_steps_per_s": ol_sps,
        "full_run_s": full_all,
        "open_loop_run_s": ol_all,
        "fastmath_full_steps_per_s": batch * steps / fm_full,
        "fastmath_open_loop_steps_per_s": batch * steps / fm_ol,
        "population": int(pop.size),
        "population_steps_per_s": pop_sps,
        "population_single_thread_steps_per_s": pop.size * steps / pop1_t,
        "population_fraction": pop_sps / full_sps,
        "numpy_steps_per_s": np_sps,
        "solve_ivp_steps_per_s": ivp_sps,
        "speedup_vs_numpy": full_sps / np_sps,
        "speedup_vs_solve_ivp": full_sps / ivp_sps,
        **stop,
        "compile_s": compile_s,
        "peak_rss_mb": rss_kb / 1024.0,
        "threads": numba.get_num_threads(),
        "numba_version": numba.__version__,
        "numpy_version": np.__version__,
        "python_version": sys.version.split()[0],
        "machine": platform.machine(),
    }


def _stop_at_identification(b: ScenarioBatch, plant: Plant, fdd: FddParams,
                            repeats: int) -> dict[str, Any]:
    """The faulty runs of the bench batch as whole runs and ending at their identification
    (what the ϑ_det and frequency-error criteria run): medians of ``repeats``, the speed-up
    (whole / stopping) and whether every decision of eq. (21) was the same."""
    import dataclasses

    idx = np.flatnonzero(b.fault.kind != 0)
    fb = b.take(idx)
    sb = dataclasses.replace(fb, stop_at_identification=np.ones(fb.size, bool))
    whole = statistics.median(_time(lambda: simulate(fb, plant, fdd)) for _ in range(repeats))
    stopping = statistics.median(_time(lambda: simulate(sb, plant, fdd))
                                 for _ in range(repeats))
    rw, rs = simulate(fb, plant, fdd), simulate(sb, plant, fdd)
    same = all(np.array_equal(np.asarray(getattr(rw, k)), np.asarray(getattr(rs, k)),
                              equal_nan=True)
               for k in ("alarm", "t_detect_s", "identified", "t_identify_s", "id_bin",
                         "theta_det", "frequency_correct"))
    return {"stop_at_identification_runs": int(fb.size),
            "stop_at_identification_whole_s": whole,
            "stop_at_identification_s": stopping,
            "stop_at_identification_speedup": whole / stopping,
            "stop_at_identification_identified": float(np.mean(rs.identified)),
            "stop_at_identification_decisions_equal": bool(same)}


def run_scaling(plant: Plant | None = None, fdd: FddParams | None = None,
                batches=(1024, 65536), durations=(10.0, 120.0), progress=None
                ) -> dict[str, Any]:
    """Throughput (closed loop, median of 3 runs, the per-call preparation included) across
    batch sizes at 10 s and across durations at batch 4096 (no histories)."""
    plant = plant or load_plant()
    fdd = fdd or load_fdd()
    say = progress or (lambda msg: None)
    simulate(bench_batch(2, 1.0), plant, fdd)
    out: dict[str, Any] = {"by_batch": {}, "by_duration": {}}
    for n in batches:
        say(f"scaling: batch {n}")
        b = bench_batch(n, 10.0)
        t = statistics.median(_time(lambda b=b: simulate(b, plant, fdd)) for _ in range(3))
        out["by_batch"][str(n)] = n * 1000 / t
    for d in durations:
        say(f"scaling: duration {d:g} s")
        b = bench_batch(4096, d)
        t = statistics.median(_time(lambda b=b: simulate(b, plant, fdd)) for _ in range(3))
        out["by_duration"][f"{d:g}"] = 4096 * int(round(d / fdd.ts_s)) / t
    return out


def run_profile(batch: int = 4096, duration_s: float = 20.0, plant: Plant | None = None,
                fdd: FddParams | None = None, progress=None) -> dict[str, Any]:
    """Where the time of a step goes: the kernel's profiling build (cycle counters around
    each phase of :data:`clearance.simulation.kernel.PHASES`) on one thread, both modes.

    Returns, per mode, the CPU cycles per scenario-step of each phase and their share; the
    counters cost a few cycles per phase and block (a few per cent of the total)."""
    plant = plant or load_plant()
    fdd = fdd or load_fdd()
    say = progress or (lambda msg: None)
    b = bench_batch(batch, duration_s)
    steps = batch * int(round(duration_s / fdd.ts_s))
    say("profiling build")
    simulate(b.take([0, 1]), plant, fdd, profile={})
    out: dict[str, Any] = {}
    for mode in ("closed_loop", "open_loop"):
        say(f"profile: {mode}")
        p: dict[str, int] = {}
        simulate(b, plant, fdd, mode=mode, profile=p, threads=1)
        tot = float(sum(p.values()))
        out[mode] = {"cycles_per_step": tot / steps,
                     "phases": {k: {"cycles_per_step": v / steps, "share": v / tot}
                                for k, v in p.items()}}
    return out


def run_anchor(batch: int = 4096, duration_s: float = 20.0, repeats: int = 3,
               plant: Plant | None = None, fdd: FddParams | None = None,
               progress=None) -> dict[str, Any]:
    """The open loop on the plain-C anchor and on the kernel (strict and fast-math builds),
    on the same packed inputs, the kernel call alone timed (no preparation): medians of
    ``repeats``; ``anchor_fraction`` = kernel / anchor throughput.  The anchor's decisions
    and event steps are compared with the kernel's (``anchor_decisions_equal``)."""
    from clearance.bench_anchor import build, run_open_loop
    from clearance.simulation import kernel as K
    from clearance.simulation.engine import OPEN_LOOP_GAIN_MM, prepare
    from clearance.simulation.kernel_driver import (
        block_runner,
        compiled_kernel,
        kernel_args,
        run_threads,
    )

    plant = plant or load_plant()
    fdd = fdd or load_fdd()
    say = progress or (lambda msg: None)
    say("anchor: compiling the C reference")
    lib, note = build()
    if lib is None:
        return {"anchor_note": note}
    b = bench_batch(batch, duration_s)
    steps = batch * int(round(duration_s / fdd.ts_s))
    S = prepare(b, plant, fdd)
    hist = np.zeros(0, np.int64)
    nblk = (batch + 63) // 64

    def kernel_once(fast: bool):
        args = kernel_args(b, plant, fdd, S, hist, True, OPEN_LOOP_GAIN_MM, block=64)
        fn = block_runner(compiled_kernel(fast), batch, 64)
        t = time.perf_counter()
        run_threads(fn, args, nblk)
        return time.perf_counter() - t, args[-1]

    kernel_once(False)
    kernel_once(True)
    out: dict[str, Any] = {"anchor_note": note}
    times: dict[str, list[float]] = {"anchor": [], "strict": [], "fast": []}
    for k in range(repeats):
        say(f"anchor: run {k + 1}/{repeats}")
        times["anchor"].append(run_open_loop(lib, b, plant, fdd, S=S)["call_s"])
        t, kout = kernel_once(False)
        times["strict"].append(t)
        times["fast"].append(kernel_once(True)[0])
    a = run_open_loop(lib, b, plant, fdd, S=S)
    med = {k: statistics.median(v) for k, v in times.items()}
    out.update({
        "anchor_open_loop_steps_per_s": steps / med["anchor"],
        "kernel_open_loop_call_steps_per_s": steps / med["strict"],
        "fastmath_kernel_open_loop_call_steps_per_s": steps / med["fast"],
        "anchor_fraction": med["anchor"] / med["strict"],
        "anchor_fraction_fastmath": med["anchor"] / med["fast"],
        "anchor_decisions_equal": bool(np.array_equal(a["iout"], kout.iout)),
        "anchor_max_theta_rel_diff": float(np.max(
            np.abs(a["fout"][K.FO_MAX_THETA] - kout.fout[K.FO_MAX_THETA])
            / np.maximum(np.abs(kout.fout[K.FO_MAX_THETA]), 1e-300))),
    })
    return out


def run_campaign_utilisation(path, progress=None) -> dict[str, Any]:
    """Run the (clearance) campaign file ``path`` into a temporary results file and report
    its wall time, CPU time and core utilisation (CPU time / (wall x cores), as ``inspect``
    reports it)."""
    import contextlib
    import tempfile
    from pathlib import Path

    from clearance.campaign import load_campaign, run_campaign

    say = progress or (lambda msg: None)
    say(f"campaign {path}")
    # the campaign's own messages go to stderr: stdout is the --json output
    with tempfile.TemporaryDirectory() as d, contextlib.redirect_stdout(sys.stderr):
        info = run_campaign(load_campaign(path), Path(d) / "bench.h5", quiet=True,
                            stream=sys.stderr)
    return {"campaign": str(path), "campaign_elapsed_s": info.get("elapsed_s"),
            "campaign_cpu_s": info.get("cpu_s"), "campaign_cores": info.get("cores"),
            "campaign_core_utilisation": info.get("core_utilisation")}
