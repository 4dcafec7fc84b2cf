"""The selective rule's lower-bin dominance test (``dft_dominance``, :mod:`clearance.fdd.dft`).

A bin whose full window passes the amplitude and frequency-gate tests may identify only if its
normalised magnitude ``|Y'|/(N/2)`` is at least lambda times that of every lower-frequency
bin's current partial window (mean removed).  Checked here against an independent reference
(:class:`clearance.simulation.reference.ScalarDftBank`, which recomputes every window and
partial window from the stored samples by direct sums) and against the compiled kernel, then
for what it is for: slow OFCs whose residual carries harmonics and drift.
"""

from __future__ import annotations

import numpy as np
import pytest

from clearance.errors import RangeError
from clearance.fdd.dft import GATE_MARGIN, DftGrid, bin_of_frequency
from clearance.simulation.kernel import DFT_AUX_ROWS, _dft_update
from clearance.simulation.kernel_driver import dft_table
from clearance.simulation.reference import ScalarDftBank
from tests.fdd.test_dft_selective import A_ID, TS, _grid, _run


def _first_identification(r: np.ndarray, new_bank, y: np.ndarray | None = None
                          ) -> tuple[list[int], list[int]]:
    """(step, bin) of the first identification of each row of r by a fresh scalar bank
    ``new_bank()`` (a callable (sample, rod sample) -> bin or -1; the rod samples are the
    rows of ``y``, 0 without); (-1, -1) if none."""
    steps, bins = [], []
    y = np.zeros_like(r) if y is None else y
    for row, yrow in zip(r, y):
        update = new_bank()
        s, b = -1, -1
        for i, (v, yv) in enumerate(zip(row, yrow)):
            m = update(float(v), float(yv))
            if m >= 0:
                s, b = i, m
                break
        steps.append(s)
        bins.append(b)
    return steps, bins


def _reference(r: np.ndarray, g: DftGrid, y: np.ndarray | None = None
               ) -> tuple[list[int], list[int]]:
    return _first_identification(r, lambda: ScalarDftBank(
        g.freq_hz, g.n_samples, g.threshold_mm, g.min_count, TS, "restart", g.selective,
        g.lower_hz, g.upper_hz, g.gate_qmin, g.lag, g.dominance, g.dominance_confirmed,
        g.neighbour_gate, g.deferral, g.dominance_rod, g.rod_veto,
        g.rod_veto_misfit).update, y)


def _kernel(r: np.ndarray, g: DftGrid, y: np.ndarray | None = None
            ) -> tuple[list[int], list[int]]:
    """The compiled kernel's own bank (interpreted here: same function, same operations)."""
    M = len(g.freq_hz)
    nmax = int(g.n_samples.max())
    tab = dft_table(g)

    def new_bank():
        st = [np.zeros((1, M)), np.zeros((1, M)), np.ones((1, M)), np.zeros((1, M)),
              np.zeros((1, M), np.int64), np.zeros(1, np.int64), np.zeros((1, 2 * nmax))]
        aux = np.zeros((1, DFT_AUX_ROWS, M))
        return lambda v, yv: _dft_update(0, v, yv, *st, nmax, g.w_re, g.w_im, g.wn_re, g.wn_im,
                                         g.n_samples, tab, g.min_count, False, aux)

    return _first_identification(r, new_bank, y)


def _same_as_reference_and_kernel(r: np.ndarray, g: DftGrid, y: np.ndarray | None = None):
    """The numpy bank's final state over r (and rod positions y), after checking that the
    kernel's bank and the direct-sum reference identify every row at the same step in the
    same bin."""
    st = _run(r, g, y)
    ref_s, ref_b = _reference(r, g, y)
    ker_s, ker_b = _kernel(r, g, y)
    np.testing.assert_array_equal(st.id_step, ref_s)
    np.testing.assert_array_equal(st.id_bin, ref_b)
    np.testing.assert_array_equal(st.id_step, ker_s)
    np.testing.assert_array_equal(st.id_bin, ker_b)
    return st


