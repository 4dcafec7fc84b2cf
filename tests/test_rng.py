"""Scenario keys: the vectorised SeedSequence hash equals numpy.random.SeedSequence."""

import numpy as np
import pytest

from clearance.rng import scenario_key, scenario_keys


def _reference(campaign_seed, seeds, purpose):
    out = []
    for s in seeds:
        w = np.random.SeedSequence([campaign_seed, int(s), purpose]).generate_state(2, np.uint32)
        out.append((int(w[0]) << 32) | int(w[1]))
    return np.array(out, np.uint64)


@pytest.mark.parametrize("campaign_seed", [0, 1, 20240801, 2**32 - 1])
@pytest.mark.parametrize("purpose", [0, 1, 3])
def test_vectorised_keys_equal_seedsequence(campaign_seed, purpose):
    rng = np.random.default_rng(campaign_seed % 97)
    seeds = np.r_[np.arange(50), rng.integers(0, 2**32, 200), 2**32 - 1]
    got = scenario_keys(campaign_seed, seeds, purpose)
    assert got.dtype == np.uint64
    np.testing.assert_array_equal(got, _reference(campaign_seed, seeds, purpose))


@pytest.mark.parametrize("campaign_seed", [0, 20240601, 2**32 - 1])
@pytest.mark.parametrize("purpose", [0, 1])
def test_two_word_seeds_vectorised(campaign_seed, purpose):
    """Seeds from 2**32 to 2**63 - 1 (the searches' per-candidate noise seeds), mixed with
    one-word seeds in one array, and the word boundaries."""
    rng = np.random.default_rng(3 + purpose)
    seeds = np.r_[rng.integers(2**32, 2**63 - 1, 300, dtype=np.int64), np.arange(5),
                  2**32 - 1, 2**32, 2**32 + 1, 2**63 - 1, rng.integers(0, 2**32, 40)]
    np.testing.assert_array_equal(scenario_keys(campaign_seed, seeds, purpose),
                                  _reference(campaign_seed, seeds, purpose))
    u = np.array([2**64 - 1, 2**63, 2**40], np.uint64)
    np.testing.assert_array_equal(scenario_keys(campaign_seed, u, purpose),
                                  _reference(campaign_seed, u, purpose))


def test_large_campaign_seeds_take_the_per_seed_path():
    seeds = np.array([2**32, 2**40 + 7, 3], np.int64)
    np.testing.assert_array_equal(scenario_keys(5, seeds), _reference(5, seeds, 0))
    np.testing.assert_array_equal(scenario_keys(2**33, np.array([1, 2])),
                                  _reference(2**33, [1, 2], 0))
    np.testing.assert_array_equal(scenario_keys(2**40, np.array([2**35, 2])),
                                  _reference(2**40, [2**35, 2], 0))
    assert scenario_keys(5, np.array([9]))[0] == scenario_key(5, 9)


def test_bad_seeds_are_rejected():
    with pytest.raises(ValueError, match="non-negative"):
        scenario_keys(1, np.array([-1, 2]))
    with pytest.raises(ValueError, match="integers"):
        scenario_keys(1, np.array([1.5]))
    assert scenario_keys(1, np.zeros(0, np.int64)).shape == (0,)
