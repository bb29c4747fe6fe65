"""Scale-out (issue 13): several devices give the results of one; a Dask cluster gives the
results of a local run and survives a worker killed mid-run."""

import json
import os
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import gearjax as gj

SCRIPT = Path(__file__).parent / "scripts" / "devices_run.py"
ICS = np.array([[1.5, 0.0], [3.0, 0.0], [0.0, 0.5], [-1.0, 1.0]])
VALS = [1.5, 1.7, 1.9, 2.0, 2.2, 2.4]


def _one_and_two_devices(tmp_path, *mode):
    # the same script with one CPU device and with two forced host devices, side by side
    procs = {}
    for n in (1, 2):
        env = dict(os.environ)
        flags = re.sub(r"--xla_force_host_platform_device_count=\S+", "", env.get("XLA_FLAGS", ""))
        env["XLA_FLAGS"] = (flags + f" --xla_force_host_platform_device_count={n}").strip()
        env["JAX_PLATFORMS"] = "cpu"
        procs[n] = subprocess.Popen([sys.executable, str(SCRIPT), str(tmp_path / f"d{n}.npz"),
                                     *mode], env=env, stdout=subprocess.PIPE,
                                    stderr=subprocess.PIPE, text=True)
    for n, p in procs.items():
        out, err = p.communicate(timeout=900)
        assert p.returncode == 0, err[-3000:]
    one, two = np.load(tmp_path / "d1.npz"), np.load(tmp_path / "d2.npz")
    assert int(one["devices"]) == 1 and int(two["devices"]) == 2
    assert sorted(one.files) == sorted(two.files)
    for key in one.files:
        if key == "devices":
            continue
        a, b = one[key], two[key]
        if key == "classify_lyapunov":
            # the exponent's reductions are vectorised by XLA for the slice's shape: rounding
            np.testing.assert_allclose(a, b, rtol=1e-13, atol=0, err_msg=key)
        else:
            np.testing.assert_array_equal(a, b, err_msg=key)  # bit for bit (NaN where failed)
    # and the run did something: periodic motions named in the diagram, states that moved
    assert any(str(lab).startswith("P-") for lab in one["bif_label"].ravel())
    assert np.all(one["iterate_status"] == 0) and np.ptp(one["iterate_y"][:, -1, 0]) > 0.1
    return one


def test_two_devices_give_the_one_device_results_engine_and_diagram(tmp_path):
    """The default suite's check: the engine (13 states, an odd batch) and a bifurcation
    diagram, one device against two, bit for bit."""
    _one_and_two_devices(tmp_path, "quick")


@pytest.mark.slow
def test_two_devices_give_the_one_device_results(tmp_path):
    """Everything that spreads over devices: also classify with λ and a basin map."""
    one = _one_and_two_devices(tmp_path)
    assert set(one["classify_label"]) >= {"P-1", "P-2"}
    assert len(set(one["basin_label"])) >= 2


distributed = pytest.importorskip("distributed")


@pytest.fixture(scope="module")
def cluster():
    from distributed import Client, LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                      silence_logs=40) as lc, Client(lc) as client:
        yield lc, client


async def _die():
    os._exit(1)  # the worker process ends at once, mid-task (a coroutine: run without waiting)


def _kill_a_busy_worker(client, done):
    """Kill the process of a worker that is running a chunk (the nanny starts a new one).
    Returns the killed worker's address, or None if no worker was busy before ``done``."""
    while not done.is_set():
        busy = [w for w, tasks in client.processing().items() if tasks]
        if busy:
            client.run(_die, workers=[busy[0]], wait=False)
            return busy[0]
        time.sleep(0.05)
    return None


def _with_a_worker_killed(client, run):
    """``run()`` while a worker is killed as soon as one runs a chunk; asserts the kill:
    the worker that was running a chunk is gone (its nanny starts one at a new address)."""
    done, killed = threading.Event(), []
    killer = threading.Thread(target=lambda: killed.append(_kill_a_busy_worker(client, done)))
    killer.start()
    try:
        return run()
    finally:
        done.set()
        killer.join()
        assert killed and killed[0] is not None  # a worker was busy with a chunk
        t0 = time.time()
        while killed[0] in client.scheduler_info()["workers"] and time.time() - t0 < 30:
            time.sleep(0.1)
        assert killed[0] not in client.scheduler_info()["workers"]  # and its process died
        client.wait_for_workers(2, timeout=60)


