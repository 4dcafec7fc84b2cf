"""scripts/identification_replay.py: the selective rule, window by window, against the compiled
kernel's recursive bank on closed-loop runs.

The replay computes every window's mean-removed DFT as a matrix product with the DFT basis and
the gate from cumulative sums, an implementation independent of the kernel's recursion
(``clearance/fdd/dft.py``, ``clearance/simulation/kernel.py``), and must name the same bin at
the same step on every run: the shipped rule (lower-bin dominance 1.0 / 0.4) and the rule
without the dominance test, on solid and liquid OFCs of the cruise band class in turbulence,
where the dominance test, the gate and the confirmation all decide some runs.  The kernel's
decisions are exact integers (step, bin), so the comparison is exact; the two sums differ in
round-off only, which could flip a decision only within ~1e-12 of a threshold.
"""

from __future__ import annotations

import numpy as np
import pytest

from clearance.fdd.dft import dft_grid_from_params
from clearance.fdd.params import load_fdd
from clearance.simulation.plant import load_plant
from tests.helpers import load_script

replay_mod = load_script("identification_replay")


@pytest.fixture(scope="module")
def runs():
    plant = load_plant()
    # the rule on restart windows that Rule() describes (shipped before 2026-12-25; the
    # staggered windows of the shipped file are tests/fdd/test_dft_hop.py's)
    fdd = load_fdd()._replace(threshold=0.71, dft_hop=1, dft_first_deferral=0.0,
                              dft_rod_veto=0.0)
    out = {}
    for kind, seed in (("solid", 5), ("liquid", 6)):
        batch = replay_mod._batch(kind, 40, seed, 1.0)
        out[kind, "shipped"] = replay_mod.record(batch, plant, fdd)
        off = fdd._replace(dft_dominance=0.0, dft_dominance_confirmed=0.0, dft_rod_veto=0.0)
        out[kind, "off"] = replay_mod.record(batch, plant, off)
    return out, dft_grid_from_params(fdd)


@pytest.mark.parametrize("kind", ["solid", "liquid"])
def test_replay_names_the_kernels_bin_at_the_kernels_step(runs, kind):
    traces, grid = runs
    for rule, key in ((replay_mod.RESTART, "shipped"),
                      (replay_mod.Rule(0.0, 0.0), "off")):
        tr = traces[kind, key]
        step, b = replay_mod.replay(tr, grid, rule)
        assert (b >= 0).sum() >= 35  # nearly every run is identified
        np.testing.assert_array_equal(b, tr["id_bin"], err_msg=f"{kind}, {key}")
        np.testing.assert_array_equal(step, tr["id_step"], err_msg=f"{kind}, {key}")
    # the dominance test decides some of these runs (else the comparison shows little)
    if kind == "solid":
        assert (traces[kind, "shipped"]["id_step"] != traces[kind, "off"]["id_step"]).any()


def test_replay_is_not_blind_to_the_rule(runs):
    """A replay with another rule than the simulated one disagrees somewhere: the test above
    can fail."""
    traces, grid = runs
    tr = traces["solid", "shipped"]
    step, b = replay_mod.replay(tr, grid, replay_mod.Rule(0.0, 0.0))
    assert ((step != tr["id_step"]) | (b != tr["id_bin"])).any()


@pytest.mark.parametrize("name", ["solid-1p5hz.toml", "liquid-0p5hz.toml"])
def test_window_table_shows_the_window_that_identified(name, capsys):
    """``--scenario``: the printed window ends line up with the bank's windows: the window of
    the identified bin that ends at the identification step passes the amplitude test and its
    gate reads a frequency inside the bin (widened by the 2 % of a shared edge)."""
    import re

    from clearance.config import CHECKOUT

    replay_mod.windows(CHECKOUT / "configs" / "scenarios" / name, n_windows=64)
    out = capsys.readouterr().out.splitlines()
    head = re.search(r"identified ([\d.]+) s in bin (\d+)", out[0])
    assert head, out[0]
    t_id, b = float(head.group(1)), int(head.group(2))
    grid = dft_grid_from_params(load_fdd())
    start = out.index(next(ln for ln in out if ln.startswith(f"bin {b}:")))
    rows = []
    for ln in out[start + 1:]:
        if not ln.startswith("  window"):
            break
        rows.append(ln)
    row = next(ln for ln in rows if f"ends {t_id:6.2f} s" in ln)
    amp = float(re.search(r"amplitude\s+([\d.]+)", row).group(1))
    f_gate = float(re.search(r"gate\s+([\d.]+) Hz", row).group(1))
    assert amp > 1.0
    assert 0.98 * grid.lower_hz[b] <= f_gate <= 1.02 * grid.upper_hz[b], row


