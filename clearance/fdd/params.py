"""Parameters of the FDD chain: residual generator, Narendra evaluation, decision, DFT bank.

One record, :class:`FddParams`, holds every tuning value of the chain of paper Fig. 1
(eq. 7, 12-14, 18-20).  It is read from ``configs/fdd.toml`` (table ``[fdd]``) by
:func:`load_fdd` and written back by :func:`fdd_to_toml` (load -> save -> load round-trips).

Units: time in s, rates in s^-1, frequencies in Hz, residual amplitudes in mm of rod.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, NamedTuple

from clearance.config import (
    build_record,
    check_keys,
    default_config_path,
    dict_to_toml,
    load_toml,
    record_to_dict,
)
from clearance.errors import ConfigError, RangeError
from clearance.fdd.dft import (
    DOMINANCE_SIGNALS,
    IDENTIFICATION_RULES,
    MAX_DEFERRAL,
    MAX_FIRST_CLEAR,
    NEIGHBOUR_RULES,
    check_grid_inputs,
)

__all__ = ["FddParams", "fdd_from_table", "fdd_to_toml", "load_fdd", "WINDOW_POLICIES"]

#: Window policies of the recursive DFT bank (see :mod:`clearance.fdd.dft`).
WINDOW_POLICIES = ("restart", "sliding")


class FddParams(NamedTuple):
    """Tuning of the FDD chain.

    Attributes
    ----------
    a_per_s
        Detector pole a [s^-1] of eq. (7), (11).
    k0_per_s
        Nominal actuator gain k0 [s^-1] of eq. (7) (paper: 14).
    alpha, beta
        Narendra weights of eq. (12), (13) (>= 0, dimensionless resp. [s^-1]).
    gamma_per_s
        Continuous-time forgetting factor gamma [s^-1] of eq. (12), (13) (> 0).
    threshold
        Decision threshold J_th of eq. (14), in units of theta [mm].
    f_min_hz, f_max_hz
        Frequency band of the OFC to identify [Hz] (eq. 19).
    a_id_mm
        Smallest residual oscillation amplitude A_id [mm] that the DFT bank must identify;
        the per-bin threshold is J_th,freq = A_id * (N/2) * J_n.
    j_n
        Normalised DFT threshold J_n (paper: 2/pi).
    window
        DFT window policy, ``"restart"`` (paper) or ``"sliding"``.
    identification
        Identification rule of the DFT bank: ``"selective"`` (default; mean-removed full
        windows, a bin fires only if it beats the lower-neighbour reference sum of the same
        window; needs ``window = "restart"``) or ``"paper"`` (eq. 18-20 with ``dft_min_fill``).
        See :mod:`clearance.fdd.dft`.
    dft_gate_divisor
        Selective rule only: the frequency gate's lag is ``round(N / dft_gate_divisor)``
        samples, in [6, 20] (default 6; see :mod:`clearance.fdd.dft`).
    dft_min_fill
        Paper rule only: fraction of its window N a bin must have accumulated before it may
        identify (0: the paper's partial sums; 1: full windows only; the selective rule always
        decides on full windows).  See :mod:`clearance.fdd.dft`.
    ts_s
        Sampling period Ts [s] of the FDD chain (0.01).
    saturation_gate_mm
        Saturation-aware residual generation: while the monitor's own signals show the
        servo-valve current saturated, ``|u_n - y_n| >= saturation_gate_mm``, the LPV model
        (which has no rate or current limit) does not describe the actuator, and its equation
        error is not fed to the residual generator (r decays freely, eq. 10 with zero input);
        see :func:`clearance.fdd.residual.residual_step`.  0 disables the gate (the paper's
        generator).
    dft_dominance
        Selective rule only: the factor lambda of the lower-bin dominance test (a bin whose
        full window passes may identify only if its normalised magnitude is at least lambda
        times that of every lower-frequency bin's current partial window); 0 (default for files
        without the key) disables it.  See :mod:`clearance.fdd.dft`.
    dft_dominance_confirmed
        Selective rule only: the dominance factor lambda_c <= lambda for a *confirmed* bin (one
        of whose earlier full windows passed); 0 (default for files without the key) waives the
        test for it.  See :mod:`clearance.fdd.dft`.
    dft_neighbour_rule
        Selective rule only: how two neighbouring bins that pass at the same step are told
        apart: ``"ratio"`` (default for files without the key: the larger |Y'|/J_th,freq wins)
        or ``"gate"`` (the lower bin's frequency gate decides on which side of their shared
        edge the oscillation lies).  See :mod:`clearance.fdd.dft`.
    dft_edge_deferral
        Selective rule only: the edge deferral delta in [0, 0.25] (relative): a bin whose gate
        puts the frequency less than delta above its lower edge (shared with a lower bin) may
        name it only at a window end of that bin, where the neighbour decision applies; 0
        (default for files without the key) defers nothing.  See :mod:`clearance.fdd.dft`.
    dft_dominance_signal
        Selective rule only: what the lower-bin dominance test reads: ``"residual"`` (default
        for files without the key: r_id) or ``"residual_or_rod"`` (a bin passes if it
        dominates the lower bins in r_id or in the measured rod position y).  See
        :mod:`clearance.fdd.dft`.
    dft_rod_veto
        Selective rule only: the rod veto factor k in [0, 1] (item 7 of
        :mod:`clearance.fdd.dft`): a bin that passes on r_id is dropped where the frequency
        gate of the measured rod position y fails and y's gated window is the clearly better
        single-sinusoid fit, ``1 - rho_y^2 < k (1 - rho_r^2)``; 0 (default for files without
        the key) vetoes nothing.  Needs ``dft_dominance_signal = "residual_or_rod"`` (the bank
        then reads y).
    dft_rod_veto_misfit
        Selective rule only: the rod veto acts only where y's misfit ``1 - rho_y^2`` is also
        below this value, in (0, 1] (1: no such floor, the default for files without the key;
        0.005 measured with k = 0.25).  See :mod:`clearance.fdd.dft`, item 7.
    dft_hop
        Selective rule only: overlapping windows (item 8 of :mod:`clearance.fdd.dft`): each
        bin judges a window of its N samples every N / dft_hop samples (dft_hop staggered
        restart windows per bin); an integer in [1, 20] that divides the top bin's N; 1
        (default for files without the key) is the restart window of the rule before.
    dft_first_deferral
        Selective rule only: in a window whose gate has fewer than N terms (the first windows
        after the alarm), a bin whose gate puts the frequency less than this far above its
        lower edge waits for a window end it shares with the bin below, in [0, 0.25]; 0
        (default for files without the key) defers nothing.  See :mod:`clearance.fdd.dft`.
    dft_first_clear
        Selective rule only: a candidate whose full window dominates every lower bin's
        partial window by this factor (mean-removed magnitude, on r_id or, with the rod
        signal, on y) does not wait for the first-window deferral, in [0, 10]; 0 (default
        for files without the key) exempts nothing.  Needs ``dft_first_deferral > 0`` and
        ``dft_dominance > 0``.  See :mod:`clearance.fdd.dft`, item 9.
    dft_rod_rescue
        Selective rule only: the rod rescue factor k_r in [0, 1]: a full window whose gate
        fails on r_id passes it where y's gate passes and y's gated window is the clearly
        better sinusoid fit, ``1 - rho_y^2 < k_r (1 - rho_r^2)``; 0 (default for files without
        the key) rescues nothing.  Needs ``dft_rod_veto > 0``.  See :mod:`clearance.fdd.dft`,
        item 10.
    dft_first_deferral_rod
        Selective rule only: the first-window deferral also holds a candidate whose gate on y
        reads the frequency less than this far above the bin's lower edge, in [0, 0.25]; 0
        (default for files without the key) reads r_id's gate alone.  Needs ``dft_rod_veto >
        0`` and ``dft_first_deferral > 0``.  Item 10.
    """

    a_per_s: float
    k0_per_s: float
    alpha: float
    beta: float
    gamma_per_s: float
    threshold: float
    f_min_hz: float
    f_max_hz: float
    a_id_mm: float
    j_n: float = 2.0 / math.pi
    window: str = "restart"
    identification: str = "selective"
    dft_gate_divisor: float = 6.0
    dft_min_fill: float = 0.0
    ts_s: float = 0.01
    saturation_gate_mm: float = 0.0
    dft_dominance: float = 0.0
    dft_dominance_confirmed: float = 0.0
    dft_neighbour_rule: str = "ratio"
    dft_edge_deferral: float = 0.0
    dft_dominance_signal: str = "residual"
    dft_rod_veto: float = 0.0
    dft_rod_veto_misfit: float = 1.0
    dft_hop: int = 1
    dft_first_deferral: float = 0.0
    dft_first_clear: float = 0.0
    dft_rod_rescue: float = 0.0
    dft_first_deferral_rod: float = 0.0

    BOUNDS = {  # class attributes read by build_record (not fields)
        "a_per_s": (1e-3, 1e4),
        "k0_per_s": (1e-3, 1e4),
        "alpha": (0.0, 1e6),
        "beta": (0.0, 1e6),
        "gamma_per_s": (1e-9, 1e4),
        "threshold": (0.0, 1e9),
        "f_min_hz": (1e-6, 1e4),
        "f_max_hz": (1e-6, 1e4),
        "a_id_mm": (1e-9, 1e6),
        "j_n": (1e-6, 1.0),
        "dft_min_fill": (0.0, 1.0),
        "dft_gate_divisor": (6.0, 20.0),
        "ts_s": (1e-6, 1.0),
        "saturation_gate_mm": (0.0, 1e3),
        "dft_dominance": (0.0, 100.0),
        "dft_dominance_confirmed": (0.0, 100.0),
        "dft_edge_deferral": (0.0, MAX_DEFERRAL),
        "dft_rod_veto": (0.0, 1.0),
        "dft_rod_veto_misfit": (1e-6, 1.0),
        "dft_hop": (1, 20),
        "dft_first_deferral": (0.0, MAX_DEFERRAL),
        "dft_first_clear": (0.0, MAX_FIRST_CLEAR),
        "dft_rod_rescue": (0.0, 1.0),
        "dft_first_deferral_rod": (0.0, MAX_DEFERRAL),
    }
    INTEGERS = frozenset({"dft_hop"})
    CHOICES = {"window": WINDOW_POLICIES, "identification": IDENTIFICATION_RULES,
               "dft_neighbour_rule": NEIGHBOUR_RULES,
               "dft_dominance_signal": DOMINANCE_SIGNALS}


def _check_cross(p: FddParams, source: str | None, prefix: str) -> None:
    """Cross-field checks: a detector that can act (alpha + beta > 0, J_th > 0), f_min < f_max
    < Nyquist and a buildable DFT grid (eq. 19)."""
    if p.alpha == 0.0 and p.beta == 0.0:
        raise ConfigError("alpha = 0 and beta = 0 make theta of eq. (13) identically 0: the "
                          "detector would never alarm; expected alpha + beta > 0",
                          source=source, key=f"{prefix}alpha")
    if p.dft_dominance_confirmed > p.dft_dominance:
        raise ConfigError(f"dft_dominance_confirmed = {p.dft_dominance_confirmed!r} exceeds "
                          f"dft_dominance = {p.dft_dominance!r}; expected a factor <= "
                          "dft_dominance (a confirmed bin needs no more than an unconfirmed one)",
                          source=source, key=f"{prefix}dft_dominance_confirmed")
    if p.dft_rod_veto > 0.0 and not (p.identification == "selective" and p.dft_dominance > 0.0
                                     and p.dft_dominance_signal == "residual_or_rod"):
        raise ConfigError(f"dft_rod_veto = {p.dft_rod_veto!r} reads the rod position y, which "
                          "the bank takes only with identification = \"selective\", "
                          "dft_dominance > 0 and dft_dominance_signal = \"residual_or_rod\"; "
                          "expected 0 here or those settings", source=source,
                          key=f"{prefix}dft_rod_veto")
    if (p.dft_hop > 1 or p.dft_first_deferral > 0.0) and p.identification != "selective":
        key = "dft_hop" if p.dft_hop > 1 else "dft_first_deferral"
        raise ConfigError(f"{key} = {getattr(p, key)!r} is a setting of the selective rule; "
                          f"expected identification = \"selective\" or the key's default",
                          source=source, key=f"{prefix}{key}")
    if p.dft_first_clear > 0.0 and not (p.dft_first_deferral > 0.0 and p.dft_dominance > 0.0):
        raise ConfigError(f"dft_first_clear = {p.dft_first_clear!r} exempts candidates from the "
                          "first-window deferral by the dominance test's magnitudes; expected "
                          "0 here or dft_first_deferral > 0 and dft_dominance > 0",
                          source=source, key=f"{prefix}dft_first_clear")
    if p.dft_rod_rescue > 0.0 and not p.dft_rod_veto > 0.0:
        raise ConfigError(f"dft_rod_rescue = {p.dft_rod_rescue!r} reads the rod position's gate "
                          "sums, which the bank keeps only with dft_rod_veto > 0; expected 0 "
                          "here or dft_rod_veto > 0", source=source,
                          key=f"{prefix}dft_rod_rescue")
    if p.dft_first_deferral_rod > 0.0 and not (p.dft_rod_veto > 0.0
                                               and p.dft_first_deferral > 0.0):
        raise ConfigError(f"dft_first_deferral_rod = {p.dft_first_deferral_rod!r} reads the "
                          "rod position's gate in the first-window deferral; expected 0 here or "
                          "dft_rod_veto > 0 and dft_first_deferral > 0", source=source,
                          key=f"{prefix}dft_first_deferral_rod")
    if p.threshold <= 0.0:
        raise ConfigError(f"threshold = {p.threshold!r}: with J_th <= 0 every run alarms "
                          "(theta >= 0 always); expected J_th > 0", source=source,
                          key=f"{prefix}threshold")
    n1, _ = check_grid_inputs(
        p.f_min_hz, p.f_max_hz, p.ts_s, p.a_id_mm, p.j_n, source=source, prefix=prefix
    )
    if n1 % p.dft_hop:
        ok = [d for d in range(1, 21) if n1 % d == 0]
        raise RangeError(f"dft_hop = {p.dft_hop} does not divide the top bin's window N_1 = "
                         f"{n1} samples; expected one of {ok}", source=source,
                         key=f"{prefix}dft_hop")
    if p.identification == "selective" and p.window != "restart":
        raise RangeError(
            f'identification = "selective" needs window = "restart", got {p.window!r}',
            source=source, key=f"{prefix}window",
        )


def fdd_from_table(
    table: dict[str, Any], *, source: str | None = None, prefix: str = "fdd."
) -> FddParams:
    """Build and validate an :class:`FddParams` from the ``[fdd]`` TOML table.

    Raises
    ------
    ConfigError, RangeError
        Unknown, missing or out-of-range key (the message names ``source`` and the key).
    """
    p = build_record(FddParams, table, source=source, prefix=prefix)
    _check_cross(p, source, prefix)
    return p


def load_fdd(path: str | Path | None = None) -> FddParams:
    """Read the FDD parameters from a TOML file (default: the shipped ``configs/fdd.toml``).

    The file must contain exactly one table, ``[fdd]``.
    """
    path = Path(path) if path is not None else default_config_path("fdd.toml")
    doc = load_toml(path)
    check_keys(doc, ("fdd", "cleared"), required=("fdd",), source=str(path))
    if not isinstance(doc["fdd"], dict):
        raise ConfigError("expected a table", source=str(path), key="fdd")
    return fdd_from_table(doc["fdd"], source=str(path))


def load_cleared(path: str | Path | None = None) -> dict[str, Any] | None:
    """The ``[cleared]`` record of an FDD file (what the design was cleared for, written by
    ``clearance export-fdd``), or None when the file has none.

    See :func:`clearance.campaign.cleared_record` for its keys.
    """
    path = Path(path) if path is not None else default_config_path("fdd.toml")
    doc = load_toml(path)
    c = doc.get("cleared")
    if c is None:
        return None
    if not isinstance(c, dict):
        raise ConfigError("expected a table", source=str(path), key="cleared")
    return c


def fdd_to_toml(p: FddParams, header: str = "FDD parameters (written by clearance)",
                cleared: dict[str, Any] | None = None) -> str:
    """TOML text of ``p`` (table ``[fdd]``, floats at full precision), with the ``[cleared]``
    record when given.

    ``fdd_from_table(tomllib.loads(fdd_to_toml(p))["fdd"]) == p``.
    """
    table = {k: v if isinstance(v, str) else int(v) if k in FddParams.INTEGERS else float(v)
             for k, v in record_to_dict(p).items()}
    if not cleared:
        return dict_to_toml({"fdd": table}, header=header)
    import tomli_w

    head = "".join(f"# {line}\n".replace("# \n", "#\n") for line in header.splitlines())
    return head + ("\n" if head else "") + tomli_w.dumps({"fdd": table,
                                                          "cleared": dict(cleared)})
