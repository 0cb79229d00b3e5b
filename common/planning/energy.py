"""How much battery a quadcopter spends on a closed tour, in wind (pure).

The tour and its speed profile are :mod:`uavcov.common.planning.tour_time`'s (a polyline in
ENU metres from the base back to the base, a trapezoidal speed profile on each leg at
``accel_mps2``, stops at the base, at the flagged PoIs and before the way home, corners
passed at their corner speed); this module adds the power drawn along it and the wind.

Wind (the wind triangle). The wind blows at ``wind_mps`` *from* ``wind_from_deg``
(meteorological convention: degrees clockwise from north, 270 is a west wind blowing
east), so its velocity in ENU is ``w = -wind_mps * (sin d, cos d)`` (m/s). On a leg of unit
direction ``u`` the vehicle keeps its track, crabbing into the crosswind: with airspeed
``V`` (``speed_mps``), along-track wind ``w_a = w . u`` and crosswind ``w_c = w x u``, its
crab angle is ``asin(w_c / V)`` and its ground speed::

    g = V cos(crab) + w_a = sqrt(V^2 - w_c^2) + w_a     (m/s, > 0 while |w| < V)

The leg's speed profile (tour_time's) cruises at ``g`` instead of ``V``: the
acceleration limit acts on the ground track, as ArduCopter's WPNav controls position. A
corner is passed no faster than the ground speeds of the legs on either side of it.

Power (W). Flying at airspeed ``v`` draws, linearly between the two measured points,
``P(v) = P_hover + (P_cruise - P_hover) * v / V_cruise`` for ``0 <= v <= V_cruise``
(``cruise_mps``, the speed at which ``p_cruise_w`` was measured; a mission flying faster
than that is refused: the model does not extrapolate). A real quadcopter's power curve
is U-shaped (induced power falls with speed, parasitic power grows with its cube); the
line between hover and the measured cruise is its chord, which errs a few per cent high
in between. On a leg the vehicle's airspeed is taken as ``V * v_ground / g`` (it is ``V``
at the leg's cruise ground speed ``g``; the exact one differs by the wind during the
speed changes only). Each phase of constant acceleration from ``v0`` to ``v1`` therefore
costs its duration ``|v1 - v0| / a`` times the power at its mean speed, and the cruise
``cruise_m / g`` at ``P(V)``. At a stop it hovers ``hold_s`` at ``P_hover``, counted as
tour_time counts it (the last braking within ``radius_m`` overlaps the hold). Hovering or
flying in wind is taken to cost the same as in still air at the same airspeed.

Climb (J). The take-off climb to ``alt_m`` costs ``climb_j_per_m * alt_m``, where
``climb_j_per_m`` is *all* the electrical energy per metre climbed at the vehicle's climb
rate (the hover power during the climb divided by the climb rate, plus the potential
energy ``m g`` over the propulsion efficiency); the descent costs ``descent_fraction``
of that per metre (0: the descent is free; a slow descent hovers most of the way down, so
0.5-0.8 is closer to what a quadcopter draws). See docs/energy.md for where to take the
numbers from an airframe's spec sheet, with a worked example.

Battery (Wh). ``usable_wh = battery_wh * (1 - reserve_fraction)``; a tour fits one battery
when its energy (the climb, the tour, the descent) is no more than that.

Not included: the landing's last metres and the motors' spin-up, the wind's gusts and its
change with height, the battery's voltage sag and its loss of capacity in the cold
(take them into ``reserve_fraction``), and the payload's own power (add it to both powers).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from uavcov.common.planning.tour_time import (
    WPNAV_ACCEL_MPS2,
    WPNAV_RADIUS_M,
    _Leg,
    corner_speeds_mps,
)

__all__ = ["EnergyModel", "check_reach", "fits_one_battery", "ground_speeds_mps",
           "leg_energy_j", "longest_out_and_back_m", "tour_energy_j", "tour_energy_wh",
           "tour_flight_wind_s", "tour_leg_costs", "wind_enu_mps"]

FloatArray = NDArray[np.float64]

_J_PER_WH = 3600.0


def _positive(name: str, value: float) -> None:
    if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")


def _fraction(name: str, value: float, *, upper_open: bool) -> None:
    ok = isinstance(value, int | float) and math.isfinite(value) and value >= 0 and (
        value < 1 if upper_open else value <= 1)
    if not ok:
        bound = "0 <= x < 1" if upper_open else "0 <= x <= 1"
        raise ValueError(f"{name} must be a fraction {bound}, got {value!r}")


@dataclass(frozen=True)
class EnergyModel:
    """A quadcopter's battery and power draw, and the wind it flies in.

    ``battery_wh``: the battery's energy (Wh: capacity in Ah times nominal voltage);
    ``reserve_fraction``: the part of it kept for landing and the unexpected (0 <= x < 1);
    ``p_hover_w``: electrical power at hover (W); ``p_cruise_w``: at ``cruise_mps`` (W, m/s);
    ``climb_j_per_m``: energy per metre climbed (J/m, >= 0); ``descent_fraction``: the
    descent's cost per metre as a fraction of the climb's (0 <= x <= 1); ``wind_mps``: the
    wind's speed (m/s, 0 <= x < ``cruise_mps``); ``wind_from_deg``: where it blows from
    (degrees clockwise from north). Every bad value is a ValueError naming its field.
    """

    battery_wh: float
    p_hover_w: float
    p_cruise_w: float
    cruise_mps: float
    reserve_fraction: float = 0.2
    climb_j_per_m: float = 0.0
    descent_fraction: float = 0.0
    wind_mps: float = 0.0
    wind_from_deg: float = 0.0

    def __post_init__(self) -> None:
        for name in ("battery_wh", "p_hover_w", "p_cruise_w", "cruise_mps"):
            _positive(name, getattr(self, name))
        _fraction("reserve_fraction", self.reserve_fraction, upper_open=True)
        _fraction("descent_fraction", self.descent_fraction, upper_open=False)
        c = self.climb_j_per_m
        if not (isinstance(c, int | float) and math.isfinite(c) and c >= 0):
            raise ValueError(f"climb_j_per_m must be a finite number >= 0, got {c!r}")
        w = self.wind_mps
        if not (isinstance(w, int | float) and math.isfinite(w) and w >= 0):
            raise ValueError(f"wind_mps must be a finite number >= 0, got {w!r}")
        if w >= self.cruise_mps:
            raise ValueError(f"wind_mps {w!r} must be below the cruise airspeed cruise_mps "
                             f"{self.cruise_mps!r}: the vehicle could not make headway")
        d = self.wind_from_deg
        if not (isinstance(d, int | float) and math.isfinite(d)):
            raise ValueError(f"wind_from_deg must be a finite number, got {d!r}")

    @property
    def usable_wh(self) -> float:
        """The energy a tour may spend (Wh): the battery less its reserve."""
        return self.battery_wh * (1.0 - self.reserve_fraction)

    def power_w(self, airspeed_mps: float) -> float:
        """Electrical power (W) at ``airspeed_mps``: hover to cruise, linearly."""
        frac = min(max(airspeed_mps / self.cruise_mps, 0.0), 1.0)
        return self.p_hover_w + (self.p_cruise_w - self.p_hover_w) * frac


def wind_enu_mps(model: EnergyModel) -> FloatArray:
    """(2,) the wind's velocity (m/s, east and north): where it blows *to*."""
    d = math.radians(model.wind_from_deg)
    return np.array([-model.wind_mps * math.sin(d), -model.wind_mps * math.cos(d)])


