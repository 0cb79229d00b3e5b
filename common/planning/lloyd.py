"""Meshing (paper Algorithm 1): centroidal Voronoi tessellation of the region of interest.

Two solvers over the same exact clipped-cell kernel (:mod:`.voronoi`):

* ``"lloyd"`` — the paper's Lloyd iteration: every generator moves to its cell's centroid;
* ``"lbfgs"`` — quasi-Newton (L-BFGS, from scipy) on the CVT energy
  ``F(z) = sum_i integral_{V_i} sigma |x - z_i|^2``, whose gradient is
  ``2 m_i (z_i - c_i)``; a few Lloyd steps first and a constrained Lloyd polish last.

Both stop when no generator is farther than ``tolerance_m`` from its cell's centroid (the
Lloyd movement) or at ``max_iterations``. Generators always end inside the region: a
centroid that falls outside a non-convex region is projected back in.
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
import shapely
from numpy.typing import NDArray
from scipy.optimize import minimize

from .progress import ProgressFn
from .voronoi import CellMoments, Domain, clipped_voronoi

__all__ = ["MeshMethod", "MeshResult", "lloyd_step", "mesh", "random_points_in"]

FloatArray = NDArray[np.float64]
MeshMethod = Literal["lloyd", "lbfgs"]


@dataclass(frozen=True)
class MeshResult:
    """Outcome of meshing.

    pois_m: (n, 2) generators = points of interest, ENU metres; cells: (n,) shapely
    polygons (the clipped Voronoi cells); iterations: Voronoi evaluations used;
    energy_history: (iterations,) total CVT energy after each evaluation (m^4);
    max_move_m: the final largest generator-to-centroid distance; converged: whether
    that is within the tolerance.
    """

    pois_m: FloatArray
    cells: NDArray[np.object_]
    moments: CellMoments
    iterations: int
    energy_history: FloatArray
    max_move_m: float
    converged: bool

    @property
    def energy(self) -> float:
        """Final total CVT energy (m^4)."""
        return float(self.energy_history[-1])


def random_points_in(domain: Domain, n: int, rng: np.random.Generator) -> FloatArray:
    """``n`` distinct points drawn uniformly inside the domain region, (n, 2) metres."""
    minx, miny, maxx, maxy = domain.region.bounds
    fill = domain.area_m2 / ((maxx - minx) * (maxy - miny))
    out = np.empty((0, 2))
    while out.shape[0] < n:
        batch = math.ceil((n - out.shape[0]) / max(fill, 1e-3) * 1.3) + 8
        cand = rng.uniform((minx, miny), (maxx, maxy), size=(batch, 2))
        out = np.vstack([out, cand[domain.contains(cand)]])
    return out[:n]


def _dominant_edge_angle(domain: Domain) -> float:
    """Direction (rad) of the region's boundary, weighted by edge length, modulo 60 degrees."""
    coords, ring = shapely.get_coordinates(
        shapely.get_rings(shapely.get_parts(domain.region)), return_index=True
    )
    same = ring[1:] == ring[:-1]
    d = np.diff(coords, axis=0)[same]
    length = np.hypot(d[:, 0], d[:, 1])
    theta = np.arctan2(d[:, 1], d[:, 0]) % (math.pi / 3.0)
    # Circular mean on the 60-degree circle of lattice symmetry.
    phase = theta * 6.0
    mean = math.atan2(float(np.sum(length * np.sin(phase))), float(np.sum(length * np.cos(phase))))
    return (mean / 6.0) % (math.pi / 3.0)


