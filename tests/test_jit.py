"""The compiled-kernel cache is keyed by the sources the kernel depends on, and only those."""

from __future__ import annotations

from clearance._jit import _module_closure, source_hash
from clearance.simulation import kernel as K


def test_kernel_cache_key_covers_the_inlined_physics_and_nothing_else():
    mods = _module_closure(K.run_block)
    for m in ("clearance.simulation.kernel", "clearance.models.actuator",
              "clearance.models.aircraft", "clearance.models.turbulence",
              "clearance.fdd.residual", "clearance.fdd.evaluation", "clearance.fdd.lpv",
              "clearance.simulation.maneuvers", "clearance._vrng", "clearance._jit"):
        assert m in mods, m
    for m in ("clearance.campaign", "clearance.cli", "clearance.report", "clearance.search.space",
              "clearance.tuning.campaign", "clearance.io.storage"):
        assert m not in mods, m
    assert source_hash(K.run_block) == source_hash(K.run_block)
    assert source_hash(K.run_block) != source_hash()  # the whole package is a different key
