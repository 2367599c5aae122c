"""The array's capacitive loads measured in ngspice on the Fig. 3a netlist of the device module.

The energy model (:mod:`cimloc.cim.energy`) charges the DACs for the gate lines they drive
and each column for its output node; the presets hold the two capacitances these functions
measure, and a test re-measures them.  Both use the card's design point (FreePDK45 BSIM4,
W = 90 nm, L = 50 nm, VDD = 1 V) with no added output load.

- :func:`gate_charge_capacitance`: a transient in which input ``inp`` steps from 0 to VDD
  while the other two sit at a fixed voltage; the charge through the input's source, less
  the gates' DC tunnelling current before and after the step, divided by VDD, is the
  capacitance one column's two gates of that input present to a DAC for a full step,
  Miller charge of the swinging output included.
- :func:`output_node_capacitance`: an AC analysis at a high frequency with a 1 A AC current
  into the output node at a DC operating point; ``C = Im(Y) / omega`` of the node
  admittance, which the stack's conductance does not enter.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["gate_charge_capacitance", "output_node_capacitance"]


def _spec(corner: str):
    from cimloc.device.spice import InverterSpec

    return InverterSpec(corner=corner, c_load_F=0.0)


def gate_charge_capacitance(inp: str = "X", others_V: float = 0.5, corner: str = "nom", rise_s: float = 1e-9) -> float:
    """Charge per volt one column's input ``inp`` draws over a 0 -> VDD step (F), from ngspice.

    Parameters
    ----------
    inp : str
        ``"X"``, ``"Y"`` or ``"Z"``.
    others_V : float
        DC voltage of the other two inputs (V).
    corner : str
        Process corner of the card's PDK.
    rise_s : float
        Rise time of the step (s).
    """
    from cimloc.device.spice import INPUTS, inverter_netlist, run_ngspice, spice_number

    spec = _spec(corner)
    vdd = spec.vdd_V
    r = spice_number(rise_s)
    src = {a: f"dc {spice_number(others_V)}" for a in INPUTS}
    src[inp] = f"dc 0 pwl(0 0 1n 0 {spice_number(1e-9 + rise_s)} {spice_number(vdd)} 10n {spice_number(vdd)})"
    control = [f"tran 1p 10n 0 {r}", f"wrdata q.txt i(v{inp.lower()})"]
    tab = run_ngspice(inverter_netlist(spec, control, src), outputs=["q"])["q"]
    t, i_in = tab[:, 0], -tab[:, 1]  # ngspice's branch current flows into the + node
    # the gates' DC tunnelling current before and after the step is not charge the DAC moves
    t_mid = 1e-9 + rise_s / 2
    leak = i_in[0] * t_mid + i_in[-1] * (t[-1] - t_mid)
    return (float(np.trapezoid(i_in, t)) - leak) / vdd


def output_node_capacitance(inputs_V: float = 0.5, corner: str = "nom", freq_Hz: float = 1e11) -> float:
    """Capacitance of one column's output node from its own transistors (F), ngspice AC.

    Parameters
    ----------
    inputs_V : float
        DC voltage of all three inputs at the operating point (V).
    corner : str
    freq_Hz : float
        Analysis frequency (Hz).
    """
    from cimloc.device.spice import INPUTS, inverter_netlist, run_ngspice, spice_number

    spec = _spec(corner)
    src = {a: f"dc {spice_number(inputs_V)}" for a in INPUTS}
    f = spice_number(freq_Hz)
    net = inverter_netlist(spec, [f"ac lin 1 {f} {f}", "wrdata a.txt v(out_0)"], src)
    # a 1 A AC current into out_0 (the source pushes current from out_0 through itself to 0,
    # so the node voltage is -Z)
    net = net.replace(".options method=gear", "IAC 0 out_0 dc 0 ac 1\n.options method=gear")
    tab = run_ngspice(net, outputs=["a"])["a"]
    z = complex(tab[0, 1], tab[0, 2])
    return float((1.0 / z).imag / (2.0 * math.pi * freq_Hz))
