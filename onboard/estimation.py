"""Filtered telemetry: a constant-velocity Kalman filter over ENU position and velocity.

The agent feeds :class:`PositionFilter` with the autopilot's position (and optionally
velocity) fixes at their own timestamps (``time_boot_ms`` of the MAVLink message, in
seconds), which arrive at irregular intervals; it publishes the :class:`FilteredState`.
This module is pure: it reads no clock, does no I/O and logs nothing. Time is whatever
``t_s`` the caller passes; only differences of it are used.

Model (filterpy ``KalmanFilter``, 6 states, all SI units)::

    x = [e_m, n_m, u_m, ve_mps, vn_mps, vu_mps]          (local ENU frame)
    F(dt) = [[I3, dt*I3], [0, I3]]                        (constant velocity)
    Q(dt) = Q_discrete_white_noise(2, dt, accel_std_mps2**2, block_size=3,
                                   order_by_dim=False)    (piecewise-constant white
                                                           acceleration, each axis)
    position fix:  z = [e, n, u],    H = [I3, 0], R = pos_std_m**2 * I3
    velocity fix:  z = [ve, vn, vu], H = [0, I3], R = vel_std_mps**2 * I3
                   (a second, sequential update at the same time)

The reported ``pos_std_m`` / ``vel_std_mps`` are horizontal: the square root of the mean
of the east and north variances (``sqrt((P_ee + P_nn) / 2)``), i.e. the per-axis 1-sigma
of a horizontal component. The vertical variance is not reported.

filterpy is imported by the first :class:`PositionFilter`, not with this module (it loads
scipy.stats, about 0.7 s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uavcov.common.errors import InputError

__all__ = [
    "DEFAULT_SETTINGS",
    "INITIAL_VEL_STD_MPS",
    "FilterInputError",
    "FilterSettings",
    "FilteredState",
    "PositionFilter",
]

FloatArray = NDArray[np.float64]

#: 1-sigma of each velocity component when the filter is (re)initialised from a position
#: fix alone: covers a quadcopter cruising at up to ~15 m/s in an unknown direction.
INITIAL_VEL_STD_MPS = 15.0

_I3 = np.eye(3)
_Z3 = np.zeros((3, 3))
_H_POS: FloatArray = np.hstack([_I3, _Z3])
_H_VEL: FloatArray = np.hstack([_Z3, _I3])


class FilterInputError(InputError, ValueError):
    """An invalid argument to the filter (NaN, wrong shape, bad setting).

    ``str(err)`` is ``<caller>: <argument>: <problem>``, e.g.
    ``PositionFilter.update: pos_enu_m: expected 3 finite values, got [1.0, nan, 2.0]``.
    A ValueError, and an InputError for the process shells.
    """


@dataclass(frozen=True)
class FilterSettings:
    """Tuning of :class:`PositionFilter`; every value must be finite and > 0.

    Attributes:
        accel_std_mps2: 1-sigma of the unmodelled acceleration per axis (m/s^2), taken as
            piecewise-constant white noise over each prediction interval (filterpy's
            discrete white-noise model, variance ``accel_std_mps2**2``). Larger follows
            turns faster, smaller smooths more.
        pos_std_m: 1-sigma noise of each position-fix component (m).
        vel_std_mps: 1-sigma noise of each velocity-fix component (m/s).
        max_gap_s: a measurement more than this many seconds after the last accepted one
            re-initialises the filter from that measurement instead of predicting across
            the gap (s).
    """

    accel_std_mps2: float = 2.0
    pos_std_m: float = 2.0
    vel_std_mps: float = 0.5
    max_gap_s: float = 5.0

    def __post_init__(self) -> None:
        for name in ("accel_std_mps2", "pos_std_m", "vel_std_mps", "max_gap_s"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise FilterInputError("FilterSettings", name,
                                       f"must be a finite number > 0, got {value!r}")


DEFAULT_SETTINGS = FilterSettings()


@dataclass(frozen=True)
class FilteredState:
    """The filter's estimate at time ``t_s``.

    Attributes:
        t_s: time of the estimate, in the caller's time base (s).
        pos_enu_m: estimated position (east, north, up) in the local ENU frame (m).
        vel_enu_mps: estimated velocity (east, north, up) (m/s).
        pos_std_m: horizontal position 1-sigma, ``sqrt((P_ee + P_nn) / 2)`` (m).
        vel_std_mps: horizontal velocity 1-sigma, ``sqrt((P_vEvE + P_vNvN) / 2)`` (m/s).
    """

    t_s: float
    pos_enu_m: tuple[float, float, float]
    vel_enu_mps: tuple[float, float, float]
    pos_std_m: float
    vel_std_mps: float


class PositionFilter:
    """Constant-velocity Kalman filter over ENU position and velocity (see module doc).

    Feed it with :meth:`update` in any order; samples not newer than the last accepted one
    are ignored (see :meth:`update` for gaps and time-base resets). Query between fixes
    with :meth:`predict_to`, which does not change the filter.
    """

    def __init__(self, settings: FilterSettings = DEFAULT_SETTINGS) -> None:
        """A filter with no state yet; the first :meth:`update` initialises it."""
        # imported here, not at the top: filterpy.kalman loads scipy.stats (~0.7 s), which
        # the agent does while its simulator boots rather than before starting it
        from filterpy.common import Q_discrete_white_noise
        from filterpy.kalman import KalmanFilter

        self._settings = settings
        # Q(dt) = diag(s) Q(1) diag(s) with s = [dt^2]*3 + [dt]*3, exactly (every entry of
        # the discrete white-noise Q is var * dt^(a+b) for state orders a, b in {1, 2});
        # Q(1) comes from filterpy once and each step only scales it (~40 us less per step
        # than calling Q_discrete_white_noise each time).
        self._q_unit: FloatArray = np.asarray(Q_discrete_white_noise(
            dim=2, dt=1.0, var=settings.accel_std_mps2**2, block_size=3, order_by_dim=False))
        self._kf = KalmanFilter(dim_x=6, dim_z=3)
        self._kf.H = _H_POS.copy()
        self._kf.R = _I3 * settings.pos_std_m**2
        self._r_vel: FloatArray = _I3 * settings.vel_std_mps**2
        self._f: FloatArray = np.eye(6)  # F(dt); only its dt entries change
        self._t_s: float | None = None
        self._state: FilteredState | None = None

    @property
    def settings(self) -> FilterSettings:
        """The settings the filter was built with."""
        return self._settings

    @property
    def state(self) -> FilteredState | None:
        """The estimate after the last accepted measurement; None before the first."""
        return self._state

    def reset(self) -> None:
        """Forget the state; the next :meth:`update` initialises the filter again."""
        self._t_s = None
        self._state = None

    def update(
        self, t_s: float, pos_enu_m: ArrayLike, vel_enu_mps: ArrayLike | None = None
    ) -> FilteredState:
        """Fuse one fix taken at time ``t_s`` and return the new estimate.

        Args:
            t_s: the measurement's own timestamp (s); intervals may be irregular.
            pos_enu_m: measured position (east, north, up), shape (3,) (m).
            vel_enu_mps: measured velocity (east, north, up), shape (3,) (m/s), or None.
                When given it is fused as a second update after the position.

        Returns:
            The estimate at ``t_s``. The first call, and a call more than
            ``settings.max_gap_s`` after the last accepted one, (re)initialise the filter
            from the measurement (velocity 1-sigma :data:`INITIAL_VEL_STD_MPS` when no
            velocity is given). A ``t_s`` not later than the last accepted one (out of
            order or duplicate) is ignored and the current estimate is returned unchanged
            (so its ``t_s`` is the last accepted time, not the sample's) -- unless it is
            more than ``settings.max_gap_s`` older: that is a reset of the time base (an
            autopilot reboot restarts ``time_boot_ms``), which re-initialises the filter
            rather than freezing it.

        Raises:
            FilterInputError: (a ValueError) ``t_s`` is not finite, or an array is not
                3 finite numbers.
        """
        where = "PositionFilter.update"
        t = _finite_time(where, t_s)
        z_pos = _vector3(where, "pos_enu_m", pos_enu_m)
        z_vel = None if vel_enu_mps is None else _vector3(where, "vel_enu_mps", vel_enu_mps)

        last_t = self._t_s
        if last_t is None or self._state is None or abs(t - last_t) > self._settings.max_gap_s:
            return self._initialise(t, z_pos, z_vel)
        if t <= last_t:
            return self._state

        kf = self._kf
        kf.predict(F=self._transition(t - last_t), Q=self._process_noise(t - last_t))
        kf.update(z_pos)
        if z_vel is not None:
            kf.update(z_vel.reshape(3, 1), R=self._r_vel, H=_H_VEL)
        self._t_s = t
        self._state = _state_of(t, kf.x, kf.P)
        return self._state

    def predict_to(self, t_s: float) -> FilteredState:
        """The estimate extrapolated to ``t_s`` without a measurement (filter unchanged).

        Args:
            t_s: time to extrapolate to (s). A time not later than the last accepted
                measurement returns that measurement's estimate; a time far ahead is
                extrapolated anyway, with a correspondingly large std.

        Raises:
            FilterInputError: (a ValueError) ``t_s`` is not finite, or no measurement has
                been fused yet.
        """
        where = "PositionFilter.predict_to"
        t = _finite_time(where, t_s)
        if self._t_s is None or self._state is None:
            raise FilterInputError(where, "t_s",
                                   "no estimate to extrapolate yet: call update() first")
        if t <= self._t_s:
            return self._state
        dt = t - self._t_s
        f = self._transition(dt)
        x = f @ self._kf.x
        p = f @ self._kf.P @ f.T + self._process_noise(dt)
        return _state_of(t, x, p)

    def _initialise(self, t: float, z_pos: FloatArray, z_vel: FloatArray | None) -> FilteredState:
        s = self._settings
        vel_std = INITIAL_VEL_STD_MPS if z_vel is None else s.vel_std_mps
        self._kf.x = np.concatenate([z_pos, np.zeros(3) if z_vel is None else z_vel])[:, None]
        self._kf.P = np.diag([s.pos_std_m**2] * 3 + [vel_std**2] * 3)
        self._t_s = t
        self._state = _state_of(t, self._kf.x, self._kf.P)
        return self._state

    def _transition(self, dt: float) -> FloatArray:
        f = self._f
        f[0, 3] = f[1, 4] = f[2, 5] = dt
        return f

    def _process_noise(self, dt: float) -> FloatArray:
        """``Q_discrete_white_noise(2, dt, accel_std_mps2**2, 3, order_by_dim=False)``."""
        s = np.array([dt * dt] * 3 + [dt] * 3)
        q: FloatArray = self._q_unit * np.outer(s, s)
        return q


def _finite_time(where: str, t_s: float) -> float:
    try:
        t = float(t_s)
    except (TypeError, ValueError):
        raise FilterInputError(where, "t_s", f"expected a number of seconds, got {t_s!r}") \
            from None
    if not math.isfinite(t):
        raise FilterInputError(where, "t_s", f"expected a finite time, got {t_s!r}")
    return t


def _vector3(where: str, name: str, value: ArrayLike) -> FloatArray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise FilterInputError(where, name, f"expected 3 numbers, got {value!r}") from None
    if arr.shape != (3,):
        raise FilterInputError(where, name,
                               f"expected shape (3,), got shape {arr.shape}: {value!r}")
    if not np.all(np.isfinite(arr)):
        raise FilterInputError(where, name,
                               f"expected 3 finite values, got {arr.tolist()!r}")
    return arr


def _state_of(t: float, x: FloatArray, p: FloatArray) -> FilteredState:
    e, n, u, ve, vn, vu = x[:, 0].tolist()
    return FilteredState(
        t_s=t,
        pos_enu_m=(e, n, u),
        vel_enu_mps=(ve, vn, vu),
        pos_std_m=math.sqrt(max(0.5 * (p[0, 0] + p[1, 1]), 0.0)),
        vel_std_mps=math.sqrt(max(0.5 * (p[3, 3] + p[4, 4]), 0.0)),
    )
