"""Command-line interface: a thin shell over library calls.

Every deliberate error (a :class:`~clearance.errors.ClearanceError`) is printed as one line
``clearance: error: ...`` on stderr with exit code 2.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Sequence
from pathlib import Path

from clearance._version import __version__
from clearance.errors import ClearanceError

_PLOT_SUFFIXES = (".png", ".pdf", ".svg")


def _plot_path(arg: str) -> Path:
    """The file ``--plot ARG`` writes (matplotlib adds ``.png`` to a name without a suffix),
    refused with one line when it cannot be a plot file."""
    from clearance.errors import ConfigError

    given = Path(arg)
    if given.is_dir():
        raise ConfigError(f"--plot {arg}: is a directory, expected a file name such as "
                          f"{given / 'plot.png'}")
    p = given.with_name(given.name + ".png") if given.suffix == "" else given
    if p.suffix.lower() not in _PLOT_SUFFIXES:
        raise ConfigError(f"--plot {arg}: expected a file name ending in "
                          f"{', '.join(_PLOT_SUFFIXES)}")
    if p.is_dir():
        raise ConfigError(f"--plot {arg}: {p} is a directory, expected a file name")
    return p


def _scenario_paths(items: Sequence[str]) -> list[Path]:
    """Scenario files from the command line: files as given, directories as their *.toml in
    name order."""
    from clearance.errors import ConfigError

    out: list[Path] = []
    for it in items:
        p = Path(it)
        if p.is_dir():
            found = sorted(q for q in p.glob("*.toml") if q.is_file())
            if not found:
                raise ConfigError(f"{p}: no scenario files (*.toml) in this directory")
            out += found
        else:
            out.append(p)
    return out


def _cmd_simulate(args: argparse.Namespace) -> int:
    from clearance.campaign import in_cleared_domain
    from clearance.errors import ConfigError, FlightPointError
    from clearance.fdd.params import load_cleared, load_fdd
    from clearance.simulation.engine import simulate
    from clearance.simulation.plant import load_plant
    from clearance.simulation.scenario import ScenarioBatch, check_in_envelope, load_scenario

    paths = _scenario_paths(args.scenario)
    if args.plot and len(paths) != 1:
        raise ConfigError("--plot needs exactly one scenario")
    scens = [load_scenario(p) for p in paths]

    def named(key: str, flag: str | None) -> str | None:
        """The plant / FDD file: the flag, else the scenarios' [files] entry (relative to each
        scenario; all scenarios of one batch must name the same file), else the shipped one."""
        if flag:
            return flag
        got = {str(sc.config_path(key)) if sc.config_path(key) else None for sc in scens}
        if len(got) > 1:
            raise ConfigError(f"the scenarios name different {key} files in their [files] "
                              f"({', '.join(sorted(str(g) for g in got))}): simulate them "
                              f"separately or pass --{key}")
        return got.pop()

    plant_path, fdd_path = named("plant", args.plant), named("fdd", args.fdd)
    plant = load_plant(plant_path)
    fdd = load_fdd(fdd_path)
    cleared = load_cleared(fdd_path)
    for sc in scens:
        check_in_envelope(sc, plant.envelope)
    plot = _plot_path(args.plot) if args.plot else None
    batch = ScenarioBatch.from_scenarios(scens)
    want_hist = [0] if plot else []
    try:
        res = simulate(batch, plant, fdd, history=want_hist, backend=args.backend)
    except FlightPointError as exc:  # e.g. a point inside the box that cannot be trimmed
        where = str(paths[0]) if len(paths) == 1 else "a scenario"
        raise FlightPointError(f"{where}: [flight] {exc}") from None
    if plot:
        from clearance.plot import plot_history

        try:
            plot.parent.mkdir(parents=True, exist_ok=True)
            plot_history(res, 0, path=str(plot))
        except OSError as exc:
            raise ConfigError(f"--plot {args.plot}: cannot write {plot}: "
                              f"{exc.strerror or exc}") from None
    for i, (p, sc) in enumerate(zip(paths, scens)):
        summ = res.summary(i)
        inside, why = in_cleared_domain(cleared, sc, plant.envelope)
        summ["in_cleared_domain"] = inside
        if inside is False:
            print(f"clearance: warning: {p}: outside the domain the FDD design was cleared for "
                  f"(campaign {cleared.get('campaign')}): {why[0]}"
                  + (f" (+{len(why) - 1} more)" if len(why) > 1 else ""), file=sys.stderr)
        if args.json:
            print(json.dumps(summ, indent=2) if len(paths) == 1 else json.dumps(summ))
        else:
            if i:
                print()
            _print_summary(str(p), summ, str(plot) if plot else None)
    return 0


def _fmt(v: float | None, unit: str = "s") -> str:
    return "—" if v is None else f"{v:.2f} {unit}".strip()


def _print_summary(name: str, s: dict, plot: str | None) -> None:
    max_theta = "—" if s["max_theta"] is None else f"{s['max_theta']:.4g}"
    print(f"scenario          {name}")
    print(f"alarm             {'yes' if s['alarm'] else 'no'}"
          f"   (max θ = {max_theta}, J_th = {s['threshold']:g})")
    if s["t_fault_s"] is not None:
        print(f"fault onset t_f   {_fmt(s['t_fault_s'])}   (t_detec = {_fmt(s['t_detec_s'])})")
    print(f"detection t_d     {_fmt(s['t_detect_s'])}")
    ident = "yes" if s["identified"] else "no"
    freq = f" at {s['frequency_hz']:g} Hz" if s["frequency_hz"] is not None else ""
    print(f"identified        {ident}{freq}   t_id = {_fmt(s['t_identify_s'])}")
    if s.get("false_identification"):
        print("FALSE IDENTIFICATION (before the fault onset or without a fault)")
    if s.get("frequency_correct") is not None:
        print(f"frequency right   {'yes' if s['frequency_correct'] else 'NO'}"
              "   (bin containing the OFC frequency)")
    if s["normalized_detection_time"] is not None:
        tag = " (MISSED: lower bound)" if s["identification_missed"] else ""
        print(f"ϑ (eq. 21)        {s['normalized_detection_time']:.3f}{tag}")
    if s["diverged"]:
        print(f"DIVERGED at       {_fmt(s['diverged_at_s'])}   (the outputs above are void)")
    if plot:
        print(f"plot              {plot}")


def _cmd_winds(args: argparse.Namespace) -> int:
    from clearance.simulation.scenario import GUST_KEYS, INTENSITIES, WIND_KINDS

    seed = {"key": "seed", "unit": "", "min": 0, "max": 2**63 - 1, "default": 0,
            "help": "turbulence realisation (seed of its counter-based stream)"}
    inten = {"key": "intensity", "unit": "", "choices": list(INTENSITIES), "default": None,
             "help": "Dryden (MIL-F-8785C) intensity: probability of exceedance 1e-2/1e-3/1e-5"}
    gust = [{"key": k, "unit": k.rsplit("_", 1)[-1] if "_" in k else "", "min": lo, "max": hi,
             "default": d, "help": h} for k, (lo, hi, d, h) in GUST_KEYS.items()]
    out = {"none": [seed], "dryden": [inten, seed], "gust": [seed] + gust,
           "dryden+gust": [inten, seed] + gust}
    assert set(out) == set(WIND_KINDS)
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    for kind, keys in out.items():
        print(kind)
        for k in keys:
            rng = (" | ".join(k["choices"]) if "choices" in k
                   else f"{k['min']:g} .. {k['max']:g}")
            dflt = "required" if k["default"] is None else f"default {k['default']:g}"
            print(f"    {k['key']:<14} [{k['unit']}]  {rng}  ({dflt})  {k['help']}")
    return 0


def _cmd_maneuvers(args: argparse.Namespace) -> int:
    from clearance.simulation.maneuvers import MANEUVER_KEYS

    if args.json:
        out = {
            kind: [
                {"key": k.name, "unit": k.unit, "min": k.lo, "max": k.hi, "default": k.default,
                 "help": k.help}
                for k in keys
            ]
            for kind, keys in MANEUVER_KEYS.items()
        }
        out["profile"] += [
            {"key": "t_s", "unit": "s", "min": 0.0, "max": 3600.0, "default": None,
             "help": "breakpoint times, strictly increasing (2..10^6 values)"},
            {"key": "stick", "unit": "stick", "min": -1.0, "max": 1.0, "default": None,
             "help": "stick value at each breakpoint (piecewise linear)"},
            {"key": "file", "unit": "path", "min": None, "max": None, "default": None,
             "help": "instead of t_s and stick: a CSV trace with columns t_s, stick "
                     "(relative to the scenario file)"},
        ]
        print(json.dumps(out, indent=2))
        return 0
    for kind, keys in MANEUVER_KEYS.items():
        print(f"{kind}")
        for k in keys:
            dflt = "required" if k.default is None else f"default {k.default:g}"
            print(f"    {k.name:<16} [{k.unit}]  {k.lo:g} .. {k.hi:g}  ({dflt})  {k.help}")
        if kind == "profile":
            print("    t_s              [s]  list, strictly increasing, 2..10^6 breakpoints")
            print("    stick            [-]  list, each in -1 .. 1 (piecewise linear)")
            print("    file             [path]  or a CSV trace with columns t_s, stick "
                  "(relative to the scenario file)")
    return 0


def _cmd_fit_lpv(args: argparse.Namespace) -> int:
    from clearance.errors import ConfigError
    from clearance.simulation.plant import load_plant

    if args.samples is not None and args.samples < 1:
        raise ConfigError(f"--samples must be a positive integer, got {args.samples}")
    if not args.duration > 0.0:
        raise ConfigError(f"--duration must be > 0, got {args.duration:g}")
    if args.max_iter < 1:
        raise ConfigError(f"--max-iter must be >= 1, got {args.max_iter}")
    if args.method == "regression":
        return _fit_lpv_regression(args, load_plant(args.plant))
    if not args.output:
        raise ConfigError("fit-lpv --method output-error needs -o RESULTS.h5 (the fit data and "
                          "coefficients are stored there)")
    from clearance.fdd.params import load_fdd
    from clearance.io.storage import create_results
    from clearance.lpv.fit import output_error_fit, write_fit_results, write_lpv_config

    plant = load_plant(args.plant)
    fdd = load_fdd(args.fdd)
    n = args.samples if args.samples is not None else 64
    command = (f"clearance fit-lpv --method output-error --samples {n} --seed {args.seed} "
               f"--duration {args.duration:g} --max-iter {args.max_iter}"
               + (f" --heldout-samples {args.heldout_samples}" if args.heldout_samples else "")
               + (f" --plant {args.plant}" if args.plant else "")
               + (f" --fdd {args.fdd}" if args.fdd else ""))

    def progress(msg: str) -> None:
        if not args.quiet:
            print(msg, file=sys.stderr, flush=True)

    # the results file is created first (refuses an existing file before any work) under a
    # temporary name; it is moved into place only once everything is written
    with create_results(args.output, "lpv-fit", overwrite=args.overwrite) as rf:
        result = output_error_fit(plant, n, args.seed, n_heldout=args.heldout_samples,
                                  duration_s=args.duration, max_iter=args.max_iter,
                                  a_per_s=fdd.a_per_s, k0_per_s=fdd.k0_per_s, ts_s=fdd.ts_s,
                                  progress=progress)
        write_fit_results(rf, result, plant, command=command)
        rf.mark_complete()
    out = result.summary()
    out["output"] = str(args.output)
    if args.write_config:
        header = (
            "LPV gain coefficients of eq. (3), k = C0(p) + C1(p) sign(xdot) (x + C2(p)), each C_i\n"
            "affine in the normalised p = ((V_cas - ref)/scale, (h - ref)/scale, (m - ref)/scale,\n"
            f"(X_cg - ref)/scale).  Written by: {command}\n"
            "(output-error fit with CasADi/IPOPT: the LPV model of eq. (1) simulated against the\n"
            "nonlinear actuator of eq. (2) over a Sobol design of the envelope; fit data in\n"
            f"{args.output}).  Held-out: RMS of y_nl - y_lpv {out['rms_fit_mm']:.3e} mm\n"
            f"(regression start {out['rms_regression_mm']:.3e}, constant k0 "
            f"{out['rms_constant_gain_mm']:.3e}); fault-free residual RMS (noise-free)\n"
            f"{out['residual_rms_fit_mm']:.3e} mm (regression "
            f"{out['residual_rms_regression_mm']:.3e}, constant k0 "
            f"{out['residual_rms_constant_gain_mm']:.3e})."
        )
        write_lpv_config(args.write_config, result.coef, header=header)
        out["written"] = str(args.write_config)
    if not (out["beats_regression"] and out["beats_constant_gain"]):
        print("clearance: warning: the fitted model does not beat "
              + ("the regression start" if not out["beats_regression"] else "the constant gain")
              + " on the held-out data", file=sys.stderr)
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        _print_fit(out)
    return 0


def _print_fit(o: dict) -> None:
    print(f"LPV output-error fit: {o['n_points']} flight points, {o['n_trajectories']} "
          f"trajectories of {o['duration_s']:g} s; IPOPT {o['ipopt_status']} after "
          f"{o['iterations']} iterations ({o['seconds']:.1f} s)")
    print(f"held-out: {o['n_heldout_points']} flight points, {o['n_heldout_trajectories']} "
          f"trajectories (held-out inputs); excluded (saturation/stop): "
          f"{o['n_excluded_saturation']}/{o['n_excluded_stop']}")
    rows = [
        ("RMS  y_nl - y_model [mm]", "rms_fit_mm", "rms_regression_mm", "rms_constant_gain_mm"),
        ("max |y_nl - y_model| [mm]", "max_fit_mm", "max_regression_mm", "max_constant_gain_mm"),
        ("RMS  k - K [1/s]", "gain_rms_fit_per_s", "gain_rms_regression_per_s",
         "gain_rms_constant_gain_per_s"),
        ("residual RMS, noise-free [mm]", "residual_rms_fit_mm", "residual_rms_regression_mm",
         "residual_rms_constant_gain_mm"),
        (f"residual RMS, noise {o['noise_std_mm']:g} mm", "residual_rms_fit_noisy_mm",
         "residual_rms_regression_noisy_mm", "residual_rms_constant_gain_noisy_mm"),
    ]
    print(f"{'':34} {'fit':>11} {'regression':>11} {'constant k0':>11}")
    for label, a, b, c in rows:
        print(f"  {label:<32} {o[a]:11.4e} {o[b]:11.4e} {o[c]:11.4e}")
    print(f"fit vs regression: output RMS {o['improvement_rms_vs_regression_pct']:+.1f} %, "
          f"residual RMS {o['improvement_residual_vs_regression_pct']:+.1f} %;  vs constant k0: "
          f"{o['improvement_rms_vs_constant_gain_pct']:+.1f} %, "
          f"{o['improvement_residual_vs_constant_gain_pct']:+.1f} %  (reductions)")
    print(f"results            {o['output']}")
    if "written" in o:
        print(f"config             {o['written']}")


def _fit_lpv_regression(args: argparse.Namespace, plant) -> int:
    from clearance.lpv.fit import regression_fit, write_lpv_config

    n = args.samples if args.samples is not None else 256
    if n < 15:
        from clearance.errors import ConfigError

        raise ConfigError(f"--samples must be at least 15 for the regression, got {n}")
    rf = None
    if args.output:
        from clearance.io.storage import create_results

        rf = create_results(args.output, "lpv-fit", overwrite=args.overwrite)
    try:
        coef, rep, held = regression_fit(plant, n_points=n, seed=args.seed)
        out = {
            "method": "regression",
            "n_points": n,
            "seed": args.seed,
            "fit_rms_per_s": rep.rms_per_s,
            "fit_max_per_s": rep.max_per_s,
            "heldout_rms_per_s": held["rms_per_s"],
            "heldout_max_per_s": held["max_per_s"],
            "heldout_rms_constant_gain_per_s": held["rms_constant_per_s"],
            "heldout_max_constant_gain_per_s": held["max_constant_per_s"],
            "heldout_samples": held["n_samples"],
        }
        if rf is not None:
            rf.write_attrs("/", {"method": "regression", "n_points": n, "seed": args.seed})
            rf.write_attrs("coefficients/regression", {k: float(v) for k, v in
                                                       coef._asdict().items()})
            rf.write_attrs("validation", {k: v for k, v in out.items() if k != "method"})
            rf.mark_complete()
            out["output"] = str(args.output)
    finally:
        if rf is not None:
            rf.close()
    if args.write_config:
        header = (
            "LPV gain coefficients of eq. (3), k = C0(p) + C1(p) sign(xdot) (x + C2(p)), each C_i\n"
            "affine in the normalised p = ((V_cas - ref)/scale, (h - ref)/scale, (m - ref)/scale,\n"
            "(X_cg - ref)/scale).  Written by: clearance fit-lpv --method regression "
            f"--samples {n} --seed {args.seed}\n"
            "(direct least-squares regression on the nonlinear gain K of eq. (2) at Sobol points\n"
            "of the envelope; held-out RMS of k - K: "
            f"{held['rms_per_s']:.4f} 1/s, constant k0: {held['rms_constant_per_s']:.4f} 1/s)."
        )
        write_lpv_config(args.write_config, coef, header=header)
        out["written"] = str(args.write_config)
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        for k, v in out.items():
            print(f"{k:<34} {v:.5g}" if isinstance(v, float) else f"{k:<34} {v}")
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    from clearance.bench import (
        run_anchor,
        run_bench,
        run_campaign_utilisation,
        run_profile,
        run_scaling,
    )
    from clearance.errors import ConfigError

    if args.batch < 1 or not args.duration > 0.0 or args.repeats < 1:
        raise ConfigError("--batch and --repeats must be >= 1 and --duration > 0")

    def say(msg: str) -> None:
        if not args.json:
            print(f"  ... {msg}", file=sys.stderr, flush=True)

    out = run_bench(batch=args.batch, duration_s=args.duration, repeats=args.repeats,
                    progress=say)
    if args.scaling:
        out["scaling"] = run_scaling(progress=say)
    if args.anchor:
        out.update(run_anchor(batch=args.batch, duration_s=args.duration,
                              repeats=args.repeats, progress=say))
    if args.profile:
        out["profile"] = run_profile(batch=args.batch, duration_s=args.duration, progress=say)
    if args.campaign is not None:
        out.update(run_campaign_utilisation(args.campaign, progress=say))
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    m = 1e6
    print(f"batch {out['batch']} x {out['duration_s']:g} s, noise + moderate turbulence, "
          f"{out['threads']} threads (numba {out['numba_version']}, "
          f"numpy {out['numpy_version']})")
    print(f"  JIT compile (or cache load)   {out['compile_s']:8.2f} s")
    print(f"  full closed loop              {out['full_steps_per_s'] / m:8.2f} M steps/s")
    print(f"  open loop (actuator + FDD)    {out['open_loop_steps_per_s'] / m:8.2f} M steps/s")
    print(f"  numpy over the batch          {out['numpy_steps_per_s'] / m:8.3f} M steps/s"
          f"   -> kernel is {out['speedup_vs_numpy']:.1f}x")
    print(f"  per-scenario solve_ivp        {out['solve_ivp_steps_per_s'] / m:8.5f} M steps/s"
          f"   -> kernel is {out['speedup_vs_solve_ivp']:.0f}x")
    print(f"  fast-math build: closed loop  {out['fastmath_full_steps_per_s'] / m:8.2f} M steps/s")
    print(f"  fast-math build: open loop    {out['fastmath_open_loop_steps_per_s'] / m:8.2f}"
          f" M steps/s")
    print(f"  a population of {out['population']:<4d}         "
          f"{out['population_steps_per_s'] / m:8.2f} M steps/s (1 thread "
          f"{out['population_single_thread_steps_per_s'] / m:.2f}; "
          f"{out['population_fraction']:.2f} of the full batch's)")
    print(f"  runs ending at identification {out['stop_at_identification_speedup']:8.2f}x"
          f" faster ({out['stop_at_identification_runs']} faulty runs, "
          f"{100 * out['stop_at_identification_identified']:.0f} % identified; same "
          f"decisions: {out['stop_at_identification_decisions_equal']})")
    print(f"  peak RSS                      {out['peak_rss_mb']:8.0f} MB")
    if "anchor_fraction" in out:
        print(f"  anchor ({out['anchor_note']}): open loop "
              f"{out['anchor_open_loop_steps_per_s'] / m:.2f} M steps/s; kernel call "
              f"{out['kernel_open_loop_call_steps_per_s'] / m:.2f} (fraction "
              f"{out['anchor_fraction']:.2f}), fast-math "
              f"{out['fastmath_kernel_open_loop_call_steps_per_s'] / m:.2f} (fraction "
              f"{out['anchor_fraction_fastmath']:.2f}); same decisions: "
              f"{out['anchor_decisions_equal']}")
    elif "anchor_note" in out:
        print(f"  anchor: {out['anchor_note']}")
    if "profile" in out:
        for mode, pr in out["profile"].items():
            print(f"  profile {mode}: {pr['cycles_per_step']:.0f} cycles per scenario-step")
            for k, v in pr["phases"].items():
                print(f"    {k:12s} {v['cycles_per_step']:8.1f} cycles  {100 * v['share']:5.1f} %")
    if out.get("campaign_core_utilisation") is not None:
        print(f"  campaign {out['campaign']}: {out['campaign_elapsed_s']:.1f} s wall, core "
              f"utilisation {100 * out['campaign_core_utilisation']:.0f} %")
    if "scaling" in out:
        for k, v in out["scaling"]["by_batch"].items():
            print(f"  scaling: batch {k:>6} (10 s)     {v / m:8.2f} M steps/s")
        for k, v in out["scaling"]["by_duration"].items():
            print(f"  scaling: {k:>5} s (batch 4096)  {v / m:8.2f} M steps/s")
    return 0

# --------------------------------------------------------------------------- campaigns


def _gated(path, info: dict | None = None) -> dict:
    """:func:`clearance.report.gating.gate` of a results file; its verdicts and strict-mode
    problems are added to ``info`` (the ``--json`` outputs)."""
    from clearance.report.gating import gate

    g = gate(path)
    if info is not None:
        info["verdicts"] = g["verdicts"]
        info["smoke_test"] = g["smoke_test"]
        info["strict"] = {"ok": g["ok"], "problems": g["problems"]}
    return g


def _strict_exit(g: dict, strict: bool) -> int:
    """0, or 1 with the problems on stderr when ``--strict`` and the gate has problems."""
    if not strict or g["ok"]:
        return 0
    for p in g["problems"]:
        print(f"clearance: strict: {p}", file=sys.stderr)
    return 1


def _cmd_run(args: argparse.Namespace) -> int:
    import signal

    from clearance.results import (
        format_results,
        is_tuning_info,
        load_campaign_file,
        run_campaign_file,
    )

    campaign = load_campaign_file(args.campaign)  # a [tuning] table: a tuning campaign
    out = args.output or f"results/{campaign.name}.h5"

    def _terminate(signum, frame):  # kill (SIGTERM): stop like Ctrl-C, the file stays resumable
        raise KeyboardInterrupt

    # the handler stays until the command ends: a SIGTERM while the summary is printed stops
    # like Ctrl-C too (exit 130), never by the default action
    old = signal.signal(signal.SIGTERM, _terminate)
    try:
        try:
            info = run_campaign_file(campaign, out, resume=args.resume, overwrite=args.overwrite,
                       scheduler=args.scheduler, quiet=args.quiet,
                       allow_scheduler_from_file=args.allow_scheduler_from_file)
        except KeyboardInterrupt:
            print(f"clearance: stopped; continue with: clearance run {args.campaign} -o {out} "
                  "--resume", file=sys.stderr)
            raise
        g = _gated(out, info)
        if args.json:
            print(json.dumps(info, indent=2))
        else:
            print(format_results(info))
            _print_verdicts(g, is_tuning_info(info))
        return _strict_exit(g, args.strict)
    finally:
        signal.signal(signal.SIGTERM, old)


def _print_verdicts(g: dict, tuning: bool = False) -> None:
    if tuning and g.get("smoke_test"):  # (format_summary says it for a clearance)
        from clearance.campaign import SMOKE_NOTE

        print(SMOKE_NOTE)
    for v in g["verdicts"]:
        print(f"{v['status']:<13} {v['requirement']}: {v['text']}")


def _cmd_inspect(args: argparse.Namespace) -> int:
    from clearance.results import format_results, inspect_typed, is_tuning_info

    rec = inspect_typed(args.results)  # the typed record; its to_dict() is the JSON
    info = rec.to_dict()
    g = _gated(args.results, info)
    if args.json:
        print(json.dumps(info, indent=2))
    elif is_tuning_info(rec):
        print(format_results(rec))
        _print_verdicts(g, True)
    else:
        print(format_results(rec))
        partial = [k for k, v in rec.stages.items() if v != "complete"]
        if partial:
            print(f"unfinished stages: {', '.join(partial)}")
        _print_verdicts(g)
    return _strict_exit(g, args.strict)


def _cmd_export_scenario(args: argparse.Namespace) -> int:
    from clearance.export import export_scenario

    out = export_scenario(args.results, args.which, args.output, overwrite=args.overwrite)
    print(f"{out['criterion']}: worst case (value {out['value']!r}, noise seed "
          f"{out['noise_seed']}) written to {out['output']}, with the run's FDD parameters "
          f"(J_th = {out['threshold']!r}) in {out['fdd_output']} and its plant in "
          f"{out['plant_output']}")
    print(f"replay with: clearance simulate {out['output']}")
    for note in out.get("notes", []):
        print(f"note: {note}")
    return 0


def _cmd_export_known(args: argparse.Namespace) -> int:
    from clearance.export import export_known

    out = export_known(args.results, args.output, merge=args.merge, overwrite=args.overwrite,
                       criteria=args.criteria or None)
    print(f"{len(out['criteria'])} worst cases read ({', '.join(out['criteria'])}); "
          f"{out['added']} added to {out['output']} ({out['cases']} cases, {out['kept']} "
          "kept from before)")
    print(f"name it in a campaign's [campaign] table: known_cases = \"{out['output']}\" "
          "(a path relative to the campaign file)")
    return 0


def _cmd_export_fdd(args: argparse.Namespace) -> int:
    from clearance.results import export_fdd

    cmd = f"clearance export-fdd {args.results} -o {args.output}" + (
        " --allow-unverified" if args.allow_unverified else "")
    out = export_fdd(args.results, args.output, allow_unverified=args.allow_unverified,
                     command=cmd, overwrite=args.overwrite)
    tag = "" if out["verified"] else " (NOT VERIFIED)"
    print(f"tuned FDD parameters{tag}: alpha = {out['alpha']:.6g}, beta = {out['beta']:.6g}, "
          f"gamma = {out['gamma_per_s']:.6g} 1/s, J_th = {out['threshold']:.6g} written to "
          f"{out['output']}")
    print(f"use with: clearance simulate SCENARIO.toml --fdd {out['output']}")
    return 0


def _cmd_verify(args: argparse.Namespace) -> int:
    from clearance.errors import ConfigError
    from clearance.verify import format_verify, verify_results

    if args.sample < 0:
        raise ConfigError(f"--sample must be >= 0, got {args.sample}")

    def say(msg: str) -> None:
        if not args.json:
            print(f"  ... {msg}", file=sys.stderr, flush=True)

    out = verify_results(args.results, sample=args.sample, seed=args.seed, say=say)
    print(json.dumps(out, indent=2, ensure_ascii=False) if args.json else format_verify(out))
    if not out["ok"]:
        print(f"clearance: verify: {out['first_mismatch']}", file=sys.stderr)
        return 1
    return 0


def _add_campaign_commands(sub) -> None:
    v = sub.add_parser("verify", help="re-simulate the stored worst cases and a sample of the "
                                      "stored evaluations, re-check stage integrity, bounds "
                                      "and configuration hashes (exit 1 on a mismatch)")
    v.add_argument("results", help="campaign or tuning results file (HDF5)")
    v.add_argument("--sample", type=int, default=32, metavar="N",
                   help="stored evaluations re-simulated per criterion (default 32)")
    v.add_argument("--seed", type=int, default=None,
                   help="seed of the random sample (default: fresh; printed)")
    v.add_argument("--json", action="store_true", help="print one JSON object")
    v.set_defaults(func=_cmd_verify)

    r = sub.add_parser("run", help="run (or resume) a clearance or tuning campaign into an HDF5 "
                                   "file")
    r.add_argument("campaign", help="campaign TOML file (see campaigns/)")
    r.add_argument("-o", "--output", metavar="RESULTS.h5", default=None,
                   help="results file (default results/NAME.h5)")
    r.add_argument("--resume", action="store_true",
                   help="continue an unfinished run of the same campaign in the file")
    r.add_argument("--overwrite", action="store_true", help="replace an existing results file")
    r.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="run on a Dask cluster (e.g. tcp://host:8786) through joblib (default "
                        "$CLEARANCE_SCHEDULER; never taken from the campaign file)")
    r.add_argument("--allow-scheduler-from-file", action="store_true",
                   help="honour [parallel] scheduler of the campaign file (only for a file you "
                        "trust: the client connects there and unpickles the replies)")
    r.add_argument("--quiet", action="store_true", help="no progress bars")
    r.add_argument("--json", action="store_true",
                   help="print the final summary as one JSON object (as inspect --json)")
    r.add_argument("--strict", action="store_true",
                   help="exit 1 on a FAIL or NOT ASSESSED verdict, a beaten optimizer, a "
                        "validation exceedance, an integrity warning or an unfinished stage")
    r.set_defaults(func=_cmd_run)

    i = sub.add_parser("inspect", help="what a campaign results file holds")
    i.add_argument("results", help="results file (HDF5)")
    i.add_argument("--json", action="store_true", help="print one JSON object")
    i.add_argument("--strict", action="store_true",
                   help="exit 1 on a FAIL or NOT ASSESSED verdict, a beaten optimizer, a "
                        "validation exceedance, an integrity warning or an unfinished stage")
    i.set_defaults(func=_cmd_inspect)

    e = sub.add_parser("export-scenario",
                       help="write a stored worst case as a scenario TOML for clearance simulate")
    e.add_argument("results", help="results file (HDF5)")
    e.add_argument("which", help="criterion: J_f, J_d or theta_det/<case> (e.g. "
                                 "theta_det/liquid-0.5); of a tuning campaign: of the final "
                                 "design's verification, or paper/<criterion> for the paper "
                                 "design's")
    e.add_argument("-o", "--output", metavar="SCENARIO.toml", required=True)
    e.add_argument("--overwrite", action="store_true",
                   help="replace existing output files (SCENARIO.toml, SCENARIO.fdd.toml)")
    e.set_defaults(func=_cmd_export_scenario)

    k = sub.add_parser("export-known",
                       help="write the stored worst cases as a known-cases file that a "
                            "campaign re-simulates in every run ([campaign] known_cases)")
    k.add_argument("results", help="results file (HDF5)")
    k.add_argument("-o", "--output", metavar="KNOWN.toml", required=True)
    k.add_argument("--merge", action="store_true",
                   help="keep the cases of an existing KNOWN.toml and append the new ones "
                        "(a case with the same criterion and scenario is not repeated)")
    k.add_argument("--overwrite", action="store_true", help="replace an existing KNOWN.toml")
    k.add_argument("--criteria", nargs="+", metavar="NAME",
                   help="only these criteria (a name or a prefix: J_f, theta_det/solid-7, "
                        "theta_det)")
    k.set_defaults(func=_cmd_export_known)

    x = sub.add_parser("export-fdd",
                       help="write the tuned (and verified) design of a tuning results file as "
                            "an FDD TOML file")
    x.add_argument("results", help="results file of a tuning campaign (HDF5)")
    x.add_argument("-o", "--output", metavar="FDD.toml", required=True)
    x.add_argument("--overwrite", action="store_true", help="replace an existing FDD.toml")
    x.add_argument("--allow-unverified", action="store_true",
                   help="export a design that the fresh clearance did not verify")
    x.set_defaults(func=_cmd_export_fdd)


# --------------------------------------------------------------------------- reports


def _cmd_report(args: argparse.Namespace) -> int:
    from clearance.report import build_report

    def say(msg: str) -> None:
        if not args.quiet:
            print(f"  ... {msg}", file=sys.stderr, flush=True)

    out = build_report(args.results, args.output, lpv=args.lpv, tuning=args.tuning,
                       baseline=not args.no_baseline, say=say)
    g = _gated(args.results, out)
    if args.junit:
        from clearance.report.gating import write_junit

        out["junit"] = str(write_junit(g, args.junit))
    if args.json:
        print(json.dumps(out, indent=2, ensure_ascii=False))
        return _strict_exit(g, args.strict)
    for v in out["verdicts"]:
        print(f"{v['status']:<13} {v['requirement']}: {v['text']}")
    missing = [k for k, v in out["missing"].items() if v != "complete"]
    if missing:
        print(f"unfinished stages: {', '.join(missing)}")
    print(f"report   {out['html']}")
    print(f"summary  {out['markdown']}")
    print(f"figures  {len(out['figures'])} PNG files next to it")
    if args.junit:
        print(f"junit    {out['junit']}")
    return _strict_exit(g, args.strict)


def _cmd_table(args: argparse.Namespace) -> int:
    from pathlib import Path

    from clearance.errors import ConfigError
    from clearance.report.table import golden_document, markdown_table, table_of, write_golden
    from clearance.results import resolve_results

    t = table_of(resolve_results(args.campaign, args.results, quiet=args.quiet))
    rows = t["rows"]  # Table1Row records; their to_dict() is the JSON
    text = (json.dumps([r.to_dict() for r in rows], indent=2, ensure_ascii=False) + "\n"
            if args.json
            else markdown_table(rows, t["info"]))
    if args.output:
        out = Path(args.output)
        try:
            out.parent.mkdir(parents=True, exist_ok=True)
            out.write_text(text, encoding="utf-8")
        except OSError as exc:
            raise ConfigError(f"cannot write {out}: {exc.strerror}") from None
        print(f"Table 1 ({len(rows)} rows, from {t['file']}) written to {out}")
    else:
        print(text, end="")
    if args.write_golden:
        g = write_golden(args.write_golden,
                         golden_document(rows, t["info"], t["campaign_toml"],
                                         record_violations=args.record_violations))
        print(f"golden table written to {g}")
    for p in t["problems"]:
        print(f"clearance: warning: {p}", file=sys.stderr)
    return 0


def _add_report_commands(sub) -> None:
    r = sub.add_parser("report", help="HTML report and Markdown summary of a campaign results "
                                      "file")
    r.add_argument("results", help="campaign results file (HDF5; an unfinished one too)")
    r.add_argument("-o", "--output", metavar="DIR", default=None,
                   help="output directory (default reports/<file stem>/)")
    r.add_argument("--lpv", metavar="LPV.h5", default=None,
                   help="LPV-fit results file (clearance fit-lpv -o ...) for the LPV section")
    r.add_argument("--tuning", metavar="FILE.h5", default=None,
                   help="results file with a /tuning group, if the campaign file has none")
    r.add_argument("--no-baseline", action="store_true",
                   help="leave out the stored comparison with the oscillation-counting "
                        "baseline (the campaign's [baseline] stage)")
    r.add_argument("--json", action="store_true", help="print the outcome as one JSON object")
    r.add_argument("--quiet", action="store_true", help="no progress messages")
    r.add_argument("--strict", action="store_true",
                   help="exit 1 on a FAIL or NOT ASSESSED verdict, a beaten optimizer, a "
                        "validation exceedance, an integrity warning or an unfinished stage")
    r.add_argument("--junit", metavar="FILE.xml", default=None,
                   help="also write the verdicts as JUnit XML (one test case per requirement "
                        "and one for the search evidence)")
    r.set_defaults(func=_cmd_report)

    t = sub.add_parser("table", help="the paper's Table 1 reproduced, beside the paper's values")
    src = t.add_mutually_exclusive_group()
    src.add_argument("--campaign", metavar="CAMPAIGN.toml", default=None,
                     help="run (or resume, or reuse) this campaign into results/NAME.h5 "
                          "(default campaigns/quick.toml)")
    src.add_argument("--results", metavar="RESULTS.h5", default=None,
                     help="take the table from an existing results file")
    t.add_argument("-o", "--output", metavar="FILE", default=None,
                   help="write the table there (Markdown, or JSON with --json) instead of "
                        "printing it")
    t.add_argument("--json", action="store_true",
                   help="a JSON list of rows {type, frequency_hz, t_detec_s, t_id_minus_tf_s, "
                        "theta_det, paper_theta_det, ...}")
    t.add_argument("--write-golden", metavar="GOLDEN.json", default=None,
                   help="also write the golden file of the tests (only on purpose)")
    t.add_argument("--record-violations", action="store_true",
                   help="with --write-golden: write a table that violates requirements, "
                        "recording its violations (a clearance's golden table; without it "
                        "such a table is refused)")
    t.add_argument("--quiet", action="store_true", help="no progress bars if a campaign runs")
    t.set_defaults(func=_cmd_table)


def _add_simulate_command(sub) -> None:
    """The ``simulate`` subcommand."""
    s = sub.add_parser("simulate", help="simulate scenario files with the FDD chain (several "
                                        "files or directories: one batch)")
    s.add_argument("scenario", nargs="+",
                   help="scenario TOML files or directories of them (see configs/scenarios/)")
    s.add_argument("--plant", default=None,
                   help="plant TOML (default: the scenario's [files] plant, else "
                        "configs/plant.toml)")
    s.add_argument("--fdd", default=None,
                   help="FDD TOML (default: the scenario's [files] fdd, else configs/fdd.toml)")
    s.add_argument("--json", action="store_true",
                   help="print one JSON object (one per line for several scenarios)")
    s.add_argument("--plot", metavar="OUT.png", default=None, help="write a Fig. 2/3-style plot")
    s.add_argument("--backend", choices=["numpy", "kernel"], default="kernel",
                   help="kernel (default): the compiled simulator the campaigns use, so an "
                        "exported worst case replays to its stored value bit for bit (compiled "
                        "once, then cached); numpy: the reference path, no compile, equal to "
                        "round-off")
    s.set_defaults(func=_cmd_simulate)


def _add_fit_lpv_command(sub) -> None:
    """The ``fit-lpv`` subcommand."""
    f = sub.add_parser("fit-lpv", help="fit the LPV gain model C_i(p) of eq. (3)")
    f.add_argument("--method", choices=["output-error", "regression"], default="output-error",
                   help="output-error (default): CasADi/IPOPT fit of the LPV output responses to "
                        "the nonlinear actuator's; regression: least squares on the nonlinear "
                        "gain of eq. (2)")
    f.add_argument("--plant", default=None, help="plant TOML (default configs/plant.toml)")
    f.add_argument("--fdd", default=None,
                   help="FDD TOML for the residual comparison (default configs/fdd.toml)")
    f.add_argument("--samples", type=int, default=None,
                   help="flight points of the design (default 64; regression: 256)")
    f.add_argument("--heldout-samples", type=int, default=None,
                   help="held-out flight points (default max(16, samples/2))")
    f.add_argument("--seed", type=int, default=0)
    f.add_argument("--duration", type=float, default=4.0,
                   help="length of each experiment [s] (output-error)")
    f.add_argument("--max-iter", type=int, default=50, help="IPOPT iteration limit")
    f.add_argument("-o", "--output", metavar="RESULTS.h5", default=None,
                   help="HDF5 results file for the coefficients and the fit data "
                        "(required for output-error)")
    f.add_argument("--overwrite", action="store_true", help="replace an existing results file")
    f.add_argument("--write-config", metavar="LPV.toml", default=None,
                   help="write the coefficients as the config the simulator reads (only after a "
                        "converged fit)")
    f.add_argument("--json", action="store_true", help="print one JSON object")
    f.add_argument("--quiet", action="store_true", help="no progress display on stderr")
    f.set_defaults(func=_cmd_fit_lpv)


def _add_bench_command(sub) -> None:
    """The ``bench`` subcommand."""
    b = sub.add_parser("bench", help="simulator throughput against its baselines")
    b.add_argument("--batch", type=int, default=4096, help="scenarios per batch")
    b.add_argument("--duration", type=float, default=30.0, help="scenario length [s]")
    b.add_argument("--repeats", type=int, default=5,
                   help="timed runs per mode (the median is kept; on a shared machine single "
                        "runs vary by up to ±30 %%)")
    b.add_argument("--scaling", action="store_true",
                   help="also measure batch 1024..65536 and 10..120 s scenarios (minutes)")
    b.add_argument("--anchor", action="store_true",
                   help="also time the plain-C open loop (compiled with the system C compiler; "
                        "skipped with a note without one) and report anchor_fraction")
    b.add_argument("--profile", action="store_true",
                   help="also time the phases of a step (the kernel's profiling build, 1 thread)")
    b.add_argument("--campaign", default=None, metavar="CAMPAIGN.toml",
                   help="also run this campaign (into a temporary file) and report its core "
                        "utilisation")
    b.add_argument("--json", action="store_true")
    b.set_defaults(func=_cmd_bench)


def _add_list_commands(sub) -> None:
    """The ``maneuvers`` and ``winds`` listings."""
    m = sub.add_parser("maneuvers", help="list the manoeuvre kinds, their keys and bounds")
    m.add_argument("--json", action="store_true")
    m.set_defaults(func=_cmd_maneuvers)
    w = sub.add_parser("winds", help="list the wind kinds ([wind] of a scenario), their keys and "
                                     "bounds")
    w.add_argument("--json", action="store_true")
    w.set_defaults(func=_cmd_winds)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``clearance`` command."""
    p = argparse.ArgumentParser(
        prog="clearance",
        description="Worst-case clearance and tuning of an OFC monitor (Varga & Ossmann).",
    )
    p.add_argument("--version", action="version", version=f"clearance {__version__}")
    sub = p.add_subparsers(dest="command", required=True)

    _add_simulate_command(sub)
    _add_fit_lpv_command(sub)
    _add_bench_command(sub)
    _add_list_commands(sub)
    _add_campaign_commands(sub)
    _add_report_commands(sub)
    _add_examples_command(sub)
    _add_export_evaluations_command(sub)
    _add_compare_command(sub)
    return p