def hex_lattice_points_in(
    domain: Domain, n: int, rng: np.random.Generator, *, aligned: bool = False
) -> FloatArray:
    """``n`` points of a randomly rotated and shifted hexagonal lattice inside the domain.

    The lattice spacing is tuned so that about ``n`` nodes fall inside; surplus nodes are
    dropped at random and a shortfall is filled with uniform points. A near-CVT start:
    Lloyd-type solvers then need far fewer iterations. Returns (n, 2) metres.
    """
    minx, miny, maxx, maxy = domain.region.bounds
    centre = np.array([(minx + maxx) / 2.0, (miny + maxy) / 2.0])
    half = 0.5 * math.hypot(maxx - minx, maxy - miny)
    angle = _dominant_edge_angle(domain) if aligned else rng.uniform(0.0, math.pi / 3.0)
    rot = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
    shift = rng.uniform(0.0, 1.0, size=2)
    spacing = math.sqrt(domain.area_m2 / n / (math.sqrt(3.0) / 2.0))
    nodes = np.empty((0, 2))
    for _ in range(12):
        rows = int(half / (spacing * math.sqrt(3.0) / 2.0)) + 2
        cols = int(half / spacing) + 2
        j, i = np.mgrid[-rows : rows + 1, -cols : cols + 1]
        lx = (i + 0.5 * (j % 2) + shift[0]) * spacing
        ly = (j + shift[1]) * spacing * math.sqrt(3.0) / 2.0
        local = np.column_stack([lx.ravel(), ly.ravel()])
        cand = centre + local @ rot.T
        nodes = cand[domain.contains(cand)]
        if n <= nodes.shape[0] <= n * 1.02 + 1:
            break
        spacing *= math.sqrt(max(nodes.shape[0], 1) / n)
    if nodes.shape[0] > n:
        nodes = nodes[np.sort(rng.choice(nodes.shape[0], n, replace=False))]
    elif nodes.shape[0] < n:
        nodes = np.vstack([nodes, random_points_in(domain, n - nodes.shape[0], rng)])
    return nodes


def lloyd_step(generators_m: FloatArray, domain: Domain) -> tuple[FloatArray, CellMoments, float]:
    """One constrained Lloyd step: returns (new generators, moments at the old ones, move m)."""
    mom = clipped_voronoi(generators_m, domain)
    target = domain.project_inside(mom.centroid, generators_m)
    move = float(np.max(np.hypot(*(mom.centroid - generators_m).T)))
    return target, mom, move


