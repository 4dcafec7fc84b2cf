"""The kernel's vectorisable Box-Muller and sinusoid against libm (numpy)."""

from __future__ import annotations

import numpy as np
import pytest

from clearance._jit import jitted
from clearance._vrng import fill_normal_pairs, sin_cycles
from clearance.rng import normal_pair, scenario_keys


def test_fill_normal_pairs_matches_libm_box_muller():
    """Same uniforms, different log/sincos implementations: a few ulp of the normals
    (|z| < 7, so 1e-14 absolute is ~30 ulp; measured 3e-15)."""
    fill = jitted(fill_normal_pairs)
    keys = scenario_keys(3, np.arange(300))
    nb = keys.size
    f_buf, b_buf = np.empty(nb), np.empty(nb, np.uint64)
    oc, os_ = np.empty(nb), np.empty(nb)
    with np.errstate(over="ignore"):
        for counter in (0, 1, 17, 123456, 2**40):
            fill(keys, 0, nb, 1, np.uint64(counter), f_buf, b_buf, oc, os_)
            rc, rs = normal_pair(keys, 1, np.uint64(counter))
            np.testing.assert_allclose(oc, rc, rtol=0, atol=1e-14)
            np.testing.assert_allclose(os_, rs, rtol=0, atol=1e-14)


@pytest.mark.parametrize("u", [0.0, 1e-12, 0.1, 0.125, 0.25, 0.3, 0.5, 0.6, 0.75, 0.9, 0.999999])
def test_sin_cycles(u):
    # the reference's own argument 2πu is rounded: |Δ| <= 2π·u·2^-53 < 7e-16
    assert sin_cycles(u) == pytest.approx(np.sin(2 * np.pi * u), abs=1e-15)


def test_sin_cycles_dense():
    u = np.linspace(0.0, 1.0, 100001, endpoint=False)
    np.testing.assert_allclose(sin_cycles(u), np.sin(2 * np.pi * u), rtol=0, atol=1e-15)