def _cmd_examples(args: argparse.Namespace) -> int:
    from pathlib import Path

    from clearance.config import shipped_dir
    from clearance.examples import copy_examples, list_examples

    if args.output is not None:
        written = copy_examples(args.output, overwrite=args.overwrite)
        out = {"output": str(Path(args.output).resolve()), "written": [str(p) for p in written],
               "files": [e["path"] for e in list_examples()]}
        if args.json:
            print(json.dumps(out, indent=2))
        else:
            print(f"copied {len(written)} files to {out['output']} "
                  f"({len(out['files']) - len(written)} already there)")
            print(f"try: clearance simulate {Path(args.output) / 'configs' / 'scenarios'}"
                  f"/liquid-0p5hz.toml")
            print(f"     clearance run {Path(args.output) / 'campaigns' / 'quick.toml'} "
                  f"-o results/quick.h5")
        return 0
    ex = list_examples()
    if args.json:
        print(json.dumps(ex, indent=2))
        return 0
    for e in ex:
        print(f"{e['kind']:<9} {e['path']:<40} {e['description']}")
    print(f"({len(ex)} files, read from {shipped_dir('configs').parent}; "
          f"clearance examples -o DIR copies them)")
    return 0


def _add_examples_command(sub) -> None:
    x = sub.add_parser("examples", help="list the shipped configs, example scenarios and "
                                        "campaigns, or copy them into a folder")
    x.add_argument("-o", "--output", metavar="DIR", default=None,
                   help="copy configs/ and campaigns/ into DIR (campaign paths stay valid)")
    x.add_argument("--overwrite", action="store_true",
                   help="replace files in DIR that differ from the shipped ones")
    x.add_argument("--json", action="store_true", help="print one JSON object")
    x.set_defaults(func=_cmd_examples)


