"""Scenario encoding: vector <-> batch, bounds, integers, the Mach constraint, export."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from clearance.search.space import SearchSpace
from clearance.simulation.scenario import ScenarioBatch
from tests.search.helpers import cruise_spec


def _fields_equal(a: ScenarioBatch, b: ScenarioBatch) -> None:
    for f in dataclasses.fields(ScenarioBatch):
        va, vb = getattr(a, f.name), getattr(b, f.name)
        if isinstance(va, tuple):
            for name, x, y in zip(va._fields, va, vb):
                np.testing.assert_array_equal(x, y, err_msg=f"{f.name}.{name}")
        else:
            np.testing.assert_array_equal(va, vb, err_msg=f.name)


def _sample(space: SearchSpace, n: int, seed: int = 0) -> np.ndarray:
    X = space.from_unit(np.random.default_rng(seed).random((n, space.n_var)))
    return X[space.margin(X) <= 0]


def test_variables_and_fixed(space, fspace):
    assert space.names[:4] == ["flight.vcas_kt", "flight.altitude_ft", "flight.mass_kg",
                               "flight.xcg_frac_mac"]
    for n in ("maneuver.kind", "wind.intensity", "wind.seed"):
        assert space.integrality[space.names.index(n)]
    assert "fault.case" not in space.names and not space.faulty
    assert {"fault.case", "fault.amplitude", "fault.frequency", "fault.phase_deg",
            "fault.onset_s"} <= set(fspace.names)
    assert "wind.intensity" not in fspace.names and fspace.fixed["wind.intensity"] == 0
    # a space over level flight only has no manoeuvre variables
    lv = SearchSpace(cruise_spec(maneuvers=("level",)), space.envelope)
    assert not [n for n in lv.names if n.startswith("maneuver.")]


def _batch_close(a: ScenarioBatch, b: ScenarioBatch) -> None:
    for f in dataclasses.fields(ScenarioBatch):
        va, vb = getattr(a, f.name), getattr(b, f.name)
        for x, y in (zip(va, vb) if isinstance(va, tuple) else [(va, vb)]):
            np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-12, err_msg=f.name)


def test_decode_encode_round_trip(space, fspace):
    for sp in (space, fspace):
        X = _sample(sp, 200)
        b = sp.decode(X)
        assert b.size == X.shape[0]
        X2 = sp.encode(b)
        _batch_close(sp.decode(X2), b)
        # the vector comes back too, except the slots a kind does not use (level: none)
        for j, name in enumerate(sp.names):
            rows = np.ones(len(X), bool)
            if name.startswith("maneuver.p"):
                slot = int(name[-1])
                rows = np.array([slot in sp._slot_keys[sp.spec.maneuvers[int(k)]]
                                 for k in (X[:, sp.names.index("maneuver.kind")])])
            if name in ("fault.amplitude", "fault.frequency"):  # the liquid case is fixed
                rows = b.fault.kind == 2
            np.testing.assert_allclose(X2[rows, j], X[rows, j], rtol=1e-12, atol=1e-9,
                                       err_msg=name)


def test_decode_semantics(space, fspace):
    X = _sample(space, 100, seed=3)
    b = space.decode(X)
    j = space.names.index("wind.intensity")
    np.testing.assert_array_equal(b.wind_intensity, X[:, j].astype(int))
    js = space.names.index("wind.seed")
    np.testing.assert_array_equal(b.wind_seed, X[:, js].astype(np.int64))
    assert space.xu[js] == 2**31 - 1 and len(np.unique(b.wind_seed)) == len(X)
    assert np.all(b.fault.kind == 0) and np.all(b.duration_s == 4.0)
    Xf = _sample(fspace, 100, seed=4)
    bf = fspace.decode(Xf)
    solid = bf.fault.kind == 2
    assert solid.any() and (~solid).any()
    assert np.all((bf.fault.frequency_hz[solid] >= 1.5) & (bf.fault.frequency_hz[solid] <= 7.0))
    np.testing.assert_array_equal(bf.fault.frequency_hz[~solid], 0.5)
    np.testing.assert_array_equal(bf.fault.amplitude_mm[~solid], 1.0)
    # the run holds the window [t_f, t_f + t_detec] (onset <= 2 s) plus 0.5 s
    assert np.all(bf.duration_s >= 2.0 + 3.0 / bf.fault.frequency_hz + 0.5 - 1e-9)


def test_nothing_is_clipped(space):
    X = _sample(space, 2)
    bad = X.copy()
    bad[0, 0] = 400.0  # above vcas_max
    with pytest.raises(ValueError, match="outside"):
        space.decode(bad)
    frac = X.copy()
    frac[0, space.names.index("maneuver.kind")] = 1.5
    with pytest.raises(ValueError, match="integer"):
        space.decode(frac)
    np.testing.assert_array_equal(space.quantize(frac)[0, space.names.index("maneuver.kind")],
                                  2.0)


def test_mach_limit_is_a_constraint(space):
    X = _sample(space, 1)
    hi = X.copy()
    hi[0, 0], hi[0, 1] = 340.0, 39000.0  # M ~ 0.98 > M_MO 0.82: inside the box, outside Π
    assert space.margin(hi)[0] > 0.0
    lo = X.copy()
    lo[0, 0], lo[0, 1] = 250.0, 25000.0
    assert space.margin(lo)[0] <= 0.0
    # decode does not move the point back into Π: the simulator would refuse it
    from clearance.errors import FlightPointError
    from clearance.models.aircraft import check_flight_point

    b = space.decode(hi)
    assert b.vcas_kt[0] == 340.0
    with pytest.raises(FlightPointError):
        check_flight_point(space.envelope, b.vcas_kt, b.altitude_ft, b.mass_kg, b.xcg_frac_mac)


def test_from_unit_integers_equally_likely(space):
    U = np.random.default_rng(1).random((40000, space.n_var))
    X = space.from_unit(U)
    k = X[:, space.names.index("maneuver.kind")]
    counts = np.bincount(k.astype(int))
    assert counts.size == 4 and counts.min() > 0.23 * len(k)
    small = space.integrality & (space.xu - space.xl < 100)  # reachable in 40 000 draws
    assert X[:, small].max(axis=0).tolist() == space.xu[small].tolist()
    assert np.all(X[:, space.integrality] <= space.xu[space.integrality])


def test_scenario_export_is_exact(space, fspace):
    for sp in (space, fspace):
        X = _sample(sp, 30, seed=7)
        for i in range(X.shape[0]):
            s = sp.scenario(X[i], noise_seed=12345 + i)
            got = ScenarioBatch.from_scenarios([s])
            want = SearchSpace.with_noise(sp.decode(X[i:i + 1]), [12345 + i])
            _fields_equal(got, want)
            # and through the TOML text
            from clearance.config import tomllib
            from clearance.simulation.scenario import parse_scenario

            again = ScenarioBatch.from_scenarios([parse_scenario(tomllib.loads(s.to_toml()))])
            _fields_equal(again, want)


def test_with_noise_is_candidate_major(space):
    b = space.decode(_sample(space, 50)[:3])
    r = SearchSpace.with_noise(b, [5, 6])
    assert r.size == 6
    np.testing.assert_array_equal(r.noise_seed, [5, 6, 5, 6, 5, 6])
    np.testing.assert_array_equal(r.vcas_kt, np.repeat(b.vcas_kt, 2))


def test_profile_is_not_searchable(space):
    with pytest.raises(ValueError, match="profile"):
        SearchSpace(cruise_spec(maneuvers=("profile",)), space.envelope)


def test_band_case_amplitude_above_requirement_log_frequency(plant):
    """A band case: frequency searched logarithmically over its range, amplitude in
    [max(lo, A_req(f)), hi] at that frequency; decode -> encode round-trips."""
    from clearance.search.space import FaultCase
    from tests.search.helpers import faulty_spec

    band = FaultCase("solid", (0.15625, 10.0), (0.0, 3.0), (0.15625, 1.0, 10.0),
                     (1.0, 0.8, 2.0))
    point = FaultCase("liquid", (0.5, 0.5), (1.0, 1.0))
    sp = SearchSpace(faulty_spec(faults=(point, band)), plant.envelope)
    assert band.band and not point.band and band.name == "solid-0.15625-10"
    X = _sample(sp, 400, seed=3)
    b = sp.decode(X)
    solid = b.fault.kind == 2
    f, a = b.fault.frequency_hz[solid], b.fault.amplitude_mm[solid]
    assert solid.sum() > 50 and np.all((f >= 0.15625 - 1e-12) & (f <= 10.0 + 1e-12))
    req = np.interp(f, band.a_req_hz, band.a_req_mm)
    assert np.all(a >= req - 1e-12) and np.all(a <= 3.0 + 1e-12)
    np.testing.assert_allclose(band.frequency_of(0.5), np.sqrt(0.15625 * 10.0))  # log scale
    assert np.mean(f < 1.25) > 0.3  # log-uniform, not crowded at the top
    X2 = sp.encode(b)
    _batch_close(sp.decode(X2), b)
    for name in ("fault.amplitude", "fault.frequency"):
        j = sp.names.index(name)
        np.testing.assert_allclose(X2[solid, j], X[solid, j], rtol=1e-12, atol=1e-9)
