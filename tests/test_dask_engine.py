"""Stability maps on Dask (issue 14, item 5): a local cluster that the test starts and
stops itself gives the serial map exactly, through engine="dask" (with the scheduler's
address too) and through a client's executor; without the [cluster] extra engine="dask"
is a one-line ImportError."""
from __future__ import annotations

import sys
import warnings

import numpy as np
import pytest

from slip_envs.analysis.engines import check_engine, dask_executor
from slip_envs.analysis.sweeps import SLIPApexSweep, stability_map

distributed = pytest.importorskip("distributed")

KS = np.array([15_000.0, 20_000.0, 25_000.0])  #: leg stiffness [N/m]
BETAS = np.deg2rad([60.0, 64.0, 66.5, 68.0, 70.0, 72.0])  #: touchdown angles [rad]


@pytest.fixture(scope="module")
def serial():
    return stability_map(SLIPApexSweep(), KS, BETAS, workers=1, progress=False)


@pytest.fixture(scope="module")
def cluster():
    """Two thread workers in this process (no worker start-up cost), stopped at the end."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # e.g. "Couldn't detect a suitable IP address"
        lc = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                      dashboard_address=None)
    yield lc
    lc.close()


def _identical(a, b):
    assert np.array_equal(a.n_fixed, b.n_fixed)
    assert np.array_equal(a.stable, b.stable)
    assert np.array_equal(a.max_abs, b.max_abs, equal_nan=True)
    assert a.points == b.points  # (stride counts differ: one row per task is not seeded
    # from the row before)


def test_map_on_a_client_executor_is_the_serial_map(serial, cluster):
    with distributed.Client(cluster) as client:
        ex = client.get_executor()
        sm = stability_map(SLIPApexSweep(), KS, BETAS, executor=ex, chunk_rows=1,
                           progress=False)
    _identical(sm, serial)
    assert sm.meta["tasks"] == KS.size and sm.meta["engine"] == "executor"
    assert serial.stable.any() and (serial.n_fixed == 0).any()


def test_engine_dask_at_a_scheduler_address_is_the_serial_map(serial, cluster):
    sm = stability_map(SLIPApexSweep(), KS, BETAS, engine="dask",
                       address=cluster.scheduler_address, progress=False)
    _identical(sm, serial)
    assert sm.meta["engine"] == "dask"


def test_dask_executor_starts_and_stops_a_local_cluster():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with dask_executor(workers=1, processes=False) as ex:
            assert ex.submit(sum, [1, 2, 3]).result() == 6
            client = ex._client
    assert client.status == "closed"


def test_engine_arguments_are_checked():
    with pytest.raises(ValueError, match="engine must be one of"):
        stability_map(SLIPApexSweep(), KS, BETAS, engine="ray", progress=False)
    with pytest.raises(ValueError, match='needs engine="dask"'):
        stability_map(SLIPApexSweep(), KS, BETAS, address="tcp://127.0.0.1:8786",
                      progress=False)
    with pytest.raises(ValueError, match="not both"):
        stability_map(SLIPApexSweep(), KS, BETAS, engine="process", progress=False,
                      executor=object())


def test_without_the_cluster_extra_engine_dask_is_a_one_line_import_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # "not installed"
    with pytest.raises(ImportError) as exc:
        check_engine("dask", None)
    msg = str(exc.value)
    assert "[cluster]" in msg and "pip install 'slip-envs[cluster]'" in msg
    assert "\n" not in msg
    with pytest.raises(ImportError, match=r"\[cluster\]"):
        stability_map(SLIPApexSweep(), KS, BETAS, engine="dask", progress=False)
