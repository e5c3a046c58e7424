"""Where the learning stage's independent fits run: this process, local worker processes, or a Dask
cluster, all through joblib.

``faceapp evaluate --jobs N`` runs the configurations and the PCA sweep on ``N`` local processes
(joblib's ``loky`` backend) and a grid search's candidate fits on ``N`` too; ``--scheduler ADDRESS``
sends the same work to a Dask ``distributed`` scheduler through joblib's ``dask`` backend (install
``faceapp[cluster]`` here and on the workers, with the same versions of faceapp and its plugins).
The results are the same wherever the fits run: every fit is seeded and runs BLAS on one thread.
"""
from __future__ import annotations

import contextlib
from typing import Any, Iterator

from faceapp.util.cores import default_jobs  # noqa: F401 - re-exported
from faceapp.util.errors import UserError


@contextlib.contextmanager
def cluster(scheduler: str | None, timeout: str = "20s") -> Iterator[Any]:
    """Inside: joblib's work goes to the Dask scheduler at ``scheduler`` (``tcp://host:8786``, or a
    scheduler file path); ``None`` changes nothing.  Yields the ``distributed.Client`` or ``None``."""
    if not scheduler:
        yield None
        return
    try:
        from distributed import Client
    except ImportError:
        raise UserError("--scheduler needs Dask's distributed package: pip install 'faceapp[cluster]'") from None
    import joblib

    try:
        client = (Client(scheduler_file=scheduler, timeout=timeout) if scheduler.endswith(".json")
                  else Client(scheduler, timeout=timeout))
    except (OSError, TimeoutError, ValueError) as exc:
        raise UserError(f"cannot reach the Dask scheduler at {scheduler}: {exc}") from None
    try:
        with joblib.parallel_config(backend="dask"):
            yield client
    finally:
        client.close()


def uses_cluster() -> bool:
    """Whether joblib's active backend is Dask (then ``n_jobs`` means every worker of the cluster)."""
    from joblib.parallel import get_active_backend

    backend, _ = get_active_backend()
    return type(backend).__name__.lower().startswith("dask")
