"""Single output files are cimloc's own: a user's file is refused without --overwrite, leftovers of killed writers
are cleaned by the next writer of the same file.

The CLI cases run ``python -m cimloc`` as a real process on a small cloud; the kill is a real SIGKILL of a real
process holding a temporary file that :func:`cimloc.fileio.atomic_path` made.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from cimloc.commands.fit import is_trace_csv, trace_csv
from cimloc.device.card import KIND as CARD_KIND
from cimloc.fileio import HTML_KIND, atomic_path, clean_temp_files, file_kind, save_npz, write_json
from cimloc.outdirs import OutputFileError, check_output_file

SRC = str(Path(__file__).resolve().parents[1] / "src")
ENV = {**os.environ, "PYTHONPATH": SRC, "CIMLOC_NO_PROGRESS": "1", "NUMBA_NUM_THREADS": "2"}


def cimloc(*args, timeout=120):
    cmd = [sys.executable, "-m", "cimloc", *map(str, args)]
    return subprocess.run(cmd, capture_output=True, text=True, env=ENV, timeout=timeout)


def refused(r, path: Path) -> None:
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip().splitlines() == [
        f"cimloc {r.args[3]}: error: {path}: exists; pass --overwrite to replace it"
    ]


@pytest.fixture(scope="module")
def cloud(tmp_path_factory):
    from cimloc.datasets import write_ply
    from cimloc.datasets.pointcloud import PointCloud

    p = tmp_path_factory.mktemp("cloud") / "cloud.ply"
    write_ply(p, PointCloud(np.random.default_rng(0).normal(size=(500, 3))))
    return p


FIT = ("--model", "gmm", "-m", "3", "--max-iter", "2")


# --------------------------------------------------------------------- which files are cimloc's, in-process
def test_file_kind_reads_cimloc_metadata_and_nothing_else(tmp_path):
    save_npz(tmp_path / "m.npz", {"w": np.ones(2)}, kind="cimloc.maps.GMM", version=1)
    np.savez(tmp_path / "user.npz", w=np.ones(2))
    write_json(tmp_path / "card.json", {"kind": CARD_KIND, "format_version": 1})
    write_json(tmp_path / "other.json", {"kind": CARD_KIND})  # no format version: not one of cimloc's files
    (tmp_path / "r.html").write_text('<!DOCTYPE html>\n<html><head><meta name="generator" content="cimloc">')
    (tmp_path / "u.html").write_text("<html><head><title>mine</title>")
    (tmp_path / "bad.npz").write_bytes(b"PK\x03\x04 truncated")
    assert file_kind(tmp_path / "m.npz") == "cimloc.maps.GMM"
    assert file_kind(tmp_path / "card.json") == CARD_KIND
    assert file_kind(tmp_path / "r.html") == HTML_KIND
    for name in ("user.npz", "other.json", "u.html", "bad.npz", "missing"):
        assert file_kind(tmp_path / name) is None, name


def test_an_existing_file_is_replaced_only_if_cimloc_wrote_it_or_with_overwrite(tmp_path):
    mine = tmp_path / "map.npz"
    np.savez(mine, w=np.ones(2))  # the user's own archive
    with pytest.raises(OutputFileError, match=r"map\.npz: exists; pass --overwrite to replace it$"):
        check_output_file(mine, kinds=("cimloc.maps.",))
    assert check_output_file(mine, overwrite=True, kinds=("cimloc.maps.",)) == mine
    save_npz(mine, {"w": np.ones(2)}, kind="cimloc.maps.HMGM", version=1)
    assert check_output_file(mine, kinds=("cimloc.maps.",)) == mine  # a map of cimloc's: replaced without the flag
    with pytest.raises(OutputFileError):  # a cimloc file of another sort is not replaced by a map
        check_output_file(mine, kinds=(CARD_KIND,))
    assert check_output_file(tmp_path / "new.npz") == tmp_path / "new.npz"


def test_the_trace_is_recognised_by_its_own_rows(tmp_path):
    class Model:
        initial_score_ = -3.5
        trace_ = np.array([-2.25, -1.0, float("-inf")])

    text = trace_csv(Model())
    assert text.splitlines()[:2] == ["iteration,model_score", "0,-3.5"]
    for content, ours in ((text, True), ("iteration,model_score\n1,2\nmy note\n", False), ("a,b\n1,2\n", False)):
        p = tmp_path / "trace.csv"
        p.write_text(content)
        assert is_trace_csv(p) is ours, content


# --------------------------------------------------------------------- the commands
def test_fit_refuses_a_users_map_and_trace_then_replaces_them_with_overwrite(tmp_path, cloud):
    out, trace = tmp_path / "map.npz", tmp_path / "trace.csv"
    out.write_bytes(b"my own bytes")
    r = cimloc("fit", cloud, *FIT, "-o", out, "--trace", trace)
    refused(r, out)
    assert out.read_bytes() == b"my own bytes" and not trace.exists()
    trace.write_text("iteration,model_score\nmine\n")
    out.unlink()
    r = cimloc("fit", cloud, *FIT, "-o", out, "--trace", trace)
    refused(r, trace)
    assert not out.exists()  # refused before fitting: nothing written
    r = cimloc("fit", cloud, *FIT, "-o", out, "--trace", trace, "--overwrite")
    assert r.returncode == 0, r.stderr
    assert file_kind(out) == "cimloc.maps.GMM" and is_trace_csv(trace)


def test_fit_replaces_its_own_map_and_trace_without_the_flag(tmp_path, cloud):
    out, trace = tmp_path / "map.npz", tmp_path / "trace.csv"
    for seed in (0, 1):  # re-running a command refreshes what it wrote
        r = cimloc("fit", cloud, *FIT, "--seed", seed, "-o", out, "--trace", trace)
        assert r.returncode == 0, r.stderr
        assert file_kind(out) == "cimloc.maps.GMM" and is_trace_csv(trace)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["map.npz", "trace.csv"]


def test_report_and_characterize_refuse_a_users_file_before_any_work(tmp_path):
    page, card = tmp_path / "report.html", tmp_path / "card.json"
    page.write_text("<html>mine</html>")
    card.write_text('{"mine": true}')
    refused(cimloc("report", tmp_path / "no-such-folder", "-o", page), page)
    refused(cimloc("characterize", "--mc-trials", "0", "--no-load-sweep", "-o", card), card)
    assert page.read_text() == "<html>mine</html>" and card.read_text() == '{"mine": true}'


def test_the_report_page_carries_the_generator_tag(tmp_path):
    import pandas as pd

    from cimloc.studies.report.html import render_page

    page = tmp_path / "report.html"
    page.write_text(render_page("t", [], [], pd.DataFrame(), {}))
    assert file_kind(page) == HTML_KIND


# --------------------------------------------------------------------- leftovers of a killed writer
_HOLD = r"""
import sys, time
from cimloc.fileio import atomic_path
with atomic_path(sys.argv[1]) as tmp:
    tmp.write_bytes(b"half a map")
    print(tmp, flush=True)
    time.sleep(120)
