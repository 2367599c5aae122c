"""The floating-gate compute-in-memory likelihood engine, emulated end to end (Fig. 2, 5, 6, 12, 13).

- :mod:`~cimloc.cim.config` -- typed hardware configuration and presets (``fgcim45``);
- :mod:`~cimloc.cim.converters` -- DACs, TIA, the logarithmic ADC of eq. 14;
- :mod:`~cimloc.cim.columns` -- weights to integer column counts (Fig. 5a);
- :mod:`~cimloc.cim.programming` -- means to V_TH shifts, ISPP program-and-verify (Fig. 6);
- :mod:`~cimloc.cim.variability` -- device-to-device sigma(V_TH) (Fig. 11);
- :mod:`~cimloc.cim.mapping` / :mod:`~cimloc.cim.banking` -- DAC mapping, width modes, banks;
- :mod:`~cimloc.cim.modes` -- the two CIM modes: the array configuration and the map of a mode;
- :mod:`~cimloc.cim.array` -- :func:`program_array`, the programming of a map in named steps;
- :mod:`~cimloc.cim.programmed` -- :class:`ProgrammedArray`, the finished array
  (``log_likelihood`` for the particle filter);
- :mod:`~cimloc.cim.evaluation` / :mod:`~cimloc.cim.lookup` -- the direct path and the
  out-of-range policy, the lookup tables and their cache (the two paths agree bit for bit);
- :mod:`~cimloc.cim.circuits` / :mod:`~cimloc.cim.frame_cost` -- the periphery's and the array's
  energy and latency from circuit parameters, term by term; :mod:`~cimloc.cim.loads` -- the
  gate and output-node capacitances measured in ngspice;
- :mod:`~cimloc.cim.energy` -- latency, power, energy, the digital baseline of Fig. 13.
"""

from cimloc.lazy import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(
    __name__,
    {
        "cimloc.cim.errors": ("CimError",),
        "cimloc.cim.config": ("CimConfig", "list_presets", "load_preset"),
        "cimloc.cim.columns": ("ColumnAllocation", "allocate_columns"),
        "cimloc.cim.converters": ("dac_locate", "dac_voltage", "log_adc_code", "log_adc_level", "tia_voltage"),
        "cimloc.cim.programming": ("ProgramResult", "ispp_program", "quantize_shifts"),
        "cimloc.cim.variability": ("perturb_columns", "sample_vth_offsets"),
        "cimloc.cim.mapping": ("DacMapping", "dac_mapping", "device_scale_V_per_m", "device_widths_m"),
        "cimloc.cim.banking": ("bank_members", "truncation_bound"),
        "cimloc.cim.evaluation": ("Evaluation", "OUT_OF_RANGE"),
        "cimloc.cim.programmed": ("ProgrammedArray",),
        "cimloc.device.card": ("load_card",),
        "cimloc.cim.array": ("program_array",),
        "cimloc.cim.energy": ("ArrayActivity", "EnergyReport", "array_activity", "estimate_energy", "frame_time_s"),
    },
)
