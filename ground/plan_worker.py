"""A helper process for ``ground-station plan`` that runs K-means off the main path.

scikit-learn takes about half a second to import, matplotlib about a third. The ground
station forks this worker as soon as the mission is read (numpy, scipy and shapely are
then loaded and shared), so scikit-learn is imported on the second core while the main
process meshes; while the worker runs K-means, the main process imports what it needs
next (matplotlib, for the figure).
This is what keeps ``ground-station plan`` of the paper's scenario 2 under two seconds,
start-up included. (Drawing the figure in the worker, or a second worker, measured slower
on two cores: the imports then compete for the same cores at the same time.)
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import sys
from collections.abc import Callable
from types import TracebackType
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import numpy as np
    from numpy.typing import NDArray

    from uavcov.common.planning.allocation import Allocation

__all__ = ["PlanWorker"]


def _preload() -> None:
    # The worker is forked with the shell's SIGTERM handler (a KeyboardInterrupt); a plan
    # refused before its allocation terminates the worker (SIGTERM) perhaps mid-import:
    # it must then end quietly, not print that interrupt's traceback.
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    import sklearn.cluster  # noqa: F401

    import uavcov.common.planning.allocation  # noqa: F401


def _allocate(points_m: NDArray[np.float64], autonomy_m: NDArray[np.float64], seed: int,
              mode: str) -> Allocation:
    from uavcov.common.planning.allocation import allocate

    return allocate(points_m, autonomy_m, seed, mode)


class PlanWorker:
    """A one-process pool whose :meth:`allocate` runs ``allocate`` there.

    ``meanwhile`` is called in this process while the worker computes (to import
    something). The worker is forked, so it starts at once with everything already
    imported; forking is only safe while this process has a single thread.
    """

    def __init__(self, meanwhile: Callable[[], object] | None = None) -> None:
        self._pool = multiprocessing.get_context("fork").Pool(1, initializer=_preload)
        self._meanwhile = meanwhile

    @classmethod
    def start_if_safe(cls, meanwhile: Callable[[], object] | None = None) -> PlanWorker | None:
        """A worker if this process runs a single OS thread (safe to fork), else None.

        A process with threads (a BLAS pool, a test runner, a Zenoh session) must not
        fork; callers then allocate in-process. The ground station's ``main`` caps
        OpenBLAS at one thread so that importing numpy starts none.
        """
        if "sklearn" in sys.modules:
            return None  # already imported: nothing to overlap
        try:
            threads = len(os.listdir("/proc/self/task"))
        except OSError:  # not Linux
            return None
        return cls(meanwhile) if threads == 1 else None

    def allocate(self, points_m: NDArray[np.float64], autonomy_m: NDArray[np.float64],
                 seed: int, mode: str) -> Allocation:
        """:func:`uavcov.common.planning.allocation.allocate`, computed in the worker."""
        pending = self._pool.apply_async(_allocate, (points_m, autonomy_m, seed, mode))
        if self._meanwhile is not None:
            self._meanwhile()
            self._meanwhile = None
        result: Allocation = pending.get()
        return result

    def close(self) -> None:
        """Stop the worker process."""
        self._pool.terminate()
        self._pool.join()

    def __enter__(self) -> PlanWorker:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()