def _check_speed(speed_mps: float, model: EnergyModel) -> None:
    _positive("speed_mps", speed_mps)
    if speed_mps > model.cruise_mps:
        raise ValueError(f"speed_mps {speed_mps!r} is above the model's cruise_mps "
                         f"{model.cruise_mps!r}, where p_cruise_w was measured")
    if model.wind_mps >= speed_mps:
        raise ValueError(f"wind_mps {model.wind_mps!r} must be below the airspeed speed_mps "
                         f"{speed_mps!r}: the vehicle could not make headway")


def ground_speeds_mps(legs_m: FloatArray, *, speed_mps: float,
                      model: EnergyModel) -> FloatArray:
    """(n,) ground speed (m/s) along each leg ``legs_m`` (n, 2) (ENU m, end minus start).

    The wind triangle at airspeed ``speed_mps``: ``sqrt(V^2 - w_c^2) + w_a``. A leg of zero
    length gets ``speed_mps``.
    """
    _check_speed(speed_mps, model)
    legs = np.asarray(legs_m, dtype=np.float64).reshape(-1, 2)
    lengths = np.hypot(legs[:, 0], legs[:, 1])
    unit = np.zeros_like(legs)
    np.divide(legs, lengths[:, None], out=unit, where=lengths[:, None] > 0)
    w = wind_enu_mps(model)
    along = unit @ w
    cross = unit[:, 0] * w[1] - unit[:, 1] * w[0]
    g = np.sqrt(np.maximum(speed_mps ** 2 - cross ** 2, 0.0)) + along
    return np.where(lengths > 0, g, float(speed_mps))


