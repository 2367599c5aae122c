"""Device layer: batching inverters into one ngspice netlist, and the card's eq. 11 current kernel.

1. Peak positions of 6 randomly offset inverters (the Monte Carlo / sensitivity step):
   all 6 as copies in one netlist and one ngspice run (ours) against one ngspice run per
   inverter.  Target: ratio >= 3.
2. ln I of eq. 11 with the card's I0, sigma, alpha for 100 columns x 1,000 input triples:
   the numba kernel against the NumPy version (``cimloc.maps.hmg.log_hmg``).  Target:
   ratio >= 2 on this 2-core machine.
"""

from __future__ import annotations

import numpy as np

from benchmarks.harness import compare
from cimloc.device.analyses import peaks_of_inputs
from cimloc.device.card import load_default_card
from cimloc.device.model import hmg_log_current, hmg_log_current_nb
from cimloc.device.spice import InverterSpec


def rows() -> list[dict]:
    spec = InverterSpec()
    offsets = np.random.default_rng(0).normal(0.0, 0.02, (6, 6))

    def batched():
        return peaks_of_inputs(spec, offsets, window_V=0.1)

    def one_by_one():
        return [peaks_of_inputs(spec, d[None], window_V=0.1) for d in offsets]

    out = [
        compare(
            "device/peaks_6_inverters",
            batched,
            "one ngspice run per inverter",
            one_by_one,
            repeats=1,
            baseline_repeats=1,
            warmup=0,
            target="ratio >= 3",
            n_inverters=6,
        )
    ]

    card = load_default_card("nom")
    rng = np.random.default_rng(1)
    v = np.repeat(rng.uniform(0, 1, (1000, 1, 3)), 100, axis=1).reshape(-1, 3)
    mu = np.tile(card.programmed_mu(rng.uniform(-0.1, 0.1, (100, 3))), (1000, 1))
    ln_i0 = float(np.log(card.i0_A))
    hmg_log_current_nb(v[:10], mu[:10], ln_i0, card.sigma_V, card.alpha_V)  # compile outside the timing
    out.append(
        compare(
            "device/card_log_current_100k",
            lambda: hmg_log_current_nb(v, mu, ln_i0, card.sigma_V, card.alpha_V),
            "numpy log_hmg",
            lambda: hmg_log_current(v, mu, card.i0_A, card.sigma_V, card.alpha_V),
            repeats=3,
            target="ratio >= 2",
            n_points=len(v),
        )
    )
    return out