def _cmd_export_evaluations(args: argparse.Namespace) -> int:
    from clearance.export import export_evaluations

    out = export_evaluations(args.results, args.criterion, args.output,
                             include_unsimulated=args.include_unsimulated)
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    print(f"{out['rows']} evaluations of {out['criterion']} ({', '.join(out['stages'])}) "
          f"-> {out['output']}")
    if out["not_simulated"]:
        print(f"{out['not_simulated']} points outside the envelope were never simulated and "
              f"are left out (--include-unsimulated adds them)")
    return 0


def _add_export_evaluations_command(sub) -> None:
    x = sub.add_parser("export-evaluations",
                       help="every evaluated scenario of a criterion as a CSV (or Parquet) "
                            "table with named, unit-suffixed columns")
    x.add_argument("results", help="results file (HDF5)")
    x.add_argument("criterion", help="J_f, J_d or theta_det/<case>; of a tuning campaign: of "
                                     "the final design's verification, paper/<criterion> for "
                                     "the paper design's")
    x.add_argument("-o", "--output", metavar="F.csv|F.parquet", default=None,
                   help="output table (default RESULTS-CRITERION.csv next to the results)")
    x.add_argument("--include-unsimulated", action="store_true",
                   help="also list the points outside the envelope that were never simulated")
    x.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    x.set_defaults(func=_cmd_export_evaluations)