def leg_energy_j(length_m: float, v0_mps: float, v1_mps: float, *, ground_mps: float,
                 speed_mps: float, model: EnergyModel,
                 accel_mps2: float = WPNAV_ACCEL_MPS2) -> float:
    """Energy (J) of one leg of ``length_m`` from ``v0_mps`` to ``v1_mps`` (ground speeds).

    The leg cruises at ``ground_mps`` (its ground speed in the wind, which is airspeed
    ``speed_mps``); the speed changes at ``accel_mps2`` cost their time at the power of
    their mean airspeed (module docstring). No hold, no climb.
    """
    if length_m <= 0.0:
        return 0.0
    leg = _Leg(length_m, v0_mps, v1_mps, ground_mps, accel_mps2)
    return _leg_j(leg, ground_mps, speed_mps, model)


def _leg_j(leg: _Leg, ground_mps: float, speed_mps: float, model: EnergyModel) -> float:
    a, peak = leg.accel, leg.peak
    to_air = speed_mps / ground_mps

    def phase_j(va: float, vb: float) -> float:
        return abs(vb - va) / a * model.power_w(0.5 * (va + vb) * to_air)

    cruise_j = leg.cruise_m / peak * model.power_w(peak * to_air) if peak > 0 else 0.0
    return phase_j(leg.v0, peak) + cruise_j + phase_j(peak, leg.v1)


