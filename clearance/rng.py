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
    """Vector of :func:`scenario_key` for an array of scenario seeds, shape (B,) uint64."""
    seeds = np.asarray(scenario_seeds).reshape(-1)
    return np.array(
        [scenario_key(campaign_seed, int(s), purpose) for s in seeds], dtype=np.uint64
    )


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