def _cmd_compare(args) -> int:
    from clearance.config import jsonable
    from clearance.report.compare import (
        compare_results,
        format_compare,
        jsonable_compare,
        write_compare_html,
    )

    c = compare_results(args.a, args.b)
    written = write_compare_html(c, args.html) if args.html else None
    if args.json:
        out = jsonable_compare(c)
        if written:
            out["written"] = written
        print(json.dumps(jsonable(out), ensure_ascii=False))
        return 0
    sys.stdout.write(format_compare(c))
    if written:
        print(f"\nhtml     {written['html']}")
    return 0


def _add_compare_command(sub) -> None:
    x = sub.add_parser("compare",
                       help="two results files side by side: bounds, Table 1 and verdicts with "
                            "deltas, overlaid Monte Carlo histograms")
    x.add_argument("a", metavar="A.h5", help="the reference results file (e.g. the baseline)")
    x.add_argument("b", metavar="B.h5", help="the results file compared with it (deltas B − A)")
    x.add_argument("--json", action="store_true", help="print the comparison as one JSON object")
    x.add_argument("--html", metavar="DIR", default=None,
                   help="also write DIR/compare.html (self-contained, with the overlaid Monte "
                        "Carlo histograms), DIR/compare_montecarlo.png and DIR/compare.json")
    x.set_defaults(func=_cmd_compare)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit code (0 ok, 2 on a clearance error, 130 interrupted, 141
    when the reader of stdout went away, e.g. ``| head``)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        code = int(args.func(args))
        sys.stdout.flush()
    except BrokenPipeError:
        code = _broken_pipe()
    except ClearanceError as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        print(f"clearance: error: {msg}", file=sys.stderr)
        code = 2
    except KeyboardInterrupt:
        print("clearance: interrupted", file=sys.stderr)
        code = 130
    _exit_if_wedged(code)
    return code


