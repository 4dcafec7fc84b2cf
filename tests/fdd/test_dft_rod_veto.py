"""The rod veto of the selective rule (``dft_rod_veto`` = k, :mod:`clearance.fdd.dft` item 7).

A bin that passes on the identification residual r_id is dropped where the frequency gate of
the measured rod position y fails and y's gated window is the clearly better single-sinusoid
fit, ``1 - rho_y^2 < k (1 - rho_r^2)`` with ``rho^2 = P^2/(Q S)``.  Checked against the
direct-sum reference and the compiled kernel's bank, against the analytic identity it rests on
(``e_k + e_{k-2L} = 2 cos(2 pi f L Ts) e_{k-L}`` for any sinusoid plus ramp, so ``P^2 = Q S``),
and for what it is for: a tone that y carries alone while r_id carries it with the control
law's reaction (a solid OFC), named in the tone's bin; the swapped pair (a liquid OFC: r_id
pure, y with the command's motion) named exactly as without the veto.
"""

from __future__ import annotations

import numpy as np
import pytest

from clearance.config import record_to_dict
from clearance.errors import ConfigError, RangeError
from clearance.fdd.dft import bin_of_frequency, dft_grid
from clearance.fdd.params import fdd_from_table, load_fdd
from tests.fdd.test_dft_dominance import _same_as_reference_and_kernel
from tests.fdd.test_dft_selective import A_ID, TS, _run

SHIPPED = dict(dominance=1.0, dominance_confirmed=0.4, neighbour_rule="gate", deferral=0.05,
               dominance_signal="residual_or_rod")


def _grid(k: float = 0.0, misfit: float = 1.0):
    return dft_grid(0.15, 10.0, TS, A_ID, rod_veto=k, rod_veto_misfit=misfit, **SHIPPED)


def _pairs(n: int, freqs=(0.29, 0.30, 0.60, 0.65, 1.2, 1.3, 2.4, 2.6), n_phase: int = 6,
           seed: int = 1):
    """(contaminated, pure, f): a tone of 3 A_id next to a bin edge (plus white noise of
    0.01 mm) alone, and with a second tone of A_id at 1.5 f or 0.7 f (the other signal's
    extra content, which biases its gate across the edge).  Rows (B, n), frequencies (B,)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * TS
    cont, pure, fs = [], [], []
    for f in freqs:
        for c in (1.5, 0.7):
            for ph in np.linspace(0.0, 2 * np.pi, n_phase, endpoint=False):
                tone = 3.0 * A_ID * np.sin(2 * np.pi * f * t + ph)
                extra = A_ID * np.sin(2 * np.pi * c * f * t + 1.3 * ph)
                pure.append(tone + 0.01 * rng.standard_normal(n))
                cont.append(tone + extra + 0.01 * rng.standard_normal(n))
                fs.append(f)
    return np.array(cont), np.array(pure), np.array(fs)


def test_bank_equals_direct_sum_reference_and_kernel() -> None:
    """numpy bank == compiled kernel == direct-sum reference with the veto, on solid-like
    pairs (the veto acts) and liquid-like ones (it must not); and the veto changes some
    identifications, so the comparison covers it."""
    r, y, _ = _pairs(700, freqs=(0.30, 0.65, 1.2, 2.6), n_phase=2)
    rr, yy = np.concatenate([r, y]), np.concatenate([y, r])
    without = _same_as_reference_and_kernel(rr, _grid(0.0), yy)
    for misfit in (1.0, 0.005):
        with_veto = _same_as_reference_and_kernel(rr, _grid(0.25, misfit), yy)
        changed = (with_veto.id_bin != without.id_bin) | (with_veto.id_step != without.id_step)
        assert changed.any()


def test_gate_sums_of_a_sinusoid_fit_it_exactly() -> None:
    """For a sinusoid plus ramp, ``P^2 = Q S`` (rho^2 = 1) at every window end of every bin
    (relative 1e-9: the sums are of O(1e2) terms of round-off 1e-16); with a second tone,
    rho^2 < 1 - 1e-5 in every bin and below 0.9 in the bins that pass it best.  Amplitudes
    below A_id, so that no bank stops at an identification and the last window of every bin
    is in the state."""
    g = _grid(0.25)
    n = int(g.n_samples.max())
    t = np.arange(n) * TS
    pure = 0.1 * A_ID * np.sin(2 * np.pi * 0.8 * t + 0.4) + 0.03 * t + 0.1
    mixed = pure + 0.07 * A_ID * np.sin(2 * np.pi * 2.9 * t)
    st = _run(np.array([pure, mixed]), g, np.array([pure, mixed]))
    assert not st.identified.any()
    aux = st.aux
    pp, qq, ss = aux[:, 0], aux[:, 1], aux[:, 10]
    assert np.all(qq > 0.0)
    rho2 = pp * pp / (qq * ss)
    np.testing.assert_allclose(rho2[0], 1.0, rtol=1e-9)
    assert np.all(rho2[1] < 1.0 - 1e-5) and rho2[1].min() < 0.9
    # the rod's sums are the same signal's here: rows 8, 9, 11 equal rows 0, 1, 10
    np.testing.assert_array_equal(aux[:, [8, 9, 11]], aux[:, [0, 1, 10]])


def test_the_tone_y_carries_alone_is_named_in_its_bin() -> None:
    """Solid-like pairs (r_id = tone + extra content, y = tone): without the veto r_id's
    biased gate names a neighbour bin in a sixth of them; with k = 0.25 every one is named in
    the tone's bin."""
    r, y, f = _pairs(1400)
    lo, hi = bin_of_frequency(_grid(), f)
    right = {}
    for k in (0.0, 0.25):
        st = _run(r, _grid(k), y)
        assert st.identified.all()
        right[k] = (st.id_bin >= lo) & (st.id_bin <= hi)
    assert right[0.0].mean() < 0.9
    assert right[0.25].all()


