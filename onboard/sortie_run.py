"""The state of an energy assignment's sorties while the agent flies them: which sortie
is next, what was flown, when the rest is split again (pure; the loop that flies them
is :func:`uavcov.onboard.agent_node._work`, the pad between two is
:class:`~uavcov.onboard.sortie_book.SwapWait`).

The planned sorties are flown in order while each ends as planned. The PoIs still to fly
are split again, from the pad, when a sortie was cut short (a low battery, the
operator's rtl: the vehicle came home early) and when the ground sent a re-plan (a newer
assignment revision, taken at the next stop on the pad; in the air the sortie flying is
finished as it is, since an amended tour could outrun its battery).
"""

from __future__ import annotations

from collections.abc import Callable, Collection, Sequence

from uavcov.common.planning.sorties import SortiePlan
from uavcov.common.schema import Assignment, Tour

from .flight import FlightMission, Outcome
from .sortie_missions import FlownSortie, mission_from_sortie, need_pct, sorties_tour_message

__all__ = ["SortieRun"]

Split = Callable[[Assignment, Sequence[int]], SortiePlan]
"""``split(assignment, poi_ids)``: the sorties through those PoIs from its pad."""


class SortieRun:
    """Sortie ``k`` of ``plan`` for assignment ``a`` is next; ``flown``: the sorties
    flown before it (their PoIs reached, predicted Wh); ``split`` re-splits."""

    def __init__(self, a: Assignment, plan: SortiePlan, split: Split,
                 flown: Sequence[FlownSortie] = ()) -> None:
        self.a, self.plan, self.split = a, plan, split
        self.k = 0
        self.flown: list[FlownSortie] = list(flown)
        self.newer: Assignment | None = None  # a re-plan, taken at the next stop

    @property
    def left(self) -> bool:
        """A sortie is still to fly."""
        return self.k < self.plan.count

    @property
    def index_in_plan(self) -> tuple[int, int]:
        """(k + 1, count): the next sortie's place in the current split."""
        return self.k + 1, self.plan.count

    def mission(self) -> FlightMission:
        """The next sortie's mission."""
        return mission_from_sortie(self.a, self.plan, self.k)

    @property
    def pois(self) -> tuple[int, ...]:
        """The next sortie's PoIs, in flight order."""
        return self.plan.poi_orders[self.k]

    @property
    def predicted_wh(self) -> float:
        return float(self.plan.energy_wh[self.k])

    @property
    def need_pct(self) -> float | None:
        """What the battery must read for the next sortie (%)."""
        return need_pct(self.a, self.predicted_wh) if self.left else None

    def todo(self, visited: Collection[int]) -> list[int]:
        """The assignment's PoIs not in ``visited``, in the assignment's order."""
        return [int(p) for p in self.a.poi_ids if int(p) not in visited]

    def tour(self) -> Tour:
        """The Tour announcing what was flown and the current split."""
        return sorties_tour_message(self.a, self.flown, self.plan)

    def ended(self, outcome: Outcome, reached: Sequence[int], predicted_wh: float,
              visited: Collection[int]) -> Tour | None:
        """The sortie flying ended with ``outcome``, reaching ``reached`` (its PoIs, in
        order); ``visited``: every PoI reached so far. The next one is set; the new
        Tour when the rest was split again (None: the plan goes on, or nothing is left)."""
        self.flown.append((tuple(int(p) for p in reached), float(predicted_wh)))
        todo = self.todo(visited)
        if not todo:
            self.k = self.plan.count
            return None
        if self.newer is None and outcome.ok and self.k + 1 < self.plan.count \
                and set(self.plan.poi_orders[self.k + 1]) <= set(todo):
            self.k += 1
            return None
        return self.resplit(visited)

    def resplit(self, visited: Collection[int]) -> Tour | None:
        """Split the PoIs still to fly again (a re-plan waiting is taken first); the new
        Tour, None when nothing is left."""
        if self.newer is not None:
            self.a, self.newer = self.newer, None
        todo = self.todo(visited)
        self.k = 0
        self.plan = self.split(self.a, todo)
        return self.tour() if todo else None