def _slow_ofcs(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Slow OFC-like residuals: 8 mm sinusoids at 0.2-0.9 Hz, 8 phases, with 0/10/20 % third
    harmonic, a drift of 1.5 mm/s and the generator's start from 0 (pole a = 30 1/s) -- the
    shapes measured on closed-loop solid OFCs (the control law's reaction)."""
    t = np.arange(n) * TS
    rows, fs, h3s = [], [], []
    for f in (0.2, 0.27, 0.45, 0.9):
        for ph in np.linspace(0, 2 * np.pi, 8, endpoint=False):
            for h3 in (0.0, 0.1, 0.2):
                x = 8.0 * np.sin(2 * np.pi * f * t + ph) + 8.0 * h3 * np.sin(
                    3 * (2 * np.pi * f * t + ph)) + 1.5 * t
                rows.append(x - x[0] * np.exp(-30.0 * t))
                fs.append(f)
                h3s.append(h3)
    return np.array(rows), np.array(fs), np.array(h3s)


@pytest.mark.parametrize("lam,lam_c", [(0.5, 0.0), (1.0, 0.0), (2.0, 0.0), (1.0, 0.4),
                                       (2.0, 2.0)])
def test_bank_equals_direct_sum_reference_and_kernel(lam: float, lam_c: float) -> None:
    """Random mixtures (a band sinusoid, a slower one, a ramp, noise) and slow OFC-like
    residuals: the numpy bank, the kernel's bank and the direct-sum reference identify at the
    same step in the same bin, with the confirmed bins' factor lambda_c too."""
    g = _grid(dominance=lam, dominance_confirmed=lam_c)
    rng = np.random.default_rng(3)
    n = 700
    t = np.arange(n) * TS
    rows = []
    for _ in range(24):
        f1, f2 = np.exp(rng.uniform(np.log(0.3), np.log(9.0), 2))
        a1, a2 = rng.uniform(0.5, 4.0, 2)
        x = (a1 * np.sin(2 * np.pi * f1 * t + rng.uniform(0, 6.3))
             + a2 * np.sin(2 * np.pi * 0.3 * f2 * t + rng.uniform(0, 6.3))
             + rng.uniform(-1, 1) * t + 0.05 * rng.standard_normal(n))
        rows.append(x)
    slow, f, _ = _slow_ofcs(n)
    r = np.concatenate([np.array(rows), slow[f >= 0.45][::3]])
    st = _same_as_reference_and_kernel(r, g)
    assert st.identified.sum() >= 20  # the comparison is not vacuous
    # from lambda = 1 the test acts: without it, some of these identify earlier or elsewhere
    st0 = _run(r, _grid())
    assert lam < 1.0 or np.any((st0.id_step != st.id_step) | (st0.id_bin != st.id_bin))
    if lam_c > 0.0:  # and lambda_c acts on confirmed bins: the waiver gives other results
        stw = _run(r, _grid(dominance=lam))
        assert np.any((stw.id_step != st.id_step) | (stw.id_bin != st.id_bin))


def stationary_sinusoids(g: DftGrid) -> tuple[np.ndarray, np.ndarray]:
    """Unit-phase grid of stationary sinusoids started with the bank: 60 log-spaced
    frequencies over the band x 12 phases x amplitudes 1.3, 3, 10 A_id, two of the longest
    windows long; rows (B, T) and their frequencies (B,)."""
    freqs = np.geomspace(g.covered_min_hz, 10.0, 60)
    phases = np.linspace(0.0, 2 * np.pi, 12, endpoint=False)
    n = 2 * int(g.n_samples.max()) + 5
    f, p, a = (v.ravel() for v in np.meshgrid(freqs, phases, np.array([1.3, 3.0, 10.0]) * A_ID,
                                              indexing="ij"))
    t = np.arange(n) * TS
    return a[:, None] * np.sin(2 * np.pi * f[:, None] * t + p[:, None]), f


def test_stationary_sinusoids_right_bin_and_delay() -> None:
    """60 log-spaced frequencies over the band, 12 phases, 1.3-10 A_id, lambda = 1: all
    identified in the right bin, within 2.36 periods of f (without the test: 2.00); a tone
    within ~15 % above a lower bin edge may wait for a second window of its bin (14 % of
    these runs)."""
    g = _grid(dominance=1.0)
    r, f = stationary_sinusoids(g)
    st = _run(r, g)
    lo, hi = bin_of_frequency(g, f)
    assert st.identified.all()
    assert np.all((st.id_bin == lo) | (st.id_bin == hi))
    periods = (st.id_step + 1) * TS * f
    assert periods.max() <= 2.36
    first = st.id_step == g.n_samples[st.id_bin] - 1
    assert 0.80 <= first.mean() < 1.0
    # the deferred ones lie just above a lower edge of their bin (or within the edge
    # tolerance GATE_MARGIN below it)
    rel = f[~first] / g.lower_hz[st.id_bin[~first]]
    assert np.all((rel >= 1.0 - GATE_MARGIN) & (rel <= 1.2))


def test_slow_ofcs_with_harmonics_and_drift() -> None:
    """Without the test a short, higher bin names most slow OFCs that carry a third harmonic
    (measured 16 % right); with lambda = 1, 88 % right (56 of 64: the misses are 0.27 Hz with
    20 % harmonic, named after the confirmation of a second window); pure ones stay right."""
    r, f, h3 = _slow_ofcs(2000)
    g0, g1 = _grid(), _grid(dominance=1.0)
    lo, hi = bin_of_frequency(g0, f)
    st0 = _run(r, g0)
    ok0 = (st0.id_bin == lo) | (st0.id_bin == hi)
    st1 = _run(r, g1)
    ok1 = st1.identified & ((st1.id_bin == lo) | (st1.id_bin == hi))
    harm = h3 > 0
    assert ok0[~harm].all() and ok1[~harm].all()
    assert ok0[harm].mean() <= 0.2
    assert ok1[harm].mean() >= 0.85


def test_dominance_confirmed_bounds(tmp_path) -> None:
    """lambda_c lies in [0, lambda]; an FDD file with more is one line naming the key."""
    from clearance.config import CONFIG_DIR
    from clearance.errors import ConfigError
    from clearance.fdd.params import load_fdd

    assert _grid(dominance=1.0, dominance_confirmed=0.4).dominance_confirmed == 0.4
    for bad in (-0.1, 1.5, float("nan")):
        with pytest.raises(RangeError, match=r"\[dft_dominance_confirmed\]"):
            _grid(dominance=1.0, dominance_confirmed=bad)
    lines = (CONFIG_DIR / "fdd.toml").read_text(encoding="utf-8").split("[cleared]")[0]
    lines = [ln for ln in lines.splitlines() if not ln.startswith("dft_dominance")]
    bad = tmp_path / "fdd.toml"
    bad.write_text("\n".join(lines + ["dft_dominance = 0.5", "dft_dominance_confirmed = 0.6"]),
                   encoding="utf-8")
    with pytest.raises(ConfigError, match=r"fdd\.dft_dominance_confirmed.*exceeds"):
        load_fdd(bad)


def test_dominance_key_bounds() -> None:
    assert _grid().dominance == 0.0
    assert _grid(identification="paper", dominance=1.0).dominance == 0.0  # selective only
    for bad in (-1.0, float("nan"), float("inf")):
        with pytest.raises(RangeError, match=r"\[dft_dominance\]"):
            _grid(dominance=bad)


def test_outer_band_edges_reference_and_kernel() -> None:
    """Tones beyond the band's outer edges, within OUTER_GATE_MARGIN (below the lowest bin's
    lower edge and above 10 Hz): the numpy bank, the kernel and the direct-sum reference agree
    (the reference once widened those edges by GATE_MARGIN only), and the tones inside the
    margin are identified in the outer bins."""
    from clearance.fdd.dft import OUTER_GATE_MARGIN

    g = _grid(dominance=1.0, dominance_confirmed=0.4)
    lo_edge, hi_edge = float(g.lower_hz[-1]), float(g.upper_hz[0])
    f = np.array([lo_edge * (1 - 0.6 * OUTER_GATE_MARGIN), lo_edge * (1 - 0.3 * OUTER_GATE_MARGIN),
                  hi_edge * (1 + 0.3 * OUTER_GATE_MARGIN), hi_edge * (1 + 0.6 * OUTER_GATE_MARGIN)])
    ph = np.linspace(0, 2 * np.pi, 3, endpoint=False)
    ff, pp = (v.ravel() for v in np.meshgrid(f, ph, indexing="ij"))
    n = 2 * int(g.n_samples.max()) + 5
    t = np.arange(n) * TS
    r = 3.0 * A_ID * np.sin(2 * np.pi * ff[:, None] * t + pp[:, None])
    st = _same_as_reference_and_kernel(r, g)
    outer = np.where(ff < 1.0, len(g.freq_hz) - 1, 0)
    assert st.identified.all() and np.array_equal(st.id_bin, outer)
