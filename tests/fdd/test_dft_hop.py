"""Staggered windows of the selective rule (``dft_hop``, ``dft_first_deferral``; item 8 of
``clearance/fdd/dft.py``).

References: ``scripts/identification_replay.py``'s :func:`replay_overlapping`, which judges
every window ``[i N/hop, i N/hop + N)`` from cumulative sums over the whole recorded run (no
recursion, no columns, its own dominance and neighbour bookkeeping), and the numpy bank
against the compiled kernel.  Decisions are integers (step, bin), so the comparison is exact;
the sums differ in round-off only (~1e-13 of the signal), which could flip a decision only
that close to a threshold.  The tests can fail: with ``hop = 1`` the replay names other steps.
"""

from __future__ import annotations

import numpy as np
import pytest

from clearance.errors import ClearanceError
from clearance.fdd.dft import (
    bank_columns,
    dft_bank_init,
    dft_bank_update,
    dft_grid_from_params,
)
from clearance.fdd.params import fdd_to_toml, load_fdd
from clearance.simulation.engine import simulate
from clearance.simulation.plant import load_plant
from tests.helpers import load_script

replay_mod = load_script("identification_replay")

HOP = dict(dft_hop=4, dft_rod_veto=0.5, dft_first_deferral=0.25, dft_first_clear=1.5,
           dft_rod_rescue=0.25, dft_first_deferral_rod=0.1)
RULE = replay_mod.Rule(hop=4, gate="veto", veto_k=0.5, veto_abs=0.0, first_deferral=0.25,
                       first_clear=1.5, rescue_k=0.25, first_deferral_y=0.1)


def test_the_shipped_rule_is_the_one_tested_here():
    """The shipped FDD file's staggered-window settings are those tested below, and the
    replay's ``SHIPPED`` rule is :data:`RULE`."""
    p = load_fdd()
    assert {k: getattr(p, k) for k in HOP} == HOP and p.dft_rod_veto_misfit == 1.0
    assert replay_mod.SHIPPED == RULE


@pytest.fixture(scope="module")
def closed_loop():
    plant = load_plant()
    fdd = load_fdd()._replace(threshold=0.71, **HOP)
    out = {}
    for kind, seed in (("solid", 5), ("liquid", 6)):
        batch = replay_mod._batch(kind, 40, seed, 1.0)
        out[kind] = (batch, replay_mod.record(batch, plant, fdd))
    return plant, fdd, out


