"""``faceapp evaluate --jobs N`` and ``--scheduler``: the same results on one process, on local worker
processes (joblib's loky) and on a Dask cluster (joblib's dask backend, an in-process LocalCluster:
no network)."""
from __future__ import annotations

import numpy as np
import pytest

from faceapp.learn import evaluation

KEYS = ("aus+lr", "aus+mlp", "distances+lr", "mean", "distances+ridge")
DIMS = (3, 5, 9)


@pytest.fixture(scope="module")
def data():
    from faceapp.bench.stage_learn import synthetic_training_data

    d = synthetic_training_data(90, seed=2)
    return {k: d[k] for k in ("aus", "distances")}


@pytest.fixture
def small_grid(monkeypatch):
    """Two candidates instead of the full MLP grid, so the test is quick (the grid search still runs)."""
    import faceapp_regressors

    monkeypatch.setattr(faceapp_regressors, "MLP_GRID", {"model__regressor__alpha": [1e-4, 1e-2],
                                                         "model__regressor__hidden_layer_sizes": [(16,)]})


def _configs():
    return [c for c in evaluation.CONFIGURATIONS if c.key in KEYS]


def _same(a: evaluation.Evaluation, b: evaluation.Evaluation) -> None:
    """Equal to the last few bits: a worker's copy of an array sits elsewhere in memory, which can
    change the rounding of an SVD by one ulp (7e-15 on RMSEs of about 20)."""
    assert [r.config.key for r in a.results] == [r.config.key for r in b.results] == list(KEYS)
    for ra, rb in zip(a.results, b.results):
        np.testing.assert_allclose(ra.rmse, rb.rmse, rtol=1e-12, atol=0, err_msg=ra.config.key)
        assert ra.best_params == rb.best_params and ra.excluded == rb.excluded
    assert a.sweep_dims == b.sweep_dims == list(DIMS)
    np.testing.assert_allclose(a.sweep_rmse, b.sweep_rmse, rtol=1e-12, atol=0)


def test_local_processes_give_the_results_of_one_process(data, small_grid):
    steps: list[str] = []
    one = evaluation.evaluate_data(data, configurations=_configs(), sweep_dims=DIMS, jobs=1)
    two = evaluation.evaluate_data(data, configurations=_configs(), sweep_dims=DIMS, jobs=2, step=steps.append)
    _same(one, two)
    assert one.result("aus+mlp").best_params["model__regressor__alpha"] in (1e-4, 1e-2)
    assert len(steps) == evaluation.n_steps(_configs(), DIMS)   # every fit reported once
    assert steps[-1] == "AUs + MLP"                              # the grid search runs last, on all jobs


def test_a_dask_cluster_gives_the_results_of_one_process(data, small_grid):
    distributed = pytest.importorskip("distributed")
    from faceapp.learn.parallel import cluster, uses_cluster

    one = evaluation.evaluate_data(data, configurations=_configs(), sweep_dims=DIMS, jobs=1)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as lc:
        with cluster(lc.scheduler_address) as client:
            assert uses_cluster() and len(client.scheduler_info()["workers"]) == 2
            on_dask = evaluation.evaluate_data(data, configurations=_configs(), sweep_dims=DIMS, jobs=2)
            done = sum(len(v) for v in client.processing().values())  # nothing left running
    _same(one, on_dask)
    assert done == 0 and not uses_cluster()


def test_a_bad_scheduler_address_is_a_clear_error():
    pytest.importorskip("distributed")
    from faceapp.learn.parallel import cluster
    from faceapp.util.errors import UserError

    with pytest.raises(UserError, match="cannot reach the Dask scheduler"):
        with cluster("tcp://127.0.0.1:1", timeout="1s"):
            pass
