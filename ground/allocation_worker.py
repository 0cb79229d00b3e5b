"""Run the allocation (scikit-learn K-means) in a process that imports scikit-learn early.

scikit-learn takes about half a second to import. The ground station starts this worker
first thing, so the import happens on the second core while the main process imports
the rest, reads the mission and meshes; by the time the PoIs are ready, K-means is too.
This is what keeps ``ground-station plan`` of the paper's scenario 2 under two seconds.
"""

from __future__ import annotations

import multiprocessing
import sys
from types import TracebackType
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import numpy as np
    from numpy.typing import NDArray

    from uavcov.common.planning.allocation import Allocation

__all__ = ["AllocationWorker"]


def _preload() -> None:
    import sklearn.cluster  # noqa: F401

    import uavcov.common.planning.allocation  # noqa: F401


def _allocate(points_m: NDArray[np.float64], autonomy_m: NDArray[np.float64], seed: int,
              mode: str) -> Allocation:
    from uavcov.common.planning.allocation import allocate

    return allocate(points_m, autonomy_m, seed, mode)


class AllocationWorker:
    """A one-process pool whose :meth:`allocate` runs ``allocate`` there.

    Create it before importing numpy or anything that starts threads: the worker is
    forked from the still-small process, so it starts at once without re-importing.
    """

    def __init__(self) -> None:
        self._pool = multiprocessing.get_context("fork").Pool(1, initializer=_preload)

    @classmethod
    def start_if_cold(cls) -> AllocationWorker | None:
        """A worker if this process has not imported numpy yet (safe to fork), else None.

        Once numpy is loaded there is nothing to overlap, and forking a process whose
        BLAS threads are running is unsafe; callers then allocate in-process.
        """
        if "numpy" in sys.modules or sys.platform == "win32":
            return None
        return cls()

    def allocate(self, points_m: NDArray[np.float64], autonomy_m: NDArray[np.float64],
                 seed: int, mode: str) -> Allocation:
        """:func:`uavcov.common.planning.allocation.allocate`, computed in the worker."""
        result: Allocation = self._pool.apply(_allocate, (points_m, autonomy_m, seed, mode))
        return result

    def close(self) -> None:
        """Stop the worker process."""
        self._pool.terminate()
        self._pool.join()

    def __enter__(self) -> AllocationWorker:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()
