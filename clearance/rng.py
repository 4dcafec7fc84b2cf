"""Counter-based random numbers: a scenario's noise is a function of the scenario alone.

Every random draw of a scenario is ``normal(key, stream, n)`` where ``key`` is derived from
(campaign seed, scenario seed) through :class:`numpy.random.SeedSequence`, ``stream`` names
the use (sensor noise, turbulence) and ``n`` is the time-step index.  Nothing depends on the
batch a scenario sits in, its position, the batch size, the thread count or the backend.

The bit generator is the SplitMix64 output function applied to ``key + (c + 1)·φ64``
(``φ64`` = 0x9E3779B97F4A7C15, the golden-ratio increment), i.e. exactly the SplitMix64
sequence seeded with ``key``, read at position ``c``; SplitMix64 passes BigCrush
(Steele, Lea & Flood, OOPSLA 2014).  One 64-bit word gives two 32-bit uniforms and, through
the Box-Muller transform, two independent standard normals.  The largest normal that can be
produced is sqrt(-2 ln 2^-33) ≈ 6.9σ.

All functions here are "ufunc-only": they run on numpy ``uint64`` arrays (wrapping integer
arithmetic) and on scalars inside numba-compiled code, and give bit-identical results.
"""

from __future__ import annotations

import numpy as np

from clearance.errors import ConfigError

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30 = np.uint64(30)
_S27 = np.uint64(27)
_S31 = np.uint64(31)
_S32 = np.uint64(32)
_ONE = np.uint64(1)
_LOW32 = np.uint64(0xFFFFFFFF)
_NSTREAM = np.uint64(4)
_TWO_M32 = 2.0**-32
_TWO_PI = 2.0 * np.pi

#: Stream numbers (at most 4 streams share one key's counter space).
STREAM_SENSOR = 0
STREAM_TURBULENCE = 1


def scenario_key(campaign_seed: int, scenario_seed: int, purpose: int = 0) -> np.uint64:
    """64-bit key of a (campaign seed, scenario seed, purpose) triple via ``SeedSequence``.

    Parameters
    ----------
    campaign_seed, scenario_seed
        Non-negative integers.
    purpose
        Separates the keys of independent random inputs (0: sensor, 1: turbulence).
    """
    words = np.random.SeedSequence([int(campaign_seed), int(scenario_seed), int(purpose)])
    w = words.generate_state(2, dtype=np.uint32)
    return np.uint64((int(w[0]) << 32) | int(w[1]))


def scenario_keys(campaign_seed: int, scenario_seeds: np.ndarray, purpose: int = 0) -> np.ndarray:
    """Vector of :func:`scenario_key` for an array of scenario seeds, shape (B,) uint64.

    Bit-identical to calling :func:`scenario_key` per seed (tests/test_rng.py checks it
    against :class:`numpy.random.SeedSequence`), but for the usual case -- the campaign seed
    and purpose below 2**32 (one 32-bit entropy word each) and every scenario seed below
    2**64 (one or two words: the searches' per-candidate seeds are 63-bit) -- the
    SeedSequence hash is evaluated over the whole array at once (:func:`_seedseq_keys`): a
    Python loop of B SeedSequence objects costs ~11 µs per scenario, 8 % of a ϑ_det search
    that ends its runs at the identification (cProfile of ``scripts/bench_search.py`` on
    theta_det/liquid-0.5).  Other seeds take the per-seed path.
    """
    seeds = np.asarray(scenario_seeds).reshape(-1)
    if seeds.size == 0:
        return np.zeros(0, np.uint64)
    if seeds.dtype.kind not in "iu":
        raise ConfigError(f"scenario seeds must be integers, got dtype {seeds.dtype}")
    lo, hi = int(seeds.min()), int(seeds.max())
    if lo < 0:
        raise ConfigError(f"scenario seeds must be non-negative, got {lo}")
    small = max(int(campaign_seed), int(purpose)) < 2**32 and min(
        int(campaign_seed), int(purpose)) >= 0 and hi < 2**64
    if small:
        return _seedseq_keys(int(campaign_seed), seeds.astype(np.uint64), int(purpose))
    return np.array(
        [scenario_key(campaign_seed, int(s), purpose) for s in seeds], dtype=np.uint64
    )


