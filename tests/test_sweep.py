"""Sweeps on a real Dask LocalCluster: a tiny sweep, a killed worker, resume, --scheduler, the CLI."""

from __future__ import annotations

import os
import signal
import subprocess
import sys

import pytest
from distributed import Client, LocalCluster

from cimloc.studies import Sweep, SweepIncomplete, execute_cell, read_results, run_sweep

# 2 grid points x 2 trials; each cell clusters 40,000 points (under a second of work).
SETTINGS = {"true_k": 4, "n_points": 40000}


def _sweep(**kw):
    base = dict(kind="kmeans-check", grid={"k": (2, 4)}, trials=2, scenes=("none",), settings=SETTINGS)
    base.update(kw)
    return Sweep(**base)


@pytest.fixture(scope="module")
def cluster():
    env = {"CIMLOC_NO_PROGRESS": "1", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    with LocalCluster(n_workers=2, processes=True, threads_per_worker=1, dashboard_address=None, env=env) as c:
        yield c


@pytest.fixture(scope="module")
def client(cluster):
    with Client(cluster) as cl:
        yield cl


@pytest.fixture(scope="module")
def reference():
    """Every cell computed in this process: what the cluster must reproduce."""
    return {c.id: execute_cell(c)[0] for c in _sweep().cells()}


def _check_table(df, reference):
    assert len(df) == len(reference)
    assert df["cell_id"].is_unique
    assert set(df["cell_id"]) == set(reference)
    for _, row in df.iterrows():
        assert row["distortion_m2"] == reference[row["cell_id"]]["distortion_m2"]


def test_tiny_sweep_on_a_default_local_cluster(tmp_path, reference):
    run = run_sweep(_sweep(), tmp_path / "s", n_workers=2)
    assert (run.n_cells, run.n_skipped, run.n_run) == (4, 0, 4) and run.complete
    df, manifest = read_results(tmp_path / "s", require_complete=True)
    _check_table(df, reference)  # the same seeds give the same results, in any process
    assert manifest["git_revision"] and manifest["cimloc_version"]
    k4 = df[df["k"] == 4]
    assert (k4["centre_error_m"] < 0.05).all()  # the real k-means found the real blobs
    assert df[df["k"] == 2]["distortion_m2"].min() > 5 * k4["distortion_m2"].max()
    again = run_sweep(_sweep(), tmp_path / "s", n_workers=2)
    assert (again.n_skipped, again.n_run) == (4, 0)


def test_killed_worker_then_rerun_gives_exactly_the_expected_rows(tmp_path, client, reference):
    out = tmp_path / "k"
    killed = []

    def kill_one_busy_worker(cell, run):
        if killed:
            return
        pids = client.run(os.getpid)
        busy = [w for w, keys in client.processing().items() if keys] or list(pids)
        os.kill(pids[busy[0]], signal.SIGKILL)
        killed.append(pids[busy[0]])

    try:
        first = run_sweep(_sweep(), out, client=client, retries=0, on_cell_done=kill_one_busy_worker)
        n_first = first.n_run
    except SweepIncomplete:
        n_first = None  # dask gave up on the lost cell; the finished ones are on disk
    assert killed
    done_before = len(read_results(out)[0])
    assert done_before >= 1
    second = run_sweep(_sweep(), out, client=client)
    assert second.n_skipped == done_before
    assert second.n_skipped + second.n_run == 4
    if n_first is not None:
        assert n_first + second.n_run == 4
    df, _ = read_results(out, require_complete=True)
    _check_table(df, reference)


def test_interrupted_client_resumes_without_duplicates(tmp_path, client, reference):
    out = tmp_path / "i"

    class Stop(Exception):
        pass

    def stop_after_first(cell, run):
        raise Stop

    with pytest.raises(Stop):
        run_sweep(_sweep(), out, client=client, on_cell_done=stop_after_first)
    assert len(read_results(out)[0]) == 1
    run = run_sweep(_sweep(), out, client=client)
    assert (run.n_skipped, run.n_run) == (1, 3)
    _check_table(read_results(out, require_complete=True)[0], reference)


def test_cli_with_an_existing_scheduler(tmp_path, cluster, reference):
    out = tmp_path / "c"
    cmd = [
        sys.executable,
        "-m",
        "cimloc",
        "sweep",
        "kmeans-check",
        "--k",
        "2,4",
        "--trials",
        "2",
        "--points",
        str(SETTINGS["n_points"]),
        "--true-k",
        "4",
        "--scenes",
        "none",
        "--scheduler",
        cluster.scheduler_address,
        "-o",
        str(out),
    ]
    env = dict(os.environ, CIMLOC_NO_PROGRESS="1")
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "4 cells, 0 already done, 4 run now" in r.stdout
    _check_table(read_results(out, require_complete=True)[0], reference)
    again = run_sweep(_sweep(), out, scheduler=cluster.scheduler_address)
    assert (again.n_skipped, again.n_run) == (4, 0)
    # bad input: one line on stderr, exit 2, nothing written
    bad = subprocess.run(
        cmd[:-1] + [str(tmp_path / "bad")] + ["--scheduler", "localhost:1"],
        capture_output=True,
        text=True,
        env=env,
        timeout=60,
    )
    assert bad.returncode == 2 and "Traceback" not in bad.stderr
    assert len(bad.stderr.strip().splitlines()) == 1 and "scheduler" in bad.stderr
    assert not (tmp_path / "bad").exists()