"""


def _holder(target: Path) -> tuple[subprocess.Popen, Path]:
    proc = subprocess.Popen([sys.executable, "-c", _HOLD, str(target)], stdout=subprocess.PIPE, text=True, env=ENV)
    return proc, Path(proc.stdout.readline().strip())


def test_temp_files_of_a_killed_writer_are_removed_by_the_next_write_of_that_file(tmp_path, cloud):
    out = tmp_path / "map.npz"
    killed, dead_tmp = _holder(out)
    live, live_tmp = _holder(out)
    try:
        killed.send_signal(signal.SIGKILL)
        assert killed.wait(timeout=30) == -signal.SIGKILL
        assert dead_tmp.is_file() and dead_tmp.name.startswith(".map.npz.") and dead_tmp.name.endswith(".tmp.npz")
        users = [tmp_path / ".map.npz.notes.tmp", tmp_path / ".other.npz.abcdefgh.tmp.npz"]
        for p in users:
            p.write_text("mine")
        (tmp_path / "sub").mkdir()
        elsewhere = tmp_path / "sub" / dead_tmp.name
        elsewhere.write_text("another folder's")
        r = cimloc("fit", cloud, *FIT, "-o", out)
        assert r.returncode == 0, r.stderr
        assert not dead_tmp.exists()  # the dead writer's temporary file is gone
        assert live_tmp.read_bytes() == b"half a map"  # a writer still at work keeps its file
        assert all(p.read_text() == "mine" for p in users) and elsewhere.exists()
        assert file_kind(out) == "cimloc.maps.GMM"
    finally:
        live.kill()
        live.wait(timeout=30)


def test_atomic_path_locks_its_temp_file_while_writing(tmp_path):
    target = tmp_path / "t.txt"
    with atomic_path(target) as tmp:
        tmp.write_text("x")
        assert clean_temp_files(target) == []  # held by this writer
        assert tmp.exists()
    assert target.read_text() == "x" and sorted(p.name for p in tmp_path.iterdir()) == ["t.txt"]
    left = tmp_path / ".t.txt.k3j2l1ab.tmp.txt"
    left.write_text("left by a killed run")  # nobody holds it
    assert clean_temp_files(target) == [left] and not left.exists()


# --------------------------------------------------------------------- defaults the cells read are checked on resume
def test_a_changed_default_of_the_kind_refuses_resuming_its_folder(tmp_path, monkeypatch):
    from cimloc.studies import Sweep
    from cimloc.studies.errors import StudyError
    from cimloc.studies.kinds import get_kind, kmeans_check
    from cimloc.studies.store import ResultStore

    kind = get_kind("kmeans-check")
    assert kind.defaults is kmeans_check.DEFAULTS
    sweep = Sweep(kind="kmeans-check", grid={"k": (2,)}, scenes=("none",), settings={"true_k": 4, "n_points": 50})
    store = ResultStore(tmp_path / "sw")
    cells = store.open(sweep, defaults=kind.defaults)
    # what the cells take from the code, and only that, is recorded
    assert store.read_manifest()["defaults"] == {"rounds": 3, "spread_m": 0.15}
    store.write_cell(pd.DataFrame({"cell_id": [cells[0].id], "seed": [cells[0].seed]}), cells[0].id)
    assert [c.id for c in store.open(sweep, defaults=kind.defaults)] == [c.id for c in cells]  # same code: resumes
    monkeypatch.setitem(kmeans_check.DEFAULTS, "spread_m", 0.3)  # a default changed in the code, same cell ids
    assert [c.id for c in sweep.cells()] == [c.id for c in cells]
    with pytest.raises(StudyError, match=r"other default settings \(spread_m: folder has 0.15, this cimloc 0.3\)"):
        store.open(sweep, defaults=kind.defaults)
    # a setting given explicitly is part of the sweep (and of the cell id), not a default
    assert store.read_manifest()["defaults"] == {"rounds": 3, "spread_m": 0.15}


def test_kmeans_cells_read_their_defaults_from_the_kind(monkeypatch):
    from cimloc.studies.kinds import kmeans_check
    from cimloc.studies.spec import make_cell

    cell = make_cell("kmeans-check", {"k": 2}, "none", "local", 0, {"n_points": 200}, 0)
    a = kmeans_check.kmeans_cell(cell)
    monkeypatch.setitem(kmeans_check.DEFAULTS, "spread_m", 0.5)  # read from DEFAULTS, so it changes the numbers
    b = kmeans_check.kmeans_cell(cell)
    assert a[0]["distortion_m2"] != b[0]["distortion_m2"]


# --------------------------------------------------------------------- memory of every kind, on any cluster
def test_the_cell_estimate_covers_every_kind_from_its_defaults():
    from cimloc.resources import POINT_BYTES, filter_bytes, sweep_cell_bytes
    from cimloc.studies.kinds import all_kinds

    kinds = all_kinds()
    for name, kind in kinds.items():  # no settings at all: the defaults the cells would read
        assert sweep_cell_bytes({}, ("local",), kind.defaults) > 0, name
    loc = kinds["precision"].defaults
    # 100 particles x 185 pixels x (12 + 8) bytes + 100 x 256 bytes, by hand
    assert sweep_cell_bytes({}, ("local",), loc) == 100 * 185 * 20 + 100 * 256 == filter_bytes(100, 185)
    assert sweep_cell_bytes({"pixels": 800}, ("global",), loc) == 2000 * 100 * 20 + 2000 * 256
    assert sweep_cell_bytes({"n_points": 10}, ("local",), kinds["kmeans-check"].defaults) == 10 * POINT_BYTES


def test_a_sweep_bigger_than_a_cluster_workers_memory_limit_is_refused_before_any_file(tmp_path):
    import dask
    from distributed import Client, LocalCluster

    from cimloc.resources import ResourceError
    from cimloc.studies import Sweep, run_sweep

    big = Sweep(kind="kmeans-check", grid={"k": (2,)}, scenes=("none",), settings={"n_points": 10**7})
    small = Sweep(kind="kmeans-check", grid={"k": (2,)}, scenes=("none",), settings={"n_points": 200})
    # the worker is in this process, so its memory monitor would measure the whole test session (over 1 GB
    # late in a run) against the 400 MB and pause it, and the small sweep would wait for ever: the limit is
    # only what cimloc reads, the monitor's thresholds are off
    off = {f"distributed.worker.memory.{k}": False for k in ("target", "spill", "pause", "terminate")}
    with (
        dask.config.set(off),
        LocalCluster(
            n_workers=1, threads_per_worker=2, processes=False, memory_limit="400MB", dashboard_address=None
        ) as cluster,
        Client(cluster) as client,
    ):
        assert client.scheduler_info(n_workers=-1)["workers"]  # an external cluster: the memory is the workers'
        with pytest.raises(ResourceError, match=r"runs 2 cells at once, each needing about 720.0 MB.*limit of 400"):
            run_sweep(big, tmp_path / "big", client=client)
        assert not (tmp_path / "big").exists()
        run = run_sweep(small, tmp_path / "small", client=client)
        assert run.n_run == 1
