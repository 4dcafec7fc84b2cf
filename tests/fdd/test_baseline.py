"""Tests of the in-service style oscillation-counting monitor (docs/design.md §4.4)."""

from __future__ import annotations

import math
import sys

import numpy as np
import pytest
from scipy import signal

from clearance.errors import ConfigError, MissingKeyError, RangeError, UnknownKeyError
from clearance.fdd.baseline import (
    BaselineParams,
    band_centre_hz,
    baseline_detect,
    baseline_filters,
    baseline_flops_per_step,
    baseline_from_table,
    baseline_init,
    baseline_to_toml,
    baseline_update,
    load_baseline,
)
from clearance.fdd.dft import dft_grid_from_params
from clearance.fdd.params import load_fdd
from tests.conftest import A_REF_MM

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

TS = 0.01
FS = 1.0 / TS


@pytest.fixture(scope="module")
def params() -> BaselineParams:
    return load_baseline()


def _butter_bandpass_gain(f_hz: np.ndarray, lo: float, hi: float, order: int) -> np.ndarray:
    """Analytic |H| of the bilinear (pre-warped) Butterworth band-pass at f_hz.

    Analogue prototype ``1/sqrt(1 + Omega^(2N))`` with the low-pass-to-band-pass map
    ``Omega = (w^2 - w0^2)/(w B)`` evaluated at the pre-warped frequencies ``w = tan(pi f Ts)``.
    """
    w = np.tan(np.pi * f_hz * TS)
    w1, w2 = np.tan(np.pi * lo * TS), np.tan(np.pi * hi * TS)
    om = (w * w - w1 * w2) / (w * (w2 - w1))
    return 1.0 / np.sqrt(1.0 + om ** (2 * order))


def _lobes(y: np.ndarray) -> np.ndarray:
    """Signed extreme of each run of constant sign of y (zeros skipped)."""
    y = y[np.abs(y) > 1e-15]
    cuts = np.flatnonzero(np.diff(np.sign(y)) != 0) + 1
    return np.array([seg[np.argmax(np.abs(seg))] for seg in np.split(y, cuts)])


# --------------------------------------------------------------------------------------------
# configuration


def test_default_bands_are_the_dft_grid(params: BaselineParams) -> None:
    g = dft_grid_from_params(load_fdd())
    expected = [*g.upper_hz.tolist(), g.lower_hz[-1]]
    np.testing.assert_allclose(params.band_edges_hz, expected, rtol=1e-15)
    assert params == BaselineParams()  # the shipped file holds the documented defaults
    f = baseline_filters(params, TS)
    assert f.sos.shape == (6, 1, 6)
    np.testing.assert_array_equal(f.timeout_steps, np.round(1.0 / (f.lower_hz * TS)))
    # the threshold lets every oscillation of the requirement's reference amplitude (0.8 mm,
    # tests/campaign/test_a_req.py) be counted in some band
    assert A_REF_MM / math.sqrt(2.0) > params.threshold_mm


def test_config_round_trip(tmp_path, params: BaselineParams) -> None:
    p2 = baseline_from_table(tomllib.loads(baseline_to_toml(params))["baseline"])
    assert p2 == params
    per_band = params._replace(threshold_mm=(0.5, 0.6, 0.7, 0.8, 0.9, 1.0), filter_order=2,
                               confirm_half_periods=5, timeout_factor=1.5)
    path = tmp_path / "b.toml"
    path.write_text(baseline_to_toml(per_band))
    assert load_baseline(path) == per_band
    np.testing.assert_array_equal(baseline_filters(per_band, TS).threshold_mm, per_band[1])


