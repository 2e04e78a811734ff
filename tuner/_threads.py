"""Running a numba kernel over blocks of a batch on several threads.

The kernels are compiled with ``nogil=True`` and take a block range
``(b0, b1)`` as their first two arguments, so plain Python threads run them in
parallel without numba's parallel backend (whose ``prange`` lowering multiplied
compile times and whose thread start-up cost milliseconds per small call).
"""

from concurrent.futures import ThreadPoolExecutor

import numpy as np
from numba import get_num_threads

__all__ = ["run_blocks"]


def run_blocks(kernel, n_items, block, args, min_blocks=2):
    """Call ``kernel(b0, b1, *args)`` over the ``ceil(n_items/block)`` blocks.

    The blocks are split into contiguous ranges, one per thread (numba's thread
    count, ``NUMBA_NUM_THREADS``); fewer than ``min_blocks`` blocks run on the
    calling thread, where starting threads would cost more than it saves.
    """
    n_blocks = (n_items + block - 1) // block
    workers = min(get_num_threads(), n_blocks)
    if workers <= 1 or n_blocks < min_blocks:
        kernel(0, n_blocks, *args)
        return
    edges = np.linspace(0, n_blocks, workers + 1).round().astype(int)
    with ThreadPoolExecutor(max_workers=workers) as pool:
        jobs = [pool.submit(kernel, int(a), int(b), *args) for a, b in zip(edges[:-1], edges[1:])]
        for job in jobs:
            job.result()
