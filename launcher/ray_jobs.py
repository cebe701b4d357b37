"""Run one function over many argument tuples on Ray, with a progress bar: the tuner's trials and the
placement sweep's rows.

Ray is started here (local with ``num_cpus`` workers, or attached to the cluster at ``address``) and
shut down again unless the caller had started it; each job takes one CPU.
"""

from __future__ import annotations

import logging
import sys
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

__all__ = ["run_jobs"]

_R = TypeVar("_R")


def run_jobs(fn: Callable[..., _R], jobs: Sequence[tuple[Any, ...]], *, address: str | None, num_cpus: int,
             progress: bool, desc: str, unit: str, postfix: Callable[[_R], str]) -> list[_R]:
    """``fn(*job)`` for every job on Ray; the results in the order they finished.

    Args:
        fn: a module-level function (Ray ships it to the workers).
        jobs: its argument tuples.
        address: a Ray cluster's address; None: a local Ray with ``num_cpus`` workers.
        num_cpus: local workers.
        progress: show a tqdm bar on stderr (``desc``, ``unit``; ``postfix`` of the last result).
    """
    import ray
    from tqdm import tqdm

    started_here = not ray.is_initialized()
    if started_here:
        if address:
            ray.init(address=address, include_dashboard=False, logging_level=logging.ERROR, log_to_driver=False)
        else:
            ray.init(num_cpus=num_cpus, include_dashboard=False, logging_level=logging.ERROR, log_to_driver=False,
                     object_store_memory=128 * 1024 * 1024)
    try:
        remote = ray.remote(num_cpus=1)(fn)
        pending = [remote.remote(*job) for job in jobs]
        results: list[_R] = []
        with tqdm(total=len(pending), desc=desc, unit=unit, file=sys.stderr, disable=not progress) as bar:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                for ref in done:
                    r: _R = ray.get(ref)
                    results.append(r)
                    bar.set_postfix_str(postfix(r))
                    bar.update(1)
        return results
    finally:
        if started_here:
            ray.shutdown()