def test_bifurcation_on_a_cluster_equals_local_and_survives_a_killed_worker(cluster, monkeypatch):
    lc, client = cluster
    m = gj.presets.perfect_p2().nondim()
    # 2 values per chunk: 3 chunks
    monkeypatch.setattr(gj._analyses.bifurcation, "BATCH_TRAJECTORIES", 8)
    # 3000 transient meshes: a chunk runs long enough for the killer's 50 ms poll to find
    # its worker busy even with every program compiled (with 40 the whole run could finish
    # between two polls, and the kill never happened)
    kw = dict(ics=ICS, n_transient=3000, n_keep=16, lyapunov=False)
    local = gj.bifurcation(m, "Omega", VALS, **kw)
    remote = gj.bifurcation(m, "Omega", VALS, client=client, **kw)
    for name in ("x", "v", "label", "contact_lost", "status"):
        np.testing.assert_array_equal(local[name].values, remote[name].values, err_msg=name)
    # a worker killed while it runs a chunk: Dask reruns its chunk elsewhere, same results
    again = _with_a_worker_killed(
        client, lambda: gj.bifurcation(m, "Omega", VALS, client=client, **kw))
    assert again.attrs["complete"] == 1
    np.testing.assert_array_equal(local["x"].values, again["x"].values)
    np.testing.assert_array_equal(local["label"].values, again["label"].values)


def test_bifurcation_client_must_be_a_client():
    m = gj.presets.perfect_p2().nondim()
    with pytest.raises(TypeError, match="client must be a dask.distributed.Client"):
        gj.bifurcation(m, "Omega", [1.5], ics=ICS[:1], n_transient=2, n_keep=4, lyapunov=False,
                       client="tcp://nowhere:8786")


BASIN_KW = dict(x=(-1.0, 3.0, 8), v=(-1.0, 1.0, 6), section="micro", max_meshes=400,
                lyapunov_meshes=64, chaos_steps=64, chunk=12)


def test_basins_on_a_cluster_equal_local_and_survive_a_killed_worker(cluster, tmp_path):
    lc, client = cluster
    m = gj.presets.perfect_p2().nondim().replace(Omega=1.8)
    local = gj.basins(m, directory=tmp_path / "local", **BASIN_KW)
    assert len(list((tmp_path / "local").glob("chunk_*.npz"))) == 4  # 48 points, 12 per chunk
    remote = _with_a_worker_killed(
        client, lambda: gj.basins(m, directory=tmp_path / "remote", client=client, **BASIN_KW))
    assert remote.attrs["complete"] == 1
    np.testing.assert_array_equal(local["basin"].values, remote["basin"].values)
    np.testing.assert_array_equal(local["label"].values, remote["label"].values)
    np.testing.assert_array_equal(local["steps"].values, remote["steps"].values)
    assert set(local["label"].values) >= {"P-1", "P-2"}
    # the chunk files are those of the local run: a resumed run reads them back
    resumed = gj.basins(m, directory=tmp_path / "remote", **BASIN_KW)
    np.testing.assert_array_equal(resumed["basin"].values, local["basin"].values)
    with pytest.raises(ValueError, match="allowed with a client: 'brute'"):
        gj.basins(m, method="cell", client=client, **BASIN_KW)


def test_cli_scheduler_runs_the_chunks_on_the_cluster(cluster, tmp_path, capsys):
    from gearjax._io import cli as _cli

    lc, _ = cluster
    args = ["bifurcation", "--preset", "perfect_p2", "--param", "Omega", "--start", "1.9",
            "--stop", "2.1", "--num", "4", "--ics", "4", "--n-transient", "60", "--chunk", "2"]
    assert _cli.main(args + ["--out", str(tmp_path / "local")]) == 0
    assert _cli.main(args + ["--out", str(tmp_path / "remote"), "--scheduler",
                             lc.scheduler_address]) == 0
    assert "on the Dask cluster" in capsys.readouterr().err
    a, b = (gj.load(tmp_path / "local" / "bifurcation.npz"),
            gj.load(tmp_path / "remote" / "bifurcation.npz"))
    np.testing.assert_array_equal(a["x"].values, b["x"].values)
    np.testing.assert_array_equal(a["label"].values, b["label"].values)
    assert sorted(p.name for p in (tmp_path / "remote" / "chunks").glob("*.npz")) == \
        ["chunk_0000.npz", "chunk_0001.npz"]
    from gearjax._core.distributed import client_from

    with pytest.raises(ValueError, match="scheduler must be an address"):
        client_from("")


