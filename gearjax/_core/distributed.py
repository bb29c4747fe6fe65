"""Running chunks of a job on a Dask cluster (optional: ``pip install gearjax[distributed]``).

The analyses cut their work into chunks that are pure functions of their arguments (a
chunk of parameter values of a bifurcation diagram, a chunk of grid points of a basin map);
here those chunks are submitted to a ``dask.distributed.Client`` and yielded as they finish.
The workers need gearjax (and so JAX) installed; they compile the engine once each. Dask
reruns the chunks of a worker that dies on the remaining workers; chunks already finished
are held by the client and are not lost (and the CLI writes each to its chunk file as it
arrives, so a run resumed later skips them).
"""

from __future__ import annotations

__all__ = ["client_from", "as_completed_chunks"]


def _require():
    try:
        import distributed  # noqa: F401
    except ImportError:
        raise ImportError("running on a Dask cluster needs dask.distributed: "
                          "pip install 'gearjax[distributed]'") from None


def client_from(scheduler):
    """A Client for ``scheduler``: an address ``tcp://host:8786``, a scheduler file path
    (``*.json``), or an existing Client (returned as is)."""
    _require()
    from distributed import Client

    if isinstance(scheduler, Client):
        return scheduler
    if not isinstance(scheduler, str) or not scheduler:
        raise ValueError(f"scheduler must be an address such as 'tcp://host:8786' or a scheduler "
                         f"file (.json), got {scheduler!r}")
    if scheduler.endswith(".json"):
        return Client(scheduler_file=scheduler)
    return Client(scheduler)


def check_client(client):
    """``client`` itself if it is a ``dask.distributed.Client``, else a TypeError."""
    _require()
    from distributed import Client

    if not isinstance(client, Client):
        raise TypeError(f"client must be a dask.distributed.Client, got {type(client).__name__}")
    return client


def as_completed_chunks(client, fn, items, args, keys):
    """Submit ``fn(*item, *args)`` for every item; yield (key, result) as each finishes."""
    from distributed import as_completed

    check_client(client)
    shared = [client.scatter(a, broadcast=True) if _is_big(a) else a for a in args]
    futures = {}
    for key, item in zip(keys, items):
        fut = client.submit(fn, *item, *shared, pure=False, retries=2)
        futures[fut] = key
    try:
        for fut in as_completed(futures):
            yield futures[fut], fut.result()
    finally:
        for fut in futures:
            fut.cancel()


def _is_big(a):
    import numpy as np

    return isinstance(a, np.ndarray) and a.nbytes > 1 << 20
