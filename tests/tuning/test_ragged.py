"""The ragged residual library: its evaluation equals, bit for bit, the former evaluation on
the zero-padded (L, T+1) array; growth in place never disturbs another library; chunking
and the streamed HDF5 storage of a library part."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from clearance._jit import jitted
from clearance.fdd.params import load_fdd
from clearance.simulation.engine import step_counts
from clearance.simulation.kernel import DFT_AUX_ROWS, T_OFFSET, _dft_update
from clearance.simulation.plant import load_plant
from clearance.simulation.scenario import ScenarioBatch
from clearance.tuning import library as LB
from clearance.tuning.library import ResidualLibrary, build_library, evaluate_tunings
from clearance.tuning.runner import chunk_bounds

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "simulation"))
from test_kernel import mixed  # noqa: E402

TUNINGS = np.array([[0.85, 0.8, 0.08], [0.3, 1.9, 0.4], [0.0, 2.0, 5.0], [1.0, 0.0, 1.0],
                    [0.05, 12.0, 6.0], [0.2, 9.0, 3.0]])


@pytest.fixture(scope="module")
def setup():
    plant, fdd = load_plant(), load_fdd()
    b = ScenarioBatch.from_scenarios(mixed(24, duration=8.0))
    # runs of different lengths (6 to 10 s): the former dense array was padded
    b = dataclasses.replace(b, duration_s=6.0 + 0.5 * (np.arange(b.size) % 9))
    case = np.where(b.fault.kind == 0, -1, 0)
    return fdd, build_library(b, case, plant, fdd)


# ---- the former passes over the dense (L, T+1) array, verbatim (the reference) ---------


def _former_stats_loop(residuals, n_steps, n_f, win, e_g, b_d, alpha):
    L = residuals.shape[0]
    P = e_g.shape[0]
    mx = np.full((P, L), -np.inf)
    mw = np.full((P, L), -np.inf)
    for l in prange(L):
        xi = np.zeros(P)
        bx = np.full(P, -np.inf)
        bw = np.full(P, -np.inf)
        nf = n_f[l]
        ne = nf + win[l]
        for m in range(1, n_steps[l] + 1):
            ra = abs(residuals[l, m - 1])
            rn = abs(residuals[l, m])
            inw = (m >= nf) & (m <= ne)
            for p in range(P):
                x = e_g[p] * xi[p] + b_d[p] * ra
                xi[p] = x
                th = x + alpha[p] * rn
                bx[p] = max(bx[p], th)
                if inw:
                    bw[p] = max(bw[p], th)
        for p in range(P):
            mx[p, l] = bx[p]
            mw[p, l] = bw[p]
    return mx, mw


def _former_first_cross_loop(residuals, n_steps, rows, e_g, b_d, alpha, thr):
    K = rows.shape[0]
    P = e_g.shape[0]
    out = np.full((P, K), -1, np.int64)
    for k in prange(K):
        l = rows[k]
        xi = np.zeros(P)
        first = np.full(P, -1, np.int64)
        left = P
        for m in range(1, n_steps[l] + 1):
            ra = abs(residuals[l, m - 1])
            rn = abs(residuals[l, m])
            for p in range(P):
                x = e_g[p] * xi[p] + b_d[p] * ra
                xi[p] = x
                if first[p] < 0 and x + alpha[p] * rn >= thr[p]:
                    first[p] = m
                    left -= 1
            if left == 0:
                break
        for p in range(P):
            out[p, k] = first[p]
    return out


def _former_identify_loop(residuals, rods, keys, n_steps, w_re, w_im, wn_re, wn_im, n_win,
                          tab, min_count, sliding):
    K = keys.shape[0]
    M = n_win.shape[0]
    nmax = 1
    for m in range(M):
        nmax = max(nmax, n_win[m])
    out = np.full(K, -1, np.int64)
    out_bin = np.full(K, -1, np.int64)  # (added: the bin, which the library now returns too)
    for k in prange(K):
        y_re = np.zeros((1, M))
        y_im = np.zeros((1, M))
        s_re = np.ones((1, M))
        s_im = np.zeros((1, M))
        cnt = np.zeros((1, M), np.int64)
        for m in range(M):  # the staggered columns start later (dft_hop)
            cnt[0, m] = -int(tab[T_OFFSET, m])
        n_seen = np.zeros(1, np.int64)
        buf = np.zeros((1, 2 * nmax if tab[1, 0] > 0.5 else (nmax if sliding else 1)))
        aux = np.zeros((1, DFT_AUX_ROWS, M))
        li = keys[k, 0]
        st = keys[k, 1]
        for m1 in range(st, n_steps[li] + 1):
            best = _dft_update(0, residuals[li, m1], rods[li, m1], y_re, y_im, s_re, s_im, cnt,
                               n_seen, buf, nmax, w_re, w_im, wn_re, wn_im, n_win, tab,
                               min_count, sliding, aux)
            if best >= 0:
                out[k] = m1
                out_bin[k] = best
                break
    return out, out_bin


prange = range  # the former loops ran their prange in parallel; serial here (same values)


def _former_evaluation(lib: ResidualLibrary, X, fdd, monkeypatch, **kw):
    """evaluate_tunings with its three compiled passes replaced by the former dense ones
    on ``lib.dense()`` (the zero-padded array the library used to hold; the identification
    pass returns the named bin too)."""
    from clearance.simulation.kernel_driver import bank_arrays

    dense = lib.dense()
    stats = jitted(_former_stats_loop)
    cross = jitted(_former_first_cross_loop)
    ident = jitted(_former_identify_loop)

    def f_stats(values, offsets, n_steps, n_f, win, e_g, b_d, al):
        return stats(dense, n_steps, n_f, win, e_g, b_d, al)

    def f_cross(values, offsets, n_steps, rows, e_g, b_d, al, thr):
        return cross(dense, n_steps, np.asarray(rows, np.int64), e_g, b_d, al,
                     np.asarray(thr, float))

    def f_pairs(values, offsets, rod_offsets, keys, n_steps, g, window):
        rods = np.zeros_like(dense)  # the rod positions the dominance test reads, dense
        for l, o in enumerate(rod_offsets):
            rods[l, :lib.n_steps[l] + 1] = values[o:o + lib.n_steps[l] + 1]
        return ident(dense, rods, keys, np.asarray(n_steps, np.int64), *bank_arrays(g),
                     window == "sliding")

    with monkeypatch.context() as m:
        m.setattr(LB, "_stats", f_stats)
        m.setattr(LB, "_first_cross", f_cross)
        m.setattr(LB, "_identify_pairs", f_pairs)
        return evaluate_tunings(lib, X, fdd, **kw)


def _assert_same(a, b):
    for f in ("J_f", "J_d", "gap", "gap_normalized", "threshold", "theta_det",
              "theta_det_worst", "td_worst", "worst_f", "worst_d", "tdn_worst", "wrong_bins",
              "frequency_error"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)


def _variants(lib: ResidualLibrary) -> dict[str, ResidualLibrary]:
    """The same scenarios held in the ways a tuning run produces: built, grown in place
    (twice, the second beyond the spare capacity), permuted (scattered offsets)."""
    L = lib.size
    perm = np.random.default_rng(5).permutation(L)
    base = ResidualLibrary.from_dense(lib.dense(), lib.n_steps, lib.n_f, lib.win_steps,
                                      lib.t_detec_s, lib.case, lib.ts_s, spare=0.3)
    grown = ResidualLibrary.concatenate([base.take(np.arange(L // 2)),
                                         base.take(np.arange(L // 2, L))])
    grown = ResidualLibrary.concatenate([grown, lib.take(perm[:5])])
    grown = ResidualLibrary.concatenate([grown, lib.take(perm[5:])])
    return {"built": lib, "from_dense": base, "grown": grown, "permuted": lib.take(perm)}


@pytest.mark.parametrize("kw", [{"kappa": 0.3}, {"thresholds": np.linspace(0.4, 1.4, 6)}])
def test_ragged_evaluation_equals_former_dense(setup, monkeypatch, kw):
    """Every field of the evaluation (J_f, J_d, J_th, ϑ_det per case, detection delays, worst
    scenarios) is bit for bit that of the former passes over the padded array, for every
    layout of the library."""
    fdd, lib = setup
    assert len(set(lib.n_steps.tolist())) > 3  # ragged for real
    for name, lb in _variants(lib).items():
        new = evaluate_tunings(lb, TUNINGS, fdd, n_cases=1, **kw)
        old = _former_evaluation(lb, TUNINGS, fdd, monkeypatch, n_cases=1, **kw)
        _assert_same(new, old)
        assert np.isfinite(new.theta_det).all(), name


def test_layouts_hold_the_same_residuals(setup):
    """Built, grown and permuted libraries hold each scenario's r_0 .. r_n unchanged (and
    r_id and the rod position y after it for the ϑ_det scenarios); no padding is stored (8
    bytes per value); their evaluations agree."""
    fdd, lib = setup
    v = _variants(lib)
    n1 = (lib.n_steps + 1) * (1 + lib.has_id())
    assert lib.has_id().sum() == 2 * (lib.case >= 0).sum() > 0
    perm = np.random.default_rng(5).permutation(lib.size)
    # r_id and y travel with their scenario when the library grows (copied beyond the spare)
    tail, want = v["grown"].take(np.arange(lib.size, 2 * lib.size)), lib.take(perm)
    for l in np.flatnonzero(want.case >= 0):
        np.testing.assert_array_equal(tail.residual_id(l), want.residual_id(l))
        np.testing.assert_array_equal(tail.residual_rod(l), want.residual_rod(l))
        assert not np.array_equal(want.residual_rod(l), want.residual_id(l))
    assert lib.values.size == n1.sum() and lib.nbytes == 8 * n1.sum()
    np.testing.assert_array_equal(v["from_dense"].dense(), lib.dense())
    g = v["grown"]
    assert g.size == 2 * lib.size
    np.testing.assert_array_equal(g.take(np.arange(lib.size)).dense(), lib.dense())
    np.testing.assert_array_equal(g.take(np.arange(lib.size, 2 * lib.size)).dense(),
                                  lib.take(perm).dense())
    ref = evaluate_tunings(lib, TUNINGS, fdd)
    sub = evaluate_tunings(g.take(np.arange(lib.size)), TUNINGS, fdd)
    _assert_same(ref, sub)


def _lib(rows: list[np.ndarray], spare: float = 0.0) -> ResidualLibrary:
    n = np.array([len(r) - 1 for r in rows])
    dense = np.zeros((len(rows), n.max() + 1))
    for i, r in enumerate(rows):
        dense[i, :len(r)] = r
    L = len(rows)
    return ResidualLibrary.from_dense(dense, n, np.full(L, 10**12), np.zeros(L, int),
                                      np.full(L, np.nan), np.full(L, -1), 0.01, spare=spare)


def test_growth_in_place_and_branches():
    """Growing the newest library appends into its spare capacity (no copy of it, the old
    one still sees exactly its own scenarios); growing an older library again (a branch)
    copies, so neither branch overwrites the other; growth beyond the capacity reallocates
    and leaves the older libraries intact; take() shares the residuals."""
    rng = np.random.default_rng(0)
    a = _lib([rng.normal(size=k) for k in (5, 9, 3)], spare=1.0)
    a_vals = a.values.copy()
    p1 = _lib([rng.normal(size=4)])
    p2 = _lib([rng.normal(size=6), rng.normal(size=2)])
    g1 = ResidualLibrary.concatenate([a, p1])
    assert np.shares_memory(g1.values, a.values)  # appended in place
    np.testing.assert_array_equal(a.values, a_vals)
    g2 = ResidualLibrary.concatenate([a, p2])  # a branch from a: must not overwrite g1
    assert not np.shares_memory(g2.values, g1.values)
    np.testing.assert_array_equal(g1.residual(3), p1.residual(0))
    np.testing.assert_array_equal(g2.residual(3), p2.residual(0))
    np.testing.assert_array_equal(g2.residual(4), p2.residual(1))
    big = [rng.normal(size=40) for _ in range(3)]  # beyond the spare capacity of g1's buffer
    g3 = ResidualLibrary.concatenate([g1, _lib(big)])
    assert not np.shares_memory(g3.values, g1.values)
    for i in range(3):
        np.testing.assert_array_equal(g3.residual(4 + i), big[i])
        np.testing.assert_array_equal(g3.residual(i), a.residual(i))
    np.testing.assert_array_equal(g1.residual(3), p1.residual(0))
    g4 = ResidualLibrary.concatenate([g3, p1])  # g3 is the newest of its buffer again
    assert np.shares_memory(g4.values, g3.values)
    t = g4.take([7, 0])
    assert np.shares_memory(t.values, g4.values)
    np.testing.assert_array_equal(t.residual(0), p1.residual(0))
    with pytest.raises(ValueError):
        ResidualLibrary(values=np.zeros(3), offsets=np.array([0]), n_steps=np.array([5]),
                        n_f=np.array([0]), win_steps=np.array([0]),
                        t_detec_s=np.array([np.nan]), case=np.array([-1]), ts_s=0.01)


def test_chunk_bounds():
    """Chunks are consecutive, cover the batch, keep rows x (longest + 1) x 8 bytes within
    the bound (a single longer scenario alone) and at most max_rows rows."""
    n = step_counts(np.random.default_rng(1).uniform(1.0, 120.0, 3000), 0.01)
    n[17] = 10**6  # one run alone above the bound
    for max_bytes, max_rows in ((64 * 2**20, 2048), (2**20, 2048), (10**9, 100)):
        ch = chunk_bounds(n, max_bytes, max_rows)
        assert ch[0][0] == 0 and ch[-1][1] == n.size
        assert all(e0 == a1 for (_, e0), (a1, _) in zip(ch, ch[1:]))
        for a, e in ch:
            assert 0 < e - a <= max_rows
            assert e - a == 1 or (e - a) * (n[a:e].max() + 1) * 8 <= max_bytes
    assert chunk_bounds(np.zeros(0, np.int64)) == []


def test_stored_residuals_stream_and_read_back(tmp_path, monkeypatch):
    """With store_residuals the library parts' residuals are appended to the file chunk by
    chunk (ragged: Σ (n_steps + 1) values, with units), and a run interrupted in its second
    verification and resumed reads them back into the library: the same tuning as an
    uninterrupted run without stored residuals."""
    from tests.tuning.test_tuning_campaign import (
        _run,
        interrupted_in_second_verification,
        tiny_tuning,
    )

    camp = tiny_tuning(tmp_path, grow_every=2)
    # files written before the ragged layout held no rod positions, which the shipped
    # dominance test (dft_dominance_signal = "residual_or_rod") reads and whose absence the
    # resume refuses; so this campaign's FDD reads r_id alone
    from clearance.config import default_config_path

    shipped = default_config_path("fdd.toml").read_text(encoding="utf-8")
    key = 'dft_dominance_signal = "residual_or_rod"'
    assert key in shipped
    # (and without the rod veto, which reads y as well)
    shipped = "\n".join(ln for ln in shipped.splitlines() if not ln.startswith(
        ("dft_rod_veto", "dft_rod_rescue", "dft_first_deferral_rod")))
    (tmp_path / "fdd-r.toml").write_text(
        shipped.replace(key, 'dft_dominance_signal = "residual"'), encoding="utf-8")
    camp.write_text(camp.read_text(encoding="utf-8").replace(
        "[campaign]\n", '[campaign]\nfdd = "fdd-r.toml"\n', 1), encoding="utf-8")
    ref = tmp_path / "ref.h5"
    info_ref = _run(camp, ref)
    assert info_ref["tuning"]["iterations"] >= 2
    camp_s = tmp_path / "ts.toml"
    camp_s.write_text(camp.read_text().replace("[tuning]\n", "[tuning]\nstore_residuals = true\n"),
                      encoding="utf-8")
    out = tmp_path / "stored.h5"
    interrupted_in_second_verification(camp_s, out, monkeypatch)
    with h5py.File(out, "r") as f:
        parts = list(f["tuning/library"])
        assert len(parts) >= 2
        for p in parts:
            g = f["tuning/library"][p]
            n = g["n_steps"][()]
            hid = g["has_id"][()]
            assert g["residual_values"].shape == (int(((n + 1) * (1 + hid)).sum()),)
            assert g["residual_values"].attrs["units"] == "mm"
            assert n.size == int(g.attrs["n_kept"])
    # the sample part as files written before the ragged layout held it: one dense (n, T+1)
    # array, zero after each run's end; the resume reads that too
    with h5py.File(out, "a") as f:
        g = f["tuning/library/sample"]
        n = g["n_steps"][()]
        vals = g["residual_values"][()]
        dense = np.zeros((n.size, n.max() + 1))
        o = np.concatenate([[0], np.cumsum((n + 1) * (1 + g["has_id"][()]))[:-1]])
        for i in range(n.size):
            dense[i, :n[i] + 1] = vals[o[i]:o[i] + n[i] + 1]
        del g["residual_values"]
        del g["has_id"]  # (those files had no r_id: the bank of that part replays on r)
        g["residuals"] = dense
    log = tmp_path / "log.txt"
    info = _run(camp_s, out, log, resume=True)
    assert log.read_text().count("stored residuals read") >= 2
    ta, tb = dict(info_ref["tuning"]), dict(info["tuning"])
    ta.pop("speedup"), tb.pop("speedup")
    assert ta == tb


def test_resume_refuses_stored_parts_without_rod_positions(tmp_path, monkeypatch, capsys):
    """The shipped rule (dft_dominance_signal = "residual_or_rod") replays the DFT bank on
    r_id and the rod position y: a stored library part that holds r_id but no y (written by a
    version that did not record it) cannot be replayed, and resuming on it is one line naming
    the file and the part, exit 2 -- never a library silently replayed on r_id alone."""
    from clearance.cli import main
    from tests.tuning.test_tuning_campaign import interrupted_in_second_verification, tiny_tuning

    camp = tiny_tuning(tmp_path, grow_every=2)
    camp.write_text(camp.read_text().replace("[tuning]\n", "[tuning]\nstore_residuals = true\n"),
                    encoding="utf-8")
    out = tmp_path / "stored.h5"
    interrupted_in_second_verification(camp, out, monkeypatch)
    with h5py.File(out, "a") as f:
        g = f["tuning/library/sample"]
        hid = g["has_id"][()]
        assert (hid == 2).any()  # this rule stores y after r_id
        # as an older version stored it: r_id only (the values are not read before the check)
        g["has_id"][...] = np.minimum(hid, 1)
    assert main(["run", str(camp), "-o", str(out), "--resume", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    line = [ln for ln in err.splitlines() if "holds no rod positions" in ln]
    assert len(line) == 1, err  # the resume's progress lines ("resuming ...") and this one
    assert str(out) in line[0] and "tuning/library/sample" in line[0]
    assert "--overwrite" in line[0]