def tour_energy_j(path_m: FloatArray, stops: NDArray[np.bool_], *, speed_mps: float,
                  model: EnergyModel, hold_s: float = 0.0, alt_m: float = 0.0,
                  accel_mps2: float = WPNAV_ACCEL_MPS2,
                  radius_m: float = WPNAV_RADIUS_M) -> float:
    """Energy (J) of the closed tour ``path_m`` (m, 2), ENU metres, with climb and descent.

    ``path_m``, ``stops``, ``hold_s``, ``accel_mps2``, ``radius_m``: as
    :func:`uavcov.common.planning.tour_time.tour_flight_s` (the base at both ends, a hold of
    ``hold_s`` at each flagged vertex); ``speed_mps``: the airspeed flown (m/s, at most
    ``model.cruise_mps`` and above ``model.wind_mps``); ``alt_m``: the take-off altitude
    above the base (m), climbed at the start and descended at the end.
    """
    pts = np.asarray(path_m, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 2:
        raise ValueError(f"path_m must have shape (m >= 2, 2), got {pts.shape}")
    held = np.asarray(stops, dtype=bool)
    if held.shape != (pts.shape[0],):
        raise ValueError(f"stops must have shape ({pts.shape[0]},), got {held.shape}")
    _positive("accel_mps2", accel_mps2)
    for name, value in (("hold_s", hold_s), ("radius_m", radius_m), ("alt_m", alt_m)):
        if not (math.isfinite(value) and value >= 0):
            raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
    legs = np.diff(pts, axis=0)
    lengths = np.hypot(legs[:, 0], legs[:, 1])
    g = ground_speeds_mps(legs, speed_mps=speed_mps, model=model)
    a = accel_mps2
    v = corner_speeds_mps(pts, held, speed_mps=float(g.max()), accel_mps2=a,
                          radius_m=radius_m)
    v[1:-1] = np.minimum(v[1:-1], np.minimum(g[:-1], g[1:]))  # no faster than either leg
    for i in range(v.shape[0] - 2, -1, -1):
        v[i] = min(v[i], math.sqrt(v[i + 1] ** 2 + 2.0 * a * lengths[i]))
    total_j = alt_m * model.climb_j_per_m * (1.0 + model.descent_fraction)
    start_mps = 0.0
    for i, length in enumerate(lengths.tolist()):
        end_mps = min(float(v[i + 1]), math.sqrt(start_mps ** 2 + 2.0 * a * length))
        tail_s = 0.0
        if length > 0.0:
            leg = _Leg(length, start_mps, end_mps, float(g[i]), a)
            total_j += _leg_j(leg, float(g[i]), speed_mps, model)
            tail_s = leg.time_s - leg.at_s(max(length - radius_m, 0.0))
        start_mps = end_mps
        if held[i + 1] and i + 1 < lengths.shape[0]:
            total_j += max(hold_s - tail_s, 0.0) * model.p_hover_w
    return total_j


def tour_energy_wh(path_m: FloatArray, stops: NDArray[np.bool_], *, speed_mps: float,
                   model: EnergyModel, hold_s: float = 0.0, alt_m: float = 0.0,
                   accel_mps2: float = WPNAV_ACCEL_MPS2,
                   radius_m: float = WPNAV_RADIUS_M) -> float:
    """:func:`tour_energy_j` in Wh."""
    return tour_energy_j(path_m, stops, speed_mps=speed_mps, model=model, hold_s=hold_s,
                         alt_m=alt_m, accel_mps2=accel_mps2, radius_m=radius_m) / _J_PER_WH


def fits_one_battery(path_m: FloatArray, stops: NDArray[np.bool_], *, speed_mps: float,
                     model: EnergyModel, hold_s: float = 0.0, alt_m: float = 0.0,
                     accel_mps2: float = WPNAV_ACCEL_MPS2,
                     radius_m: float = WPNAV_RADIUS_M) -> bool:
    """Whether the tour (as :func:`tour_energy_wh`) needs no more than ``model.usable_wh``."""
    return tour_energy_wh(path_m, stops, speed_mps=speed_mps, model=model, hold_s=hold_s,
                          alt_m=alt_m, accel_mps2=accel_mps2,
                          radius_m=radius_m) <= model.usable_wh


#: bearings (deg, from the wind's direction) at which an out-and-back is tried
_BEARINGS_DEG = tuple(float(b) for b in range(0, 360, 15))


def _out_and_back_j(d_m: float, *, speed_mps: float, model: EnergyModel, hold_s: float,
                    alt_m: float, accel_mps2: float, radius_m: float) -> float:
    # the most it costs over bearings every 15 degrees from the wind's. Cruising, the worst
    # is straight into the wind and back (an out-and-back's time is
    # 2 d sqrt(V^2 - w_c^2) / (V^2 - |w|^2), largest with no crosswind); the speed changes
    # and the hold's overlap with the braking make the two orders (out upwind or out
    # downwind) differ a little, and can favour a crosswind on legs short against V^2 / a
    bearings = _BEARINGS_DEG if model.wind_mps > 0 else (0.0,)
    stops = np.array([False, True, False])
    worst_j = 0.0
    for bearing in bearings:
        b = math.radians(model.wind_from_deg + bearing)
        path = np.array([[0.0, 0.0], [d_m * math.sin(b), d_m * math.cos(b)], [0.0, 0.0]])
        worst_j = max(worst_j, tour_energy_j(
            path, stops, speed_mps=speed_mps, model=model, hold_s=hold_s, alt_m=alt_m,
            accel_mps2=accel_mps2, radius_m=radius_m))
    return worst_j


def longest_out_and_back_m(*, speed_mps: float, model: EnergyModel, hold_s: float = 0.0,
                           alt_m: float = 0.0, accel_mps2: float = WPNAV_ACCEL_MPS2,
                           radius_m: float = WPNAV_RADIUS_M, tol_m: float = 1e-3) -> float:
    """The farthest (m) the battery takes the vehicle from the base and back, in any wind.

    The distance ``d`` of a PoI such that the tour base -> PoI (held ``hold_s``) -> base,
    on the worst of 24 bearings around the wind's (straight into it and back, or nearly:
    a PoI on any bearing at that distance fits within 15 degrees' difference), with the climb to
    ``alt_m`` and the descent, spends exactly ``model.usable_wh``: 0 if the climb and
    descent alone do not fit. Found by bisection to ``tol_m``; the energy grows with ``d``.
    """
    def energy_j(d_m: float) -> float:
        return _out_and_back_j(d_m, speed_mps=speed_mps, model=model, hold_s=hold_s,
                               alt_m=alt_m, accel_mps2=accel_mps2, radius_m=radius_m)

    budget_j = model.usable_wh * _J_PER_WH
    if energy_j(0.0) > budget_j:
        return 0.0
    # the vehicle never flies faster than V + w nor draws less than the smaller power
    p_min = min(model.p_hover_w, model.p_cruise_w)
    hi = budget_j / p_min * (speed_mps + model.wind_mps) / 2.0 + 1.0
    lo = 0.0
    while hi - lo > tol_m:
        mid = 0.5 * (lo + hi)
        if energy_j(mid) <= budget_j:
            lo = mid
        else:
            hi = mid
    return lo


def check_reach(farthest_m: float, *, speed_mps: float, model: EnergyModel,
                hold_s: float = 0.0, alt_m: float = 0.0,
                accel_mps2: float = WPNAV_ACCEL_MPS2,
                radius_m: float = WPNAV_RADIUS_M) -> None:
    """Raise ValueError naming ``battery_wh`` if a PoI ``farthest_m`` (m) from the base is
    beyond :func:`longest_out_and_back_m`: no sortie split could reach it."""
    reach_m = longest_out_and_back_m(speed_mps=speed_mps, model=model, hold_s=hold_s,
                                     alt_m=alt_m, accel_mps2=accel_mps2, radius_m=radius_m)
    if farthest_m > reach_m:
        raise ValueError(
            f"battery_wh {model.battery_wh!r} (usable {model.usable_wh:.1f} Wh) cannot fly "
            f"out to the farthest PoI, {farthest_m:.0f} m from the base, and back: its "
            f"reach is {reach_m:.0f} m at {speed_mps} m/s in this wind")


def tour_leg_costs(path_m: FloatArray, stops: NDArray[np.bool_], *, speed_mps: float,
                   model: EnergyModel, hold_s: float = 0.0,
                   accel_mps2: float = WPNAV_ACCEL_MPS2, radius_m: float = WPNAV_RADIUS_M,
                   ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """The tour of :func:`tour_energy_j` broken down leg by leg, with its times in wind.

    Returns ``(leg_j, leg_s, hold_j, hold_s)``: (m - 1,) energy (J) and flight time (s) of
    each leg of ``path_m`` (m, 2), flown at airspeed ``speed_mps`` in the model's wind
    (ground speed :func:`ground_speeds_mps`, the same speed profile), and (m,) the energy
    (J) and time (s) of the hold at each vertex (0 where not held and at the two ends).
    ``leg_j.sum() + hold_j.sum()`` plus the climb and descent is :func:`tour_energy_j` (to
    rounding: this one is vectorised, for long tours); ``leg_s.sum() + hold_s.sum()`` is
    the tour's flight time in wind, which in still air is
    :func:`uavcov.common.planning.tour_time.tour_flight_s`.
    """
    pts = np.asarray(path_m, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 2:
        raise ValueError(f"path_m must have shape (m >= 2, 2), got {pts.shape}")
    held = np.asarray(stops, dtype=bool)
    if held.shape != (pts.shape[0],):
        raise ValueError(f"stops must have shape ({pts.shape[0]},), got {held.shape}")
    _positive("accel_mps2", accel_mps2)
    for name, value in (("hold_s", hold_s), ("radius_m", radius_m)):
        if not (math.isfinite(value) and value >= 0):
            raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
    legs = np.diff(pts, axis=0)
    length = np.hypot(legs[:, 0], legs[:, 1])
    g = ground_speeds_mps(legs, speed_mps=speed_mps, model=model)
    a = accel_mps2
    cap = corner_speeds_mps(pts, held, speed_mps=float(g.max()), accel_mps2=a,
                            radius_m=radius_m)
    cap[1:-1] = np.minimum(cap[1:-1], np.minimum(g[:-1], g[1:]))
    # tour_energy_j's two passes over the vertices, on squared speeds: slow enough for
    # what follows (a suffix minimum), no faster than speeding up allows (a prefix one)
    along = 2.0 * a * np.concatenate([[0.0], np.cumsum(length)])
    reach = np.minimum.accumulate((cap ** 2 + along)[::-1])[::-1] - along
    ahead = reach - along
    ahead[0] = 0.0
    sq = np.minimum.accumulate(ahead) + along
    sq[cap == 0.0] = 0.0
    speed = np.sqrt(np.maximum(sq, 0.0))
    v0, v1 = speed[:-1], speed[1:]
    peak = np.maximum(np.minimum(g, np.sqrt(a * length + 0.5 * (v0 ** 2 + v1 ** 2))),
                      np.maximum(v0, v1))
    up_m = (peak ** 2 - v0 ** 2) / (2.0 * a)
    down_m = (peak ** 2 - v1 ** 2) / (2.0 * a)
    cruise_m = np.maximum(length - up_m - down_m, 0.0)
    moving = (length > 0.0) & (peak > 0.0)
    safe_peak = np.where(moving, peak, 1.0)

    def at_s(x_m: FloatArray) -> FloatArray:  # _Leg.at_s, leg by leg
        rising = (np.sqrt(v0 ** 2 + 2.0 * a * np.minimum(x_m, up_m)) - v0) / a
        t_up = (peak - v0) / a
        cruising = t_up + (x_m - up_m) / safe_peak
        into = np.clip(x_m - up_m - cruise_m, 0.0, down_m)
        falling = t_up + cruise_m / safe_peak + \
            (peak - np.sqrt(np.maximum(peak ** 2 - 2.0 * a * into, 0.0))) / a
        out: FloatArray = np.where(x_m <= up_m, rising,
                                   np.where(x_m <= up_m + cruise_m, cruising, falling))
        return out

    to_air = speed_mps / g
    slope = (model.p_cruise_w - model.p_hover_w) / model.cruise_mps

    def power_w(air_mps: FloatArray) -> FloatArray:  # EnergyModel.power_w
        return model.p_hover_w + slope * np.clip(air_mps, 0.0, model.cruise_mps)

    leg_j = np.abs(peak - v0) / a * power_w(0.5 * (v0 + peak) * to_air) + \
        cruise_m / safe_peak * power_w(peak * to_air) + \
        np.abs(v1 - peak) / a * power_w(0.5 * (peak + v1) * to_air)
    leg_s = at_s(length)
    tail_s = leg_s - at_s(np.maximum(length - radius_m, 0.0))
    leg_j = np.where(moving, leg_j, 0.0)
    leg_s = np.where(moving, leg_s, 0.0)
    tail_s = np.where(moving, tail_s, 0.0)
    hold_t = np.zeros(pts.shape[0])
    inner = held[1:-1]
    hold_t[1:-1] = np.where(inner, np.maximum(hold_s - tail_s[:-1], 0.0), 0.0)
    return leg_j, leg_s, hold_t * model.p_hover_w, hold_t


def tour_flight_wind_s(path_m: FloatArray, stops: NDArray[np.bool_], *, speed_mps: float,
                       model: EnergyModel, hold_s: float = 0.0,
                       accel_mps2: float = WPNAV_ACCEL_MPS2,
                       radius_m: float = WPNAV_RADIUS_M) -> float:
    """Flight time (s) of the closed tour ``path_m`` (m, 2) at airspeed ``speed_mps`` in
    the model's wind, holds included, climb and descent not (:func:`tour_leg_costs`)."""
    _, leg_s, _, hold_t = tour_leg_costs(path_m, stops, speed_mps=speed_mps, model=model,
                                         hold_s=hold_s, accel_mps2=accel_mps2,
                                         radius_m=radius_m)
    return float(leg_s.sum() + hold_t.sum())
