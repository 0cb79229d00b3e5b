"""A helper process for ``ground-station plan`` that runs K-means off the main path.

scikit-learn takes about half a second to import, matplotlib about a third. The ground
station forks this worker first thing, so scikit-learn is imported on the second core
while the main process imports the rest, reads the mission and meshes; while the worker
runs K-means, the main process imports what it needs next (matplotlib, for the figure).
This is what keeps ``ground-station plan`` of the paper's scenario 2 under two seconds,
start-up included. (Drawing the figure in the worker, or a second worker, measured slower
on two cores: the imports then compete for the same cores at the same time.)
"""

from __future__ import annotations

import multiprocessing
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
    import sklearn.cluster  # noqa: F401

    import uavcov.common.planning.allocation  # noqa: F401


def _allocate(points_m: NDArray[np.float64], autonomy_m: NDArray[np.float64], seed: int,
              mode: str) -> Allocation:
    from uavcov.common.planning.allocation import allocate

    return allocate(points_m, autonomy_m, seed, mode)


class PlanWorker:
    """A one-process pool whose :meth:`allocate` runs ``allocate`` there.

    ``meanwhile`` is called in this process while the worker computes (to import
    something). Create the worker before importing numpy or anything that starts
    threads: it is forked from the still-small process, so it starts at once.
    """

    def __init__(self, meanwhile: Callable[[], object] | None = None) -> None:
        self._pool = multiprocessing.get_context("fork").Pool(1, initializer=_preload)
        self._meanwhile = meanwhile

    @classmethod
    def start_if_cold(cls, meanwhile: Callable[[], object] | None = None) -> PlanWorker | None:
        """A worker if this process has not imported numpy yet (safe to fork), else None.

        Once numpy is loaded there is nothing to overlap, and forking a process whose
        BLAS threads are running is unsafe; callers then allocate in-process.
        """
        if "numpy" in sys.modules or sys.platform == "win32":
            return None
        return cls(meanwhile)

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
