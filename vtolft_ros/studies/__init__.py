# SPDX-License-Identifier: Apache-2.0
"""Studies on top of the core: the paper's tables re-run (``vtolft reproduce``) and the fault-tolerance
envelope (``vtolft sweep``). No rclpy needed except to write bags (``vtolft_ros.bag.sim_bag``)."""


def run_all(fn, items, jobs: int, progress=None, chunksize: int = 1, while_waiting=None) -> list:
    """``[fn(x) for x in items]``, in this process (``jobs`` <= 1, or one item) or in a pool of up to ``jobs``
    worker processes (``fn`` and the items picklable); ``progress(done, total)`` after each result.
    ``while_waiting()``, if given, is called once the first item has finished in the pool (a core is free then and
    this process would otherwise only wait), or after the items when they run in this process."""
    from concurrent.futures import ProcessPoolExecutor, as_completed
    items = list(items)
    pool = ProcessPoolExecutor(max_workers=min(jobs, len(items))) if jobs > 1 and len(items) > 1 else None
    out: list = []
    try:
        if pool and while_waiting:
            futs = [pool.submit(fn, x) for x in items]
            next(as_completed(futs))
            while_waiting()
            results = (f.result() for f in futs)
        else:
            results = pool.map(fn, items, chunksize=chunksize) if pool else map(fn, items)
        for r in results:
            out.append(r)
            if progress:
                progress(len(out), len(items))
        if not pool and while_waiting:
            while_waiting()
    finally:
        if pool:
            pool.shutdown()
    return out


def span(vals, spec: str, empty: str = "n/a") -> str:
    """'lo-hi' of the values that are not None, formatted with ``spec`` (one figure if they agree to it);
    ``empty`` if there are none."""
    vals = [v for v in vals if v is not None]
    if not vals:
        return empty
    lo, hi = min(vals), max(vals)
    return format(lo, spec) if abs(hi - lo) < 0.5 * 10 ** -int(spec[-2]) else f"{format(lo, spec)}-{format(hi, spec)}"
