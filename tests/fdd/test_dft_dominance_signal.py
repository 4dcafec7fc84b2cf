"""The dominance test's signal (``dft_dominance_signal``, :mod:`clearance.fdd.dft` item 6).

With ``"residual_or_rod"`` a bin passes the lower-bin dominance test if it passes it on the
identification residual r_id or on the measured rod position y (its normalised magnitude
against the largest of the lower bins' partial windows, in the same signal): under a solid OFC
r_id carries the control law's drifting command and y the OFC, under a liquid OFC the other
way round, and a slow OFC is in both.  Checked against the direct-sum reference
(:class:`clearance.simulation.reference.ScalarDftBank`) and the compiled kernel's bank, then
for what it is for: an oscillation under a drift that only one of the two signals carries, and
slow OFCs that both carry and that must still not be named by a higher bin.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from clearance.errors import ConfigError, RangeError
from clearance.fdd.dft import bin_of_frequency, dft_bank_init, dft_bank_update, dft_grid_from_params
from clearance.fdd.params import load_fdd
from tests.fdd.test_dft_dominance import _same_as_reference_and_kernel, _slow_ofcs
from tests.fdd.test_dft_selective import A_ID, TS, _grid, _run

SHIPPED = dict(dominance=1.0, dominance_confirmed=0.4, neighbour_rule="gate", deferral=0.05)


def _drifting(n: int, seed: int = 7, per_freq: int = 4):
    """Pairs (r, y) of the solid OFC's shape: a band tone of 1.3-3 A_id at 0.5-8 Hz in both,
    plus in r a drift of 0.5-2 mm/s with curvature (the control law's command running away)
    and in y an offset; white noise of 0.02 A_id in both.  Rows (B, n), frequencies (B,)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * TS
    r_rows, y_rows, fs = [], [], []
    for f in np.geomspace(0.5, 8.0, 9):
        for _ in range(per_freq):
            a = A_ID * rng.uniform(1.3, 3.0)
            tone = a * np.sin(2 * np.pi * f * t + rng.uniform(0, 2 * np.pi))
            slope = rng.choice([-1.0, 1.0]) * rng.uniform(0.5, 2.0)
            drift = slope * t + 0.3 * slope * t * t
            r_rows.append(tone - drift + 0.02 * A_ID * rng.standard_normal(n))
            y_rows.append(tone - 5.0 + 0.02 * A_ID * rng.standard_normal(n))
            fs.append(f)
    return np.array(r_rows), np.array(y_rows), np.array(fs)


@pytest.mark.parametrize("kw", [dict(dominance=1.0), dict(dominance=1.0, dominance_confirmed=0.4),
                                SHIPPED])
def test_bank_equals_direct_sum_reference_and_kernel(kw) -> None:
    """numpy bank == compiled kernel's bank == direct-sum reference, step and bin, on drifting
    pairs (passing on the rod signal), swapped pairs (on r_id) and slow OFCs in both."""
    n = 700
    r, y, _ = _drifting(n, per_freq=1)
    slow, f, _ = _slow_ofcs(n)
    slow = slow[::4]
    rr = np.concatenate([r, y, slow])
    yy = np.concatenate([y, r, slow + 0.1 * np.sin(2 * np.pi * 3.0 * np.arange(n) * TS)])
    g = _grid(dominance_signal="residual_or_rod", **kw)
    assert g.dominance_rod
    st = _same_as_reference_and_kernel(rr, g, yy)
    assert st.identified.sum() >= 12  # not vacuous
    # and the signal matters on these rows: on r_id alone some identify elsewhere or later
    st0 = _run(rr, _grid(**kw))
    assert np.any((st0.id_step != st.id_step) | (st0.id_bin != st.id_bin))


def test_drift_on_one_signal_no_longer_defers() -> None:
    """A band tone under a drift that r_id carries and y does not: read on r_id the dominance
    test defers some of them beyond three periods (the slowest, 0.5 Hz: 3.2 periods); with
    "residual_or_rod" every one is named in its bin within 2.3 periods.  Swapping the signals
    (the liquid OFC's case) gives the same identifications here: the test passes on the
    signal without the drift."""
    r, y, f = _drifting(1200)
    lo, hi = bin_of_frequency(_grid(), f)
    g0, g1 = _grid(**SHIPPED), _grid(dominance_signal="residual_or_rod", **SHIPPED)

    def periods_and_right(st):
        right = st.identified & ((st.id_bin == lo) | (st.id_bin == hi))
        return np.where(st.identified, (st.id_step + 1) * TS * f, np.inf), right

    p0, ok0 = periods_and_right(_run(r, g0, y))
    p1, ok1 = periods_and_right(_run(r, g1, y))
    assert np.mean(p0 > 3.0) >= 0.1  # the failure being fixed is there (measured 14 %)
    # every one in its bin, never later than on r_id, within 2.3 periods (the edge wait of a
    # tone above a lower bin edge, test_dft_dominance; measured 2.26)
    assert ok1.all() and np.all(p1 <= p0) and p1.max() <= 2.3
    s1 = _run(r, g1, y)
    s2 = _run(y, g1, r)
    np.testing.assert_array_equal(s1.id_step, s2.id_step)
    np.testing.assert_array_equal(s1.id_bin, s2.id_bin)


def test_slow_ofcs_in_both_signals_keep_their_protection() -> None:
    """Slow OFC-like residuals (0.2-0.9 Hz, harmonics, a drift) that the rod carries too (y =
    the OFC without the drift, plus noise): the test still keeps a higher bin from naming
    them, at least as well as on r_id alone (88 % right there, test_dft_dominance)."""
    r, f, h3 = _slow_ofcs(2000)
    t = np.arange(r.shape[1]) * TS
    y = r - 1.5 * t + 0.02 * A_ID * np.random.default_rng(2).standard_normal(r.shape)
    lo, hi = bin_of_frequency(_grid(), f)
    s0 = _run(r, _grid(dominance=1.0))
    s1 = _run(r, _grid(dominance=1.0, dominance_signal="residual_or_rod"), y)
    ok0 = s0.identified & ((s0.id_bin == lo) | (s0.id_bin == hi))
    ok1 = s1.identified & ((s1.id_bin == lo) | (s1.id_bin == hi))
    assert ok1[h3 == 0].all()
    assert ok1.mean() >= ok0.mean()
    # and without the test most of the harmonic ones go to a higher bin (the test is needed)
    sn = _run(r, _grid())
    okn = (sn.id_bin == lo) | (sn.id_bin == hi)
    assert okn[h3 > 0].mean() <= 0.2


def test_dominance_signal_key(tmp_path) -> None:
    """The FDD key: "residual" for files without it, "residual_or_rod" shipped; anything else is
    one error naming the file and the key; a bank of that rule refuses updates without y."""
    assert _grid(dominance=1.0).dominance_rod is False
    assert dft_grid_from_params(load_fdd()).dominance_rod is True
    # it needs the dominance test and the selective rule
    assert _grid(dominance_signal="residual_or_rod").dominance_rod is False
    assert _grid(identification="paper", dominance=1.0,
                 dominance_signal="residual_or_rod").dominance_rod is False
    with pytest.raises(RangeError, match="dft_dominance_signal"):
        _grid(dominance=1.0, dominance_signal="rod")
    from clearance.config import default_config_path

    text = Path(default_config_path("fdd.toml")).read_text(encoding="utf-8")
    key = 'dft_dominance_signal = "residual_or_rod"'
    assert key in text
    p = tmp_path / "fdd.toml"
    p.write_text(text.replace(key, 'dft_dominance_signal = "least_drfit"'), encoding="utf-8")
    with pytest.raises(ConfigError) as e:
        load_fdd(p)
    msg = str(e.value)
    assert "fdd.dft_dominance_signal" in msg and str(p) in msg and "residual_or_rod" in msg
    # without the key (and without the rod veto, which reads y: tests/fdd/test_dft_rod_veto.py)
    p.write_text("\n".join(ln for ln in text.splitlines()
                           if not ln.startswith(("dft_dominance_signal", "dft_rod_veto",
                                                 "dft_rod_rescue", "dft_first_deferral_rod"))),
                 encoding="utf-8")
    assert load_fdd(p).dft_dominance_signal == "residual"
    g = _grid(dominance=1.0, dominance_signal="residual_or_rod")
    st = dft_bank_init(2, g)
    with pytest.raises(RangeError, match="dft_dominance_signal"):
        dft_bank_update(st, np.zeros(2), np.ones(2, bool), 0, g)
