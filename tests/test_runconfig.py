"""Run configuration files: --config FILE.toml (flags win), one-line errors, and config.toml that reproduces a run."""

from __future__ import annotations

import importlib.metadata as md
import json
import math
import tomllib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cimloc.cli import build_parser, main
from cimloc.runconfig import dependency_versions, dumps

# --------------------------------------------------------------------------- the TOML writer

_scalars = (
    st.text(max_size=12)
    | st.integers(min_value=-(2**63), max_value=2**63 - 1)
    | st.floats(allow_nan=False)
    | st.booleans()
)
_keys = st.text(min_size=1, max_size=8)
_flat = st.dictionaries(_keys, _scalars | st.lists(_scalars, max_size=4), max_size=6)
_nested = st.recursive(_flat, lambda inner: st.dictionaries(_keys, inner | _scalars, max_size=4), max_leaves=12)


@settings(max_examples=200, deadline=None)
@given(_nested)
def test_written_toml_reads_back_with_tomllib(data):
    assert tomllib.loads(dumps(data)) == data


def test_writer_spells_values_as_toml():
    text = dumps({"a-b": 0.01, "s": 'q"\\\n', "n": [1, 2.5, "x"], "f": True, "big": 1e300, "inf": -math.inf, "t": {}})
    assert 'a-b = 0.01\ns = "q\\"\\\\\\n"\nn = [1, 2.5, "x"]\nf = true\nbig = 1e+300\ninf = -inf\n\n[t]\n' == text
    with pytest.raises(TypeError, match="x: set"):
        dumps({"x": {1}})


# --------------------------------------------------------------------------- reading: precedence and errors


def _parse(*argv: str):
    return build_parser().parse_args(list(argv))


def test_file_sets_options_flags_override_and_defaults_fill_in(tmp_path):
    cfg = tmp_path / "run.toml"
    cfg.write_text(
        'command = "localize"\ndataset = "synthetic"\noutput = "out/a"\nparticles = 50\nseed = 3\n'
        'vth_sigma_mv = 20\nkld = true\nbackend = "cim"\n'
    )
    args = _parse("localize", "--seed", "7", "--config", str(cfg), "--pixels", "64")
    assert args.dataset == "synthetic" and str(args.output) == "out/a"  # required flags given by the file
    assert args.particles == 50 and args.backend == "cim" and args.kld is True
    assert args.vth_sigma_mv == 20.0 and isinstance(args.vth_sigma_mv, float)
    assert args.seed == 7 and args.pixels == 64  # flags before and after --config win
    assert args.weighting == "bayesian" and args.mode == "local"  # the defaults


def test_a_flag_given_at_its_default_value_still_wins(tmp_path):
    cfg = tmp_path / "run.toml"
    cfg.write_text('dataset = "synthetic"\noutput = "o"\nseed = 5\n')
    assert _parse("localize", "--config", str(cfg), "--seed", "0").seed == 0


def test_required_options_still_required_without_the_file(capsys):
    with pytest.raises(SystemExit) as e:
        _parse("localize", "--dataset", "synthetic")
    assert e.value.code == 2 and "-o/--output" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("text", "key", "words"),
    [
        ("framez = 4\n", "framez", "unknown key"),
        ('frames = "4"\n', "frames", "expected an integer"),
        ("frames = 4.0\n", "frames", "expected an integer"),
        ("frames = true\n", "frames", "expected an integer"),
        ('scale = "big"\n', "scale", "expected a number"),
        ("preset = 45\n", "preset", "expected a string"),
        ('backend = "fpga"\n', "backend", "expected one of gmm, hmgm, cim"),
        ('kld = "yes"\n', "kld", "expected true or false"),
        ('command = "map"\n', "command", "for cimloc map, not cimloc localize"),
        ('kind = "banks"\n', "kind", "unknown key"),
        ("seed = 1\nseed-x = [\n", None, "not valid TOML"),
        ("seed = 1\n[versions]\n", None, None),  # an empty versions table is fine: not an error
        ("frames = 2\nframes_ = 3\n", "frames_", "unknown key"),
    ],
)
def test_bad_file_is_one_line_naming_file_and_key(tmp_path, capsys, text, key, words):
    cfg = tmp_path / "bad.toml"
    cfg.write_text(text)
    argv = ["localize", "--config", str(cfg), "--dataset", "synthetic", "-o", str(tmp_path / "o")]
    if words is None:
        assert _parse(*argv).seed == 1
        return
    with pytest.raises(SystemExit) as e:
        _parse(*argv)
    err = capsys.readouterr().err
    assert e.value.code == 2
    assert len(err.strip().splitlines()) == 1 and err.startswith("cimloc localize: error: ")
    assert str(cfg) in err and words in err
    if key:
        assert f"field '{key}'" in err


