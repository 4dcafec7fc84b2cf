"""The frequency-selective identification rule of the DFT bank (``identification =
"selective"``, :mod:`clearance.fdd.dft`) against an independent reference.

The reference decides from the true frequency and ``numpy.fft`` of the same windows: a window of
bin l (samples ``[k N_l, (k+1) N_l)`` after the bank start) identifies iff the true frequency
lies in bin l (edges from the eq. 19 grid; on an edge, both bins) and
``|fft(seg - mean(seg), 2 N_l)[3]| > J_th,freq`` (bin 3 of a 2N-point FFT is the bin centre).
The bank must identify at the first such window end, in that bin.
"""

from __future__ import annotations

import numpy as np
import pytest

from clearance.errors import RangeError
from clearance.fdd.dft import (
    DftGrid,
    bin_of_frequency,
    dft_bank_init,
    dft_bank_update,
    dft_grid,
)

TS = 0.01
A_ID = 0.8


def _grid(**kw) -> DftGrid:
    return dft_grid(0.15, 10.0, TS, A_ID, **kw)


def _run(r: np.ndarray, grid: DftGrid, y: np.ndarray | None = None):
    """Bank started at step 0 over r (B, T) (and rod positions y (B, T), 0 without); the
    final state."""
    b, n = r.shape
    st = dft_bank_init(b, grid)
    on = np.ones(b, bool)
    for i in range(n):
        dft_bank_update(st, r[:, i], on, i, grid, rod=None if y is None else y[:, i])
    return st


