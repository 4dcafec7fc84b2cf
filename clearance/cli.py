"""Command-line interface: a thin shell over library calls.

Every deliberate error (a :class:`~clearance.errors.ClearanceError`) is printed as one line
``clearance: error: ...`` on stderr with exit code 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

from clearance import __version__
from clearance.errors import ClearanceError


def _cmd_simulate(args: argparse.Namespace) -> int:
    from clearance.fdd.params import load_fdd
    from clearance.simulation.engine import simulate
    from clearance.simulation.plant import load_plant
    from clearance.simulation.scenario import ScenarioBatch, load_scenario

    scen = load_scenario(args.scenario)
    plant = load_plant(args.plant)
    fdd = load_fdd(args.fdd)
    batch = ScenarioBatch.from_scenarios([scen])
    want_hist = [0] if args.plot else []
    res = simulate(batch, plant, fdd, history=want_hist, backend=args.backend)
    summ = res.summary(0)
    if args.plot:
        from clearance.plot import plot_history

        plot_history(res, 0, path=args.plot)
    if args.json:
        print(json.dumps(summ, indent=2))
    else:
        _print_summary(args.scenario, summ, args.plot)
    return 0


def _fmt(v: float | None, unit: str = "s") -> str:
    return "—" if v is None else f"{v:.2f} {unit}".strip()


def _print_summary(name: str, s: dict, plot: str | None) -> None:
    print(f"scenario          {name}")
    print(f"alarm             {'yes' if s['alarm'] else 'no'}"
          f"   (max θ = {s['max_theta']:.4g}, J_th = {s['threshold']:g})")
    if s["t_fault_s"] is not None:
        print(f"fault onset t_f   {_fmt(s['t_fault_s'])}   (t_detec = {_fmt(s['t_detec_s'])})")
    print(f"detection t_d     {_fmt(s['t_detect_s'])}")
    ident = "yes" if s["identified"] else "no"
    freq = f" at {s['frequency_hz']:g} Hz" if s["frequency_hz"] is not None else ""
    print(f"identified        {ident}{freq}   t_id = {_fmt(s['t_identify_s'])}")
    if s["normalized_detection_time"] is not None:
        tag = " (MISSED: lower bound)" if s["identification_missed"] else ""
        print(f"ϑ (eq. 21)        {s['normalized_detection_time']:.3f}{tag}")
    if s["diverged"]:
        print(f"DIVERGED at       {_fmt(s['diverged_at_s'])}")
    if plot:
        print(f"plot              {plot}")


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
             "help": "breakpoint times, strictly increasing (2..32 values)"},
            {"key": "stick", "unit": "stick", "min": -1.0, "max": 1.0, "default": None,
             "help": "stick value at each breakpoint (piecewise linear)"},
        ]
        print(json.dumps(out, indent=2))
        return 0
    for kind, keys in MANEUVER_KEYS.items():
        print(f"{kind}")
        for k in keys:
            dflt = "required" if k.default is None else f"default {k.default:g}"
            print(f"    {k.name:<16} [{k.unit}]  {k.lo:g} .. {k.hi:g}  ({dflt})  {k.help}")
        if kind == "profile":
            print("    t_s              [s]  list, strictly increasing, 2..32 breakpoints")
            print("    stick            [-]  list, each in -1 .. 1 (piecewise linear)")
    return 0


def _cmd_fit_lpv(args: argparse.Namespace) -> int:
    from pathlib import Path

    from clearance.fdd.lpv import lpv_to_toml
    from clearance.lpv_fit import regression_fit
    from clearance.simulation.plant import load_plant

    plant = load_plant(args.plant)
    coef, rep, held = regression_fit(plant, n_points=args.samples, seed=args.seed)
    out = {
        "method": "regression",
        "n_points": args.samples,
        "seed": args.seed,
        "fit_rms_per_s": rep.rms_per_s,
        "fit_max_per_s": rep.max_per_s,
        "heldout_rms_per_s": held["rms_per_s"],
        "heldout_max_per_s": held["max_per_s"],
        "heldout_rms_constant_gain_per_s": held["rms_constant_per_s"],
        "heldout_max_constant_gain_per_s": held["max_constant_per_s"],
        "heldout_samples": held["n_samples"],
    }
    if args.write_config:
        header = (
            "LPV gain coefficients of eq. (3), k = C0(p) + C1(p) sign(xdot) (x + C2(p)), each C_i\n"
            "affine in the normalised p = ((V_cas - ref)/scale, (h - ref)/scale, (m - ref)/scale,\n"
            "(X_cg - ref)/scale).  Written by: clearance fit-lpv --method regression "
            f"--samples {args.samples} --seed {args.seed}\n"
            "(direct least-squares regression on the nonlinear gain K of eq. (2) at Sobol points\n"
            "of the envelope; held-out RMS of k - K: "
            f"{held['rms_per_s']:.4f} 1/s, constant k0: {held['rms_constant_per_s']:.4f} 1/s)."
        )
        Path(args.write_config).write_text(lpv_to_toml(coef, header=header), encoding="utf-8")
        out["written"] = str(args.write_config)
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        for k, v in out.items():
            print(f"{k:<34} {v:.5g}" if isinstance(v, float) else f"{k:<34} {v}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``clearance`` command."""
    p = argparse.ArgumentParser(
        prog="clearance",
        description="Worst-case clearance and tuning of an OFC monitor (Varga & Ossmann).",
    )
    p.add_argument("--version", action="version", version=f"clearance {__version__}")
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("simulate", help="simulate one scenario file with the FDD chain")
    s.add_argument("scenario", help="scenario TOML file (see configs/scenarios/)")
    s.add_argument("--plant", default=None, help="plant TOML (default configs/plant.toml)")
    s.add_argument("--fdd", default=None, help="FDD TOML (default configs/fdd.toml)")
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.add_argument("--plot", metavar="OUT.png", default=None, help="write a Fig. 2/3-style plot")
    s.add_argument("--backend", choices=["numpy", "kernel"], default="numpy",
                   help="numpy (no compile time, best for one scenario) or the compiled kernel")
    s.set_defaults(func=_cmd_simulate)

    f = sub.add_parser("fit-lpv", help="fit the LPV gain model C_i(p) of eq. (3)")
    f.add_argument("--method", choices=["regression"], default="regression",
                   help="regression: least squares on the nonlinear gain of eq. (2)")
    f.add_argument("--plant", default=None, help="plant TOML (default configs/plant.toml)")
    f.add_argument("--samples", type=int, default=256, help="flight points of the design")
    f.add_argument("--seed", type=int, default=0)
    f.add_argument("--write-config", metavar="LPV.toml", default=None,
                   help="write the coefficients as the config the simulator reads")
    f.add_argument("--json", action="store_true")
    f.set_defaults(func=_cmd_fit_lpv)

    m = sub.add_parser("maneuvers", help="list the manoeuvre kinds, their keys and bounds")
    m.add_argument("--json", action="store_true")
    m.set_defaults(func=_cmd_maneuvers)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit code (0 ok, 2 on a clearance error)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except ClearanceError as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        print(f"clearance: error: {msg}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("clearance: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
