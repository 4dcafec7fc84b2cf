"""The residual library: tune (α, β, γ, J_th) without re-simulating (docs/design.md §7).

The FDD chain only watches the plant, so the residual r(t) of a scenario does not depend on
the evaluation parameters.  A library holds the residual histories of a set of scenarios
(a space-filling sample plus the worst cases found so far); the evaluation signal θ, the
decision and the DFT identification of any tuning are recomputed from it exactly as the
simulator computes them (same recursions, same order of operations), vectorised over the
library and looped over the tunings of a population.  The DFT identification's own parameters
(:data:`BANK_VARIABLES`: A_id and the selective rule's factors) act on the bank only, so a
tuning may carry its own (``evaluate_tunings(variables=...)``, docs/tuning-variables.md): the
bank is replayed with each tuning's grid, and the bin it names is checked against the OFC
frequency (``wrong_bins``, ``frequency_error``).

Two residuals per faulty scenario: the DFT bank of the simulator is fed the identification
residual r_id (r without the saturation gate, :func:`clearance.fdd.residual.residual_step_pair`),
not the decision residual r that θ is computed from.  While a large OFC saturates the
servo-valve current the gate holds r and the two differ; replayed on r, the identification of
such a scenario is not the simulator's (measured on the shipped cruise clearance's solid band
worst case, 1.29 Hz, 1.51 mm: ϑ_det 1.37 on r against the simulated 2.84; its solid 1.5 Hz
worst case identified at ϑ_det 0.83 on r, not at all in the simulation).  So every scenario
that counts for ϑ_det stores r_id after its r, and the bank is replayed on it
(``tests/tuning/test_library_identification.py``).  The selective rule's dominance test of
``dft_dominance_signal = "residual_or_rod"`` also reads the measured rod position y, so those
scenarios store y after r_id too (the library's ``has_id`` counts the segments after r: 1 for
r_id, 2 for r_id and y).

Memory: the residuals are ragged, one flat float64 array holding r_0 .. r_n of every
scenario back to back (followed by r_id,0 .. r_id,n for the ϑ_det scenarios), read in place by
the compiled passes.  Padding every run to the
longest (the former (L, T+1) array) cost 3.9 times the residuals on the cruise tuning's
sample, whose band ϑ_det runs last up to 99 s and its 7 Hz ones 7.7 s.  A library grows by
appending to spare capacity of that array (a larger buffer when it is exhausted, so growing
by k scenarios copies only those k, amortised), not by copying the whole library.
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Callable, Mapping, Sequence

import numpy as np
from scipy.signal import lfilter

from clearance.fdd.dft import DftGrid, bin_of_frequency, dft_grid_from_params
from clearance.fdd.evaluation import narendra_constants
from clearance.fdd.params import FddParams
from clearance.simulation.engine import prepare, simulate
from clearance.simulation.plant import Plant
from clearance.simulation.scenario import ScenarioBatch

#: ϑ_det assigned to a missed identification (a violation, finite so objectives stay finite).
MISSED_THETA_DET = 10.0

#: Roles of a library scenario (``ResidualLibrary.role``): which criteria it counts for.
#: ROLE_ANY: by its fault (fault-free: J_f; faulty: J_d and ϑ_det); ROLE_J_F, ROLE_J_D,
#: ROLE_THETA: only that criterion (the scenario comes from that criterion's search space:
#: J_d's runs end one detection window after t_f, too early for the identification, and
#: ϑ_det's may have turbulence, which eq. (16) excludes).
ROLE_ANY, ROLE_J_F, ROLE_J_D, ROLE_THETA = 0, 1, 2, 3

#: The :class:`~clearance.fdd.params.FddParams` fields of the DFT identification that a tuning
#: may vary per candidate (``[tuning.variables]``, docs/tuning-variables.md): they act on the
#: bank only (its per-bin thresholds A_id (N/2) J_n and the selective rule's factors), never on
#: θ, the decision or the residual, so the library's residuals hold for every value.  The
#: detector pole ``a_per_s`` is not among them: it changes r itself.
BANK_VARIABLES = ("a_id_mm", "dft_first_deferral", "dft_rod_veto", "dft_edge_deferral",
                  "dft_dominance", "dft_dominance_confirmed", "dft_first_clear",
                  "dft_rod_rescue")


class _Store:
    """A flat float64 buffer with spare capacity, shared by the libraries viewing its prefix.

    ``data`` (capacity,) holds ``used`` valid values; the libraries built on it view
    ``data[:n]`` for their own n <= used, so appending beyond ``used`` changes nothing they
    see.  Spare capacity is allocated but never written before it is used, so it costs
    address space, not resident memory.
    """

    __slots__ = ("data", "used")

    def __init__(self, capacity: int):
        self.data = np.empty(max(int(capacity), 1), np.float64)
        self.used = 0

    def reserve(self, n: int) -> int:
        """Make room for ``n`` more values (when short, a new buffer of at least twice the
        capacity and 1.5 times the need, so appends copy amortised O(1) per value); returns
        the start of the room."""
        need = self.used + int(n)
        if need > self.data.size:
            new = np.empty(max(need + need // 2, 2 * self.data.size), np.float64)
            new[:self.used] = self.data[:self.used]
            self.data = new
        start = self.used
        self.used = need
        return start

    def holds_prefix(self, values: np.ndarray) -> bool:
        """Whether ``values`` is exactly this store's valid prefix (the library may grow in
        place)."""
        return (values.size == self.used and values.size > 0
                and values.__array_interface__["data"][0]
                == self.data.__array_interface__["data"][0])


#: Per-scenario fields of a :class:`ResidualLibrary` (arrays (L,)), besides the offsets.
_META = ("n_steps", "n_f", "win_steps", "t_detec_s", "case")


@dataclasses.dataclass(frozen=True)
class ResidualLibrary:
    """Residual histories of L scenarios and what the criteria need about them.

    The residuals are ragged: scenario l's r_0 .. r_{n_steps[l]} [mm] are
    ``values[offsets[l] : offsets[l] + n_steps[l] + 1]`` (:meth:`residual`); nothing is
    padded.  :meth:`from_dense` builds a library from a zero-padded (L, T+1) array (the
    simulator's ``record_residuals`` output), :meth:`dense` gives that array back.

    Attributes
    ----------
    values : (N,) float64 residuals of all scenarios, back to back (N >= Σ (n_steps + 1)).
    offsets : (L,) int64 start of each scenario's residuals in ``values``.
    n_steps : (L,) steps of each scenario.
    n_f : (L,) fault-onset step (huge without a fault).
    win_steps : (L,) steps of t_detec = three periods (0 without a fault).
    t_detec_s : (L,) three periods [s] (NaN without a fault).
    case : (L,) -1 for the fault-free scenarios (J_f), else the index of the fault case
        (J_d and ϑ_det of that case).
    ts_s : sample time [s].
    role : (L,) optional ROLE_* of each scenario (None: all ROLE_ANY).
    id_offsets : (L,) optional int64 start of each scenario's identification residual r_id
        in ``values`` (the DFT bank's input), -1 where it is not stored (then the bank is
        replayed on r: a library built before r_id was recorded).  None: none stored.
    rod_offsets : (L,) optional int64 start of each scenario's measured rod position y in
        ``values`` (the second input of the bank's ``residual_or_rod`` dominance test), -1 where
        it is not stored.  None: none stored.
    """

    values: np.ndarray
    offsets: np.ndarray
    n_steps: np.ndarray
    n_f: np.ndarray
    win_steps: np.ndarray
    t_detec_s: np.ndarray
    case: np.ndarray
    ts_s: float
    role: np.ndarray | None = None
    id_offsets: np.ndarray | None = None
    rod_offsets: np.ndarray | None = None
    #: the growable buffer whose prefix ``values`` is (set by the constructors below only:
    #: a library made otherwise, e.g. by ``dataclasses.replace``, never grows in place)
    _store: _Store | None = dataclasses.field(default=None, init=False, repr=False,
                                              compare=False)

    def __post_init__(self) -> None:
        v = np.asarray(self.values)
        if v.dtype != np.float64 or v.ndim != 1:
            raise ValueError(f"library values must be a 1-D float64 array, got {v.dtype} "
                             f"of shape {v.shape}")
        off = np.asarray(self.offsets, np.int64)
        n = np.asarray(self.n_steps, np.int64)
        if off.shape != n.shape or off.ndim != 1:
            raise ValueError(f"library offsets {off.shape} and n_steps {n.shape} must be "
                             "equal 1-D shapes")
        if off.size and (off.min() < 0 or int((off + n).max()) + 1 > v.size
                         or n.min() < 0):
            raise ValueError("library offsets/n_steps reach outside its values")
        for name in ("id_offsets", "rod_offsets"):  # the segments after r (-1: none)
            if getattr(self, name) is None:
                continue
            io = np.asarray(getattr(self, name), np.int64)
            if io.shape != off.shape:
                raise ValueError(f"library {name} {io.shape} must match offsets {off.shape}")
            has = io >= 0
            if has.any() and int((io + n)[has].max()) + 1 > v.size:
                raise ValueError(f"library {name}/n_steps reach outside its values")
            object.__setattr__(self, name, io)
        object.__setattr__(self, "values", v)
        object.__setattr__(self, "offsets", off)
        object.__setattr__(self, "n_steps", n)

    @property
    def size(self) -> int:
        return int(self.offsets.shape[0])

    @property
    def nbytes(self) -> int:
        """Bytes of residuals this library uses (8 Σ (n_steps + 1) (1 + has_id): r, and r_id
        and y where stored)."""
        return int(8 * ((self.n_steps + 1) * (1 + self.has_id())).sum())

    def has_id(self) -> np.ndarray:
        """(L,) int64: the segments stored after the scenario's r: 0, 1 (its identification
        residual r_id) or 2 (r_id and the measured rod position y)."""
        if self.id_offsets is None:
            return np.zeros(self.size, np.int64)
        h = (np.asarray(self.id_offsets) >= 0).astype(np.int64)
        if self.rod_offsets is not None:
            h = h + (np.asarray(self.rod_offsets) >= 0)
        return h

    def rod_input_offsets(self) -> np.ndarray:
        """(L,) start of the signal the bank's ``residual_or_rod`` dominance test reads as the
        measured rod position y: y where stored, else the bank's own input
        (:meth:`identification_offsets`), which makes that test the one on r_id alone (a
        library of synthetic residuals; the tuning runner refuses stored parts without y
        for that rule)."""
        ident = self.identification_offsets()
        if self.rod_offsets is None:
            return ident
        return np.where(self.rod_offsets >= 0, self.rod_offsets, ident).astype(np.int64)

    def identification_offsets(self) -> np.ndarray:
        """(L,) start of the residual the DFT bank is replayed on: r_id where stored, else
        r."""
        if self.id_offsets is None:
            return self.offsets
        return np.where(self.id_offsets >= 0, self.id_offsets, self.offsets)

    def residual(self, l: int) -> np.ndarray:
        """r_0 .. r_{n_steps[l]} of scenario ``l`` (a view, shape (n_steps[l] + 1,))."""
        o = int(self.offsets[l])
        return self.values[o:o + int(self.n_steps[l]) + 1]

    def residual_id(self, l: int) -> np.ndarray | None:
        """r_id,0 .. r_id,n of scenario ``l`` (a view), None when not stored."""
        if self.id_offsets is None or int(self.id_offsets[l]) < 0:
            return None
        o = int(self.id_offsets[l])
        return self.values[o:o + int(self.n_steps[l]) + 1]

    def residual_rod(self, l: int) -> np.ndarray | None:
        """y_0 .. y_n (measured rod position) of scenario ``l`` (a view), None when not
        stored."""
        if self.rod_offsets is None or int(self.rod_offsets[l]) < 0:
            return None
        o = int(self.rod_offsets[l])
        return self.values[o:o + int(self.n_steps[l]) + 1]

    def dense(self) -> np.ndarray:
        """The residuals as an (L, T+1) array, T = max n_steps, zero after each scenario's
        end (the layout of the simulator's ``record_residuals``)."""
        T1 = int(self.n_steps.max()) + 1 if self.size else 1
        out = np.zeros((self.size, T1))
        for l in range(self.size):
            out[l, :int(self.n_steps[l]) + 1] = self.residual(l)
        return out

    def roles(self) -> np.ndarray:
        """(L,) role of every scenario (ROLE_ANY where none is set)."""
        if self.role is None:
            return np.zeros(self.size, np.int64)
        return np.asarray(self.role, np.int64)

    def masks(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(J_f, J_d, ϑ_det) membership of every scenario, three (L,) bool arrays."""
        r = self.roles()
        ff = self.case < 0
        jf = ff & ((r == ROLE_ANY) | (r == ROLE_J_F))
        jd = ~ff & ((r == ROLE_ANY) | (r == ROLE_J_D))
        th = ~ff & ((r == ROLE_ANY) | (r == ROLE_THETA))
        return jf, jd, th

    @staticmethod
    def _on_store(store: _Store, offsets: np.ndarray, meta: dict, ts_s: float,
                  role: np.ndarray | None,
                  id_offsets: np.ndarray | None = None,
                  rod_offsets: np.ndarray | None = None) -> ResidualLibrary:
        lib = ResidualLibrary(values=store.data[:store.used], offsets=offsets, ts_s=ts_s,
                              role=role, id_offsets=id_offsets, rod_offsets=rod_offsets,
                              **meta)
        object.__setattr__(lib, "_store", store)
        return lib

    @staticmethod
    def from_dense(residuals: np.ndarray, n_steps: np.ndarray, n_f: np.ndarray,
                   win_steps: np.ndarray, t_detec_s: np.ndarray, case: np.ndarray,
                   ts_s: float, role: np.ndarray | None = None, *,
                   spare: float = 0.0,
                   residuals_id: np.ndarray | None = None,
                   rod_measured: np.ndarray | None = None) -> ResidualLibrary:
        """A library from residuals (L, T+1) padded after each scenario's end (only
        ``residuals[l, :n_steps[l] + 1]`` is kept), with room for ``spare`` times as many
        values again to grow into (address space only until used).  ``residuals_id`` (L, T+1):
        the identification residuals, kept for the ϑ_det scenarios (:func:`needs_id`), and
        with them ``rod_measured`` (L, T+1), the measured rod positions, if given."""
        n1 = np.asarray(n_steps) + 1
        b = LibraryBuilder(ts_s, capacity=int((1.0 + spare) * 3 * n1.sum()))
        b.add_dense(residuals, n_steps, n_f, win_steps, t_detec_s, case, role,
                    residuals_id=residuals_id, rod_measured=rod_measured)
        return b.build()

    @staticmethod
    def concatenate(libs: Sequence[ResidualLibrary]) -> ResidualLibrary:
        """Join libraries.  When the first one is the newest library of its growable buffer,
        the others' residuals are appended to that buffer (the first one's residuals are not
        copied, and it stays valid); otherwise everything is copied into a new buffer."""
        libs = list(libs)
        first = libs[0]
        st = first._store
        if st is not None and st.holds_prefix(first.values):
            offs = [first.offsets]
            ids = [first.id_offsets if first.id_offsets is not None
                   else np.full(first.size, -1, np.int64)]
            rods = [first.rod_offsets if first.rod_offsets is not None
                    else np.full(first.size, -1, np.int64)]
            rest = libs[1:]
        else:
            st = _Store(sum(lb.nbytes // 8 for lb in libs))
            offs, ids, rods = [], [], []
            rest = libs
        for lb in rest:
            o, io, ro = _copy_segments(lb, st)
            offs.append(o)
            ids.append(io)
            rods.append(ro)
        meta = {f: np.concatenate([np.asarray(getattr(lb, f)) for lb in libs]) for f in _META}
        role = None
        if any(lb.role is not None for lb in libs):
            role = np.concatenate([lb.roles() for lb in libs])
        id_offsets = np.concatenate(ids).astype(np.int64)
        rod_offsets = np.concatenate(rods).astype(np.int64)
        return ResidualLibrary._on_store(st, np.concatenate(offs).astype(np.int64), meta,
                                         first.ts_s, role,
                                         id_offsets if (id_offsets >= 0).any() else None,
                                         rod_offsets if (rod_offsets >= 0).any() else None)

    def take(self, idx: np.ndarray) -> ResidualLibrary:
        """The scenarios ``idx`` (a sub-library viewing the same residuals, no copy)."""
        idx = np.asarray(idx)
        kw = {f: np.asarray(getattr(self, f))[idx] for f in _META}
        return ResidualLibrary(values=self.values, offsets=self.offsets[idx], ts_s=self.ts_s,
                               role=None if self.role is None else np.asarray(self.role)[idx],
                               id_offsets=(None if self.id_offsets is None
                                           else self.id_offsets[idx]),
                               rod_offsets=(None if self.rod_offsets is None
                                            else self.rod_offsets[idx]), **kw)


def _segment_offsets(start: int, n1: np.ndarray, has_id: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Offsets of r, r_id and y (-1 where none) of scenarios laid out back to back from
    ``start``, each as r_0 .. r_n, then r_id,0 .. r_id,n (``has_id`` >= 1), then y_0 .. y_n
    (``has_id`` = 2); and the values used."""
    seg = n1 * (1 + has_id)
    off = start + np.concatenate([[0], np.cumsum(seg)[:-1]]).astype(np.int64)
    return (off, np.where(has_id > 0, off + n1, -1).astype(np.int64),
            np.where(has_id > 1, off + 2 * n1, -1).astype(np.int64), int(seg.sum()))


def _copy_segments(lib: ResidualLibrary, store: _Store
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Append the residuals (r, and r_id and y where stored) of ``lib`` to ``store``; their
    offsets there, three (L,) arrays (r_id, y: -1 where none)."""
    n1 = lib.n_steps + 1
    has = lib.has_id()
    seg = n1 * (1 + has)
    start = store.reserve(int(seg.sum()))
    new, new_id, new_rod, tot = _segment_offsets(start, n1, has)
    if lib.size == 0:
        return new, new_id, new_rod
    ids = lib.id_offsets if lib.id_offsets is not None else np.full(lib.size, -1, np.int64)
    rods = lib.rod_offsets if lib.rod_offsets is not None else np.full(lib.size, -1, np.int64)
    o0 = int(lib.offsets[0])
    if (np.array_equal(lib.offsets - o0, new - start)
            and np.array_equal(np.where(has > 0, ids - o0, -1),
                               np.where(has > 0, new_id - start, -1))
            and np.array_equal(np.where(has > 1, rods - o0, -1),
                               np.where(has > 1, new_rod - start, -1))):  # back to back
        store.data[start:start + tot] = lib.values[o0:o0 + tot]
    else:
        for l in range(lib.size):
            store.data[new[l]:new[l] + n1[l]] = lib.residual(l)
            if has[l]:
                store.data[new_id[l]:new_id[l] + n1[l]] = lib.residual_id(l)
            if has[l] > 1:
                store.data[new_rod[l]:new_rod[l] + n1[l]] = lib.residual_rod(l)
    return new, new_id, new_rod


class LibraryBuilder:
    """Collects library scenarios batch by batch into one ragged buffer.

    Parameters
    ----------
    ts_s : sample time [s].
    capacity : values to allocate at once (more are added by doubling when needed);
        allocating more than needed costs address space only, so size it for the growth
        expected after :meth:`build` too.
    """

    def __init__(self, ts_s: float, capacity: int = 0):
        self.ts_s = float(ts_s)
        self.store = _Store(capacity)
        self._offsets: list[np.ndarray] = []
        self._id_offsets: list[np.ndarray] = []
        self._rod_offsets: list[np.ndarray] = []
        self._meta: dict[str, list[np.ndarray]] = {f: [] for f in _META}
        self._role: list[np.ndarray] = []
        self._has_role = False

    def add_ragged(self, n_steps: np.ndarray, n_f: np.ndarray, win_steps: np.ndarray,
                   t_detec_s: np.ndarray, case: np.ndarray,
                   role: np.ndarray | None = None,
                   has_id: np.ndarray | None = None) -> np.ndarray:
        """Add k scenarios (per-scenario arrays (k,)) and return the room for their
        residuals: a writable flat view of the buffer, shape (Σ (n_steps + 1)(1 + has_id),),
        to be filled with r_0 .. r_{n_steps[0]} of the first scenario, then (where
        ``has_id``, (k,) 0/1/2, default none, is 1 or 2) its r_id,0 .. r_id,n, then (where it
        is 2) its y_0 .. y_n, then the next scenario's."""
        n = np.asarray(n_steps, np.int64)
        if n.ndim != 1 or (n.size and n.min() < 0):
            raise ValueError(f"n_steps must be (k,) non-negative, got {n.shape}")
        hid = (np.zeros(n.size, np.int64) if has_id is None
               else np.clip(np.asarray(has_id, np.int64), 0, 2))
        if hid.shape != n.shape:
            raise ValueError(f"has_id {hid.shape} does not match n_steps {n.shape}")
        n1 = n + 1
        tot = int((n1 * (1 + hid)).sum())
        start = self.store.reserve(tot)
        off, off_id, off_rod, _ = _segment_offsets(start, n1, hid)
        self._offsets.append(off)
        self._id_offsets.append(off_id)
        self._rod_offsets.append(off_rod)
        for f, v in zip(_META, (n, n_f, win_steps, t_detec_s, case)):
            v = np.asarray(v)
            if v.shape != n.shape:
                raise ValueError(f"{f} {v.shape} does not match n_steps {n.shape}")
            self._meta[f].append(v)
        self._role.append(np.zeros(n.size, np.int64) if role is None
                          else np.asarray(role, np.int64))
        self._has_role = self._has_role or role is not None
        return self.store.data[start:start + tot]

    def add_dense(self, residuals: np.ndarray, n_steps: np.ndarray, n_f: np.ndarray,
                  win_steps: np.ndarray, t_detec_s: np.ndarray, case: np.ndarray,
                  role: np.ndarray | None = None, *,
                  rows: np.ndarray | None = None,
                  residuals_id: np.ndarray | None = None,
                  rod_measured: np.ndarray | None = None) -> np.ndarray:
        """Add the k scenarios ``rows`` (default: all) of ``residuals`` (B, T+1), row
        ``rows[j]`` valid up to ``n_steps[j]``; the other arrays are (k,).  With
        ``residuals_id`` (B, T+1), the identification residuals of the ϑ_det scenarios
        (:func:`needs_id`) are kept too, and with ``rod_measured`` (B, T+1, needs
        ``residuals_id``) their measured rod positions.  Returns their residuals as one flat
        array (:meth:`add_ragged`)."""
        res = np.asarray(residuals)
        n = np.asarray(n_steps, np.int64)
        rows = np.arange(res.shape[0]) if rows is None else np.asarray(rows, np.int64)
        if res.ndim != 2 or rows.shape != n.shape or (n.size and
                                                      int(n.max()) + 1 > res.shape[1]):
            raise ValueError(f"residuals {res.shape} do not hold n_steps + 1 values for "
                             f"each of the {n.size} rows")
        hid = (needs_id(case, role, rod=rod_measured is not None)
               if residuals_id is not None else np.zeros(n.size, np.int64))
        if residuals_id is not None and np.shape(residuals_id) != res.shape:
            raise ValueError(f"residuals_id {np.shape(residuals_id)} must match residuals "
                             f"{res.shape}")
        if rod_measured is not None and (residuals_id is None
                                         or np.shape(rod_measured) != res.shape):
            raise ValueError(f"rod_measured {np.shape(rod_measured)} needs residuals_id and "
                             f"must match residuals {res.shape}")
        flat = self.add_ragged(n, n_f, win_steps, t_detec_s, case, role, has_id=hid)
        pos = 0
        for j, r in enumerate(rows.tolist()):
            m = int(n[j]) + 1
            flat[pos:pos + m] = res[r, :m]
            pos += m
            if hid[j]:
                flat[pos:pos + m] = residuals_id[r, :m]
                pos += m
            if hid[j] > 1:
                flat[pos:pos + m] = rod_measured[r, :m]
                pos += m
        return flat

    def build(self) -> ResidualLibrary:
        """The library of everything added (it may go on growing in place, see
        :meth:`ResidualLibrary.concatenate`)."""
        def cat(parts, dt):
            return np.concatenate(parts).astype(dt) if parts else np.zeros(0, dt)

        meta = {"n_steps": cat(self._meta["n_steps"], np.int64),
                "n_f": cat(self._meta["n_f"], np.int64),
                "win_steps": cat(self._meta["win_steps"], np.int64),
                "t_detec_s": cat(self._meta["t_detec_s"], float),
                "case": cat(self._meta["case"], np.int64)}
        role = cat(self._role, np.int64) if self._has_role else None
        ids = cat(self._id_offsets, np.int64)
        rods = cat(self._rod_offsets, np.int64)
        return ResidualLibrary._on_store(self.store, cat(self._offsets, np.int64), meta,
                                         self.ts_s, role, ids if (ids >= 0).any() else None,
                                         rods if (rods >= 0).any() else None)


def needs_id(case: np.ndarray, role: np.ndarray | None = None, *,
             rod: bool = False) -> np.ndarray:
    """(k,) 0/1 (0/2 with ``rod``): the segments the library keeps after r, the
    identification residual r_id (and the measured rod position y) of the scenarios that
    count for ϑ_det (faulty, role ROLE_ANY or ROLE_THETA; :meth:`ResidualLibrary.masks`)."""
    c = np.asarray(case, np.int64)
    r = np.zeros(c.shape, np.int64) if role is None else np.asarray(role, np.int64)
    keep = ((c >= 0) & ((r == ROLE_ANY) | (r == ROLE_THETA))).astype(np.int64)
    return keep * 2 if rod else keep


def build_library(batch: ScenarioBatch, case: np.ndarray, plant: Plant, fdd: FddParams, *,
                  campaign_seed: int = 0, threads: int | None = None) -> ResidualLibrary:
    """Simulate a batch once with residual recording and wrap it as a library.

    ``case`` (B,): -1 for fault-free scenarios, else a fault-case index.
    """
    res = simulate(batch.whole_runs(), plant, fdd, campaign_seed=campaign_seed,
                   record_residuals=True, record_rod=True,
                   threads=threads)
    S = prepare(batch, plant, fdd, campaign_seed)
    if res.diverged.any():
        bad = np.flatnonzero(res.diverged)
        raise ValueError(f"library scenarios {bad.tolist()} diverged; remove them first")
    return ResidualLibrary.from_dense(
        res.residuals, n_steps=S.n_steps.copy(), n_f=S.n_f.copy(),
        win_steps=S.win_steps.copy(), t_detec_s=np.asarray(S.t_detec, float),
        case=np.asarray(case, np.int64).copy(), ts_s=S.ts, residuals_id=res.residuals_id,
        rod_measured=res.rod_measured,
    )


def library_theta(lib: ResidualLibrary, alpha: float, beta: float, gamma_per_s: float
                  ) -> np.ndarray:
    """θ(t) of every library scenario for one (α, β, γ), shape (L, T+1) (T = max n_steps;
    the numpy oracle of the compiled passes: it builds the dense residuals).

    ξ_{m} = e^{−γTs} ξ_{m−1} + β(1 − e^{−γTs})/γ · |r_{m−1}| (the exact ZOH discretisation
    of eq. 13, :func:`clearance.fdd.evaluation.narendra_constants`), θ_m = ξ_m + α|r_m|.
    """
    nc = narendra_constants(alpha, beta, gamma_per_s, lib.ts_s)
    ar = np.abs(lib.dense())
    xi = lfilter([0.0, nc.b_d_s], [1.0, -nc.e_g], ar, axis=1)
    return xi + alpha * ar


def _steps_mask(lib: ResidualLibrary) -> np.ndarray:
    T1 = int(lib.n_steps.max()) + 1
    m = np.arange(T1)[None, :]
    return (m >= 1) & (m <= lib.n_steps[:, None])


def _window_mask(lib: ResidualLibrary) -> np.ndarray:
    T1 = int(lib.n_steps.max()) + 1
    m = np.arange(T1)[None, :]
    return (m >= lib.n_f[:, None]) & (m <= (lib.n_f + lib.win_steps)[:, None]) & \
        (m <= lib.n_steps[:, None])


@dataclasses.dataclass(frozen=True)
class TuningEvaluation:
    """Criteria of P tunings on a library, arrays (P,) unless stated.

    J_f : max θ over the J_f scenarios (eq. 15); J_d : min over the J_d scenarios of max θ
    over [t_f, t_f + t_detec] (eq. 16); gap = J_d − J_f; gap_normalized = (J_d − J_f)/J_d
    (invariant to scaling (α, β), see :mod:`clearance.tuning.nsga`); threshold : the J_th
    used for the decisions (J_f + κ·gap, or the given one); theta_det : (P, C) worst ϑ_det
    per fault case over the ϑ_det scenarios (missed identification = MISSED_THETA_DET);
    theta_det_worst : max over the cases; td_worst : (P,) worst detection delay t_d − t_f
    over the faulty scenarios [s] (inf if an alarm is missed); tdn_worst : (P,) the same
    normalised by t_detec, (t_d − t_f)/t_detec (a missed alarm = MISSED_THETA_DET);
    worst_f, worst_d : (P,) library indices of the worst scenarios.
    wrong_bins : (P,) ϑ_det scenarios the bank names wrongly: identified in a bin that does
    not contain the OFC frequency 3/t_detec, or before the onset (a false identification);
    what the simulator's ``frequency_correct`` calls not correct among the identified runs;
    frequency_error : (P,) their share of the library's ϑ_det scenarios (0 without any);
    id_bin : (P, L) the bin each ϑ_det scenario is named in (-1: not identified, or not a
    ϑ_det scenario) and wrong_bin : (P, L) bool which of them are named wrongly, only when
    :func:`evaluate_tunings` is asked for them (``bins=True``).
    required : (C,) bool, the fault cases that are requirements (a Table 1 point below its
    kind's A_req(f) is not: ``FaultCase.required``); None: every case.  ``theta_det`` holds
    every case; ``theta_det_worst``, ``wrong_bins`` and ``frequency_error`` count the
    required ones only, and the choice (:func:`clearance.tuning.nsga.choose`) ignores the
    others.
    """

    J_f: np.ndarray
    J_d: np.ndarray
    gap: np.ndarray
    gap_normalized: np.ndarray
    threshold: np.ndarray
    theta_det: np.ndarray
    theta_det_worst: np.ndarray
    td_worst: np.ndarray
    worst_f: np.ndarray
    worst_d: np.ndarray
    tdn_worst: np.ndarray | None = None
    wrong_bins: np.ndarray | None = None
    frequency_error: np.ndarray | None = None
    id_bin: np.ndarray | None = None
    wrong_bin: np.ndarray | None = None
    required: np.ndarray | None = None

    def row(self, p: int) -> dict:
        """Tuning ``p`` as a dict of plain floats (theta_det as a list)."""
        return {"J_f": float(self.J_f[p]), "J_d": float(self.J_d[p]),
                "gap": float(self.gap[p]), "gap_normalized": float(self.gap_normalized[p]),
                "threshold": float(self.threshold[p]),
                "theta_det": [float(v) for v in self.theta_det[p]],
                "theta_det_worst": float(self.theta_det_worst[p]),
                "td_worst_s": float(self.td_worst[p]),
                "tdn_worst": (float(self.tdn_worst[p]) if self.tdn_worst is not None
                              else None)}


def _constants(X: np.ndarray, ts_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    c = [narendra_constants(float(a), float(b), float(g), ts_s) for a, b, g in X]
    return (np.array([k.e_g for k in c]), np.array([k.b_d_s for k in c]),
            np.array([k.alpha for k in c]))


def _worst_scenario(stat: np.ndarray, mask: np.ndarray, pick: Callable[..., np.ndarray],
                    empty: float) -> tuple[np.ndarray, np.ndarray]:
    """Per tuning (row of ``stat`` (P, N)), the scenario among ``mask`` that ``pick``
    (``np.argmax`` / ``np.argmin``) selects and its value; ``(-1, empty)`` without one."""
    P = stat.shape[0]
    if not mask.any():
        return np.full(P, -1, np.int64), np.full(P, empty)
    idx = np.flatnonzero(mask)
    w = idx[pick(stat[:, idx], axis=1)]
    return w, stat[np.arange(P), w]


def bank_groups(fdd: FddParams, variables: Mapping[str, np.ndarray] | None, P: int,
                grid: DftGrid | None = None) -> tuple[list[DftGrid], np.ndarray]:
    """The distinct DFT grids of P candidates and each candidate's group, (grids, (P,) int64).

    ``variables`` maps :data:`BANK_VARIABLES` names to (P,) values (or scalars); each distinct
    vector of them is one grid, ``dft_grid_from_params(fdd._replace(**values))``, built once.
    Without ``variables``: the one grid of ``fdd`` (or ``grid``), every candidate in group 0.
    """
    if not variables:
        return [grid or dft_grid_from_params(fdd)], np.zeros(P, np.int64)
    if grid is not None:
        raise ValueError("give either grid or variables (each candidate's grid follows from "
                         "its variables)")
    names = list(variables)
    bad = [n for n in names if n not in BANK_VARIABLES]
    if bad:
        raise ValueError(f"not a DFT bank variable: {bad} (expected some of {BANK_VARIABLES})")
    V = np.column_stack([np.broadcast_to(np.asarray(variables[n], float), (P,))
                         for n in names])
    uniq, inv = np.unique(V, axis=0, return_inverse=True)
    grids = [dft_grid_from_params(fdd._replace(**{n: float(u[j]) for j, n in enumerate(names)}))
             for u in uniq]
    return grids, np.asarray(inv, np.int64).reshape(-1)


def evaluate_tunings(lib: ResidualLibrary, X: np.ndarray, fdd: FddParams, *, kappa: float = 0.5,
                     n_cases: int | None = None, grid: DftGrid | None = None,
                     thresholds: np.ndarray | None = None,
                     variables: Mapping[str, np.ndarray] | None = None,
                     bins: bool = False,
                     required: np.ndarray | None = None) -> TuningEvaluation:
    """Evaluate a population of tunings X (P, 3) = (α, β, γ [1/s]) on the library.

    The threshold of each tuning follows from its own gap: J_th = J_f + κ(J_d − J_f)
    (docs/design.md §5), unless ``thresholds`` (P,) are given (e.g. the paper's J_th = 0.7); the
    decision (θ ≥ J_th, eq. 14) starts the DFT bank of the faulty scenarios, whose
    identification (replayed on the identification residual r_id where the library holds it,
    as the simulator feeds its bank) gives ϑ_det (eq. 21) and the bin it names
    (``wrong_bins``, ``frequency_error``; per scenario ``id_bin`` and ``wrong_bin`` with
    ``bins``).

    ``variables`` ({name: (P,) values} of :data:`BANK_VARIABLES`, docs/tuning-variables.md):
    each tuning's own DFT identification parameters, ``fdd._replace(**values)``; they change
    only the bank (θ, J_f, J_d and the alarms are those of (α, β, γ)).  None: ``fdd``'s (or
    ``grid``) for every tuning.

    ``required`` (C,) bool: the fault cases that are requirements (:class:`TuningEvaluation`);
    None: all of them.

    Vectorised: one compiled pass over the residuals computes θ of all P tunings at once
    (the recursion of :func:`library_theta`, which is the simulator's), the running maxima
    over the run and over the detection window; a second pass finds the first crossing of
    each faulty scenario; the DFT bank (the kernel's own update) runs once per distinct
    (scenario, start, bank parameters) (:func:`identify_offline`).  The passes read the ragged
    residuals in place (no copy of them).  Memory besides the library: a few (P, L) arrays.
    """
    X = np.atleast_2d(np.asarray(X, float))
    P = X.shape[0]
    grids, group = bank_groups(fdd, variables, P, grid)
    m_f, m_d, m_t = lib.masks()
    faulty = lib.case >= 0
    C = int(n_cases if n_cases is not None else (lib.case.max() + 1 if faulty.any() else 0))
    e_g, b_d, al = _constants(X, lib.ts_s)
    vals, offs = lib.values, lib.offsets
    n_steps = np.asarray(lib.n_steps, np.int64)
    n_f = np.asarray(lib.n_f, np.int64)
    win = np.asarray(lib.win_steps, np.int64)
    mx, mw = _stats(vals, offs, n_steps, n_f, win, e_g, b_d, al)
    wf, jf = _worst_scenario(mx, m_f, np.argmax, 0.0)  # J_f: the largest max θ (eq. 15)
    wd, jd = _worst_scenario(mw, m_d, np.argmin, np.inf)  # J_d: the smallest window max (16)
    if thresholds is not None:
        thr = np.broadcast_to(np.asarray(thresholds, float), (P,)).copy()
    else:
        thr = np.where(np.isfinite(jd), jf + kappa * (jd - jf), jf)
    rows = np.flatnonzero(faulty & (m_d | m_t))
    starts = np.full((P, lib.size), -1, np.int64)
    if rows.size:
        starts[:, rows] = _first_cross(vals, offs, n_steps, rows, e_g, b_d, al, thr)
    st_t = np.where(m_t[None, :], starts, -1)
    id_step, id_bin = identify_offline(vals, lib.identification_offsets(), st_t, n_steps,
                                       grids, fdd.window, lib.rod_input_offsets(),
                                       group=group, bins=True)
    theta_det = np.full((P, C), np.nan)
    for c in range(C):
        sel = m_t & (lib.case == c)
        if not sel.any():
            continue
        ok = id_step[:, sel] >= 0
        val = (id_step[:, sel] - n_f[sel][None, :]) * lib.ts_s / lib.t_detec_s[sel][None, :]
        theta_det[:, c] = np.where(ok, val, MISSED_THETA_DET).max(axis=1)
    req = (np.ones(C, bool) if required is None
           else np.asarray(required, bool).reshape(-1))
    if req.size != C:
        raise ValueError(f"required has {req.size} entries for {C} fault cases")
    case_req = np.zeros(lib.size, bool)  # per scenario: a faulty one of a required case
    case_req[faulty] = req[lib.case[faulty]]
    m_req = m_t & case_req
    wrong = named_wrongly(grids[0], id_step, id_bin, lib, m_req)
    n_t = int(m_req.sum())
    wrong_bins = wrong.sum(axis=1).astype(np.int64)
    freq_err = wrong_bins / n_t if n_t else np.zeros(P)
    sel = faulty & (m_d | m_t)
    if sel.any():
        d = (starts[:, sel] - n_f[sel][None, :]) * lib.ts_s
        hit = starts[:, sel] >= 0
        tdw = np.where(hit, d, np.inf).max(axis=1)
        tdn = np.where(hit, d / lib.t_detec_s[sel][None, :], MISSED_THETA_DET).max(axis=1)
    else:
        tdw = np.zeros(P)
        tdn = np.zeros(P)
    gap = jd - jf
    with np.errstate(divide="ignore", invalid="ignore"):
        gn = np.where(jd > 0, gap / jd, -np.inf)
    if C:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # a case without scenarios: NaN
            tw = (np.nanmax(theta_det[:, req], axis=1) if req.any()
                  else np.zeros(P))
    else:
        tw = np.zeros(P)
    return TuningEvaluation(
        J_f=jf, J_d=jd, gap=gap, gap_normalized=gn, threshold=thr, theta_det=theta_det,
        theta_det_worst=tw, td_worst=tdw, worst_f=wf, worst_d=wd, tdn_worst=tdn,
        wrong_bins=wrong_bins, frequency_error=np.asarray(freq_err, float),
        id_bin=np.where(m_t[None, :], id_bin, -1) if bins else None,
        wrong_bin=wrong if bins else None,
        required=None if required is None else req,
    )


def true_frequency_hz(lib: ResidualLibrary) -> np.ndarray:
    """(L,) the OFC frequency of each faulty scenario, 3 / t_detec (t_detec is three periods,
    :func:`clearance.simulation.engine.prepare`), NaN without a fault."""
    t = np.asarray(lib.t_detec_s, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where((lib.case >= 0) & np.isfinite(t) & (t > 0), 3.0 / t, np.nan)


def named_wrongly(grid: DftGrid, id_step: np.ndarray, id_bin: np.ndarray, lib: ResidualLibrary,
                  mask: np.ndarray) -> np.ndarray:
    """(P, L) bool: the scenarios ``mask`` that the bank names (``id_step`` >= 0) but not as the
    simulator's ``frequency_correct`` counts right: before the onset (a false identification)
    or in a bin that does not contain the true frequency (:func:`true_frequency_hz`; the bins
    of :func:`clearance.fdd.dft.bin_of_frequency`, edges widened by the gate's margin, as the
    simulator's ``SimulationResult.true_bins``).  The bins' edges depend on the band and Ts
    only, the same for every tuning."""
    lo, hi = bin_of_frequency(grid, true_frequency_hz(lib))
    right = (id_step >= np.asarray(lib.n_f, np.int64)[None, :]) & (lo >= 0)[None, :] & (
        (id_bin == lo[None, :]) | (id_bin == hi[None, :]))
    return (id_step >= 0) & ~right & np.asarray(mask, bool)[None, :]


def evaluate_tunings_reference(lib: ResidualLibrary, X: np.ndarray, fdd: FddParams, *,
                               kappa: float = 0.5) -> tuple[np.ndarray, np.ndarray,
                                                            np.ndarray]:
    """(J_f, J_d, first crossing (P, L)) from :func:`library_theta` (numpy): the oracle of the
    compiled passes in the tests."""
    X = np.atleast_2d(np.asarray(X, float))
    m_f, m_d, _ = lib.masks()
    run, win = _steps_mask(lib), _window_mask(lib)
    out_f, out_d, starts = [], [], []
    for a, b, g in X:
        th = library_theta(lib, a, b, g)
        mx = np.where(run, th, -np.inf).max(axis=1)
        mw = np.where(win, th, -np.inf).max(axis=1)
        jf = mx[m_f].max() if m_f.any() else 0.0
        jd = mw[m_d].min() if m_d.any() else np.inf
        thr = jf + kappa * (jd - jf) if np.isfinite(jd) else jf
        fire = run & (th >= thr)
        starts.append(np.where(fire.any(axis=1), fire.argmax(axis=1), -1))
        out_f.append(jf)
        out_d.append(jd)
    return np.array(out_f), np.array(out_d), np.array(starts)


def _stats(values, offsets, n_steps, n_f, win, e_g, b_d, al):
    from clearance._jit import jitted

    return jitted(_stats_ragged, parallel=True, top=True)(values, offsets, n_steps, n_f, win,
                                                          e_g, b_d, al)


def _first_cross(values, offsets, n_steps, rows, e_g, b_d, al, thr):
    from clearance._jit import jitted

    return jitted(_first_cross_ragged, parallel=True, top=True)(
        values, offsets, n_steps, np.asarray(rows, np.int64), e_g, b_d, al,
        np.asarray(thr, float))


def _stats_ragged(values, offsets, n_steps, n_f, win, e_g, b_d, alpha):
    """max θ over the run (m = 1..n_steps) and over the window [n_f, n_f + win] of every
    (tuning, scenario): (P, L) each.  θ_m = ξ_m + α|r_m|, ξ_m = e_g ξ_{m−1} + b_d |r_{m−1}|:
    the kernel's update, operation for operation; r_m of scenario l is
    ``values[offsets[l] + m]``."""
    L = offsets.shape[0]
    P = e_g.shape[0]
    mx = np.full((P, L), -np.inf)
    mw = np.full((P, L), -np.inf)
    for l in prange(L):
        xi = np.zeros(P)
        bx = np.full(P, -np.inf)
        bw = np.full(P, -np.inf)
        nf = n_f[l]
        ne = nf + win[l]
        o = offsets[l]
        rn = abs(values[o])
        for m in range(1, n_steps[l] + 1):
            ra = rn
            rn = abs(values[o + m])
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


def _first_cross_ragged(values, offsets, n_steps, rows, e_g, b_d, alpha, thr):
    """First step m in 1..n_steps with θ_m ≥ J_th of each (tuning, scenario ``rows[k]``),
    (P, K), -1 if none (the decision of eq. 14)."""
    K = rows.shape[0]
    P = e_g.shape[0]
    out = np.full((P, K), -1, np.int64)
    for k in prange(K):
        l = rows[k]
        o = offsets[l]
        xi = np.zeros(P)
        first = np.full(P, -1, np.int64)
        left = P
        rn = abs(values[o])
        for m in range(1, n_steps[l] + 1):
            ra = rn
            rn = abs(values[o + m])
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


def identify_offline(values: np.ndarray, offsets: np.ndarray, starts: np.ndarray,
                     n_steps: np.ndarray, grid: DftGrid | Sequence[DftGrid], window: str,
                     rod_offsets: np.ndarray | None = None, *,
                     group: np.ndarray | None = None, bins: bool = False):
    """Identification step of each (tuning, scenario) whose bank starts at ``starts``.

    The bank is the kernel's own (:func:`clearance.simulation.kernel._dft_update`, compiled),
    fed r_start, r_start+1, ... exactly as in the simulator; r_m of scenario l is
    ``values[offsets[l] + m]`` (a :class:`ResidualLibrary`'s ragged residuals), its measured
    rod position y_m ``values[rod_offsets[l] + m]`` (:meth:`ResidualLibrary.rod_input_offsets`;
    0 where ``rod_offsets`` is None or -1; read only by the ``residual_or_rod`` dominance test).

    ``grid``: the bank's grid, or a sequence of grids with ``group`` (P,) the index of each
    tuning's grid (its own DFT parameters, :func:`bank_groups`); the bank's arrays are built
    once per grid.

    Returns
    -------
    (P, L) steps, -1 if not identified (or not started); with ``bins`` also (P, L) the bin
    named (the kernel's return value: a bin of the grid, also with staggered windows, whose
    columns ``l hop + s`` :func:`~clearance.simulation.kernel._dominant_bin_hop` folds to
    their bin l), -1 where none.  Pairs with the same (scenario, start, grid) are computed
    once (in parallel, one compiled call per distinct grid).
    """
    P, L = starts.shape
    grids = [grid] if isinstance(grid, DftGrid) else list(grid)
    out = np.full((P, L), -1, np.int64)
    out_bin = np.full((P, L), -1, np.int64)
    pi, li = np.nonzero(starts >= 0)
    if pi.size == 0:
        return (out, out_bin) if bins else out
    st = starts[pi, li].astype(np.int64)
    gi = (np.zeros(pi.size, np.int64) if group is None
          else np.asarray(group, np.int64)[pi])
    width = int(np.max(n_steps)) + 2
    code = (gi * L + li.astype(np.int64)) * width + st
    uniq, inv = np.unique(code, return_inverse=True)
    keys = np.column_stack([(uniq // width) % L, uniq % width]).astype(np.int64)
    ugrp = uniq // (width * L)
    rod = (np.full(offsets.shape, -1, np.int64) if rod_offsets is None
           else np.asarray(rod_offsets, np.int64))
    ids = np.full(uniq.size, -1, np.int64)
    ib = np.full(uniq.size, -1, np.int64)
    # uniq is sorted by group first: each grid's pairs are one contiguous run
    edges = np.flatnonzero(np.diff(ugrp)) + 1
    for a, e in zip(np.concatenate([[0], edges]), np.concatenate([edges, [uniq.size]])):
        ids[a:e], ib[a:e] = _identify_pairs(values, offsets, rod, keys[a:e], n_steps,
                                            grids[int(ugrp[a])], window)
    out[pi, li] = ids[inv.reshape(-1)]
    out_bin[pi, li] = ib[inv.reshape(-1)]
    return (out, out_bin) if bins else out


def _identify_pairs(values, offsets, rod_offsets, keys, n_steps, grid, window):
    """(steps, bins) of the pairs ``keys`` (K, 2) = (scenario, start) on one grid."""
    from clearance._jit import jitted
    from clearance.simulation.kernel_driver import bank_arrays

    fn = jitted(_identify_ragged, parallel=True, top=True)
    return fn(np.asarray(values, np.float64), np.asarray(offsets, np.int64),
              np.asarray(rod_offsets, np.int64), np.ascontiguousarray(keys, np.int64),
              np.asarray(n_steps, np.int64), *bank_arrays(grid), window == "sliding")


def _identify_ragged(values, offsets, rod_offsets, keys, n_steps, w_re, w_im, wn_re, wn_im,
                     n_win, tab, min_count, sliding):
    K = keys.shape[0]
    M = n_win.shape[0]
    nmax = 1
    for m in range(M):
        nmax = max(nmax, n_win[m])
    out = np.full(K, -1, np.int64)
    out_bin = np.full(K, -1, np.int64)
    for k in prange(K):
        y_re = np.zeros((1, M))
        y_im = np.zeros((1, M))
        s_re = np.ones((1, M))
        s_im = np.zeros((1, M))
        cnt = np.zeros((1, M), np.int64)
        for m in range(M):  # a staggered column starts later (dft_hop)
            cnt[0, m] = -int(tab[T_OFFSET, m])
        n_seen = np.zeros(1, np.int64)
        n_buf = nmax if (sliding or tab[1, 0] > 0.5) else 1
        # with the rod veto the running sums of y follow those of r (kernel._dft_update)
        buf = np.zeros((1, 2 * n_buf if tab[T_ROD_VETO, 0] > 0.0 else n_buf))
        aux = np.zeros((1, DFT_AUX_ROWS, M))  # the selective rule's state (kernel._dft_update)
        li = keys[k, 0]
        st = keys[k, 1]
        o = offsets[li]
        ro = rod_offsets[li]
        for m1 in range(st, n_steps[li] + 1):
            ry = values[ro + m1] if ro >= 0 else 0.0
            best = _dft_update(0, values[o + m1], ry, y_re, y_im, s_re, s_im, cnt, n_seen,
                               buf, nmax, w_re, w_im, wn_re, wn_im, n_win, tab, min_count,
                               sliding, aux)
            if best >= 0:
                out[k] = m1
                out_bin[k] = best  # the bin (kernel: iout[IO_ID_BIN] = best_m)
                break
    return out, out_bin


prange = range  # the compiled loops get numba.prange (clearance._jit.jitted(parallel=True))

from clearance.simulation.kernel import (  # noqa: E402  (the kernel's bank)
    DFT_AUX_ROWS,
    T_OFFSET,
    T_ROD_VETO,
    _dft_update,
)