def _reference(r: np.ndarray, f_hz: np.ndarray, grid: DftGrid) -> tuple[np.ndarray, np.ndarray]:
    """Expected (id_step, id_bin) of each row of r from numpy.fft of the windows (-1: none)."""
    lo, hi = bin_of_frequency(grid, f_hz)
    b, n = r.shape
    step = np.full(b, -1, np.int64)
    which = np.full(b, -1, np.int64)
    for i in range(b):
        best = (n, -1)
        for ell in {int(lo[i]), int(hi[i])} - {-1}:
            nn = int(grid.n_samples[ell])
            for k in range(n // nn):
                seg = r[i, k * nn:(k + 1) * nn]
                y = abs(np.fft.fft(seg - seg.mean(), n=2 * nn)[3])
                if y > grid.threshold_mm[ell]:
                    end = (k + 1) * nn - 1
                    # two bins closing at the same step: the larger |Y|/J_th,freq
                    if end < best[0] or (end == best[0] and best[1] >= 0 and
                                         y / grid.threshold_mm[ell] > best[2]):
                        best = (end, ell, y / grid.threshold_mm[ell])
                    break
        if best[1] >= 0:
            step[i], which[i] = best[0], best[1]
    return step, which


def _sines(freqs: np.ndarray, phases: np.ndarray, amps: np.ndarray, n: int):
    f, p, a = (v.ravel() for v in np.meshgrid(freqs, phases, amps, indexing="ij"))
    t = np.arange(n) * TS
    return a[:, None] * np.sin(2 * np.pi * f[:, None] * t + p[:, None]), f, a


def _edges_and_centres(grid: DftGrid) -> np.ndarray:
    return np.unique(np.concatenate([grid.freq_hz, grid.lower_hz, grid.upper_hz]))


def test_grid_of_the_selective_rule() -> None:
    g = _grid()
    assert g.selective and not _grid(identification="paper").selective
    np.testing.assert_array_equal(g.min_count, g.n_samples)  # full windows only
    np.testing.assert_array_equal(g.lag, [3, 7, 13, 27, 53, 107])  # round(N/6)
    cy = [np.exp(-2j * np.pi * f * TS * np.arange(nn)).sum()
          for f, nn in zip(g.freq_hz, g.n_samples)]
    np.testing.assert_allclose(g.cy_re + 1j * g.cy_im, cy, rtol=1e-12)
    # the gate: P/Q = 2 cos(2 pi f L Ts) is decreasing over each bin (2 pi f_upper L Ts < pi)
    assert np.all(2 * np.pi * g.upper_hz * g.lag * TS < np.pi)
    assert np.all(g.gate_hi < g.gate_lo)
    with pytest.raises(RangeError, match=r"\[identification\]"):
        _grid(identification="fft")
    with pytest.raises(RangeError, match=r"\[window\]"):
        dft_bank_init(1, g, "sliding")


def test_bin_of_frequency_edges() -> None:
    g = _grid()
    # within GATE_MARGIN (2 %) of a shared edge: both bins; of an outer edge: the outer bin
    lo, hi = bin_of_frequency(g, np.array([10.0, 7.5, 5.0, 4.999, 4.85, 5.15, 0.15625, 0.15,
                                           0.1535, 10.01, 10.3, np.nan]))
    assert lo.tolist() == [0, 0, 0, 0, 1, 0, 5, -1, 5, 0, -1, -1]
    assert hi.tolist() == [0, 0, 1, 1, 1, 0, 5, -1, 5, 0, -1, -1]


@pytest.mark.parametrize("amp", [1.0, 1.3, 2.0, 5.0, 10.0])
def test_sinusoids_at_centres_and_edges_against_fft(amp: float) -> None:
    """Bin centres and edges, 24 phases, 1-10 A_id: the bank identifies exactly when and where
    the FFT reference says (right bin; on an edge one of its two bins)."""
    g = _grid()
    freqs = _edges_and_centres(g)
    phases = np.linspace(0.0, 2 * np.pi, 24, endpoint=False)
    n = 2 * int(g.n_samples.max()) + 5
    r, f, _ = _sines(freqs, phases, np.array([amp * A_ID]), n)
    st = _run(r, g)
    step, which = _reference(r, f, g)
    np.testing.assert_array_equal(st.id_step, step)
    np.testing.assert_array_equal(st.id_bin, which)
    if amp >= 1.3:  # above J_n / min|Y'|/(N/2) = 1.26 A_id (module docstring): always
        assert st.identified.all()
    else:
        assert st.identified.any() and not st.identified.all()


def test_band_all_phases_right_bin_within_own_window() -> None:
    """60 log-spaced frequencies over the covered band, 12 phases, 1.3-10 A_id: every one
    identified in its own bin at the end of that bin's first window (<= 2 periods)."""
    g = _grid()
    freqs = np.geomspace(g.covered_min_hz, 10.0, 60)
    phases = np.linspace(0.0, 2 * np.pi, 12, endpoint=False)
    n = int(g.n_samples.max()) + 5
    r, f, _ = _sines(freqs, phases, np.array([1.3, 3.0, 10.0]) * A_ID, n)
    st = _run(r, g)
    lo, hi = bin_of_frequency(g, f)
    assert st.identified.all()
    assert np.all((st.id_bin == lo) | (st.id_bin == hi))
    np.testing.assert_array_equal(st.id_step, g.n_samples[st.id_bin] - 1)
    assert np.all((st.id_step + 1) * TS * f <= 2.0 + 1e-9)


@pytest.mark.parametrize("amp", [3.0, 10.0, 50.0])
def test_slow_components_and_ramps_are_not_named_higher(amp: float) -> None:
    """Constants, ramps, quadratics and sinusoids below the covered band, far above A_id:
    never identified; a sinusoid in a bin on top of a large ramp and offset: its own bin."""
    g = _grid()
    n = 2 * int(g.n_samples.max())
    t = np.arange(n) * TS
    a = amp * A_ID
    slow = [
        np.full(n, a),                                   # constant
        a * t / t[-1],                                   # ramp
        a * (1.0 - 2.0 * t / t[-1]) + 0.3 * a,           # ramp + offset
        a * (t / t[-1]) ** 2,                            # quadratic
        a * np.sin(2 * np.pi * 0.05 * t + 0.3),          # below the band
        a * np.sin(2 * np.pi * 0.1 * t + 2.0),
        a * np.sin(2 * np.pi * 0.14 * t),
        a * (np.sin(2 * np.pi * 0.08 * t) + t / t[-1]),  # slow sine + ramp
    ]
    st = _run(np.array(slow), g)
    assert not st.identified.any(), st.id_bin
    # the paper's rule (full windows) names most of these as an OFC of a band frequency
    paper = _run(np.array(slow), _grid(identification="paper", min_fill=1.0))
    assert paper.identified.sum() >= 4
    # an OFC in each bin on top of a large ramp and offset: identified in its bin
    ramp = 2.0 * a * t / t[-1] - a
    r = np.array([ramp + 2.0 * A_ID * np.sin(2 * np.pi * fc * t + 1.0) for fc in g.freq_hz])
    st = _run(r, g)
    lo, hi = bin_of_frequency(g, g.freq_hz)
    assert np.all(~st.identified | (st.id_bin == lo))
    assert st.identified.sum() >= len(g.freq_hz) - 1


def test_noise_alone_and_ofc_in_noise() -> None:
    """White residual noise of 0.25 A_id (0.2 mm) alone: no identification in 6 000 samples;
    noise of 0.0625 A_id (0.05 mm, about the residual's sensor-noise level) with a 2 A_id OFC
    at 1.5 Hz (bin 1.875 Hz) or 6 Hz (bin 7.5 Hz) on top: identified, right bin, in the bin's
    first or second window."""
    g = _grid()
    rng = np.random.default_rng(7)
    n = 6000
    t = np.arange(n) * TS
    noise = 0.25 * A_ID * rng.standard_normal((24, n))
    assert not _run(noise[:8], g).identified.any()
    noise *= 0.25
    ph = np.linspace(0, 2 * np.pi, 8, endpoint=False)[:, None]
    sig = np.concatenate([2 * A_ID * np.sin(2 * np.pi * f * t + ph) for f in (1.5, 6.0)])
    st = _run(sig + noise[8:], g)
    assert st.identified.all()
    np.testing.assert_array_equal(st.id_bin, [2] * 8 + [0] * 8)
    assert np.all(st.id_step < 2 * g.n_samples[st.id_bin])


def test_identification_rule_in_fdd_file(tmp_path) -> None:
    """The shipped file uses the selective rule, the paper's file the paper's; a bad rule or
    the selective rule with sliding windows is a one-line error naming the key."""
    from pathlib import Path

    from clearance.errors import ClearanceError
    from clearance.fdd.params import fdd_to_toml, load_fdd

    configs = Path(__file__).resolve().parents[2] / "configs"
    p = load_fdd()
    assert p.identification == "selective"
    assert load_fdd(configs / "fdd-paper.toml").identification == "paper"
    for fields, key in (({"identification": "fft"}, "identification"),
                        ({"window": "sliding"}, "window")):
        text = fdd_to_toml(p)
        for k, v in fields.items():
            old = f'{k} = "{getattr(p, k)}"'
            assert old in text
            text = text.replace(old, f'{k} = "{v}"')
        f = tmp_path / "fdd.toml"
        f.write_text(text)
        with pytest.raises(ClearanceError, match=rf"\[fdd\.{key}\]"):
            load_fdd(f)
    assert load_fdd(configs / "fdd-paper.toml")._replace(window="sliding").window == "sliding"


@pytest.mark.slow
def test_guarantees_of_the_module_docstring() -> None:
    """241 log-spaced frequencies x 24 phases: >= 1.3 A_id always identified in the right bin
    within 2 periods; 1.2 A_id >= 99.9 %, 1.0 A_id >= 98.7 % identified, never a wrong bin."""
    g = _grid()
    freqs = np.geomspace(g.covered_min_hz, 10.0, 241)
    phases = np.linspace(0.0, 2 * np.pi, 24, endpoint=False)
    n = 2 * int(g.n_samples.max()) + 10
    for amps, rate in (([1.3, 1.5, 2.0, 3.0, 5.0, 10.0], 1.0), ([1.2], 0.999), ([1.0], 0.987)):
        r, f, _ = _sines(freqs, phases, np.array(amps) * A_ID, n)
        st = _run(r, g)
        lo, hi = bin_of_frequency(g, f)
        right = (st.id_bin == lo) | (st.id_bin == hi)
        assert np.all(right | ~st.identified)
        assert st.identified.mean() >= rate
        if rate == 1.0:
            assert np.all((st.id_step + 1) * TS * f <= 2.0 + 1e-9)


@pytest.mark.slow
@pytest.mark.parametrize(("sigma_mm", "rate"), [(0.02, 0.995), (0.05, 0.97),
                                                (0.1, 0.9525), (0.2, 0.845)])
def test_right_bin_rate_in_white_noise(sigma_mm: float, rate: float) -> None:
    """400 runs (40 log-spaced frequencies x 10 random phases) per amplitude 1.3, 2, 5 A_id in
    white noise: the right-bin rates of the module docstring."""
    g = _grid()
    rng = np.random.default_rng(1)
    n = 1400
    t = np.arange(n) * TS
    f = np.repeat(np.geomspace(g.covered_min_hz, 10.0, 40), 10)
    lo, hi = bin_of_frequency(g, f)
    for amp in (1.3, 2.0, 5.0):
        ph = rng.uniform(0, 2 * np.pi, f.size)
        r = amp * A_ID * np.sin(2 * np.pi * f[:, None] * t + ph[:, None])
        st = _run(r + sigma_mm * rng.standard_normal(r.shape), g)
        right = st.identified & ((st.id_bin == lo) | (st.id_bin == hi))
        assert right.mean() >= rate, (amp, right.mean())


def test_gate_divisor_sets_the_lag_and_keeps_the_exact_gate() -> None:
    g = _grid(gate_divisor=8.0)
    np.testing.assert_array_equal(g.lag, np.maximum(1, np.round(g.n_samples / 8.0)))
    for bad in (5.0, 21.0, float("nan")):
        with pytest.raises(RangeError, match=r"\[dft_gate_divisor\]"):
            _grid(gate_divisor=bad)
    # the gate stays exact: bin centres and edges, all phases, against the FFT reference
    freqs = _edges_and_centres(g)
    phases = np.linspace(0.0, 2 * np.pi, 12, endpoint=False)
    r, f, _ = _sines(freqs, phases, np.array([2.0 * A_ID]), 2 * int(g.n_samples.max()) + 5)
    st = _run(r, g)
    step, which = _reference(r, f, g)
    np.testing.assert_array_equal(st.id_step, step)
    np.testing.assert_array_equal(st.id_bin, which)
