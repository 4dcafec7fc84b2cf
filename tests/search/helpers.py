"""Helpers of the search tests: small search spaces."""

from __future__ import annotations

from clearance.search.space import FaultCase, SpaceSpec


def cruise_spec(**kw) -> SpaceSpec:
    """A cruise search space (the Mach limit cuts its high-speed, high-altitude corner)."""
    base = dict(
        flight={"vcas_kt": (250.0, 340.0), "altitude_ft": (25000.0, 39000.0),
                "mass_kg": (100000.0, 150000.0), "xcg_frac_mac": (0.15, 0.35)},
        errors={"vcas_kt": (-3.0, 3.0), "altitude_ft": (-100.0, 100.0),
                "mass_kg": (-3000.0, 3000.0), "xcg_frac_mac": (-0.02, 0.02)},
        maneuvers=("level", "pitch_doublet", "turn", "speed_change"),
        maneuver_bounds={"pitch_doublet": {"amplitude": (0.0, 0.5),
                                           "half_period_s": (0.5, 2.0)},
                         "turn": {"bank_deg": (-30.0, 30.0), "duration_s": (1.0, 3.0),
                                  "roll_rate_deg_s": (3.0, 10.0)}},
        start_s=(0.5, 2.0), wind_max=3, duration_s=4.0,
    )
    base.update(kw)
    return SpaceSpec(**base)


def faulty_spec(**kw) -> SpaceSpec:
    cases = (FaultCase("liquid", (0.5, 0.5), (1.0, 1.0)),
             FaultCase("solid", (1.5, 7.0), (1.0, 2.0)))
    base = dict(faults=cases, phase_deg=(0.0, 360.0), onset_s=(1.0, 2.0), wind_max=0,
                periods_after=1.0)
    base.update(kw)
    return cruise_spec(**base)
