"""The selective rule's neighbour decision (``dft_neighbour_rule``, :mod:`clearance.fdd.dft`).

Two neighbouring bins l (upper) and l + 1 (lower) whose full windows pass at the same step --
a window end of the lower bin is always one of the upper bin -- are told apart by the lower
bin's frequency gate (``"gate"``: its ``P/Q`` above or below ``2 cos(2 pi upper_{l+1} L Ts)``)
instead of by their ratios (``"ratio"``).  Checked against the direct-sum reference
(:class:`clearance.simulation.reference.ScalarDftBank`) and the compiled kernel's bank, then for
what it is for: tones next to a shared edge whose harmonics pull the upper bin's gate upwards
(the closed-loop liquid OFCs of ``scripts/identification_replay.py``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from clearance.errors import ConfigError, RangeError
from clearance.fdd.dft import bin_of_frequency, dft_grid_from_params
from clearance.fdd.params import load_fdd
from tests.fdd.test_dft_dominance import _same_as_reference_and_kernel, stationary_sinusoids
from tests.fdd.test_dft_selective import A_ID, TS, _grid, _run


def _near_edges(per_edge_phases: int = 6, seed: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Tones within 4 % of the grid's shared edges (both sides), 1.3-3 A_id, with a third
    harmonic of 0-15 % and white noise of 0.02 A_id; rows (B, T) long enough for two windows
    of the lower bin; their frequencies (B,)."""
    g = _grid()
    rng = np.random.default_rng(seed)
    rows, freqs = [], []
    n_len = 4 * int(g.n_samples[-1])
    t = np.arange(n_len) * TS
    for edge in g.upper_hz[1:]:
        for rel in (-0.04, -0.03, -0.015, -0.005, 0.005, 0.015, 0.03, 0.04):
            f = edge * (1.0 + rel)
            for _ in range(per_edge_phases):
                ph = rng.uniform(0, 2 * np.pi)
                amp = A_ID * rng.uniform(1.3, 3.0)
                h3 = rng.uniform(0.0, 0.15)
                x = amp * (np.sin(2 * np.pi * f * t + ph) + h3 * np.sin(6 * np.pi * f * t + 3 * ph))
                x += 0.02 * A_ID * rng.standard_normal(n_len)
                rows.append(x)
                freqs.append(f)
    return np.array(rows), np.array(freqs)


@pytest.mark.parametrize("lam, lam_c, delta", [(0.0, 0.0, 0.0), (1.0, 0.4, 0.0),
                                               (1.0, 0.4, 0.05), (0.0, 0.0, 0.08)])
def test_bank_equals_direct_sum_reference_and_kernel(lam: float, lam_c: float,
                                                     delta: float) -> None:
    """numpy bank == compiled kernel's bank == direct-sum reference, step and bin, with the
    neighbour decision (with and without the dominance test and the edge deferral)."""
    r, _ = _near_edges(per_edge_phases=1)
    g = _grid(dominance=lam, dominance_confirmed=lam_c, neighbour_rule="gate", deferral=delta)
    assert g.neighbour_gate and g.deferral == delta
    _same_as_reference_and_kernel(r, g)


def test_gate_decides_the_side_of_the_edge() -> None:
    """Where the two rules disagree, the neighbour decision names a bin that contains the
    tone's frequency; and it does disagree (the test can fail both ways)."""
    r, f = _near_edges()
    lo, hi = bin_of_frequency(_grid(), f)
    out = {}
    for rule in ("ratio", "gate"):
        st = _run(r, _grid(dominance=1.0, dominance_confirmed=0.4, neighbour_rule=rule))
        b = st.id_bin
        out[rule] = (st.id_step.copy(), b.copy(), (b >= lo) & (b <= hi) & (b >= 0))
    differ = out["ratio"][1] != out["gate"][1]
    assert differ.sum() >= 5
    assert out["gate"][2][differ].all()
    # the decision takes no time: a pair is decided at the step where both passed
    np.testing.assert_array_equal(out["ratio"][0][differ], out["gate"][0][differ])
    assert (~out["gate"][2]).sum() < (~out["ratio"][2]).sum()


def test_stationary_sinusoids_keep_their_guarantee() -> None:
    """The shipped rule (lambda 1, lambda_c 0.4, neighbours by the gate) on the stationary
    sinusoids of test_dft_dominance (60 log-spaced frequencies over the band, 12 phases,
    1.3-10 A_id): every one identified in its own bin within 2.36 periods of f, as before the
    neighbour decision."""
    g = _grid(dominance=1.0, dominance_confirmed=0.4, neighbour_rule="gate")
    r, f = stationary_sinusoids(g)
    st = _run(r, g)
    lo, hi = bin_of_frequency(g, f)
    assert st.identified.all()
    assert np.all((st.id_bin == lo) | (st.id_bin == hi))
    assert ((st.id_step + 1) * TS * f).max() <= 2.36


def test_edge_deferral_waits_for_the_lower_bin() -> None:
    """With the deferral an upper bin never names a tone whose gate reads it less than delta
    above the bin's lower edge at a window end the lower bin does not share: every
    identification that changes is later, never earlier, and what it replaces was an upper
    bin's identification at such a non-shared window end (an odd number of its windows)."""
    r, f = _near_edges()
    # without the dominance test, which already defers most of these first windows
    g0 = _grid(neighbour_rule="gate")
    g1 = _grid(neighbour_rule="gate", deferral=0.05)
    s0, s1 = _run(r, g0), _run(r, g1)
    moved = (s0.id_step != s1.id_step) | (s0.id_bin != s1.id_bin)
    assert moved.sum() >= 3
    assert np.all(s1.id_step[moved] > s0.id_step[moved])
    # deferred: the bin named without the deferral was an upper bin at a non-shared window end
    b0 = s0.id_bin[moved]
    ends0 = (s0.id_step[moved] + 1) // g0.n_samples[b0]
    assert np.all(b0 < len(g0.freq_hz) - 1) and np.all(ends0 % 2 == 1)
    with pytest.raises(RangeError, match="dft_edge_deferral"):
        _grid(deferral=0.3)


def test_neighbour_rule_key(tmp_path) -> None:
    """The FDD key: "ratio" for files without it, "gate" shipped; anything else is one error
    naming the file and the key."""
    assert _grid().neighbour_gate is False
    assert dft_grid_from_params(load_fdd()).neighbour_gate is True
    assert _grid(identification="paper", neighbour_rule="gate").neighbour_gate is False
    with pytest.raises(RangeError, match="dft_neighbour_rule"):
        _grid(neighbour_rule="edge")
    text = Path(_shipped()).read_text()
    p = tmp_path / "fdd.toml"
    p.write_text(text.replace('dft_neighbour_rule = "gate"', 'dft_neighbour_rule = "gates"'))
    with pytest.raises(ConfigError) as e:
        load_fdd(p)
    msg = str(e.value)
    assert "fdd.dft_neighbour_rule" in msg and str(p) in msg and "gate" in msg
    p.write_text("\n".join(line for line in text.splitlines()
                           if not line.startswith("dft_neighbour_rule")))
    assert load_fdd(p).dft_neighbour_rule == "ratio"


def _shipped() -> str:
    from clearance.config import default_config_path

    return str(default_config_path("fdd.toml"))
