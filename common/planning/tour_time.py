"""How long a quadcopter takes to fly a closed tour, with its stops and holds (pure).

The tour is a polyline in ENU metres from the base back to the base. The vehicle flies
it as an ArduCopter-style AUTO mission does, and as the built-in simulator
(:mod:`uavcov.onboard.sim.model`) flies it:

* on each leg it speeds up and slows down at ``accel_mps2`` and cruises at ``speed_mps``
  in between: a trapezoidal speed profile, or a triangular one on a leg too short to
  reach cruise speed;
* it *stops* at the ends (the base: it starts there at rest after the take-off climb and
  ends there at rest before landing), at every vertex flagged as a stop (a PoI waypoint
  with a hold, followed by the camera trigger), and at the last vertex before the base
  (the way home is a RETURN_TO_LAUNCH item, which starts from a stop);
* it *passes* any other vertex (a detour point) at the speed at which its acceleration can
  still bend it onto the next leg within half the acceptance radius of the corner,
  ``sqrt(accel * radius / 2 / (1 - cos turn))`` (full speed straight on, 1.6 m/s at a
  right angle with the defaults), slowing down for it and speeding up after it;
* at a stop with a hold it hovers ``hold_s``, counted from when it comes within
  ``radius_m`` of the point, so the last metres of braking (``sqrt(2 radius / accel)``,
  1.3 s with the defaults) overlap the hold, as in the simulator. ArduCopter 4.x starts
  the timer once its S-curve target has come to rest at the point: expect up to that
  much more per PoI there. A hold shorter than that braking lets the vehicle leave before
  it has stopped; it is counted as a full stop, so the estimate errs long (at ``hold_s``
  0, by a few per cent on legs of hundreds of metres, up to 10 % on legs of tens).

Included: the time from leaving the take-off altitude over the base to arriving back
over it. Not included: the take-off climb, the landing, wind, and ArduCopter's jerk
limit (WPNAV_JERK), which makes each speed change a little slower than the constant
acceleration here.

The defaults are ArduCopter 4.x's: ``WPNAV_ACCEL`` 250 cm/s/s (``WPNAV_ACCELERATION`` in
libraries/AC_WPNav/AC_WPNav.h; 2.5 m/s^2, ``WPNAV_ACCELERATION_MS``, in later releases)
and ``WPNAV_RADIUS`` 200 cm (``WPNAV_WP_RADIUS_CM`` in AC_WPNav.cpp), the same as the
simulator's ``accel_mps2`` and ``acceptance_radius_m``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

__all__ = ["WPNAV_ACCEL_MPS2", "WPNAV_RADIUS_M", "corner_speeds_mps", "estimated_flight_s",
           "tour_flight_s"]

FloatArray = NDArray[np.float64]

#: ArduCopter 4.x's default WPNAV_ACCEL (250 cm/s/s): the waypoint acceleration limit.
WPNAV_ACCEL_MPS2 = 2.5
#: ArduCopter's default WPNAV_RADIUS (200 cm): within it a waypoint counts as reached.
WPNAV_RADIUS_M = 2.0

_SHORT_M = 1e-6  # a leg shorter than this has no direction: the vehicle stops at it


def corner_speeds_mps(path_m: FloatArray, stops: NDArray[np.bool_], *, speed_mps: float,
                      accel_mps2: float = WPNAV_ACCEL_MPS2,
                      radius_m: float = WPNAV_RADIUS_M) -> FloatArray:
    """(m,) the speed (m/s) at which each vertex of ``path_m`` (m, 2) may be passed.

    0 at the two ends, at every vertex with ``stops`` (m,) True, at the last vertex before
    the end and at a vertex next to a leg of zero length; ``speed_mps`` where the path goes
    straight on; otherwise ``min(speed_mps, sqrt(accel * radius / 2 / (1 - cos turn)))``.
    """
    pts = np.asarray(path_m, dtype=np.float64)
    m = pts.shape[0]
    caps = np.zeros(m)
    if m < 4:  # base, at most one vertex (a stop before the way home), base
        return caps
    legs = np.diff(pts, axis=0)  # (m - 1, 2)
    lengths = np.hypot(legs[:, 0], legs[:, 1])
    inner = np.arange(1, m - 2)  # the last vertex before the end is a stop
    n_in, n_out = lengths[inner - 1], lengths[inner]
    passed = (n_in >= _SHORT_M) & (n_out >= _SHORT_M) & ~np.asarray(stops, dtype=bool)[inner]
    cos_turn = np.ones(inner.shape[0])
    dots = np.einsum("ij,ij->i", legs[inner - 1], legs[inner])
    np.divide(dots, n_in * n_out, out=cos_turn, where=passed)
    bend = 1.0 - np.minimum(cos_turn, 1.0)
    turning = bend > 1e-9
    corner = np.full(inner.shape[0], float(speed_mps))
    corner[turning] = np.sqrt(accel_mps2 * radius_m / 2.0 / bend[turning])
    caps[inner] = np.where(passed, np.minimum(corner, speed_mps), 0.0)
    return caps


class _Leg:
    """One leg's speed profile: from ``v0`` up to ``peak``, cruise, down to ``v1`` (m/s)."""

    def __init__(self, length_m: float, v0: float, v1: float, v_max: float,
                 accel: float) -> None:
        self.length_m, self.v0, self.v1, self.accel = length_m, v0, v1, accel
        peak = min(v_max, math.sqrt(accel * length_m + 0.5 * (v0 * v0 + v1 * v1)))
        self.peak = max(peak, v0, v1)
        self.up_m = (self.peak ** 2 - v0 * v0) / (2.0 * accel)
        self.down_m = (self.peak ** 2 - v1 * v1) / (2.0 * accel)
        self.cruise_m = max(length_m - self.up_m - self.down_m, 0.0)

    @property
    def time_s(self) -> float:
        """Time to fly the whole leg."""
        return self.at_s(self.length_m)

    def at_s(self, x_m: float) -> float:
        """Time from the leg's start to ``x_m`` metres along it."""
        a, peak = self.accel, self.peak
        if x_m <= self.up_m:
            return (math.sqrt(self.v0 ** 2 + 2.0 * a * x_m) - self.v0) / a
        t_up = (peak - self.v0) / a
        if x_m <= self.up_m + self.cruise_m:
            return t_up + (x_m - self.up_m) / peak
        into_m = min(x_m - self.up_m - self.cruise_m, self.down_m)
        return t_up + self.cruise_m / peak + \
            (peak - math.sqrt(max(peak * peak - 2.0 * a * into_m, 0.0))) / a