def test_missing_file_and_both_spellings(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        _parse("map", "--config", str(tmp_path / "none.toml"))
    assert e.value.code == 2 and "none.toml: configuration file not found" in capsys.readouterr().err
    cfg = tmp_path / "twice.toml"
    cfg.write_text("max-iter = 3\nmax_iter = 4\n")
    with pytest.raises(SystemExit):
        _parse("map", "--config", str(cfg), "--dataset", "d", "-o", "m.npz")
    assert "field 'max_iter': given twice" in capsys.readouterr().err


def test_sweep_files_are_per_kind(tmp_path, capsys):
    cfg = tmp_path / "s.toml"
    cfg.write_text('command = "sweep"\nkind = "kmeans-check"\nk = "2,3"\ntrials = 2\n')
    args = _parse("sweep", "kmeans-check", "--config", str(cfg))
    assert (args.k, args.trials, args.points) == ("2,3", 2, 20000)
    with pytest.raises(SystemExit):
        _parse("sweep", "precision", "--config", str(cfg))
    err = capsys.readouterr().err
    assert "field 'kind': this file is for cimloc sweep kmeans-check, not cimloc sweep precision" in err


def test_other_versions_are_a_warning_not_an_error(tmp_path, caplog):
    cfg = tmp_path / "old.toml"
    cfg.write_text('dataset = "synthetic"\noutput = "o"\n[versions]\nnumpy = "0.0.1"\n')
    with caplog.at_level("WARNING", logger="cimloc"):
        assert _parse("localize", "--config", str(cfg)).dataset == "synthetic"
    assert "numpy 0.0.1 (now " in caplog.text


def test_versions_are_the_installed_ones():
    v = dependency_versions()
    for name in ("numpy", "numba", "scipy"):
        assert v[name] == md.version(name)
    o3d = [n for n in ("open3d-cpu", "open3d") if _installed(n)]
    assert v["open3d"] == (md.version(o3d[0]) if o3d else "not installed")


def _installed(name: str) -> bool:
    try:
        md.version(name)
    except md.PackageNotFoundError:
        return False
    return True


# --------------------------------------------------------------------------- written configs reproduce runs


def _metrics(folder):
    m = json.loads((folder / "metrics.json").read_text())
    return {k: v for k, v in m.items() if not k.startswith("ms_per_frame")}  # all but the wall-clock times


def test_localize_config_reproduces_the_run(tmp_path):
    cfg = tmp_path / "in.toml"
    cfg.write_text('dataset = "synthetic"\nframes = 4\nparticles = 20\npixels = 32\ncomponents = 16\nseed = 3\n')
    a, b = tmp_path / "a", tmp_path / "b"
    assert main(["localize", "--config", str(cfg), "--seed", "4", "-o", str(a)]) == 0
    written = tomllib.loads((a / "config.toml").read_text())
    assert written["command"] == "localize" and written["seed"] == 4 and written["particles"] == 20
    assert written["output"] == str(a.resolve()) and written["backend"] == "hmgm"  # defaults recorded too
    assert written["versions"] == dependency_versions()
    assert main(["localize", "--config", str(a / "config.toml"), "-o", str(b)]) == 0
    assert (a / "trajectory.tum").read_text() == (b / "trajectory.tum").read_text()
    assert _metrics(a) == _metrics(b) and "ate_rmse_m" in _metrics(a)
    again = tomllib.loads((b / "config.toml").read_text())
    assert {**again, "output": None} == {**written, "output": None}
    # the file counts as cimloc's own: the same run into its own folder is no clash with a user's file
    listed = json.loads((a / ".cimloc-output.json").read_text())["files"]
    assert "config.toml" in listed and "metrics.json" in listed
    assert main(["localize", "--config", str(a / "config.toml")]) == 0
    assert (a / "trajectory.tum").read_text() == (b / "trajectory.tum").read_text()


def test_map_config_reproduces_the_map(tmp_path):
    from cimloc.datasets import procedural_scene, write_tum_sequence
    from cimloc.geometry import PinholeCamera

    scene = procedural_scene(0, n_frames=6, camera=PinholeCamera.rgbd_scenes_v2().scaled(0.2))
    write_tum_sequence(tmp_path / "seq", scene.sequence())
    m1, m2 = tmp_path / "m1.npz", tmp_path / "m2.npz"
    flags = ["--components", "8", "--max-iter", "3", "--voxel-m", "0.1", "--seed", "2", "--model", "gmm"]
    assert main(["map", "--dataset", str(tmp_path / "seq"), "-o", str(m1), *flags]) == 0
    written = tomllib.loads((tmp_path / "m1.config.toml").read_text())
    assert written["dataset"] == str((tmp_path / "seq").resolve()) and written["model"] == "gmm"
    assert main(["map", "--config", str(tmp_path / "m1.config.toml"), "-o", str(m2)]) == 0
    with np.load(m1) as f1, np.load(m2) as f2:
        assert sorted(f1.files) == sorted(f2.files)
        for k in f1.files:
            if f1[k].dtype.kind in "fiub":
                np.testing.assert_array_equal(f1[k], f2[k], err_msg=k)


def test_sweep_config_reproduces_the_sweep(tmp_path):
    from cimloc.studies import read_results

    s1, s2 = tmp_path / "s1", tmp_path / "s2"
    flags = ["--k", "2,3", "--points", "3000", "--seed", "5", "--workers", "1"]
    assert main(["sweep", "kmeans-check", *flags, "-o", str(s1)]) == 0
    written = tomllib.loads((s1 / "config.toml").read_text())
    assert (written["command"], written["kind"], written["k"], written["out"]) == (
        "sweep",
        "kmeans-check",
        "2,3",
        str(s1.resolve()),
    )
    assert main(["sweep", "kmeans-check", "--config", str(s1 / "config.toml"), "-o", str(s2)]) == 0
    d1, _ = read_results(s1)
    d2, _ = read_results(s2)
    cols = ["k", "trial", "distortion_m2", "centre_error_m"]
    key = [c for c in ("k", "trial") if c in d1.columns]
    assert len(d1) == 2
    a = d1[[c for c in cols if c in d1.columns]].sort_values(key).reset_index(drop=True)
    b = d2[[c for c in cols if c in d2.columns]].sort_values(key).reset_index(drop=True)
    assert a.equals(b)
    assert main(["sweep", "kmeans-check", "--config", str(s1 / "config.toml")]) == 0  # resumes its own folder


def test_resolved_paths_are_absolute(tmp_path, monkeypatch):
    from cimloc.runconfig import resolved_settings

    monkeypatch.chdir(tmp_path)
    (tmp_path / "seq").mkdir()
    parser = build_parser()
    for dataset, want in (("seq", str(tmp_path / "seq")), ("synthetic", "synthetic")):
        args = parser.parse_args(["localize", "--dataset", dataset, "--map", "m.npz", "-o", "out"])
        sub = next(a for a in parser._actions if a.dest == "command").choices["localize"]
        got = resolved_settings(sub, args, sub.config_spec)
        assert got["dataset"] == want
        assert got["map"] == str(tmp_path / "m.npz") and got["output"] == str(tmp_path / "out")
        assert "scene" not in got and "rerun" not in got  # None: left out, the default again on reading


def test_no_config_written_when_the_run_fails(tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["localize", "--dataset", "synthetic", "--particles", "0", "-o", str(out)]) == 2
    assert not (out / "config.toml").exists()
