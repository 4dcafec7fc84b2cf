"""Tests of the recursive DFT bank (eq. 18-20) and its frequency grid (eq. 19), the paper's
identification rule (``identification = "paper"``; the selective rule: test_dft_selective.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from clearance.errors import RangeError
from clearance.fdd.dft import (
    DftBankState,
    DftGrid,
    dft_bank_init,
    dft_bank_update,
    dft_grid,
    dft_grid_from_params,
)
from clearance.fdd.params import load_fdd

TS = 0.01
PAPER_FREQ = [7.5, 3.75, 1.875, 0.9375, 0.46875, 0.234375]
PAPER_N = [20, 40, 80, 160, 320, 640]


def _run(
    r: np.ndarray, start: np.ndarray, grid: DftGrid, window: str
) -> tuple[DftBankState, np.ndarray]:
    """Run the bank over r (B, T); return the state and |Y| after every step (T, B, M)."""
    b, n = r.shape
    st = dft_bank_init(b, grid, window)
    mags = np.empty((n, b, len(grid.freq_hz)))
    for i in range(n):
        dft_bank_update(st, r[:, i], start[:, i], i, grid, window)
        mags[i] = np.hypot(st.Y_re, st.Y_im)
    return st, mags


def test_grid_is_the_papers() -> None:
    g = dft_grid(0.15, 10.0, TS, a_id_mm=0.1, j_n=2 / math.pi)
    np.testing.assert_allclose(g.freq_hz, PAPER_FREQ, rtol=1e-14)
    np.testing.assert_array_equal(g.n_samples, PAPER_N)
    np.testing.assert_allclose(g.upper_hz, [10, 5, 2.5, 1.25, 0.625, 0.3125], rtol=1e-14)
    np.testing.assert_allclose(g.lower_hz[:-1], g.upper_hz[1:], rtol=1e-15)  # contiguous bins
    np.testing.assert_allclose(g.upper_hz - g.lower_hz, 1 / (g.n_samples * TS), rtol=1e-14)
    np.testing.assert_allclose(g.freq_hz * g.n_samples * TS, 1.5, rtol=1e-14)
    assert g.covered_min_hz == pytest.approx(0.15625, rel=1e-15) and g.covered_min_hz > 0.15
    np.testing.assert_allclose(g.threshold_mm, 0.1 * g.n_samples / 2 * 2 / math.pi, rtol=1e-15)
    np.testing.assert_allclose(g.w_re + 1j * g.w_im, np.exp(-2j * np.pi * g.freq_hz * TS))
    np.testing.assert_allclose(g.wn_re + 1j * g.wn_im, -1.0, atol=1e-12)
    assert dft_grid_from_params(load_fdd()).freq_hz.tolist() == g.freq_hz.tolist()


def test_strict_grid_covers_f_min() -> None:
    g = dft_grid(0.15, 10.0, TS, 0.1, strict=True)
    assert len(g.freq_hz) == 7 and g.covered_min_hz <= 0.15
    assert g.n_samples[-1] == 1280
    g1 = dft_grid(9.0, 10.0, TS, 0.1)  # narrow band: one bin
    assert len(g1.freq_hz) == 1 and g1.freq_hz[0] == 7.5
    assert len(dft_grid(0.15625, 10.0, TS, 0.1, strict=True).freq_hz) == 6  # exact power of 2


@pytest.mark.parametrize(
    ("args", "key"),
    [
        ((10.0, 10.0, TS, 0.1), "f_min_hz"),
        ((0.2, 0.15, TS, 0.1), "f_min_hz"),
        ((0.15, 50.0, TS, 0.1), "f_max_hz"),  # Nyquist
        ((0.15, 9.0, TS, 0.1), "f_max_hz"),  # 2/(f_max Ts) = 22.2
        ((0.15, 10.0, 0.0, 0.1), "ts_s"),
        ((0.15, 10.0, TS, -1.0), "a_id_mm"),
        ((1e-7, 10.0, TS, 0.1), "f_min_hz"),  # window too long
    ],
)
def test_grid_validation(args: tuple, key: str) -> None:
    with pytest.raises(RangeError, match=rf"\[{key}\]"):
        dft_grid(*args)


@pytest.mark.parametrize("window", ["restart", "sliding"])
def test_bank_against_fft(window: str) -> None:
    """After N samples, |Y| = |fft(segment, 2N)[3]| (f_c N Ts = 1.5: FFT bin 3 of 2N points is
    the bin centre), for each bin; restart: first and second windows; sliding: every window."""
    # huge threshold: never identifies
    grid = dft_grid(0.15, 10.0, TS, a_id_mm=1e9, identification="paper")
    rng = np.random.default_rng(30)
    b, n = 3, 1500
    r = rng.normal(size=(b, n)) + np.sin(2 * np.pi * 0.8 * np.arange(n) * TS)
    t0 = np.array([0, 17, 150])
    start = np.arange(n)[None, :] >= t0[:, None]
    start[2, 400:] = False  # the start condition may drop later: the bank keeps running
    st, mags = _run(r, start, grid, window)
    assert not st.identified.any() and st.active.all()
    np.testing.assert_array_equal(st.start_step, t0)
    for ib in range(b):
        for ell, nn in enumerate(grid.n_samples):
            if window == "restart":
                ends = [t0[ib] + nn - 1, t0[ib] + 2 * nn - 1]
            else:
                ends = range(t0[ib] + nn - 1, n, 37)
            for e in ends:
                if e >= n:
                    continue
                seg = r[ib, e - nn + 1 : e + 1]
                ref = abs(np.fft.fft(seg, n=2 * nn)[3])
                assert mags[e, ib, ell] == pytest.approx(ref, rel=1e-10)


def test_partial_sums_follow_eq18() -> None:
    """Before the window is full, Y_K = sum_{i<K} r_i W^i with the first sample weighted 1."""
    grid = dft_grid(0.15, 10.0, TS, a_id_mm=1e9, identification="paper")
    rng = np.random.default_rng(31)
    r = rng.normal(size=(1, 60))
    st, mags = _run(r, np.ones_like(r, dtype=bool), grid, "restart")
    w = np.exp(-2j * np.pi * grid.freq_hz[1] * TS)
    ref = np.cumsum(r[0, :40] * w ** np.arange(40))
    np.testing.assert_allclose(mags[:40, 0, 1], np.abs(ref), rtol=1e-12)
    assert mags[0, 0, 1] == pytest.approx(abs(r[0, 0]), rel=1e-15)


@pytest.mark.parametrize("window", ["restart", "sliding"])
def test_unit_sinusoid_at_centre_reaches_half_n(window: str) -> None:
    grid = dft_grid(0.15, 10.0, TS, a_id_mm=1e9, identification="paper")
    m = len(grid.freq_hz)
    t = np.arange(700) * TS
    r = np.sin(2 * np.pi * grid.freq_hz[:, None] * t + 0.4)  # scenario l: centre of bin l
    _, mags = _run(r, np.ones_like(r, dtype=bool), grid, window)
    for ell, nn in enumerate(grid.n_samples):
        assert mags[nn - 1, ell, ell] == pytest.approx(nn / 2, rel=1e-10)
    assert m == 6


def test_bin_edges_paper_claim_and_real_sinusoid() -> None:
    """Paper: |X|/(N/2) > 2/pi at a bin edge, for the positive-frequency term of a unit
    sinusoid, (1/2)|sin(dw N Ts/2)/sin(dw Ts/2)| = 1/(2 sin(pi/(2N))).  Checked with the
    analytic signal from two bank runs: Y[cos] + j Y[sin] = 2 x (positive-frequency term).

    For a real sinusoid the image at -f_x adds at most (1/2)/|sin(pi (f_x + f_c) Ts)|:
    |Y_N| >= main - image; worst phase |Y_N| falls to ~0.80 of the threshold.  The best partial
    sum, max over bins and K <= N of |Y_K|/threshold, stays >= 0.95 (module docstring).
    """
    grid = dft_grid(0.15, 10.0, TS, a_id_mm=1e9, identification="paper")
    nmax = int(grid.n_samples.max())
    t = np.arange(nmax) * TS
    thr = grid.n_samples / 2 * (2 / math.pi)
    first_window = np.arange(nmax)[:, None] < grid.n_samples[None, :]  # (T, M)
    phases = np.linspace(0.0, 2 * np.pi, 24, endpoint=False)
    p = len(phases)
    worst_full = 1.0
    for ell, nn in enumerate(grid.n_samples):
        for fx in (grid.lower_hz[ell], grid.upper_hz[ell]):
            arg = 2 * np.pi * fx * t[:, None] + phases
            r = np.concatenate([np.cos(arg), np.sin(arg)], axis=1).T  # (2P, T)
            st, mags = _run(r, np.ones_like(r, dtype=bool), grid, "restart")
            y_win = mags[nn - 1, :, ell]  # |Y_N| of bin ell
            # complex Y_N of bin ell from the FFT (validated against the bank elsewhere)
            y_cplx = np.fft.fft(r[:, :nn], n=2 * nn, axis=1)[:, 3]
            main = np.abs(y_cplx[:p] + 1j * y_cplx[p:]) / 2
            np.testing.assert_allclose(np.abs(y_cplx), y_win, rtol=1e-10)
            np.testing.assert_allclose(main, 1 / (2 * math.sin(math.pi / (2 * nn))), rtol=1e-9)
            assert np.all(main > thr[ell])  # the paper's claim
            image = 0.5 / abs(math.sin(math.pi * (fx + grid.freq_hz[ell]) * TS))
            assert np.all(y_win[:p] >= main - image - 1e-9)
            worst_full = min(worst_full, float(np.min(y_win[:p] / thr[ell])))
            best = np.max(np.where(first_window[:, None, :], mags / thr, 0.0), axis=(0, 2))
            assert np.all(best[:p] >= 0.95), (nn, fx, best[:p].min())
    assert 0.79 < worst_full < 0.81  # real sinusoid, worst phase, full window: below threshold


def test_noise_only_restart_stays_bounded() -> None:
    """White noise (sigma = 1): each restart window is a sum of <= N terms of unit modulus, so
    |Y|^2/(N sigma^2) is ~Exp(1): |Y| <= 6 sqrt(N) (P(exceed) ~ e^-36 per sample).  Without
    restart |Y| would grow like sqrt(t) (expected ~sqrt(10000) = 100 > 6 sqrt(20) = 27)."""
    grid = dft_grid(0.15, 10.0, TS, a_id_mm=1e9, identification="paper")
    rng = np.random.default_rng(32)
    r = rng.normal(size=(1, 10000))
    for window in ("restart", "sliding"):
        st, mags = _run(r, np.ones_like(r, dtype=bool), grid, window)
        assert np.all(mags.max(axis=0) <= 6 * np.sqrt(grid.n_samples))
        assert np.all(st.count[:, :] <= grid.n_samples)
    naive = np.abs(np.cumsum(r[0] * np.exp(-2j * np.pi * grid.freq_hz[0] * TS * np.arange(10000))))
    assert naive.max() > 6 * np.sqrt(grid.n_samples[0])


def _sine_case(amp_mm: float, window: str, min_fill: float = 0.0) -> tuple[DftBankState, DftGrid]:
    p = load_fdd()
    grid = dft_grid_from_params(p._replace(dft_min_fill=min_fill, identification="paper"))
    phases = np.linspace(0.0, 2 * np.pi, 8, endpoint=False)
    n, t0 = 400, 50
    t = np.arange(n) * TS
    r = amp_mm * p.a_id_mm * np.sin(2 * np.pi * 1.5 * (t[None, :] - t0 * TS) + phases[:, None])
    r[:, :t0] = 0.0
    start = np.zeros_like(r, dtype=bool)
    start[:, t0:] = True
    st, _ = _run(r, start, grid, window)
    assert st.identified.all() and not st.active.any()
    assert np.all(st.id_step >= t0)
    assert np.all((st.id_step - t0) * TS <= 3 / 1.5)  # within three periods
    return st, grid


@pytest.mark.parametrize("window", ["restart", "sliding"])
def test_identifies_1p5_hz_within_three_periods(window: str) -> None:
    """1.5 Hz at 2 A_id: identified within 3 periods.  Paper rule (partial sums): mostly by
    the 7.5 / 3.75 Hz bins (quasi-static leakage, module docstring); full windows only
    (min_fill = 1): always in the 1.875 Hz bin, after its N = 80 samples."""
    st, _ = _sine_case(2.0, window)
    assert set(st.id_bin.tolist()) <= {0, 1, 2} and np.any(st.id_bin != 2)
    st, grid = _sine_case(2.0, window, min_fill=1.0)
    assert grid.freq_hz[2] == 1.875
    np.testing.assert_array_equal(st.id_bin, 2)
    np.testing.assert_array_equal(st.id_step - st.start_step, 79)
    # a smaller amplitude (1.2 A_id) is identified in its own bin with the paper's rule too
    st, _ = _sine_case(1.2, window)
    np.testing.assert_array_equal(st.id_bin, 2)


@pytest.mark.parametrize("min_fill", [0.0, 1.0])
def test_constant_residual_leaks_above_1p5_a_id(min_fill: float) -> None:
    """A constant r fires the 7.5 Hz bin iff r > A_id (N/pi)/|sum W^i|max = 1.487 A_id."""
    grid = dft_grid(0.15, 10.0, TS, a_id_mm=0.1, min_fill=min_fill, identification="paper")
    lim = 0.1 * (20 / math.pi) * math.sin(1.5 * math.pi / 20)
    assert lim == pytest.approx(0.1487, abs=1e-4)
    r = np.array([[0.999 * lim], [1.001 * lim]]) * np.ones((2, 2000))
    st, _ = _run(r, np.ones_like(r, dtype=bool), grid, "restart")
    assert st.identified.tolist() == [False, True] and st.id_bin[1] == 0
    # |1 - W^K| = 2 only at K = N (N/3 is not an integer), so both rules fire at K = N = 20
    assert st.id_step[1] == 19


def test_start_stop_semantics_and_tie_break() -> None:
    grid = dft_grid(0.15, 10.0, TS, a_id_mm=1e-3, identification="paper")
    st = dft_bank_init(3, grid)
    # nothing starts while start_mask is false
    dft_bank_update(st, np.ones(3), np.zeros(3, bool), 0, grid)
    assert not st.active.any() and np.all(st.Y_re == 0) and np.all(st.start_step == -1)
    # r = 1 at the start step: |Y| = 1 in every bin, all exceed; largest |Y|/thr = smallest N
    newly = dft_bank_update(st, np.array([1.0, 0.0, 0.0]), np.array([True, True, False]), 5, grid)
    np.testing.assert_array_equal(newly, [True, False, False])
    assert st.id_step[0] == 5 and st.id_bin[0] == 0 and st.identified[0]
    assert st.active.tolist() == [False, True, False]
    y_frozen = st.Y_re[0].copy()
    dft_bank_update(st, np.array([7.0, 0.0, 0.0]), np.ones(3, bool), 6, grid)
    np.testing.assert_array_equal(st.Y_re[0], y_frozen)  # stopped after identification
    assert st.start_step.tolist() == [5, 5, 6]
    with pytest.raises(RangeError):
        dft_bank_update(st, np.zeros(3), np.ones(3, bool), 7, grid, "sliding")
    with pytest.raises(RangeError):
        dft_bank_init(2, grid, "hann")
