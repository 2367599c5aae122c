"""Configuration and presets of the CIM layer."""

import json

import pytest

from cimloc.cim import CimConfig, CimError, list_presets, load_preset
from cimloc.cim.config import DACConfig, ProgrammingConfig


def test_fgcim45_is_the_papers_design_point():
    cfg = load_preset("fgcim45")
    assert "fgcim45" in list_presets() and "paper-calibrated" in list_presets()
    assert cfg.columns == 100 and cfg.technology_nm == 45
    assert cfg.dac.bits == 8 and cfg.dac.count == 3 and cfg.adc.bits == 8
    assert cfg.device_card == "default:nom"
    # parameters taken from the paper say so; ours say so too
    assert cfg.source_of("dac.bits").startswith("paper")
    assert cfg.source_of("adc.code_efficiency").startswith("ours")
    # the default computes its converters: no energy or latency override, none solved from the paper
    assert cfg.dac.energy_fom_J_per_step is None and cfg.adc.energy_fom_J_per_step is None
    assert cfg.dac.latency_ns is None and cfg.adc.latency_ns is None and cfg.array_settle_ns is None
    assert cfg.dac.calibrated_energy_J is None and cfg.adc.calibrated_energy_J is None
    assert not any(str(v).startswith("paper (calibrated)") for v in cfg.sources.values())
    for key in ("gate_capacitance_F", "output_node_capacitance_F", "dac.unit_capacitance_F", "adc.stage_bias_A"):
        assert cfg.source_of(key) != "ours" and len(cfg.source_of(key)) > 20  # a stated source, not the default
    assert cfg.source_of("gate_capacitance_F").startswith("ngspice")


def test_paper_calibrated_preset_says_what_it_took_from_the_paper():
    cal = load_preset("paper-calibrated")
    phys = load_preset("fgcim45")
    # the same array; the converters' energy per conversion is fom * 2^bits
    assert cal.columns == phys.columns and cal.device_card == phys.device_card
    assert cal.dac.calibrated_energy_J == cal.dac.energy_fom_J_per_step * 2**cal.dac.bits
    assert cal.adc.calibrated_energy_J == cal.adc.energy_fom_J_per_step * 2**cal.adc.bits
    for key in ("dac.energy_fom_J_per_step", "adc.energy_fom_J_per_step", "dac.latency_ns", "adc.latency_ns"):
        assert cal.source_of(key).startswith("paper (calibrated)")
    assert cal.source_of("array_load_F").startswith("paper (calibrated)")


def test_aihwkit_names():
    cfg = load_preset("fgcim45")
    assert cfg.dac.inp_res == pytest.approx(1 / 255)
    assert cfg.adc.out_res == pytest.approx(1 / 255)
    assert cfg.dac.inp_bound == (0.0, 1.0)
    assert cfg.adc.out_bound == cfg.adc.v_range_V


def test_round_trip_and_overrides(tmp_path):
    cfg = load_preset("fgcim45")
    p = cfg.save(tmp_path / "c.json")
    assert CimConfig.load(p) == cfg
    c2 = cfg.with_overrides({"columns": 256, "dac.bits": 6, "banking.tiles": [2, 2, 1]})
    assert c2.columns == 256 and c2.dac.bits == 6 and c2.banking.tiles == (2, 2, 1)
    assert load_preset(str(p)) == cfg
    cal = load_preset("paper-calibrated")
    assert CimConfig.load(cal.save(tmp_path / "cal.json")) == cal


@pytest.mark.parametrize(
    "override, field",
    [
        ({"dac.bits": 0}, "dac.bits"),
        ({"dac.bits": 17}, "dac.bits"),
        ({"dac.v_hi_V": -1.0}, "dac.v_hi_V"),
        ({"adc.code_efficiency": 1.0}, "adc.code_efficiency"),
        ({"columns": 0}, "columns"),
        ({"width_mode": "inches"}, "width_mode"),
        ({"programming.verify_tol_V": 1e-4}, "programming.verify_tol_V"),
        ({"banking.tiles": [2, 2]}, "banking.tiles"),
        ({"variability.sigma_vth_V": -0.01}, "variability.sigma_vth_V"),
        ({"digital.ops_per_tuple": {"fma": 3}}, "digital.ops_per_tuple.fma"),
        ({"dac.buffer_bias_A": 0.0}, "dac.buffer_bias_A"),
        ({"dac.energy_fom_J_per_step": -1.0}, "dac.energy_fom_J_per_step"),
        ({"adc.stage_capacitance_F": 0.0}, "adc.stage_capacitance_F"),
        ({"adc.latency_ns": "fast"}, "adc.latency_ns"),
        ({"tia.bias_A": -1e-6}, "tia.bias_A"),
        ({"output_toggle_rate": 1.5}, "output_toggle_rate"),
        ({"gate_capacitance_F": -1e-15}, "gate_capacitance_F"),
    ],
)
def test_bad_values_name_the_field(override, field):
    with pytest.raises(CimError) as ei:
        load_preset("fgcim45").with_overrides(override)
    assert f"field '{field}'" in str(ei.value)


def test_bad_preset_file_names_file_and_field(tmp_path):
    d = load_preset("fgcim45").to_dict()
    d["adc"]["bitz"] = 8
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(d))
    with pytest.raises(CimError) as ei:
        CimConfig.load(p)
    assert str(p) in str(ei.value) and "adc.bitz" in str(ei.value)
    with pytest.raises(CimError, match="unknown preset"):
        load_preset("nope")


def test_section_validation_directly():
    with pytest.raises(CimError, match="v_hi_V > v_lo_V"):
        DACConfig(v_lo_V=0.5, v_hi_V=0.5)
    with pytest.raises(CimError, match="fine_step_V"):
        ProgrammingConfig(step_V=0.001, fine_step_V=0.002)
    assert ProgrammingConfig(mean_bits=2, dvth_max_V=0.6).mean_step_V == pytest.approx(0.4)