def entry() -> int:
    """The ``clearance`` command and ``python -m clearance``: :func:`main`, and once the
    command stops on an interrupt (exit 130), SIGINT and SIGTERM ignored for the rest of the
    process, so that a second signal, or one arriving while main() returns, cannot cut the
    closing of files and worker pools at exit (the process would end by the signal instead
    of with 130)."""
    import signal

    try:
        code = main()
    except KeyboardInterrupt:
        print("clearance: interrupted", file=sys.stderr)
        code = 130
    if code == 130:
        for name in ("SIGINT", "SIGTERM"):
            if hasattr(signal, name):
                signal.signal(getattr(signal, name), signal.SIG_IGN)
    return code


def _broken_pipe() -> int:
    """stdout's reader closed the pipe: no traceback, and none at exit when Python flushes
    stdout again (it is pointed at /dev/null)."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):  # stdout is not a real file (tests)
        pass
    return 141


def _exit_if_wedged(code: int) -> None:
    """Leave at once when a results file could not be closed (e.g. the disk is full): the HDF5
    library would otherwise try to flush it again at interpreter exit and crash.  What was
    flushed before the failure stays on disk (the file is resumable)."""
    storage = sys.modules.get("clearance.io.storage")
    if storage is not None and storage.wedged_files():
        for f in (sys.stdout, sys.stderr):
            try:
                f.flush()
            except (OSError, ValueError):
                pass
        os._exit(code)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