@pytest.mark.parametrize(
    ("text", "exc", "match"),
    [
        ("band_edges_hz=[10.0, 5.0]\nthreshold_mm=0.5\nconfirm_half_period=3\n",
         UnknownKeyError, "did you mean 'confirm_half_periods'"),
        ("band_edges_hz=[10.0, 5.0]\n", MissingKeyError, "threshold_mm"),
        ("band_edges_hz=[5.0, 10.0]\nthreshold_mm=0.5\n", RangeError, "strictly decreasing"),
        ("band_edges_hz=[10.0, 5.0, 2.5]\nthreshold_mm=[0.5]\n", RangeError, "one per band"),
        ("band_edges_hz=[10.0, 5.0]\nthreshold_mm=0.5\ntimeout_factor=0.3\n", RangeError,
         "timeout_factor"),
        ("band_edges_hz=[10.0, 5.0]\nthreshold_mm=0.5\nfilter_order=1.5\n", ConfigError,
         "integer"),
    ],
)
def test_config_errors(tmp_path, text: str, exc: type, match: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text("[baseline]\n" + text)
    with pytest.raises(exc, match=match) as info:
        load_baseline(path)
    assert "bad.toml" in str(info.value)
    with pytest.raises(UnknownKeyError, match="did you mean 'baseline'"):
        path.write_text("[baselin]\n" + text)
        load_baseline(path)


def test_nyquist_is_checked() -> None:
    with pytest.raises(RangeError, match="Nyquist"):
        baseline_filters(BaselineParams(), ts_s=0.1)


# --------------------------------------------------------------------------------------------
# filters


@pytest.mark.parametrize("order", [1, 2])
def test_filter_response(order: int) -> None:
    f = baseline_filters(BaselineParams(filter_order=order), TS)
    freqs = np.geomspace(0.02, 45.0, 400)
    for k in range(len(f.centre_hz)):
        lo, hi, fc = f.lower_hz[k], f.upper_hz[k], f.centre_hz[k]
        _, h = signal.sosfreqz(f.sos[k], worN=np.r_[fc, lo, hi, freqs], fs=FS)
        g = np.abs(h)
        assert g[0] == pytest.approx(1.0, abs=1e-9)  # unit gain at the centre
        np.testing.assert_allclose(g[1:3], 1 / math.sqrt(2.0), rtol=1e-9)  # -3 dB edges
        np.testing.assert_allclose(g[3:], _butter_bandpass_gain(freqs, lo, hi, order),
                                   rtol=1e-7, atol=1e-12)
        # attenuation outside: an octave beyond either edge, at least the analogue value
        _, h_out = signal.sosfreqz(f.sos[k], worN=[hi * 2, lo / 2], fs=FS)
        assert np.all(np.abs(h_out) < {1: 0.29, 2: 0.085}[order])
        # the centre is the maximum of |H|
        _, hf = signal.sosfreqz(f.sos[k], worN=np.linspace(lo, hi, 2001), fs=FS)
        assert np.abs(hf).max() <= 1.0 + 1e-12
    # adjacent bands meet at -3 dB: some band has |H| >= 1/sqrt(2) over the covered band
    inside = freqs[(freqs >= f.lower_hz[-1]) & (freqs <= f.upper_hz[0])]
    best = np.max([np.abs(signal.sosfreqz(s, worN=inside, fs=FS)[1]) for s in f.sos], axis=0)
    assert best.min() >= 1 / math.sqrt(2.0) - 1e-9


def test_band_centre_formula() -> None:
    # analogue limit (Ts -> 0): the geometric mean of the edges
    assert band_centre_hz(1.0, 2.0, 1e-6) == pytest.approx(math.sqrt(2.0), rel=1e-9)
    f = baseline_filters(BaselineParams(), TS)
    assert np.all((f.centre_hz > f.lower_hz) & (f.centre_hz < f.upper_hz))


# --------------------------------------------------------------------------------------------
# detection


def test_sinusoid_at_band_centre_detected_in_its_band(params: BaselineParams) -> None:
    """Amplitude 2A at each band centre, starting at t0 with 4 phases.

    Bound: the filtered amplitude 2A|H| = 2A exceeds A once the output has built up (within a
    period of the onset for these octave bands), the first crossing follows within half a
    period and N_conf - 1 more crossings come every half period, so the delay is at most
    (N_conf/2 + 1) periods of the centre; it is at least (N_conf - 1)/2 periods.
    """
    f = baseline_filters(params, TS)
    a = 2.0 * params.threshold_mm
    n_conf = params.confirm_half_periods
    t0 = 1.0
    t = np.arange(int(60.0 / TS)) * TS
    phases = np.linspace(0.0, 2 * np.pi, 4, endpoint=False)
    rows, band, fc = [], [], []
    for k, fk in enumerate(f.centre_hz):
        for ph in phases:
            rows.append(np.where(t >= t0, a * np.sin(2 * np.pi * fk * (t - t0) + ph), 0.0))
            band.append(k)
            fc.append(fk)
    res = baseline_detect(np.array(rows), TS, params)
    assert res.detected.all()
    np.testing.assert_array_equal(res.band, band)
    np.testing.assert_allclose(res.band_freq_hz, fc, rtol=1e-15)
    periods = (res.detect_step * TS - t0) * np.array(fc)
    assert periods.max() <= n_conf / 2 + 1.0
    assert periods.min() >= (n_conf - 1) / 2


def test_white_noise_never_triggers(params: BaselineParams) -> None:
    rng = np.random.default_rng(20240601)
    r = rng.normal(0.0, 0.05, size=(6, int(60.0 / TS)))  # 6 seeds' worth, 60 s each
    res = baseline_detect(r, TS, params)
    assert not res.detected.any()
    np.testing.assert_array_equal(res.detect_step, -1)
    np.testing.assert_array_equal(res.band, -1)
    assert np.isnan(res.band_freq_hz).all()


def test_below_threshold_over_gain_is_not_detected(params: BaselineParams) -> None:
    """Steady sinusoids of amplitude c A / max_b |H_b(f)|: never for c = 0.95, always for 1.1."""
    f = baseline_filters(params, TS)
    freqs = np.geomspace(0.16, 9.9, 12)
    gain = np.max([np.abs(signal.sosfreqz(s, worN=freqs, fs=FS)[1]) for s in f.sos], axis=0)
    t = np.arange(int(40.0 / TS)) * TS
    rows = []
    for c in (0.95, 1.1):
        amp = c * params.threshold_mm / gain
        rows += [a * np.sin(2 * np.pi * fr * t + 0.3) for a, fr in zip(amp, freqs)]
    start = int(20.0 / TS)  # skip the onset transient (lowest band: time constant ~2 s)
    res = baseline_detect(np.array(rows), TS, params, start_step=start)
    n = len(freqs)
    assert not res.detected[:n].any()
    assert res.detected[n:].all()
    assert (res.detect_step[n:] >= start).all()


def _step_and_impulse_lobes(params: BaselineParams) -> tuple[np.ndarray, np.ndarray]:
    """Lobes (n_bands, 3) of the step and unit-sample responses, from the (b, a) design."""
    edges = params.band_edges_hz
    steps, imps = [], []
    for hi, lo in zip(edges[:-1], edges[1:]):
        b, a = signal.butter(params.filter_order, [lo, hi], btype="band", fs=FS)
        n = int(8.0 / lo / TS)
        _, (ys,) = signal.dstep((b, a, TS), n=n)
        _, (yi,) = signal.dimpulse((b, a, TS), n=n)
        steps.append(_lobes(ys.ravel())[:3])
        imps.append(_lobes(yi.ravel())[:3])
    return np.abs(np.array(steps)), np.abs(np.array(imps))


def test_isolated_step_and_spike(params: BaselineParams) -> None:
    """A step/spike is confirmed only if the N_conf-th lobe of its ringing exceeds A."""
    assert params.confirm_half_periods == 3
    step_l, imp_l = _step_and_impulse_lobes(params)
    a = params.threshold_mm
    h_step = a / step_l[:, 2].max()
    h_spike = a / imp_l[:, 2].max()
    assert 12.0 < h_step < 15.0 and 13.0 < h_spike < 16.0  # the values quoted in the docs
    t_n = int(20.0 / TS)
    i0 = 100
    rows = []
    for c in (0.95, 1.05):
        step = np.zeros(t_n)
        step[i0:] = c * h_step
        spike = np.zeros(t_n)
        spike[i0] = -c * h_spike
        rows += [step, spike]
    res = baseline_detect(np.array(rows), TS, params)
    np.testing.assert_array_equal(res.detected, [False, False, True, True])
    # a step of ordinary size: one crossing per band at most, never confirmed
    small = np.zeros((1, t_n))
    small[0, i0:] = 5.0
    assert not baseline_detect(small, TS, params).detected.any()


def test_time_out_separates_isolated_spikes(params: BaselineParams) -> None:
    """Spikes of alternating sign whose response crosses +-A once each (top band only).

    Within the time-out they are counted as successive half periods; further apart, every
    spike restarts the counter and the train is never confirmed.
    """
    f = baseline_filters(params, TS)
    _, imp_l = _step_and_impulse_lobes(params)
    a = params.threshold_mm
    h = a / math.sqrt(imp_l[0, 0] * imp_l[0, 1])  # top band: lobe 1 above A, lobe 2 below
    assert h * imp_l[0, 1] < a < h * imp_l[0, 0] and (h * imp_l[1:, 0] < a).all()
    tout = int(f.timeout_steps[0])
    spacings = [tout - 5, tout, tout + 1, 2 * tout]
    rows = np.zeros((len(spacings), 1000))
    for j, sp in enumerate(spacings):
        for i in range(8):
            rows[j, 100 + i * sp] = h * (-1) ** i
    res = baseline_detect(rows, TS, params)
    np.testing.assert_array_equal(res.detected, [True, True, False, False])
    np.testing.assert_array_equal(res.band[:2], 0)


def test_per_step_update_matches_batch(params: BaselineParams) -> None:
    rng = np.random.default_rng(7)
    t_n = 2500
    t = np.arange(t_n) * TS
    f = baseline_filters(params, TS)
    b = 8
    fr = rng.uniform(0.2, 9.0, b)
    amp = rng.uniform(0.3, 1.5, b)
    r = amp[:, None] * np.sin(2 * np.pi * fr[:, None] * t) * (t >= rng.uniform(0, 5, b)[:, None])
    r += rng.normal(0.0, 0.05, (b, t_n)) + 0.3  # constant offset: no start transient
    start = rng.integers(0, 300, b)
    ref = baseline_detect(r, TS, params, start_step=start)
    st = baseline_init(b, f, r0=r[:, 0], start_step=start)
    for n in range(t_n):
        baseline_update(st, r[:, n], n, f)
    np.testing.assert_array_equal(st.detected, ref.detected)
    np.testing.assert_array_equal(st.detect_step, ref.detect_step)
    np.testing.assert_array_equal(st.band, ref.band)
    assert ref.detected.any() and not ref.detected.all()
    one_row_chunks = baseline_detect(r, TS, params, start_step=start, max_chunk_elements=1)
    for got, want in zip(one_row_chunks, ref):
        np.testing.assert_array_equal(got, want)
    # the hand-written cascade (transposed direct form II) reproduces scipy's sosfilt
    x = rng.normal(size=(3, 400))
    st2 = baseline_init(3, f, start_step=10**9)  # filters only, no counting
    ys = np.empty((3, 400, len(f.centre_hz)))
    for n in range(400):
        baseline_update(st2, x[:, n], n, f)
        ys[:, n] = st2.y
    for k in range(len(f.centre_hz)):
        np.testing.assert_allclose(ys[:, :, k], signal.sosfilt(f.sos[k], x, axis=-1),
                                   rtol=1e-12, atol=1e-15)


# --------------------------------------------------------------------------------------------
# cost


def test_flop_count(params: BaselineParams) -> None:
    # one band, 2nd-order band-pass (prototype order 1: one section).  Transposed direct form II:
    #   y = b0 x + z1          1 mul + 1 add
    #   z1 = b1 x - a1 y + z2  2 mul + 2 add
    #   z2 = b2 x - a2 y       2 mul + 1 add      -> 9
    # counting: y > A, y < -A, sign != last, n - last, > time-out, count += 1, count >= N -> 7
    one = BaselineParams(band_edges_hz=(2.5, 1.25), filter_order=1)
    assert baseline_flops_per_step(one) == 16
    assert baseline_flops_per_step(params) == 6 * 16 == 96
    assert baseline_flops_per_step(params._replace(filter_order=2)) == 6 * (18 + 7)
