"""The onboard position filter on simulated noisy quadcopter tracks.

The track: a quadcopter cruising at 10 m/s on straight legs joined by coordinated turns
(0.3 rad/s, i.e. 3 m/s^2 centripetal) with a climb and a descent (1 m/s^2 vertical
acceleration), sampled at irregular 8-12 Hz with GPS-like position noise (2 m per axis)
and optionally velocity noise (0.3 m/s per axis).
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import threading
import time
from dataclasses import dataclass

import numpy as np
import pytest
from filterpy.common import Q_discrete_white_noise
from numpy.typing import NDArray

from uavcov.common.geometry import EnuFrame
from uavcov.onboard.autopilot.base import MissionCurrent, StatusText, TelemetrySample
from uavcov.onboard.estimation import (
    INITIAL_VEL_STD_MPS,
    FilteredState,
    FilterInputError,
    FilterSettings,
    PositionFilter,
)
from uavcov.onboard.fly import DeferredTracker
from uavcov.onboard.telemetry import TelemetryRecord, TelemetryTracker

FloatArray = NDArray[np.float64]

SPEED_MPS = 10.0
TURN_RATE_RADPS = 0.3
POS_NOISE_M = 2.0
VEL_NOISE_MPS = 0.3
WARM_UP_SAMPLES = 20  # ~2 s: the first fixes are the initialisation, not the filter
SETTLE_S = 3.0
#: An agent filters its vehicle's 10 Hz positions; at the simulator's 60x that is 600
#: updates per wall second, 1.7 ms each at most. 0.3 ms leaves room for the rest of the
#: agent (measured 0.22 ms on this 2-core machine on 22 December 2026; 0.19 before).
UPDATE_BUDGET_S = 0.3e-3


@dataclass(frozen=True)
class Track:
    """Truth and noisy fixes at the sample times: t_s and manoeuvring (n,), the rest (n, 3).

    ``manoeuvring`` marks samples in a turn or a vertical acceleration, or less than
    ``SETTLE_S`` after one.
    """

    t_s: FloatArray
    manoeuvring: NDArray[np.bool_]
    pos_enu_m: FloatArray
    vel_enu_mps: FloatArray
    meas_pos_enu_m: FloatArray
    meas_vel_enu_mps: FloatArray


def simulate_track(rng: np.random.Generator, duration_s: float = 180.0) -> Track:
    """Legs of 10-20 s at 10 m/s joined by 45-120 degree turns; one climb, one descent."""
    h = 1e-3  # integration step (s); samples fall on this grid
    n = int(duration_s / h)
    omega = np.zeros(n)
    i = 0
    while i < n:
        i += int(rng.uniform(10.0, 20.0) / h)  # straight leg
        turn = rng.choice([-1.0, 1.0]) * rng.uniform(math.pi / 4, 2 * math.pi / 3)
        steps = int(abs(turn) / TURN_RATE_RADPS / h)
        omega[i:i + steps] = math.copysign(TURN_RATE_RADPS, turn)
        i += steps
    heading = rng.uniform(0, 2 * math.pi) + np.cumsum(omega) * h
    az = np.zeros(n)  # climb to 2 m/s from 30 s to 40 s, descend at 3 m/s from 100 s to 105 s
    for start_s, dv in ((30.0, 2.0), (40.0, -2.0), (100.0, -3.0), (105.0, 3.0)):
        az[int(start_s / h):int((start_s + abs(dv)) / h)] = math.copysign(1.0, dv)
    vz = np.cumsum(az) * h
    active = (omega != 0) | (az != 0)
    settle = int(SETTLE_S / h)
    manoeuvring = np.convolve(active, np.ones(settle), mode="full")[:n] > 0
    vel = np.column_stack([SPEED_MPS * np.cos(heading), SPEED_MPS * np.sin(heading), vz])
    pos = np.array([50.0, -20.0, 30.0]) + np.cumsum(vel, axis=0) * h
    gaps = rng.integers(84, 126, size=n // 84)  # ms: 8-12 Hz
    idx = np.cumsum(gaps)
    idx = idx[idx < n]
    return Track(
        t_s=np.asarray(idx * h + 1000.0, dtype=np.float64),  # any time base (s since boot)
        manoeuvring=manoeuvring[idx],
        pos_enu_m=pos[idx],
        vel_enu_mps=vel[idx],
        meas_pos_enu_m=pos[idx] + rng.normal(0.0, POS_NOISE_M, size=(idx.size, 3)),
        meas_vel_enu_mps=vel[idx] + rng.normal(0.0, VEL_NOISE_MPS, size=(idx.size, 3)),
    )


def run_filter(track: Track, *, with_velocity: bool = False,
               settings: FilterSettings | None = None) -> list[FilteredState]:
    filt = PositionFilter() if settings is None else PositionFilter(settings)
    return [
        filt.update(t, z, v if with_velocity else None)
        for t, z, v in zip(track.t_s, track.meas_pos_enu_m, track.meas_vel_enu_mps,
                           strict=True)
    ]


def rmse_3d(a: FloatArray, b: FloatArray) -> float:
    """Root mean square of the 3D error norm, after the warm-up samples."""
    d = (a - b)[WARM_UP_SAMPLES:]
    return float(np.sqrt(np.mean(np.sum(d * d, axis=1))))


def positions(states: list[FilteredState]) -> FloatArray:
    return np.array([s.pos_enu_m for s in states])


def velocities(states: list[FilteredState]) -> FloatArray:
    return np.array([s.vel_enu_mps for s in states])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_filtered_position_is_much_closer_to_truth_than_raw_fixes(seed: int) -> None:
    track = simulate_track(np.random.default_rng(seed))
    states = run_filter(track)
    raw = rmse_3d(track.meas_pos_enu_m, track.pos_enu_m)
    filtered = rmse_3d(positions(states), track.pos_enu_m)
    assert raw == pytest.approx(POS_NOISE_M * math.sqrt(3), rel=0.05)
    assert filtered < 0.6 * raw, f"filtered {filtered:.2f} m vs raw {raw:.2f} m"


def test_velocity_estimate_from_positions_alone_tracks_true_velocity() -> None:
    track = simulate_track(np.random.default_rng(3))
    vel_err = velocities(run_filter(track)) - track.vel_enu_mps
    sq = np.sum(vel_err * vel_err, axis=1)[WARM_UP_SAMPLES:]
    steady = ~track.manoeuvring[WARM_UP_SAMPLES:]
    overall = float(np.sqrt(np.mean(sq)))
    on_legs = float(np.sqrt(np.mean(sq[steady])))
    # differencing consecutive raw fixes would be ~2*sqrt(3)/0.1 ~ 35 m/s off
    assert on_legs < 1.0, f"velocity RMSE {on_legs:.2f} m/s on straight legs"
    assert overall < 0.25 * SPEED_MPS, f"velocity RMSE {overall:.2f} m/s (turns included)"


def test_velocity_fixes_tighten_the_velocity_estimate() -> None:
    track = simulate_track(np.random.default_rng(4))
    pos_only = run_filter(track)
    with_vel = run_filter(track, with_velocity=True)
    err_pos_only = rmse_3d(velocities(pos_only), track.vel_enu_mps)
    err_with_vel = rmse_3d(velocities(with_vel), track.vel_enu_mps)
    assert err_with_vel < 0.3 * err_pos_only
    assert err_with_vel < VEL_NOISE_MPS * math.sqrt(3)
    raw = rmse_3d(track.meas_pos_enu_m, track.pos_enu_m)
    assert rmse_3d(positions(with_vel), track.pos_enu_m) < rmse_3d(
        positions(pos_only), track.pos_enu_m) < 0.6 * raw
    assert with_vel[-1].vel_std_mps < pos_only[-1].vel_std_mps


def test_reported_std_matches_the_actual_horizontal_error() -> None:
    track = simulate_track(np.random.default_rng(5))
    states = run_filter(track)
    err = (positions(states) - track.pos_enu_m)[WARM_UP_SAMPLES:, :2]
    actual_per_axis_m = float(np.sqrt(np.mean(err * err)))
    reported_m = float(np.sqrt(np.mean([s.pos_std_m**2 for s in states[WARM_UP_SAMPLES:]])))
    assert 0.6 < actual_per_axis_m / reported_m < 1.6


def test_state_std_shrinks_over_the_first_updates() -> None:
    track = simulate_track(np.random.default_rng(6))
    states = run_filter(track)[:30]
    pos_std = [s.pos_std_m for s in states]
    vel_std = [s.vel_std_mps for s in states]
    assert pos_std[0] == pytest.approx(POS_NOISE_M)
    assert vel_std[0] == pytest.approx(INITIAL_VEL_STD_MPS)
    # strictly while converging; near steady state the irregular intervals make it jitter
    assert all(b < a for a, b in itertools.pairwise(pos_std[:15]))
    assert all(b < a for a, b in itertools.pairwise(vel_std[:15]))
    assert pos_std[-1] < 0.6 * pos_std[0]
    assert vel_std[-1] < 0.1 * vel_std[0]


def test_first_update_initialises_from_the_fix() -> None:
    filt = PositionFilter()
    assert filt.state is None
    s = filt.update(12.5, [1.0, 2.0, 3.0])
    assert s.t_s == 12.5
    assert s.pos_enu_m == (1.0, 2.0, 3.0)
    assert s.vel_enu_mps == (0.0, 0.0, 0.0)
    assert filt.state == s
    s = PositionFilter().update(0.0, np.array([1.0, 2.0, 3.0]), (4.0, 5.0, 6.0))
    assert s.vel_enu_mps == (4.0, 5.0, 6.0)
    assert s.vel_std_mps == pytest.approx(FilterSettings().vel_std_mps)
    filt.update(12.6, [2.0, 2.0, 3.0])
    filt.reset()
    assert filt.state is None
    assert filt.update(1.0, [7.0, 8.0, 9.0]).pos_enu_m == (7.0, 8.0, 9.0)  # older t: fresh start


def test_out_of_order_and_duplicate_samples_are_ignored() -> None:
    track = simulate_track(np.random.default_rng(7), duration_s=10.0)
    filt, reference = PositionFilter(), PositionFilter()
    for k, (t, z) in enumerate(zip(track.t_s, track.meas_pos_enu_m, strict=True)):
        expected = reference.update(t, z)
        got = filt.update(t, z)
        assert got == expected
        if k in (10, 40, 41):
            late = filt.update(t - 0.05, z + 500.0)  # older than the last accepted fix
            assert late == expected
            assert filt.update(t, z - 500.0) == expected  # duplicate timestamp
    assert filt.state == reference.state


def test_gap_longer_than_max_gap_reinitialises() -> None:
    settings = FilterSettings(max_gap_s=5.0)
    track = simulate_track(np.random.default_rng(8), duration_s=10.0)
    states = run_filter(track, settings=settings)
    t_end = float(track.t_s[-1])
    far = track.pos_enu_m[-1] + np.array([300.0, -200.0, 10.0])

    filt = PositionFilter(settings)
    for t, z in zip(track.t_s, track.meas_pos_enu_m, strict=True):
        filt.update(t, z)
    after_gap = filt.update(t_end + 5.5, far)
    assert after_gap.pos_enu_m == pytest.approx(tuple(far))
    assert after_gap.vel_enu_mps == (0.0, 0.0, 0.0)
    assert after_gap.pos_std_m == pytest.approx(settings.pos_std_m)
    assert after_gap.vel_std_mps == pytest.approx(INITIAL_VEL_STD_MPS)

    filt = PositionFilter(settings)
    for t, z in zip(track.t_s, track.meas_pos_enu_m, strict=True):
        filt.update(t, z)
    assert filt.state == states[-1]
    within = filt.update(t_end + 4.5, far)  # predicted across the gap, then fused
    assert within.pos_enu_m != pytest.approx(tuple(far), abs=1.0)
    assert within.vel_enu_mps != (0.0, 0.0, 0.0)


def test_time_base_reset_reinitialises_instead_of_freezing() -> None:
    settings = FilterSettings(max_gap_s=5.0)
    filt = PositionFilter(settings)
    for k in range(20):
        filt.update(600.0 + 0.1 * k, [float(k), 0.0, 30.0])
    rebooted = filt.update(0.5, [400.0, 10.0, 0.0])  # time_boot_ms restarted
    assert rebooted.t_s == 0.5
    assert rebooted.pos_enu_m == (400.0, 10.0, 0.0)
    assert filt.update(0.6, [401.0, 10.0, 0.0]).t_s == 0.6


def test_predict_to_extrapolates_without_changing_the_filter() -> None:
    filt, reference = PositionFilter(), PositionFilter()
    for k in range(50):  # noiseless 10 m/s eastward flight at 10 Hz
        t, z = 0.1 * k, [1.0 * k, 5.0, 30.0]
        filt.update(t, z)
        reference.update(t, z)
    now = filt.update(5.0, [50.0, 5.0, 30.0])
    ahead = filt.predict_to(6.0)
    assert ahead.t_s == 6.0
    assert ahead.pos_enu_m == pytest.approx((60.0, 5.0, 30.0), abs=0.05)
    assert ahead.vel_enu_mps == pytest.approx((10.0, 0.0, 0.0), abs=0.05)
    assert ahead.pos_std_m > now.pos_std_m
    assert ahead.vel_std_mps > now.vel_std_mps
    assert filt.predict_to(4.0) == now  # not later than the last fix
    assert filt.state == now
    assert filt.update(5.1, [51.0, 5.0, 30.0]) == (
        reference.update(5.0, [50.0, 5.0, 30.0]), reference.update(5.1, [51.0, 5.0, 30.0]))[1]


def test_process_noise_is_filterpys_discrete_white_noise() -> None:
    settings = FilterSettings(accel_std_mps2=1.7)
    filt = PositionFilter(settings)
    for dt in (0.083, 0.1, 0.125, 1.0, 4.9):
        expected = Q_discrete_white_noise(2, dt=dt, var=1.7**2, block_size=3,
                                          order_by_dim=False)
        np.testing.assert_allclose(filt._process_noise(dt), expected, rtol=1e-12, atol=0)


@pytest.mark.parametrize(
    ("call", "name"),
    [
        (lambda f: f.update(float("nan"), [0.0, 0.0, 0.0]), "t_s"),
        (lambda f: f.update("soon", [0.0, 0.0, 0.0]), "t_s"),
        (lambda f: f.update(1.0, [0.0, float("nan"), 0.0]), "pos_enu_m"),
        (lambda f: f.update(1.0, [0.0, 0.0]), "pos_enu_m"),
        (lambda f: f.update(1.0, [[0.0, 0.0, 0.0]]), "pos_enu_m"),
        (lambda f: f.update(1.0, ["a", "b", "c"]), "pos_enu_m"),
        (lambda f: f.update(1.0, [0.0, 0.0, 0.0], [0.0, math.inf, 0.0]), "vel_enu_mps"),
        (lambda f: f.update(1.0, [0.0, 0.0, 0.0], [0.0, 0.0]), "vel_enu_mps"),
        (lambda f: f.predict_to(1.0), "t_s"),  # nothing to extrapolate yet
    ],
)
def test_invalid_inputs_raise_value_error_naming_the_argument(call: object, name: str) -> None:
    filt = PositionFilter()
    assert callable(call)
    with pytest.raises(ValueError, match=name) as err:
        call(filt)
    assert isinstance(err.value, FilterInputError)
    assert filt.state is None  # nothing was half-applied


def test_invalid_inputs_leave_an_initialised_filter_unchanged() -> None:
    filt = PositionFilter()
    s = filt.update(0.0, [0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match=r"pos_enu_m.*nan"):
        filt.update(0.1, [float("nan"), 0.0, 0.0])
    with pytest.raises(ValueError, match="t_s"):
        filt.predict_to(math.inf)
    assert filt.state == s


@pytest.mark.parametrize("field", ["accel_std_mps2", "pos_std_m", "vel_std_mps", "max_gap_s"])
@pytest.mark.parametrize("value", [0.0, -1.0, math.nan, math.inf])
def test_invalid_settings_are_rejected_naming_the_field(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=field):
        FilterSettings(**{field: value})


def test_one_update_takes_under_0_3_ms() -> None:
    """Mean wall time of one position+velocity update over 1000 updates (best of 5 runs)."""
    track = simulate_track(np.random.default_rng(9), duration_s=110.0)
    assert track.t_s.size >= 1000
    samples = list(zip(track.t_s[:1000].tolist(), track.meas_pos_enu_m[:1000],
                       track.meas_vel_enu_mps[:1000], strict=True))
    best_s = math.inf
    for _ in range(5):  # best of several runs: robust to a busy machine
        filt = PositionFilter()
        start = time.perf_counter()
        for t, z, v in samples:
            filt.update(t, z, v)
        best_s = min(best_s, (time.perf_counter() - start) / len(samples))
    print(f"PositionFilter.update (position + velocity): {best_s * 1e6:.1f} us per step")
    assert best_s < UPDATE_BUDGET_S, f"{best_s * 1e6:.1f} us per update"


# ---------------------------------------------------------------- TelemetryTracker


def tracker_samples(track: Track, frame: EnuFrame) -> tuple[list[TelemetrySample], FloatArray]:
    """The track's noisy fixes as autopilot samples (WGS84, altitude above home), and the
    true positions as (lat_deg, lon_deg, alt_m) rows."""
    meas = frame.to_geodetic(track.meas_pos_enu_m)
    truth = frame.to_geodetic(track.pos_enu_m)
    samples = [
        TelemetrySample(time_s=float(t), lat_deg=float(lat), lon_deg=float(lon),
                        rel_alt_m=float(alt), vel_north_mps=float(v[1]),
                        vel_east_mps=float(v[0]), vel_up_mps=float(v[2]), mode="AUTO",
                        armed=True, battery_pct=80.0, landed=False)
        for t, (lat, lon, alt), v in zip(track.t_s, meas, track.meas_vel_enu_mps, strict=True)
    ]
    return samples, truth


def horizontal_rmse_m(frame: EnuFrame, lat_lon: FloatArray, truth: FloatArray) -> float:
    """RMS horizontal distance (m) between (lat, lon) rows, after the warm-up samples."""
    d = (frame.to_enu(lat_lon[:, 0], lat_lon[:, 1]) - frame.to_enu(truth[:, 0], truth[:, 1]))
    d = d[WARM_UP_SAMPLES:, :2]
    return float(np.sqrt(np.mean(np.sum(d * d, axis=1))))


@pytest.mark.parametrize("fuse_velocity", [False, True])
def test_tracker_filtered_lat_lon_is_much_closer_to_truth_than_raw(fuse_velocity: bool) -> None:
    frame = EnuFrame(45.0, 7.6)
    samples, truth = tracker_samples(simulate_track(np.random.default_rng(11)), frame)
    tracker = TelemetryTracker(frame, FilterSettings(pos_std_m=POS_NOISE_M), uav=3,
                               mission="noisy", fuse_velocity=fuse_velocity)
    records = [tracker.update(s, ()) for s in samples]
    assert all(rec is not None for rec in records)
    got = np.array([(rec.lat_deg, rec.lon_deg) for rec in records if rec is not None])
    raw = horizontal_rmse_m(frame, np.array([(s.lat_deg, s.lon_deg) for s in samples]), truth)
    filtered = horizontal_rmse_m(frame, got, truth)
    assert raw == pytest.approx(POS_NOISE_M * math.sqrt(2), rel=0.1)
    assert filtered < 0.6 * raw, f"filtered {filtered:.2f} m vs raw {raw:.2f} m"
    alt_err = np.array([rec.alt_m for rec in records if rec is not None]) - truth[:, 2]
    assert float(np.sqrt(np.mean(alt_err[WARM_UP_SAMPLES:] ** 2))) < 0.6 * POS_NOISE_M
    stds = [rec.pos_std_m for rec in records if rec is not None][WARM_UP_SAMPLES:]
    assert all(math.isfinite(s) and 0 < s < POS_NOISE_M for s in stds)


def test_tracker_records_carry_the_flight_status_and_skip_stale_samples() -> None:
    frame = EnuFrame(45.0, 7.6)
    samples, _ = tracker_samples(simulate_track(np.random.default_rng(12), duration_s=5.0),
                                 frame)
    tracker = TelemetryTracker(frame, uav=2, mission="m")
    assert tracker.observe(StatusText(6, "hello"), ()) is None
    assert tracker.observe(MissionCurrent(4), ()) is None
    first = tracker.observe(samples[0], [7])
    assert first is not None
    assert (first.uav, first.mission, first.t_s) == (2, "m", samples[0].time_s)
    assert (first.mode, first.armed, first.battery_pct) == ("AUTO", True, 80.0)
    assert (first.current_seq, first.visited) == (4, (7,))
    assert (first.lat_deg, first.lon_deg) == pytest.approx(
        (samples[0].lat_deg, samples[0].lon_deg), abs=1e-9)  # initialised from the fix
    second = tracker.update(samples[1], [7, 9])
    assert second is not None
    assert second.t_s > first.t_s
    assert second.visited == (7, 9)
    assert tracker.update(samples[1], [7, 9]) is None  # duplicate
    assert tracker.update(samples[0], [7, 9]) is None  # out of order
    assert tracker.last == second
    doc = json.loads(json.dumps(second.to_dict()))
    assert list(doc) == [f.name for f in dataclasses.fields(TelemetryRecord)]
    assert doc["vel_enu_mps"] == list(second.vel_enu_mps)
    assert doc["visited"] == [7, 9]


def test_deferred_tracker_replays_the_samples_that_came_while_it_was_being_built() -> None:
    frame = EnuFrame(45.0, 7.6)
    samples, _ = tracker_samples(simulate_track(np.random.default_rng(13), duration_s=2.0),
                                 frame)
    release = threading.Event()

    def build() -> TelemetryTracker:
        assert release.wait(10.0)
        return TelemetryTracker(frame, uav=4, mission="m")

    deferred = DeferredTracker(build)
    early = [deferred.observe(MissionCurrent(2), [])]
    early += [deferred.observe(s, [1]) for s in samples[:5]]
    assert early == [[]] * 6  # kept back while the tracker is being built
    release.set()
    deferred.wait(10.0)
    records = deferred.observe(samples[5], [1, 3])
    assert [r.t_s for r in records] == [s.time_s for s in samples[:6]]  # in order, none lost
    assert [r.visited for r in records] == [(1,)] * 5 + [(1, 3)]
    assert all(r.current_seq == 2 for r in records)
    assert deferred.observe(samples[5], [1, 3]) == []  # a duplicate gives no record
    assert len(deferred.observe(samples[6], [1, 3])) == 1


def test_deferred_tracker_raises_the_build_error_on_the_flight_thread() -> None:
    def build() -> TelemetryTracker:
        raise ValueError("no filter here")

    deferred = DeferredTracker(build)
    deferred.wait(10.0)
    with pytest.raises(ValueError, match="no filter here"):
        deferred.observe(MissionCurrent(1), [])