def tour_flight_s(path_m: FloatArray, stops: NDArray[np.bool_], *, speed_mps: float,
                  accel_mps2: float = WPNAV_ACCEL_MPS2, hold_s: float = 0.0,
                  radius_m: float = WPNAV_RADIUS_M) -> float:
    """Estimated flight time (s) of the closed tour ``path_m`` (m, 2), ENU metres.

    ``path_m[0]`` and ``path_m[-1]`` are the base; ``stops`` (m,) flags the vertices where
    the vehicle stops and hovers ``hold_s`` (s) before going on (a camera tour's PoIs; the
    ends are never held at); the others are passed at their corner speed
    (:func:`corner_speeds_mps`). ``speed_mps``: cruise speed; ``accel_mps2``: the
    horizontal acceleration limit; ``radius_m``: the acceptance radius, from which the hold
    counts. See the module docstring for what is included (from leaving the take-off
    altitude over the base to arriving back over it at rest).
    """
    pts = np.asarray(path_m, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 2:
        raise ValueError(f"path_m must have shape (m >= 2, 2), got {pts.shape}")
    held = np.asarray(stops, dtype=bool)
    if held.shape != (pts.shape[0],):
        raise ValueError(f"stops must have shape ({pts.shape[0]},), got {held.shape}")
    if not (speed_mps > 0 and accel_mps2 > 0 and hold_s >= 0 and radius_m >= 0):
        raise ValueError("speed_mps and accel_mps2 must be > 0, hold_s and radius_m >= 0")
    legs = np.diff(pts, axis=0)
    lengths = np.hypot(legs[:, 0], legs[:, 1])
    v = corner_speeds_mps(pts, held, speed_mps=speed_mps, accel_mps2=accel_mps2,
                          radius_m=radius_m)
    a = accel_mps2
    # reach each vertex slow enough to make the ones after it, and (below) no faster
    # than speeding up from the ones before allows
    for i in range(v.shape[0] - 2, -1, -1):
        v[i] = min(v[i], math.sqrt(v[i + 1] ** 2 + 2.0 * a * lengths[i]))
    total = 0.0
    start_mps = 0.0  # the speed at the vertex the next leg starts from
    for i, length in enumerate(lengths.tolist()):
        end_mps = min(float(v[i + 1]), math.sqrt(start_mps ** 2 + 2.0 * a * length))
        leg_s = tail_s = 0.0
        if length > 0.0:
            leg = _Leg(length, start_mps, end_mps, speed_mps, a)
            leg_s = leg.time_s
            tail_s = leg_s - leg.at_s(max(length - radius_m, 0.0))
        total += leg_s
        start_mps = end_mps
        if held[i + 1] and i + 1 < lengths.shape[0]:
            # the PoI counts as reached within radius_m of it, still braking, and the
            # hold starts there. A hold shorter than that braking lets the vehicle leave
            # before it has stopped, sideways to the next leg: counted as a full stop
            # (the simulator flies it no faster than that on legs of 100 m and more)
            total += max(hold_s - tail_s, 0.0)
    return total


def estimated_flight_s(path_m: FloatArray, stops: NDArray[np.bool_], length_m: float,
                       speed_mps: float, hold_s: float | None) -> float:
    """A tour's estimated flight time (s), the one plan.json and the agents' tours carry.

    With a camera (``hold_s`` not None): :func:`tour_flight_s`, the vehicle stopping at
    every vertex flagged in ``stops`` (m,) (the PoIs) and hovering ``hold_s`` there.
    Without one: ``length_m / speed_mps``, the tour at cruise speed (the simulator flies
    scenario 2's plain tours 7-10 % longer, slowing down for their corners and ends).
    """
    if hold_s is None:
        return length_m / speed_mps
    return tour_flight_s(path_m, stops, speed_mps=speed_mps, hold_s=hold_s)
