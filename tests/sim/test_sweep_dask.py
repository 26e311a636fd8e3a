"""teleop sweep --scheduler: the same sweep on a Dask cluster (scheduler and two worker processes on
loopback) gives the identical table, sorted by run id, as the local process pool."""

import io
import logging
import os

import pytest

if os.environ.get("TELEOP_REQUIRE_CLUSTER"):  # CI installs the extra: there this test must run, not skip
    import distributed  # noqa: F401
else:
    pytest.importorskip("distributed", reason="the cluster extra is not installed (pip install -e '.[cluster]')")

from distributed import LocalCluster  # noqa: E402

from common.lab.sweep.executors import LocalPool  # noqa: E402
from common.lab.sweep.expand import expand  # noqa: E402
from common.lab.sweep.runner import run_sweep  # noqa: E402
from common.lab.sweep.load import load_sweep  # noqa: E402
from common.lab.sweep.table import read_table  # noqa: E402
from sweep_util import comparable, teleop, write  # noqa: E402

SWEEP = """
    scenario = "paper-contact-sine-variable"
    set = ["run.duration_s=1.5"]
    [sweep]
    "smc.enabled" = [true, false]
    "environment.stiffness_n_per_m" = { log = [1e3, 1e4], num = 3 }
    [sweep.repeat]
    count = 2
    """


def test_dask_cluster_gives_the_identical_table(tmp_path):
    f = write(tmp_path / "d.toml", SWEEP)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None,
                      silence_logs=logging.ERROR) as cluster:
        r = teleop("sweep", f, "--scheduler", cluster.scheduler_address, "--out", tmp_path / "dask", timeout=120)
        worker_pids = {w.process.pid for w in cluster.workers.values()}
    assert r.returncode == 0, r.stderr
    assert "12 runs (2 x 3 x 2)" in r.stdout and "Dask cluster at tcp://127.0.0.1:" in r.stdout, r.stdout
    assert "12 ok" in r.stdout and "0 void" in r.stdout and "0 errors" in r.stdout, r.stdout
    dask_table = read_table(tmp_path / "dask")
    ran_on = {int(w.rsplit(":", 1)[1]) for w in dask_table.column("worker").to_pylist()}
    assert ran_on <= worker_pids and len(ran_on) == 2, (ran_on, worker_pids)  # both Dask workers ran some

    pool = LocalPool(2)
    try:
        run_sweep(expand(load_sweep(f)), tmp_path / "pool", pool, out=io.StringIO(), err=io.StringIO(), tty=False)
    finally:
        pool.close()
    pool_table = read_table(tmp_path / "pool")
    assert dask_table.num_rows == pool_table.num_rows == 12
    assert comparable(dask_table) == comparable(pool_table)
