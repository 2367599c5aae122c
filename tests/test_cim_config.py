"""Configuration and presets of the CIM layer."""

import json

import pytest

from cimloc.cim import CimConfig, CimError, list_presets, load_preset
from cimloc.cim.config import DACConfig, ProgrammingConfig


def test_fgcim45_is_the_papers_design_point():
    cfg = load_preset("fgcim45")
    assert "fgcim45" in list_presets()
    assert cfg.columns == 100 and cfg.technology_nm == 45
    assert cfg.dac.bits == 8 and cfg.dac.count == 3 and cfg.adc.bits == 8
    assert cfg.device_card == "default:nom"
    # parameters taken from the paper say so; ours say so too
    assert cfg.source_of("adc.energy_fom_J_per_step").startswith("paper")
    assert cfg.source_of("dac.latency_ns").startswith("paper")
    assert cfg.source_of("adc.code_efficiency").startswith("ours")
    # converter energies reproduce the paper's breakdown: 74% / 19% of 17 uW over 1.33 ms
    n = 100 * 185
    e_frame = 17e-6 * 1.33e-3
    assert n * cfg.adc.energy_per_conversion_J == pytest.approx(0.74 * e_frame, rel=1e-3)
    assert 3 * n * cfg.dac.energy_per_conversion_J == pytest.approx(0.19 * e_frame, rel=1e-3)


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