@pytest.mark.parametrize("order", [2, 3])
def test_gate_variants_read_a_sinusoid_under_a_drift(order):
    """The replay's gate of either difference order reads a sinusoid's frequency exactly
    (P/Q = 2 cos(2 pi f L Ts), an analytic identity for any linear filter of a sinusoid)
    under the drift that order removes (a ramp for 2, a quadratic for 3), and a third order
    gate does so where the second order's is pulled off by the quadratic."""
    fdd = load_fdd()
    ts, n, lag = fdd.ts_s, 160, 20  # the 1.875 Hz bin's window, lag N/8
    k = np.arange(4 * n)
    f = 1.7
    t = k * ts
    x = np.sin(2 * np.pi * f * t + 0.4) + 0.3 + 0.8 * t + (1.5 * t * t if order == 3 else 0.0)
    c = np.concatenate([np.zeros(8 * lag), np.cumsum(x)])[None, :]
    pp, qq, nt = replay_mod._gate_sums(c, 8 * lag, 4, n, lag, order)
    assert nt[0, 0] == n - (order + 3) * lag and (nt[0, 1:] == n).all()
    np.testing.assert_allclose(pp / qq, 2 * np.cos(2 * np.pi * f * lag * ts), rtol=0,
                               atol=1e-9)
    if order == 3:  # the shipped second difference does not remove the quadratic
        pp2, qq2, _ = replay_mod._gate_sums(c, 8 * lag, 4, n, lag, 2)
        assert np.abs(pp2 / qq2 - 2 * np.cos(2 * np.pi * f * lag * ts)).max() > 1e-3


def test_gate_with_history_uses_every_term_of_a_first_window():
    """With ``gate_history`` the gate's taps reach before the bank start: a sinusoid that
    was there before it gives all N terms of a first window (not N - 5L) and still reads
    P/Q = 2 cos(2 pi f L Ts); with the history zeroed (the shipped bank) the same sums over
    all N terms would see the zeros and read another frequency."""
    fdd = load_fdd()
    ts, n, lag = fdd.ts_s, 160, 27  # the 1.875 Hz bin's window, lag round(N/6)
    h = 5 * lag + 1
    f = 2.2
    t = (np.arange(h + 2 * n) - h) * ts
    x = np.sin(2 * np.pi * f * t + 1.1) + 0.5 * t
    c = np.cumsum(x)[None, :]
    pp, qq, nt = replay_mod._gate_sums(c, h, 2, n, lag, 2, history=True)
    assert (nt == n).all()
    np.testing.assert_allclose(pp / qq, 2 * np.cos(2 * np.pi * f * lag * ts), rtol=0,
                               atol=1e-9)
    zeroed = np.cumsum(np.where(t < 0, 0.0, x))[None, :]
    pz, qz, _ = replay_mod._gate_sums(zeroed, h, 2, n, lag, 2, history=True)
    assert abs(pz[0, 0] / qz[0, 0] - 2 * np.cos(2 * np.pi * f * lag * ts)) > 1e-2
    ps, qs, ns = replay_mod._gate_sums(zeroed, h, 2, n, lag, 2)  # shipped: no history terms
    assert ns[0, 0] == n - 5 * lag
    np.testing.assert_allclose(ps / qs, 2 * np.cos(2 * np.pi * f * lag * ts), atol=1e-9)



