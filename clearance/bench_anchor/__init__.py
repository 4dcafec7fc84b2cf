"""The plain-C anchor of ``clearance bench --anchor``: the open loop (actuator + FDD chain) in
the kernel's structure-of-arrays block layout (``open_loop.c``, shipped with the package),
compiled with the system C compiler and called through ctypes.

:func:`build` compiles it once per source and compiler into the kernel cache folder (None,
with the reason, when no compiler is found or it fails); :func:`run_open_loop` runs it on the
kernel's own packed inputs (:func:`clearance.simulation.kernel_driver.kernel_args`) on several
threads (ctypes releases the GIL), a block of ``anchor_block_size()`` scenarios at a time.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np

SOURCE = Path(__file__).resolve().parent / "open_loop.c"
#: Compiler flags: SIMD for this CPU and fast-math (which lets GCC call the C library's vector
#: sin/cos/log; the divergence test is on the bits, so it stays); the -march level is chosen
#: by :func:`march`.
CFLAGS = ("-O3", "-ffast-math", "-fopenmp-simd", "-fPIC", "-shared")


def march() -> str:
    """``-march`` for this CPU: the x86-64 level its flags support (GCC 12's ``native`` does
    not enable AVX-512 on every virtual CPU), else ``native``."""
    try:
        flags = set(Path("/proc/cpuinfo").read_text().split("flags")[1].split("\n")[0].split())
    except (OSError, IndexError):
        return "-march=native"
    if {"avx512f", "avx512dq", "avx512bw", "avx512vl"} <= flags:
        return "-march=x86-64-v4"
    if {"avx2", "fma", "bmi2"} <= flags:
        return "-march=x86-64-v3"
    return "-march=native"

_D, _I = ctypes.c_double, ctypes.c_int64
_P = ctypes.c_void_p


class _Args(ctypes.Structure):
    """``anchor_args`` of open_loop.c (same field order)."""

    _fields_ = ([(n, _I) for n in ("B", "T", "M", "nmax", "nsub", "P", "selective")]
                + [(n, _D) for n in ("ts", "ol_gain", "sigma", "quant", "kci", "kp", "imax",
                                     "dp", "dpref", "area", "kd", "arm", "surf", "chord", "ch0",
                                     "cha", "chd", "rod_min", "rod_max", "e_a", "q_s", "k_min",
                                     "k_max", "gate", "e_g", "b_d", "alpha", "thr")]
                + [(n, _P) for n in ("psi", "sc", "si", "dryc", "dry0", "bp_t", "bp_v", "nkey",
                                     "wkey", "w_re", "w_im", "n_win", "min_count", "tab", "fout",
                                     "iout", "buf")])


def compiler() -> str | None:
    """The system C compiler (``$CC``, ``cc``, ``gcc`` or ``clang``), or None."""
    for c in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if c and shutil.which(c):
            return shutil.which(c)
    return None


def build() -> tuple[ctypes.CDLL | None, str]:
    """The compiled anchor library and a note (the compiler, or why there is none)."""
    cc = compiler()
    if cc is None:
        return None, "no C compiler found (cc, gcc, clang or $CC): anchor skipped"
    from clearance._jit import cache_dir

    src = SOURCE.read_bytes()
    flags = (march(), *CFLAGS)
    tag = hashlib.sha256(src + cc.encode() + " ".join(flags).encode()
                         + b" link: -shared -lmvec -lm").hexdigest()[:16]
    out = cache_dir().parent / "anchor" / f"open_loop-{tag}.so"
    if not out.exists():
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_suffix(f".{os.getpid()}.tmp")
        obj = out.with_suffix(f".{os.getpid()}.o")
        # compiled with -ffast-math but linked without: linked with it, GCC adds a start-up
        # routine that sets flush-to-zero for the whole process (every later computation
        # of the kernel in it would change)
        for cmd in ([cc, *flags[:-1], "-c", "-o", str(obj), str(SOURCE)],
                    [cc, "-shared", "-o", str(tmp), str(obj), "-lmvec", "-lm"]):
            p = subprocess.run(cmd, capture_output=True, text=True)
            if p.returncode != 0:
                obj.unlink(missing_ok=True)
                return None, f"{cc} failed: {p.stderr.strip().splitlines()[:1]}"
        obj.unlink(missing_ok=True)
        os.replace(tmp, out)
    before = _flushes_subnormals()
    lib = ctypes.CDLL(str(out))
    if _flushes_subnormals() != before:
        raise RuntimeError(f"loading {out} changed the floating-point mode of the process")
    lib.anchor_run_blocks.argtypes = [ctypes.POINTER(_Args), _I, _I]
    lib.anchor_run_blocks.restype = ctypes.c_int
    lib.anchor_block_size.restype = ctypes.c_int
    return lib, f"{Path(cc).name} {' '.join(flags[:-2])}"


def _flushes_subnormals() -> bool:
    """Whether this thread flushes subnormal floats to zero (FTZ/DAZ)."""
    return bool(np.array([1e-310])[0] * 1.0 == 0.0)


def _ptr(a: np.ndarray) -> int:
    return a.ctypes.data


def run_open_loop(lib: ctypes.CDLL, batch, plant, fdd, threads: int | None = None,
                  S=None) -> dict:
    """The open loop of ``batch`` on the anchor: the kernel's outputs (``fout`` and ``iout``
    arrays, rows as :data:`clearance.simulation.kernel.FOUT_ROWS` / ``IOUT_ROWS``) and
    ``call_s``, the wall time of the C calls alone; ``S`` an engine.prepare of the batch."""
    import time

    from clearance.fdd.lpv import lpv_coefficients_at
    from clearance.fdd.residual import _PSI_COEF, K_MAX_TS
    from clearance.models.atmosphere import FT_TO_M, KT_TO_MS
    from clearance.simulation import kernel as K
    from clearance.simulation.engine import OPEN_LOOP_GAIN_MM, prepare
    from clearance.simulation.kernel_driver import kernel_args, run_threads

    S = prepare(batch, plant, fdd) if S is None else S
    kp, kf, ki, kr, _ = kernel_args(batch, plant, fdd, S, np.zeros(0, np.int64), True,
                                    OPEN_LOOP_GAIN_MM)
    fin, B = ki.fin, batch.size
    c0, c1, c2 = lpv_coefficients_at(plant.lpv, fin[K.F_VCAS_TRIM] / KT_TO_MS
                                     + fin[K.F_ERR_VCAS_KT], fin[K.F_H0] / FT_TO_M
                                     + fin[K.F_ERR_H_FT], fin[K.F_M_EST], fin[K.F_XCG_EST])
    rows = [K.F_X0, K.F_V0, K.F_QBAR_HINGE0, K.F_ALPHA_T0, K.F_MAN_START, K.F_MAN_P1,
            K.F_MAN_P2, K.F_MAN_P3, K.F_F_AMP, K.F_F_FREQ, K.F_F_PHASE, K.F_F_OFFSET,
            K.F_F_HOLD, K.F_G_ONSET, K.F_G_RATE, K.F_G_AMP_W]
    sc = np.ascontiguousarray(np.vstack([fin[rows], np.broadcast_to(c0, (B,)),
                                         np.broadcast_to(c1, (B,)), np.broadcast_to(c2, (B,))]))
    si = np.ascontiguousarray(ki.iin[[K.I_MAN_KIND, K.I_F_KIND, K.I_N_F, K.I_WIN,
                                      K.I_N_STEPS]])
    nmax = int(max(1, kf.n_win.max()))
    fout = np.zeros((2, B))
    iout = np.zeros((4, B), np.int64)
    buf = np.zeros((B, nmax))
    psi = np.ascontiguousarray(_PSI_COEF, float)
    keep = (psi, sc, si, ki.dryc, ki.dry0, ki.bp_t, ki.bp_v, ki.nkey, ki.wkey, kf.w_re, kf.w_im,
            kf.n_win, kf.min_count, kf.tab, fout, iout, buf)
    A, rc, nc = plant.actuator, kf.rc, kf.nc
    args = _Args(
        B, kr.T, len(kf.w_re), nmax, A.n_substeps, ki.bp_t.shape[1],
        int(kf.tab[K.T_SELECTIVE, 0] > 0.5), kr.ts, kr.ol_gain_mm, kp.sensor_std_mm,
        kp.sensor_quant_mm, A.kci_mm_per_s_per_ma, A.kp_ma_per_mm, A.current_max_ma,
        A.supply_pressure_pa, A.reference_pressure_pa, A.piston_area_m2,
        A.damping_kd_n_s2_per_m2, A.lever_arm_m, A.surface_area_m2, A.surface_chord_m, A.ch0,
        A.ch_alpha_per_rad, A.ch_delta_per_rad, A.rod_min_mm, A.rod_max_mm, rc.e_a, rc.q_s,
        rc.k_min_per_s, K_MAX_TS / rc.ts_s, rc.gate_mm, nc.e_g, nc.b_d_s, kf.alpha,
        kf.threshold, *(_ptr(a) for a in keep))
    if kf.sliding:
        raise ValueError("the anchor implements the restart window only")
    # the C source's table rows (its enums) must be the kernel's
    if (K.T_THR2, K.T_LAG, K.T_GATE_QMIN, K.T_HOP, K.T_OFFSET) != (0, 2, 7, 19, 22):
        raise ValueError("open_loop.c's DFT table rows differ from kernel.DFT_TABLE_ROWS")
    blk = lib.anchor_block_size()
    nblk = (B + blk - 1) // blk

    def call(b, a):
        if lib.anchor_run_blocks(ctypes.byref(a), b, b + 1) != 0:
            raise ValueError("the anchor supports at most 128 DFT bins")

    t = time.perf_counter()
    run_threads(call, (args,), nblk, threads)
    call_s = time.perf_counter() - t
    del keep
    return {"fout": fout, "iout": iout, "call_s": call_s}