def test_the_misfit_floor_limits_the_veto_to_a_clean_rod_signal() -> None:
    """The same solid-like pairs with white noise of 1 mm added to y: with the misfit floor
    0.005 the veto acts on fewer of them than without a floor (measured: 7 against 11 of
    96), and on none when the floor is 1e-6 (below the misfit of any of these noisy
    windows)."""
    r, y, f = _pairs(1400)
    rng = np.random.default_rng(5)
    y = y + 1.0 * rng.standard_normal(y.shape)
    base = _run(r, _grid(0.0), y)

    def changed(misfit):
        st = _run(r, _grid(0.25, misfit), y)
        return int(((st.id_bin != base.id_bin) | (st.id_step != base.id_step)).sum())

    assert changed(1.0) > changed(0.005)
    assert changed(1e-6) == 0


def test_a_pure_residual_is_named_as_without_the_veto() -> None:
    """Liquid-like pairs (r_id = tone, y = tone + the command's extra content): the veto
    drops nothing (y is never the better fit), same steps and bins as without it."""
    r, y, _ = _pairs(1400)
    a, b = _run(y, _grid(0.25), r), _run(y, _grid(0.0), r)
    np.testing.assert_array_equal(a.id_step, b.id_step)
    np.testing.assert_array_equal(a.id_bin, b.id_bin)


def test_bad_veto_settings_name_the_key() -> None:
    table = record_to_dict(load_fdd())
    with pytest.raises((ConfigError, RangeError), match="dft_rod_veto"):
        fdd_from_table({**table, "dft_rod_veto": 1.5}, source="f.toml")
    with pytest.raises(ConfigError, match="dft_rod_veto") as e:
        fdd_from_table({**table, "dft_rod_veto": 0.25, "dft_dominance_signal": "residual"},
                       source="f.toml")
    assert "f.toml" in str(e.value)
    with pytest.raises((ConfigError, RangeError), match="dft_rod_veto_misfit"):
        fdd_from_table({**table, "dft_rod_veto_misfit": 0.0}, source="f.toml")
    with pytest.raises(RangeError, match="dft_rod_veto"):
        dft_grid(0.15, 10.0, TS, A_ID, rod_veto=-0.1, **SHIPPED)
    # a grid built in code without y in the bank has no veto (nothing to read)
    assert dft_grid(0.15, 10.0, TS, A_ID, rod_veto=0.25, dominance=1.0).rod_veto == 0.0
    assert _grid(0.25).rod_veto == 0.25
