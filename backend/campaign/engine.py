"""The Dask cluster a campaign runs on, and its tasks' results streamed back with a progress bar.

Embedded default: a `distributed.LocalCluster` of one single-threaded worker process per core (the
simulator and the diagnosis are compiled loops over arrays: processes, not threads), started and
stopped by the command.  `--scheduler tcp://HOST:8786` joins a running cluster (`dask scheduler`,
`dask worker tcp://HOST:8786 --nthreads 1` on each machine, in the same environment as this one, with
the recordings and configs at the same paths) and leaves it as it was.
"""
from __future__ import annotations

import logging
import os
import sys
from contextlib import contextmanager
from typing import Callable, Iterable

CONNECT_TIMEOUT_S = 20


class ClusterError(RuntimeError):
    """The scheduler cannot be reached or the local cluster cannot start; one line for the user."""


@contextmanager
def dask_client(scheduler: str | None = None, workers: int | None = None,
                connect_timeout_s: float = CONNECT_TIMEOUT_S):
    """A distributed.Client on the given scheduler (given up after connect_timeout_s), or on a LocalCluster
    started (and stopped) here."""
    from distributed import Client, LocalCluster

    if scheduler:
        try:
            client = Client(scheduler, timeout=f"{connect_timeout_s}s")
        except (OSError, TimeoutError, ValueError) as e:
            raise ClusterError(f"--scheduler {scheduler}: cannot connect ({type(e).__name__}: "
                               f"{str(e).splitlines()[0] if str(e) else 'timed out'})") from None
        try:
            yield client
        finally:
            client.close()
        return
    n = workers or os.cpu_count() or 1
    # the dashboard on a free port: a fixed one clashes with any other cluster on the machine
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address="127.0.0.1:0",
                           silence_logs=logging.ERROR)
    try:
        client = Client(cluster)
        try:
            yield client
        finally:
            client.close()
    finally:
        cluster.close()


def run_tasks(client, fn: Callable, batches: Iterable[list], args: tuple, on_rows: Callable[[list], None],
              total: int, label: str, quiet: bool = False) -> list[tuple[list, str]]:
    """Submit fn(batch, *args) for every batch; call on_rows(rows) as each finishes (in finishing order).

    The progress bar (tqdm, stderr) counts items with their rate and the time left.  Returns the batches
    whose task the cluster could not run (e.g. a worker died on them twice), with the reason.
    """
    from distributed import as_completed
    from tqdm import tqdm

    batches = list(batches)
    futures = {client.submit(fn, b, *args, pure=False): b for b in batches}
    failed = []
    with tqdm(total=total, unit="flight", desc=label, file=sys.stderr, disable=quiet, smoothing=0.05,
              dynamic_ncols=True) as bar:
        for fut in as_completed(futures):
            try:
                rows = fut.result()
            except Exception as e:  # noqa: BLE001 - the cluster's failure of one task: reported, the rest goes on
                failed.append((futures[fut], f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}"))
                bar.update(len(futures[fut]))
                continue
            on_rows(rows)
            bar.update(len(rows))
            fut.release()
    return failed
