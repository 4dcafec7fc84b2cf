"""The kernel's fast-math build against the strict build: the same decisions.

The fast build (:data:`clearance.simulation.kernel_driver.FASTMATH_FLAGS`) lets LLVM contract
a*b + c into one FMA, reassociate sums and products, replace divisions by a loop-invariant
divisor with a multiplication by its reciprocal and use approximate library functions.  Each
such rewrite changes a result by at most a few units in the last place (2^-52 ~ 2.2e-16
relative); the closed loop, the residual generator and the Narendra filter are stable linear
filters of these round-off errors (no chaotic amplification: the kernel and the numpy path,
another round-off pattern, agree to ~1e-14 on θ, tests/simulation/test_kernel.py), so θ
moves by ~1e-13 relative: measured 3.6e-14 (closed loop) and 6.4e-16 (open loop) on the
mixed batch below, 5.1e-14 and 3.5e-15 on the bench batch, 3.1e-13 and 1.3e-14 on the
4096 x 20 s batch of ``clearance bench`` (whose decisions and event steps are identical
too).  A decision changes only if θ (or |Y_m|²/thr²) passes within that distance of its
threshold at some step.  The tolerance on θ is 1e-9 relative, the one of the
kernel-versus-numpy test; the decisions and the step of every event must be identical.
"""

from __future__ import annotations

import numpy as np
import pytest

from clearance.bench import bench_batch
from clearance.simulation.engine import simulate
from clearance.simulation.scenario import ScenarioBatch
from tests.simulation.test_kernel import mixed

# slow: the fast-math build is a kernel compile of its own (about a minute of CPU); CI, which
# must stay under 20 minutes on 2 cores beside the full cruise clearance, leaves it to
# `python -m pytest -m slow`, as `clearance bench` leaves its timing
pytestmark = pytest.mark.slow

DECISIONS = ("alarm", "identified", "id_bin", "diverged", "frequency_correct",
             "false_identification")
EVENTS = ("t_detect_s", "t_identify_s", "diverged_step")
RTOL = 1e-9


def _compare(strict, fast):
    for name in DECISIONS + EVENTS:
        np.testing.assert_array_equal(getattr(fast, name), getattr(strict, name), err_msg=name)
    for name in ("max_theta", "max_theta_window", "theta_det"):
        np.testing.assert_allclose(getattr(fast, name), getattr(strict, name), rtol=RTOL,
                                   err_msg=name)


@pytest.fixture(scope="module")
def batches():
    return {"mixed": ScenarioBatch.from_scenarios(mixed(48, duration=8.0)),
            "bench": bench_batch(128, 12.0)}


@pytest.mark.parametrize("mode", ["closed_loop", "open_loop"])
@pytest.mark.parametrize("which", ["mixed", "bench"])
def test_fastmath_takes_the_strict_decisions(plant, fdd, batches, mode, which):
    b = batches[which]
    strict = simulate(b, plant, fdd, mode=mode)
    fast = simulate(b, plant, fdd, mode=mode, fastmath=True)
    _compare(strict, fast)
    assert strict.alarm.any() and (~strict.alarm).any() and strict.identified.any()
    # the builds do differ (otherwise this test would prove nothing)
    assert not np.array_equal(strict.max_theta, fast.max_theta)


@pytest.mark.parametrize("rule", ["paper", "selective"])
def test_fastmath_identification_rules(plant, fdd, batches, rule):
    p = fdd._replace(identification=rule, a_id_mm=0.3 if rule == "selective" else fdd.a_id_mm)
    b = batches["mixed"]
    _compare(simulate(b, plant, p), simulate(b, plant, p, fastmath=True))


def test_fastmath_keeps_the_divergence_check(plant, fdd, batches):
    """No ``nnan``/``ninf``: a NaN injected into one scenario is still caught at its step."""
    import dataclasses

    b = batches["mixed"]
    f = b.fault
    j = int(np.flatnonzero(f.kind == 0)[0])
    kind, amp, onset = f.kind.copy(), f.amplitude_mm.copy(), f.onset_s.copy()
    kind[j], amp[j], onset[j] = 1, np.nan, 2.0
    bad = dataclasses.replace(b, fault=f._replace(kind=kind, amplitude_mm=amp, onset_s=onset))
    strict = simulate(bad, plant, fdd)
    fast = simulate(bad, plant, fdd, fastmath=True)
    assert fast.diverged[j] and fast.diverged_step[j] == 201
    _compare(strict, fast)