@pytest.mark.parametrize("kind", ["solid", "liquid"])
def test_kernel_names_the_replays_bin_at_the_replays_step(closed_loop, kind):
    plant, fdd, out = closed_loop
    batch, tr = out[kind]
    grid = dft_grid_from_params(fdd)
    step, b = replay_mod.replay_overlapping(tr, grid, RULE)
    assert (b >= 0).sum() >= 35
    np.testing.assert_array_equal(b, tr["id_bin"])
    np.testing.assert_array_equal(step, tr["id_step"])
    # the hop decides something here: the restart windows alone name other steps
    s1, _ = replay_mod.replay_overlapping(tr, grid, RULE._replace(hop=1))
    assert (s1 != step).any()
    k = step[b >= 0] - tr["det"][b >= 0] + 1 - grid.n_samples[b[b >= 0]]
    assert ((k % (grid.n_samples[b[b >= 0]] // 4)) == 0).all() and (k >= 0).all()


@pytest.mark.parametrize("kind", ["solid", "liquid"])
def test_numpy_bank_equals_kernel(closed_loop, kind):
    plant, fdd, out = closed_loop
    batch, tr = out[kind]
    sub = batch.take(np.arange(12))
    res = simulate(sub, plant, fdd, backend="numpy")
    ident = res.identified
    step = np.where(ident, np.round(res.t_identify_s / fdd.ts_s), -1).astype(np.int64)
    np.testing.assert_array_equal(res.id_bin, tr["id_bin"][:12])
    np.testing.assert_array_equal(step, tr["id_step"][:12])


@pytest.mark.parametrize("f_rel", [0.02, 0.5, 0.98])
def test_sinusoids_are_named_in_their_bin_at_every_phase(f_rel):
    """Stationary sinusoids from the bank start, 1.5-10 A_id, 12 phases, at a bin's lower
    edge, centre and upper edge (relative position ``f_rel`` in the bin, for every bin):
    named in their own bin (or the neighbour across an edge within 2 %), no later than the
    restart windows alone, at a window end of the staggered grid."""
    fdd = load_fdd()._replace(**HOP)
    grid = dft_grid_from_params(fdd)
    one = dft_grid_from_params(fdd._replace(dft_hop=1, dft_first_deferral=0.0,
                                            dft_first_clear=0.0))
    t = np.arange(2600) * fdd.ts_s
    for ell in range(len(grid.freq_hz)):
        f = grid.lower_hz[ell] + f_rel * (grid.upper_hz[ell] - grid.lower_hz[ell])
        amp = np.array([1.5, 3.0, 10.0])[:, None] * fdd.a_id_mm
        ph = np.linspace(0, 2 * np.pi, 12, endpoint=False)[None, :]
        a = (amp * np.ones_like(ph)).ravel()
        p = (ph * np.ones_like(amp)).ravel()
        x = a[:, None] * np.sin(2 * np.pi * f * t[None, :] + p[:, None])
        got = []
        for g in (grid, one):
            st = dft_bank_init(x.shape[0], g)
            for k in range(t.size):
                dft_bank_update(st, x[:, k], np.ones(x.shape[0], bool), k, g, rod=x[:, k])
                if st.identified.all():
                    break
            got.append((st.id_step.copy(), st.id_bin.copy()))
        (s4, b4), (s1, b1) = got
        ok = (b4 == ell) | ((f_rel < 0.5) & (b4 == ell + 1) & (f < grid.upper_hz[min(
            ell + 1, len(grid.freq_hz) - 1)] * 1.02)) | ((f_rel > 0.5) & (b4 == ell - 1))
        assert ok.all(), (ell, f, b4)
        assert (s4 >= 0).all() and (s4 <= s1).all(), (ell, f, s4, s1)
        n = grid.n_samples[b4]
        assert ((s4 + 1 - n) % (n // 4) == 0).all()


def test_columns_and_offsets():
    grid = dft_grid_from_params(load_fdd()._replace(**HOP))
    cols, off = bank_columns(grid)
    assert cols.n_samples.size == 4 * grid.n_samples.size
    np.testing.assert_array_equal(cols.n_samples[:4], [20, 20, 20, 20])
    np.testing.assert_array_equal(off[:8], [0, 5, 10, 15, 0, 10, 20, 30])
    st = dft_bank_init(3, grid)
    assert st.count.shape == (3, 4 * grid.n_samples.size) and (st.count[:, 1] == -5).all()


@pytest.mark.parametrize("edit, key", [
    ({"dft_hop": "3"}, "fdd.dft_hop"),
    ({"dft_hop": "0"}, "fdd.dft_hop"),
    ({"dft_hop": "2.5"}, "fdd.dft_hop"),
    ({"dft_first_deferral": "0.3"}, "fdd.dft_first_deferral"),
    ({"dft_first_clear": "11"}, "fdd.dft_first_clear"),
    ({"dft_first_clear": "-1"}, "fdd.dft_first_clear"),
    ({"dft_first_deferral": "0.0"}, "fdd.dft_first_clear"),
])
def test_bad_keys_name_the_key(tmp_path, edit, key):
    text = fdd_to_toml(load_fdd()._replace(**HOP))
    for k, v in edit.items():
        line = next(ln for ln in text.splitlines() if ln.startswith(f"{k} ="))
        text = text.replace(line, f"{k} = {v}")
    f = tmp_path / "fdd.toml"
    f.write_text(text)
    with pytest.raises(ClearanceError, match=rf"\[{key}\]"):
        load_fdd(f)


def test_hop_needs_the_selective_rule(tmp_path):
    text = fdd_to_toml(load_fdd(None)._replace(dft_hop=2, dft_rod_veto=0.0, dft_first_clear=0.0,
                                               dft_rod_rescue=0.0,
                                               dft_first_deferral_rod=0.0))
    text = text.replace('identification = "selective"', 'identification = "paper"')
    f = tmp_path / "fdd.toml"
    f.write_text(text)
    with pytest.raises(ClearanceError, match=r"\[fdd\.dft_hop\]"):
        load_fdd(f)


def test_round_trip():
    from clearance.config import tomllib
    from clearance.fdd.params import fdd_from_table

    p = load_fdd()._replace(**HOP)

    assert fdd_from_table(tomllib.loads(fdd_to_toml(p))["fdd"]) == p
