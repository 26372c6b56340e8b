"""Evaluate independent cases serially (with a tqdm bar) or on a dask.distributed cluster: the one loop of the
studies that scale out (:mod:`cemsim.whatif`, :mod:`cemsim.sensitivity`)."""

from __future__ import annotations

__all__ = ["LOOPBACK", "evaluate_cases", "local_cluster"]

#: The one address every server cemsim starts listens on (scheduler, workers, nannies, the dashboard's HTTP server).
LOOPBACK = "127.0.0.1"


def local_cluster(n_workers, threads_per_worker=1):
    """A ``dask.distributed.LocalCluster`` of ``n_workers`` processes listening on 127.0.0.1 only.

    Scheduler, nannies and workers bind to the loopback interface; the scheduler's HTTP server (which dask starts even
    with ``dashboard_address=None``: its health and metrics routes) binds to a free loopback port (127.0.0.1:0: no
    clash with another cluster's 8787); the workers have no dashboard. Nothing is reachable from another machine.
    """
    from distributed import LocalCluster

    return LocalCluster(n_workers=n_workers, threads_per_worker=threads_per_worker, processes=True, host=LOOPBACK,
                        dashboard_address=f"{LOOPBACK}:0", worker_dashboard_address=None, protocol="tcp://")


def evaluate_cases(func, cases, *, shared=(), extra=(), client=None, progress=True, desc="cases", unit="case"):
    """``[func(*shared, case, *extra) for case in cases]`` and the backend that ran it.

    Parameters
    ----------
    func : callable
        Module-level (picklable) function.
    cases : sequence
        One evaluation each.
    shared : tuple
        Large arguments before the case (e.g. the structure and its modes): scattered to every worker once.
    extra : tuple
        Small arguments after the case, sent with every task.
    client : dask.distributed.Client, optional
        Evaluate on this cluster; serially without.
    progress : bool
        A tqdm bar on stderr with the number of cases as its total (serial, or as the cluster's tasks finish).
    desc, unit : str
        The progress bar's label and unit.

    Returns
    -------
    (list, str)
        The results in the order of ``cases`` and ``"serial"`` or the scheduler's address.
    """
    from cemsim.progress import progress_bar

    cases = list(cases)
    if client is None:
        with progress_bar(len(cases), desc, unit, progress) as bar:
            results = []
            for c in cases:
                results.append(func(*shared, c, *extra))
                bar.update(1)
        return results, "serial"
    n = len(cases)
    scattered = client.scatter(list(shared), broadcast=True) if shared else []
    futures = client.map(func, *[[s] * n for s in scattered], cases, *[[e] * n for e in extra], pure=False)
    if progress:  # a tqdm bar on stderr (dask's own progress bar writes to stdout, which --json keeps clean)
        from distributed import as_completed

        with progress_bar(n, desc, unit) as bar:
            for _ in as_completed(futures):
                bar.update(1)
    return client.gather(futures), str(client.scheduler.address)
