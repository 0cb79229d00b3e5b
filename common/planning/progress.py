"""How the long planning algorithms report progress (pure: a callback type, no output).

Meshing (:func:`~.lloyd.mesh`, :func:`~.coverage.cover_region`) and the GAs
(:func:`~.tsp_ga.solve_paper`, :func:`~.tsp_ga.solve_enhanced`) take an optional
``progress`` callback and call it as they go; they never print. The shells render it
(:class:`uavcov.common.progress_view.ProgressView`: a bar on a terminal, a status line
otherwise). A callback must be cheap: the algorithms call it at most once per Voronoi
evaluation (milliseconds each) or per block of GA generations.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

__all__ = ["PlanProgress", "ProgressFn"]

ProgressFn = Callable[[int, int | None, Mapping[str, float]], None]
"""``progress(done, total, stats)``: ``done`` units of work so far (Voronoi evaluations,
GA generations; increasing within one run, a smaller value starts a new run), ``total``
the cap (None: open-ended, e.g. a GA that stops on stall), ``stats`` named figures with
their unit in the name (``shift_m``, ``best_m``; ``n_pois``, ``n_nodes``: counts)."""


@dataclass(frozen=True)
class PlanProgress:
    """The callbacks of :func:`~uavcov.ground.planner.plan_mission`: ``mesh`` for every
    meshing run (the coverage search meshes several PoI counts), ``route`` for every GA
    solve (one per cluster, more while balancing the makespan)."""

    mesh: ProgressFn | None = None
    route: ProgressFn | None = None
