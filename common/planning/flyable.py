"""Obstacle-aware distances: shortest flyable paths around no-fly zones (ENU metres).

A leg between two points (PoIs or the base) is *blocked* when it meets the interior of a
raw no-fly zone; touching a zone's boundary or one of its vertices is allowed. A blocked
leg goes around the zones along a visibility graph whose nodes are the vertices of the
zones buffered by a clearance with mitred corners (and of the buffers' union), so the
detour keeps the clearance at the corners and has few waypoints. Every edge of the graph,
and every connection from a point to a node, is itself an unblocked segment, so no leg of
any path this module returns crosses a zone.

All-pairs distances are min-plus products ``P2V (n, V) . VV (V, V) . V2P (V, n)`` over the
graph's all-pairs shortest paths, evaluated in numpy.

With ``clearance_m == 0`` the nodes are the zones' own vertices and the distances are the
exact shortest-path metric of the free space. With a clearance they are not quite a
metric: a direct leg may graze a zone inside its clearance band while a detour keeps the
clearance, so ``d(i, k)`` can exceed ``d(i, j) + d(j, k)`` by the order of the clearance.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import shapely
from numpy.typing import NDArray
from scipy.sparse.csgraph import shortest_path
from shapely.geometry import Polygon

__all__ = ["FlyableSpace"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]

_MITRE_LIMIT = 2.0  # corners sharper than ~60 degrees are bevelled, not spiked
_BLOCKING = "T********"  # DE-9IM: the segment's interior meets the zone's interior
_CORE_INSET_M = 1e-3  # a segment meeting a zone shrunk by this surely meets its interior


def _min_plus(left: FloatArray, right: FloatArray) -> FloatArray:
    """Min-plus product ``out[i, j] = min_k left[i, k] + right[k, j]``, (n, k) . (k, m).

    One vectorised (n, m) pass per ``k`` keeps memory at O(n m) whatever the sizes.
    """
    n, k = left.shape
    out = np.full((n, right.shape[1]), np.inf)
    term = np.empty_like(out)
    for c in range(k):
        np.add(left[:, c, None], right[None, c, :], out=term)
        np.minimum(out, term, out=out)
    return out


def _fmt(point_m: FloatArray) -> str:
    """``(x, y)`` of one point, to 0.1 m."""
    return f"({float(point_m[0]):.1f}, {float(point_m[1]):.1f})"


class FlyableSpace:
    """No-fly zones (ENU metres) and the shortest paths that avoid them.

    Args:
        no_fly: the raw no-fly zones, valid non-empty polygons in ENU metres.
        clearance_m: how far outside the zones the detour waypoints sit (>= 0).
    """

    def __init__(self, no_fly: Sequence[Polygon], clearance_m: float = 10.0) -> None:
        if not clearance_m >= 0.0:
            raise ValueError(f"clearance_m must be >= 0, got {clearance_m}")
        zones = list(no_fly)
        for index, zone in enumerate(zones):
            if not isinstance(zone, Polygon) or zone.is_empty or not zone.is_valid:
                raise ValueError(f"no-fly zone {index} is not a valid non-empty polygon")
        self.clearance_m = float(clearance_m)
        self._zones: NDArray[np.object_] = np.array(zones, dtype=object)
        shapely.prepare(self._zones)
        self._tree = shapely.STRtree(self._zones)
        cores = shapely.buffer(
            self._zones, -_CORE_INSET_M, join_style="mitre", mitre_limit=_MITRE_LIMIT
        )
        shapely.prepare(cores)
        self._core_tree = shapely.STRtree(cores)
        self.nodes_m: FloatArray = self._graph_nodes()
        """(V, 2) detour waypoints: buffered-zone vertices that lie outside every raw zone."""
        self._node_dist, self._node_pred = self._node_graph()

    # -- construction ---------------------------------------------------------------------

    def _graph_nodes(self) -> FloatArray:
        """(V, 2) vertices of the buffered zones and of their union, not inside a raw zone.

        Hole vertices are kept as well: a point in a pocket enclosed by the buffers (but
        not by the raw zones) needs them to reach the gap it can fly out through.
        """
        if len(self._zones) == 0:
            return np.zeros((0, 2))
        buffered = shapely.buffer(
            self._zones, self.clearance_m, join_style="mitre", mitre_limit=_MITRE_LIMIT
        )
        # The merged outline adds the points where buffers cross; the zones' own buffered
        # vertices keep the waypoints that thread a gap narrower than twice the clearance.
        parts = [*shapely.get_parts(shapely.union_all(buffered)), *buffered]
        rings: list[FloatArray] = []
        for part in parts:
            if not isinstance(part, Polygon) or part.is_empty:
                continue
            for ring in (part.exterior, *part.interiors):
                rings.append(np.asarray(ring.coords, dtype=np.float64)[:-1, :2])
        if not rings:
            return np.zeros((0, 2))
        nodes = np.unique(np.concatenate(rings), axis=0)
        inside = self._inside_zone(nodes) >= 0
        return np.ascontiguousarray(nodes[~inside])

    def _node_graph(self) -> tuple[FloatArray, IntArray]:
        """All-pairs shortest distances (V, V) over the visibility graph, and predecessors."""
        v = self.nodes_m.shape[0]
        if v == 0:
            return np.zeros((0, 0)), np.zeros((0, 0), dtype=np.intp)
        ii, jj = np.triu_indices(v, k=1)
        a, b = self.nodes_m[ii], self.nodes_m[jj]
        clear = ~self._blocked(a, b)
        weights = np.zeros((v, v))
        lengths = np.hypot(b[:, 0] - a[:, 0], b[:, 1] - a[:, 1])
        # csgraph treats 0 as "no edge"; coincident nodes were merged by np.unique.
        weights[ii[clear], jj[clear]] = lengths[clear]
        dist, pred = shortest_path(weights, method="D", directed=False, return_predecessors=True)
        return np.asarray(dist, dtype=np.float64), np.asarray(pred, dtype=np.intp)

    # -- predicates -----------------------------------------------------------------------

    def _inside_zone(self, points_m: FloatArray) -> IntArray:
        """(n,) index of a raw zone whose interior holds each point, or -1."""
        n, none = points_m.shape[0], len(self._zones)
        out = np.full(n, none, dtype=np.intp)
        if none and n:
            p_idx, z_idx = self._tree.query(shapely.points(points_m), predicate="within")
            np.minimum.at(out, p_idx, z_idx)  # the lowest zone index wins
        out[out == none] = -1
        return out

    def _blocked(self, a_m: FloatArray, b_m: FloatArray) -> NDArray[np.bool_]:
        """(k,) whether each segment ``a_m[i] -> b_m[i]`` meets the interior of a raw zone."""
        k = a_m.shape[0]
        out = np.zeros(k, dtype=bool)
        if len(self._zones) == 0 or k == 0:
            return out
        geoms = np.empty(k, dtype=object)
        same = np.all(a_m == b_m, axis=1)
        if np.any(same):
            geoms[same] = shapely.points(a_m[same])
        if not np.all(same):
            geoms[~same] = shapely.linestrings(np.stack([a_m[~same], b_m[~same]], axis=1))
        # Fast pass: meeting a zone's slightly shrunk core means meeting its interior.
        s_idx, _ = self._core_tree.query(geoms, predicate="intersects")
        out[s_idx] = True
        # Exact pass on the rest: only these can merely touch a zone's boundary.
        rest = np.flatnonzero(~out)
        s_idx, z_idx = self._tree.query(geoms[rest], predicate="intersects")
        if s_idx.size:
            hit = shapely.relate_pattern(geoms[rest[s_idx]], self._zones[z_idx], _BLOCKING)
            out[rest[s_idx[hit]]] = True
        return out

    def leg_is_clear(self, a_m: FloatArray, b_m: FloatArray) -> bool:
        """Whether the straight leg ``a_m`` (2,) -> ``b_m`` (2,) avoids every zone's interior."""
        a = np.asarray(a_m, dtype=np.float64).reshape(1, 2)
        b = np.asarray(b_m, dtype=np.float64).reshape(1, 2)
        return not bool(self._blocked(a, b)[0])

    def check_points(self, points_m: FloatArray, names: Sequence[str]) -> None:
        """Raise ``ValueError`` if a point (n, 2) lies inside a raw zone (its boundary is fine).

        The message names the first such point (``names[i]``), its coordinates and the zone.
        """
        pts = self._as_points(points_m)
        if len(names) != pts.shape[0]:
            raise ValueError(f"{len(names)} names for {pts.shape[0]} points")
        zone = self._inside_zone(pts)
        bad = np.flatnonzero(zone >= 0)
        if bad.size:
            i = int(bad[0])
            raise ValueError(
                f"{names[i]} at {_fmt(pts[i])} m lies inside no-fly zone {int(zone[i])}"
            )

    # -- distances and paths --------------------------------------------------------------

    @staticmethod
    def _as_points(points_m: FloatArray) -> FloatArray:
        pts = np.asarray(points_m, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2:
            raise ValueError(f"points must have shape (n, 2), got {pts.shape}")
        return pts

    def _to_nodes(self, points_m: FloatArray) -> FloatArray:
        """(n, V) straight distance from each point to each node it sees, inf where blocked."""
        n, v = points_m.shape[0], self.nodes_m.shape[0]
        a = np.repeat(points_m, v, axis=0)
        b = np.tile(self.nodes_m, (n, 1))
        dist: FloatArray = np.hypot(b[:, 0] - a[:, 0], b[:, 1] - a[:, 1])
        dist[self._blocked(a, b)] = np.inf
        return dist.reshape(n, v)

    def distances(
        self, points_m: FloatArray, names: Sequence[str] | None = None
    ) -> FloatArray:
        """(n, n) symmetric shortest flyable distances (m) between points (n, 2).

        The diagonal is 0. ``names`` (default ``point 0``, ``point 1``, ...) label the
        points in errors: ``ValueError`` if a point lies inside a zone, or if some pair has
        no flyable path (a point enclosed by zones).
        """
        pts = self._as_points(points_m)
        n = pts.shape[0]
        labels = list(names) if names is not None else [f"point {i}" for i in range(n)]
        diff = pts[:, None, :] - pts[None, :, :]
        euclid: FloatArray = np.hypot(diff[..., 0], diff[..., 1])
        if len(self._zones) == 0 or n < 2:
            return euclid
        self.check_points(pts, labels)
        out = self._pairwise(pts, euclid)
        if not np.all(np.isfinite(out)):
            # Name a point that cannot reach the open sky outside every zone.
            outside = shapely.total_bounds(self._zones)[:2] - (self.clearance_m + 1.0)
            both = np.vstack([pts, outside])
            diff = both[:, None, :] - both[None, :, :]
            reach = self._pairwise(both, np.hypot(diff[..., 0], diff[..., 1]))[-1, :-1]
            cut_off = np.flatnonzero(~np.isfinite(reach))
            i = int(cut_off[0]) if cut_off.size else int(np.argmin(np.isfinite(out).sum(1)))
            j = int(np.flatnonzero(~np.isfinite(out[i]))[0])
            raise ValueError(
                f"{labels[i]} at {_fmt(pts[i])} m has no flyable path to {labels[j]} at "
                f"{_fmt(pts[j])} m: it is enclosed by no-fly zones"
            )
        return out

    def _pairwise(self, pts: FloatArray, euclid: FloatArray) -> FloatArray:
        """(n, n) flyable distances given the (n, n) Euclidean ones; inf where cut off."""
        ii, jj = np.triu_indices(pts.shape[0], k=1)
        blocked = self._blocked(pts[ii], pts[jj])
        out = euclid.copy()
        if np.any(blocked):
            p2v = self._to_nodes(pts)
            p2vv = _min_plus(p2v, self._node_dist)  # (n, V)
            via = _min_plus(p2vv, p2v.T)  # (n, n)
            bi, bj = ii[blocked], jj[blocked]
            d = np.minimum(via[bi, bj], via[bj, bi])
            out[bi, bj] = d
            out[bj, bi] = d
        return out

    def _node_chain(self, u: int, v: int) -> list[int]:
        """Node indices on the graph's shortest path from node u to node v, inclusive."""
        chain = [v]
        while chain[-1] != u:
            chain.append(int(self._node_pred[u, chain[-1]]))
        return chain[::-1]

    def _detour(
        self, a_m: FloatArray, b_m: FloatArray, a2v: FloatArray, b2v: FloatArray
    ) -> FloatArray:
        """(k, 2) shortest via-node path a -> b given each end's (V,) distances to the nodes."""
        via = a2v[:, None] + self._node_dist  # (V, V): a -> first node u -> last node v
        first = np.argmin(via, axis=0) if via.size else np.zeros(0, dtype=np.intp)
        total = via[first, np.arange(via.shape[1])] + b2v  # (V,) a -> ... -> v -> b
        v = int(np.argmin(total)) if total.size else -1
        if v < 0 or not np.isfinite(total[v]):
            raise ValueError(
                f"no flyable path from {_fmt(a_m)} m to {_fmt(b_m)} m: "
                "one end is enclosed by no-fly zones"
            )
        chain = self._node_chain(int(first[v]), v)
        return np.vstack([a_m, self.nodes_m[chain], b_m])

    def path(self, a_m: FloatArray, b_m: FloatArray) -> FloatArray:
        """(k, 2) shortest flyable polyline from ``a_m`` (2,) to ``b_m`` (2,), both included.

        ``k == 2`` when the straight leg is clear; otherwise the detour waypoints lie in
        between. Its length equals the matching entry of :meth:`distances`.
        Raises ``ValueError`` if there is no flyable path.
        """
        a = np.asarray(a_m, dtype=np.float64).reshape(2)
        b = np.asarray(b_m, dtype=np.float64).reshape(2)
        if self.leg_is_clear(a, b):
            return np.vstack([a, b])
        self.check_points(np.vstack([a, b]), ["start", "end"])
        to_nodes = self._to_nodes(np.vstack([a, b]))
        return self._detour(a, b, to_nodes[0], to_nodes[1])

    def route(
        self, points_m: FloatArray, order: Sequence[int]
    ) -> tuple[FloatArray, IntArray]:
        """Closed route visiting ``points_m`` (n, 2) in ``order`` and back to ``order[0]``.

        Returns the (m, 2) polyline expanded with detours, starting and ending at
        ``points_m[order[0]]``, and the (m,) index of the point each vertex is, or -1 for a
        detour waypoint. Raises ``ValueError`` on an empty order, a bad index or a leg
        with no flyable path.
        """
        pts = self._as_points(points_m)
        seq = np.asarray(order, dtype=np.intp).reshape(-1)
        if seq.size == 0:
            raise ValueError("order is empty")
        if np.any((seq < 0) | (seq >= pts.shape[0])):
            raise ValueError(f"order holds an index outside 0..{pts.shape[0] - 1}")
        starts, ends = seq, np.roll(seq, -1)
        blocked = self._blocked(pts[starts], pts[ends])
        to_nodes: FloatArray | None = None
        if np.any(blocked):
            self.check_points(pts, [f"point {i}" for i in range(pts.shape[0])])
            to_nodes = self._to_nodes(pts)
        vertices: list[FloatArray] = [pts[seq[0]][None, :]]
        index: list[IntArray] = [seq[:1]]
        for s, e, cut in zip(starts.tolist(), ends.tolist(), blocked.tolist(), strict=True):
            if cut:
                assert to_nodes is not None
                inner = self._detour(pts[s], pts[e], to_nodes[s], to_nodes[e])[1:-1]
                vertices.append(inner)
                index.append(np.full(inner.shape[0], -1, dtype=np.intp))
            vertices.append(pts[e][None, :])
            index.append(np.array([e], dtype=np.intp))
        return np.vstack(vertices), np.concatenate(index)