def mesh(
    domain: Domain,
    n_pois: int,
    rng: np.random.Generator,
    *,
    method: MeshMethod = "lbfgs",
    max_iterations: int = 1000,
    tolerance_m: float = 0.1,
    initial_m: FloatArray | None = None,
    starts: int = 3,
    screening_tolerance_m: float = 2.0,
    progress: ProgressFn | None = None,
) -> MeshResult:
    """Mesh ``domain`` into ``n_pois`` centroidal Voronoi cells.

    ``"lloyd"`` is the paper's algorithm: uniform random generators, then Lloyd steps.
    ``"lbfgs"`` starts from ``starts`` hexagonal lattices (the first aligned with the
    region's edges, the others at random angles), takes each to ``screening_tolerance_m``
    with L-BFGS, and polishes the lowest-energy one to ``tolerance_m``. ``initial_m``
    (n, 2) replaces the initial generators (one start). ``max_iterations`` caps the total
    Voronoi evaluations (the paper's numIter). ``progress(evaluations, max_iterations,
    {"shift_m", "n_pois"})`` is called after every Voronoi evaluation (``shift_m``: the
    largest generator-to-centroid distance there, inf while a generator is outside).
    """
    if n_pois < 1:
        raise ValueError("n_pois must be at least 1")
    ticker = _Ticker(progress, max_iterations, n_pois)
    trace = _Trace()
    if method == "lloyd":
        z = random_points_in(domain, n_pois, rng) if initial_m is None else initial_m.copy()
        z, move = _lloyd_until(z, domain, max_iterations, tolerance_m, trace, ticker)
    elif method == "lbfgs":
        if initial_m is not None:
            candidates = [initial_m.copy()]
        else:
            candidates = [
                hex_lattice_points_in(domain, n_pois, rng, aligned=(k == 0))
                for k in range(max(1, starts))
            ]
        screen_tol = max(tolerance_m, screening_tolerance_m) if len(candidates) > 1 else tolerance_m
        per_start = max(1, max_iterations // (len(candidates) + 1))
        best_z, best_trace = candidates[0], _Trace()
        spent = 0
        for z0 in candidates:
            start_trace = _Trace()
            z = _lbfgs(z0, domain, per_start, screen_tol, start_trace, ticker)
            spent += start_trace.evaluations
            if start_trace.best() < best_trace.best():
                best_z, best_trace = z, start_trace
        trace = best_trace
        trace.evaluations = spent
        z = _lbfgs(best_z, domain, max(max_iterations - trace.evaluations, 1), tolerance_m,
                   trace, ticker)
        z, move = _lloyd_until(z, domain, max(max_iterations - trace.evaluations, 1),
                               tolerance_m, trace, ticker)
    else:
        raise ValueError(f"unknown meshing method {method!r}")
    final = clipped_voronoi(z, domain, with_cells=True)
    assert final.cells is not None
    return MeshResult(
        pois_m=z,
        cells=final.cells,
        moments=final,
        iterations=trace.evaluations,
        energy_history=np.asarray(trace.energies),
        max_move_m=move,
        converged=move <= tolerance_m,
    )


class _Ticker:
    """Counts every Voronoi evaluation of one :func:`mesh` call for its ``progress``."""

    def __init__(self, progress: ProgressFn | None, total: int, n_pois: int) -> None:
        self.progress, self.total, self.n_pois = progress, total, n_pois
        self.done = 0

    def tick(self, shift_m: float) -> None:
        self.done += 1
        if self.progress is not None:
            self.progress(self.done, self.total, {"shift_m": shift_m, "n_pois": self.n_pois})


class _Trace:
    """Voronoi evaluations spent, and the energy (m^4) at each accepted iterate."""

    def __init__(self) -> None:
        self.evaluations = 0
        self.energies: list[float] = []

    def best(self) -> float:
        return min(self.energies, default=math.inf)


def _lloyd_until(
    z: FloatArray, domain: Domain, budget: int, tolerance_m: float, trace: _Trace,
    ticker: _Ticker,
) -> tuple[FloatArray, float]:
    """Lloyd steps until the move is within tolerance or ``budget`` evaluations are spent.

    Returns generators at which the last evaluation was made when converged (so the
    reported move is theirs), else the last step's targets; and the last move (m).
    """
    move = math.inf
    for _ in range(budget):
        target, mom, move = lloyd_step(z, domain)
        trace.evaluations += 1
        ticker.tick(move)
        trace.energies.append(float(mom.energy.sum()))
        if move <= tolerance_m:
            return z, move
        z = target
    return z, move


class _ConvergedError(Exception):
    """Raised from the L-BFGS callback once the Lloyd movement is within tolerance."""


def _lbfgs(
    z0: FloatArray, domain: Domain, budget: int, tolerance_m: float, trace: _Trace,
    ticker: _Ticker,
) -> FloatArray:
    """Minimise the CVT energy with scipy's L-BFGS-B from ``z0`` (n, 2).

    Stops once the Lloyd movement at an accepted iterate is within ``tolerance_m`` or after
    ``budget`` evaluations; returns the lowest-energy generators that were all inside the
    region (``z0`` if none was).
    """
    scale = 1.0 / domain.area_m2
    state = _LbfgsState(z0)
    first_evaluation = trace.evaluations

    def energy_and_gradient(flat: FloatArray) -> tuple[float, FloatArray]:
        if trace.evaluations - first_evaluation >= budget:
            raise _ConvergedError
        z = flat.reshape(-1, 2)
        mom = clipped_voronoi(z, domain)
        f = float(mom.energy.sum())
        trace.evaluations += 1
        state.last_f = f
        inside = bool(domain.contains(z).all())
        state.last_flat = flat.copy()
        state.last_move = float(np.max(np.hypot(*(mom.centroid - z).T))) if inside else math.inf
        ticker.tick(state.last_move)
        if inside and f < state.best_f:
            state.best_z, state.best_f = z.copy(), f
        grad = 2.0 * mom.mass[:, None] * (z - mom.centroid)
        return f * scale, (grad * scale).ravel()

    def on_iteration(xk: FloatArray) -> None:
        if not np.array_equal(xk, state.last_flat):
            return
        trace.energies.append(state.last_f)
        if state.last_move <= tolerance_m:
            raise _ConvergedError

    with contextlib.suppress(_ConvergedError):
        minimize(
            energy_and_gradient,
            z0.ravel(),
            jac=True,
            method="L-BFGS-B",
            callback=on_iteration,
            options={"maxiter": budget, "maxfun": budget, "maxcor": 20, "ftol": 0.0, "gtol": 0.0},
        )
    return state.best_z


class _LbfgsState:
    """Book-keeping shared by the L-BFGS objective and callback."""

    def __init__(self, z0: FloatArray) -> None:
        self.best_z = z0
        self.best_f = math.inf
        self.last_flat: FloatArray = np.empty(0)
        self.last_move = math.inf
        self.last_f = math.inf