def test_inside_a_users_shard_map_the_batch_is_not_split_again():
    import jax
    import jax.numpy as jnp
    from jax.sharding import Mesh
    from jax.sharding import PartitionSpec as P

    m = gj.presets.seed().nondim()
    ys = jnp.asarray(np.random.default_rng(0).uniform(-1, 3, (8, 2)))
    mesh = Mesh(np.array(jax.devices()), ("u",))
    f = jax.shard_map(lambda y: gj.iterate(m, y, 5, last_only=True).y, mesh=mesh,
                      in_specs=P("u"), out_specs=P("u"), check_vma=False)
    np.testing.assert_array_equal(np.asarray(f(ys)),
                                  np.asarray(gj.iterate(m, ys, 5, last_only=True).y))


@pytest.mark.slow  # the cluster path of tracking; bifurcation's and basins' stay in the default run
def test_tracking_on_a_cluster_equals_local_and_survives_a_killed_worker(cluster):
    # the first wave of every value (the fixed states) runs on the workers, the seeds' wave
    # here in value order: the local run's dendrogram, also with a worker killed mid-value
    lc, client = cluster
    m = gj.presets.perfect_p2().nondim()
    kw = dict(ics=24, max_meshes=600, lyapunov_meshes=64, chaos_steps=64)
    vals = [1.8, 1.84, 1.92]
    local = gj.track_attractors(m, "Omega", vals, **kw)
    remote = _with_a_worker_killed(client, lambda: gj.track_attractors(m, "Omega", vals,
                                                                      client=client, **kw))
    assert remote.attrs["complete"] == 1
    assert remote.attrs["events"] == local.attrs["events"]
    for name in ("present", "label", "fraction", "fate", "points_x", "amplitude"):
        np.testing.assert_array_equal(local[name].values, remote[name].values, err_msg=name)
    assert any(e["type"] == "death" and e["label"] == "P-1"
               for e in json.loads(local.attrs["events"]))


@pytest.mark.slow  # the cluster path of tracking; bifurcation's and basins' stay in the default run
def test_cli_dendrogram_scheduler_gives_the_local_tracking(cluster, tmp_path, capsys):
    from gearjax._io import cli as _cli

    lc, _ = cluster
    args = ["dendrogram", "--start", "1.8", "--stop", "1.92", "--num", "2", "--ics", "12",
            "--no-sweep"]
    assert _cli.main(args + ["--out", str(tmp_path / "local")]) == 0
    assert _cli.main(args + ["--out", str(tmp_path / "remote"), "--scheduler",
                             lc.scheduler_address]) == 0
    assert "on the Dask cluster" in capsys.readouterr().err
    a, b = (gj.load(tmp_path / d / "tracking.npz") for d in ("local", "remote"))
    for name in ("present", "label", "fraction", "fate"):
        np.testing.assert_array_equal(a[name].values, b[name].values, err_msg=name)
    assert a.attrs["events"] == b.attrs["events"]


@pytest.mark.slow
def test_operating_map_on_a_cluster_equals_local_and_survives_a_killed_worker(cluster, tmp_path):
    # one task per row of the map; a worker killed while it runs a row: Dask reruns the
    # row elsewhere and the map is the local one bit for bit; its rows resume a local run
    lc, client = cluster
    m = gj.presets.neighboring_p2().nondim()
    params = {"Omega": [1.6, 1.7, 1.8], "Fm": [0.5, 0.55, 0.6]}
    kw = dict(ics=24, max_meshes=800, lyapunov_meshes=64, chaos_steps=64)
    local = gj.operating_map(m, params, **kw)
    remote = _with_a_worker_killed(client, lambda: gj.operating_map(
        m, params, client=client, directory=tmp_path / "rows", **kw))
    assert remote.attrs["complete"] == 1
    for name in local.data_vars:
        np.testing.assert_array_equal(local[name].values, remote[name].values, err_msg=name)
    assert {"N-1", "N-2"} <= set(local["label"].values.ravel())
    again = gj.operating_map(m, params, directory=tmp_path / "rows", **kw)  # read back
    np.testing.assert_array_equal(again["fate"].values, local["fate"].values)