# The hash of numpy.random.SeedSequence (O'Neill's seed_seq mixing, pool of 4 words; see
# the numpy documentation of SeedSequence), for entropy = [campaign, scenario, purpose] of one
# 32-bit word each and no spawn key: the pool is mixed from the three words and one zero
# word, then two output words are drawn.  All arithmetic modulo 2**32 on uint32 arrays.
_SS_INIT_A = 0x43B0D7E5
_SS_MULT_A = 0x931E8875
_SS_INIT_B = 0x8B51F9DD
_SS_MULT_B = 0x58F38DED
_SS_MIX_L = 0xCA01F9DD
_SS_MIX_R = 0x4973F715
_SS_POOL = 4


def _seedseq_keys(campaign_seed: int, seeds: np.ndarray, purpose: int) -> np.ndarray:
    """:func:`scenario_key` for uint64 scenario seeds (B,), vectorised; returns (B,) uint64.

    SeedSequence turns each entropy integer into its 32-bit words, least significant first
    (one word below 2**32, two from there), so the entropy is [campaign, seed, purpose] +
    one zero pad word for a one-word seed and [campaign, seed_lo, seed_hi, purpose] for a
    two-word seed: four words either way, the pool size, and the hash constant advances per
    word position, not per value -- so both cases are one array pass, word by word."""
    u32 = np.uint32
    mask = 0xFFFFFFFF
    n = seeds.shape[0]
    hc = _SS_INIT_A  # the hash constant advances identically for every scenario: a Python int

    def hashmix(v: np.ndarray) -> np.ndarray:
        nonlocal hc
        v = v ^ u32(hc)
        hc = (hc * _SS_MULT_A) & mask
        v = v * u32(hc)
        return v ^ (v >> u32(16))

    with np.errstate(over="ignore"):
        two = seeds >= np.uint64(2**32)
        lo = (seeds & np.uint64(mask)).astype(u32)
        hi = (seeds >> np.uint64(32)).astype(u32)
        p = np.full(n, purpose, u32)
        entropy = [np.full(n, campaign_seed, u32), lo, np.where(two, hi, p),
                   np.where(two, p, u32(0))]
        pool = [hashmix(e) for e in entropy]
        for src in range(_SS_POOL):
            for dst in range(_SS_POOL):
                if src != dst:
                    h = hashmix(pool[src])
                    r = u32(_SS_MIX_L) * pool[dst] - u32(_SS_MIX_R) * h
                    pool[dst] = r ^ (r >> u32(16))
        out = []
        hb = _SS_INIT_B
        for k in range(2):
            v = pool[k] ^ u32(hb)
            hb = (hb * _SS_MULT_B) & mask
            v = v * u32(hb)
            out.append(v ^ (v >> u32(16)))
    return (out[0].astype(np.uint64) << np.uint64(32)) | out[1].astype(np.uint64)


def mix64(z):
    """SplitMix64 output function (ufunc-only, uint64 in and out)."""
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


def random_word(key, stream, counter):
    """64 random bits for (key, stream, counter); counter and stream are uint64-convertible."""
    c = np.uint64(counter) * _NSTREAM + np.uint64(stream)
    return mix64(key + (c + _ONE) * _GOLDEN)


def sensor_normal(key, stream, n):
    """Standard normal number n of a stream that uses both halves of each Box-Muller pair.

    Draw n is the cosine half of pair n // 2 for even n and the sine half for odd n, so a
    stream of one normal per step costs half a pair per step.  Returns a float (or array).
    """
    c, s = normal_pair(key, stream, np.uint64(n) >> _ONE)
    odd = 1.0 * ((np.uint64(n) & _ONE) == _ONE)
    return c + odd * (s - c)


def normal_pair(key, stream, counter):
    """Two independent standard normals (Box-Muller) for (key, stream, counter)."""
    w = random_word(key, stream, counter)
    u1 = ((w >> _S32) + 0.5) * _TWO_M32
    u2 = ((w & _LOW32) + 0.5) * _TWO_M32
    rad = np.sqrt(-2.0 * np.log(u1))
    ang = _TWO_PI * u2
    return rad * np.cos(ang), rad * np.sin(ang)