@pytest.mark.parametrize("kind", ["solid", "liquid"])
def test_overlapping_replay_with_one_window_per_n_is_the_shipped_rule(runs, kind):
    """:func:`replay_overlapping` (cumulative sums over the run, its own window indexing,
    dominance and neighbour bookkeeping) with ``hop = 1`` names the kernel's bin at the
    kernel's step on every run, with and without the dominance test; with the rod veto it
    names what :func:`replay`'s veto names."""
    traces, grid = runs
    for rule, key in ((replay_mod.Rule(), "shipped"), (replay_mod.Rule(0.0, 0.0), "off")):
        tr = traces[kind, key]
        step, b = replay_mod.replay_overlapping(tr, grid, rule)
        np.testing.assert_array_equal(b, tr["id_bin"], err_msg=f"{kind}, {key}")
        np.testing.assert_array_equal(step, tr["id_step"], err_msg=f"{kind}, {key}")
    veto = replay_mod.Rule(gate="veto", veto_abs=0.0)
    tr = traces[kind, "shipped"]
    s1, b1 = replay_mod.replay(tr, grid, veto)
    s2, b2 = replay_mod.replay_overlapping(tr, grid, veto)
    np.testing.assert_array_equal(b1, b2)
    np.testing.assert_array_equal(s1, s2)


def test_overlapping_windows_name_at_their_own_window_ends(runs):
    """With ``hop = 4`` every identification lies at the end of a window of the named bin,
    ``N - 1 + i N/4`` samples after the alarm, some of them between the restart windows'
    ends (else the hop changed nothing), never later than the shipped rule's on these runs
    where both name the same bin; a hop that does not divide every window is refused."""
    traces, grid = runs
    tr = traces["solid", "shipped"]
    step, b = replay_mod.replay_overlapping(tr, grid, replay_mod.Rule(hop=4))
    ident = b >= 0
    assert ident.sum() >= 35
    n = grid.n_samples[b[ident]]
    k = step[ident] - tr["det"][ident]
    assert (k >= n - 1).all() and ((k + 1 - n) % (n // 4) == 0).all()
    assert ((k + 1) % n != 0).any()
    same = ident & (b == tr["id_bin"])
    assert (step[same] <= tr["id_step"][same]).all()
    with pytest.raises(ValueError, match="hop 3"):
        replay_mod.replay_overlapping(tr, grid, replay_mod.Rule(hop=3))
    with pytest.raises(ValueError, match="does not implement"):
        replay_mod.replay_overlapping(tr, grid, replay_mod.Rule(neighbour="ratio"))


def test_first_deferral_waits_in_windows_with_few_gate_terms():
    """A tone 8 % above a bin's lower edge, alone in the residual from the alarm on (the
    dominance test off: it would defer such a tone too): without the first-window deferral
    its bin names it at the end of its first window (whose gate has N - 5L terms, exact for a
    sinusoid); with it, at a later window end shared with the bin below, and still in that
    bin."""
    fdd = load_fdd()
    grid = dft_grid_from_params(fdd)
    ell = 2  # the 1.875 Hz bin, [1.25, 2.5] Hz
    f = grid.lower_hz[ell] * 1.08
    ts, n_steps, det = fdd.ts_s, 1200, 100
    t = np.arange(n_steps + 1) * ts
    on = np.arange(n_steps + 1) >= det
    x = np.where(on, 3.0 * fdd.a_id_mm * np.sin(2 * np.pi * f * t + 0.3), 0.0)[None, :]
    tr = dict(rid=x, rod=x.copy(), det=np.array([det]), n_steps=np.array([n_steps]))
    base = replay_mod.Rule(0.0, 0.0, hop=2, deferral=0.0)
    s0, b0 = replay_mod.replay_overlapping(tr, grid, base)
    s1, b1 = replay_mod.replay_overlapping(tr, grid, base._replace(first_deferral=0.15))
    n = int(grid.n_samples[ell])
    assert b0[0] == ell and s0[0] - det == n - 1
    assert b1[0] == ell and s1[0] > s0[0]
    k = s1[0] - det + 1  # a window end of the bin below: 2 N + j N
    assert k >= 2 * n and k % n == 0
