#!/usr/bin/env python3
"""A flight log made by a generator no one here wrote: PyPI's `inu` (its inverse
mechanisation `inu.mech_inv`, WGS84, Somigliana gravity), converted to recal's log format.

Routes are our own and unlike the project's simulator: a high-latitude east-west leg and an
antimeridian crossing, each parked -> taxi with a turn -> take-off -> climb -> cruise with
coordinated turns -> descent -> landing -> taxi -> parked. The trajectory (position and
attitude at every sample) is laid out here from smooth speed, heading and climb profiles;
everything the IMU reads is inu's.

Conventions converted (method.md §2):
  * inu's navigation frame is NED and its body frame forward-right-down, attitude roll,
    pitch, yaw (zyx); recal's body frame is X forward, Y up, Z right wing, so
    recal (X, Y, Z) = inu (x, -z, y) for both the rates and the specific force.
  * inu's sensor sample k holds over [t_k, t_k+1] (forward Euler: "the rotation rates lead
    by half a sampling period, the specific forces by a full one"). A rate row is stamped
    at t_k; an increment row (`sample_kind: increment`, the change over the interval ending
    at its stamp) is stamped t_k+1 and holds the sample times T.
  * inu's height is above the ellipsoid; the log's baro altitude is that height.

With --noise-seed the unit's errors are added: constant gyro drifts and accelerometer biases
drawn from N(0, (0.01 deg/h)^2) and N(0, (50 ug)^2) per axis, white noise of the navigation
class (ARW 0.002 deg/sqrt(h), VRW 10 ug/sqrt(Hz)); the drawn values go to --truth as JSON
(deg/h and ug, recal's axes).

Usage: inu-flight.py --route arctic-east|antimeridian --rate HZ --kind rate|increment
                     --out LOG.rlog [--truth T.json] [--noise-seed N] [--cruise-min M]
"""
import argparse
import json
import math
import struct
import sys
from importlib.metadata import version

import numpy as np
import inu

DEG_H = math.pi / 180 / 3600  # rad/s per deg/h
UG = 9.81e-6  # m/s^2 per ug (method.md §2: the paper's g)
A_E = 6378137.0
E2 = 0.00669437999014

INTERNAL_HZ = 400.0  # the grid inu is run on (see main)

ROUTES = {
    # start lat, lon [deg], initial heading [deg], cruise turns [(heading change deg)]
    "arctic-east": (69.3, 16.1, -10.0, [25.0, -40.0, 30.0]),
    "antimeridian": (52.0, 178.4, 5.0, [-20.0, 35.0, -30.0]),
}


def smooth(x):
    """Quintic smoothstep on [0, 1]: C2 at both ends."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * x * (10 - 15 * x + 6 * x * x)


class Profile:
    """A channel made of smooth ramps: level(t) = initial + sum of ramped changes."""

    def __init__(self, initial):
        self.initial = initial
        self.ramps = []

    def ramp(self, t0, dur, delta):
        self.ramps.append((t0, dur, delta))

    def __call__(self, t):
        v = np.full_like(t, self.initial, dtype=float)
        for t0, dur, delta in self.ramps:
            v += delta * smooth((t - t0) / dur)
        return v


def layout(route, cruise_min):
    """Speed, heading-rate and climb-rate profiles of the flight, and its length [s]."""
    lat0, lon0, hdg0, turns = ROUTES[route]
    speed = Profile(0.0)
    turn = Profile(0.0)  # heading rate [deg/s]
    climb = Profile(0.0)
    t = 600.0  # the initial park
    # Taxi: to 8 m/s, a 90 deg turn at 3 deg/s, stop short of the runway.
    speed.ramp(t, 20, 8.0)
    t += 40
    turn.ramp(t, 5, 3.0)
    turn.ramp(t + 25, 5, -3.0)
    t += 60
    speed.ramp(t, 15, -8.0)
    t += 30
    # Take-off roll and climb.
    speed.ramp(t, 40, 80.0)
    t += 40
    climb.ramp(t, 10, 12.0)
    speed.ramp(t, 600, 150.0)
    t += 10
    climb_s = 10_000.0 / 12.0
    climb.ramp(t + climb_s - 10, 20, -12.0)
    t += climb_s + 20
    # Cruise with coordinated turns (2 deg/s heading rate, ramped over 8 s).
    cruise_s = cruise_min * 60.0
    gap = cruise_s / (len(turns) + 1)
    for i, dh in enumerate(turns):
        t0 = t + gap * (i + 1)
        rate = 1.5 * math.copysign(1, dh)
        hold = abs(dh) / 1.5 - 8
        turn.ramp(t0, 8, rate)
        turn.ramp(t0 + 8 + hold, 8, -rate)
    t += cruise_s
    # Descent, approach, landing.
    climb.ramp(t, 20, -9.0)
    speed.ramp(t, 900, -150.0)
    descent_s = 9_900.0 / 9.0
    climb.ramp(t + descent_s, 20, 9.0)
    t += descent_s + 30
    speed.ramp(t, 40, -72.0)
    t += 60
    # Taxi to the stand: a 120 deg turn, stop.
    turn.ramp(t, 5, -3.0)
    turn.ramp(t + 35, 5, 3.0)
    t += 60
    speed.ramp(t, 15, -8.0)
    t += 15
    return (lat0, lon0, hdg0), speed, turn, climb, t + 600.0  # the final park


def cumtrapz(y, T):
    """The running trapezoid integral of samples `y` at spacing T, starting at 0."""
    return np.concatenate(([0.0], np.cumsum(0.5 * (y[1:] + y[:-1]) * T)))


def trajectory(route, rate_hz, cruise_min):
    (lat0, lon0, hdg0), speed, turn, climb, end_s = layout(route, cruise_min)
    T = 1.0 / rate_hz
    k = np.arange(int(round(end_s * rate_hz)) + 1)
    t = k * T
    v = speed(t)
    turn_deg_s = turn(t)
    psi = np.radians(hdg0) + np.radians(cumtrapz(turn_deg_s, T))
    hdot = climb(t)
    h = 100.0 + cumtrapz(hdot, T)
    vn, ve = v * np.cos(psi), v * np.sin(psi)
    # Position on the WGS84 radii, by the trapezoid rule (smooth, so inu's differences of it
    # are smooth too); the radii at a first pass's latitude, then again at the second's.
    lat = np.full_like(t, math.radians(lat0))
    for _ in range(3):
        s2 = np.sin(lat) ** 2
        m = A_E * (1 - E2) / (1 - E2 * s2) ** 1.5
        n = A_E / np.sqrt(1 - E2 * s2)
        lat = math.radians(lat0) + cumtrapz(vn / (m + h), T)
    lon = math.radians(lon0) + cumtrapz(ve / ((n + h) * np.cos(lat)), T)
    # Coordinated flight: pitch is the flight path angle plus an angle of attack that grows
    # with airspeed, roll the bank of the turn, yaw the track (no wind).
    gamma = np.arctan2(hdot, np.maximum(v, 1e-9))
    pitch = gamma + np.radians(2.0) * smooth((v - 60.0) / 40.0)
    roll = np.arctan(v * np.radians(turn_deg_s) / 9.81)
    llh = np.vstack((lat, lon, h))
    rpy = np.vstack((roll, pitch, psi))
    return t, llh, rpy, T


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--route", choices=sorted(ROUTES), required=True)
    p.add_argument("--rate", type=float, required=True)
    p.add_argument("--kind", choices=["rate", "increment"], default="rate")
    p.add_argument("--cruise-min", type=float, default=40.0)
    p.add_argument("--noise-seed", type=int)
    p.add_argument("--out", required=True)
    p.add_argument("--truth")
    a = p.parse_args()

    # inu is run on a finer grid (INTERNAL_HZ) and its outputs brought to the log's rate as
    # an IMU does it: increments summed, rates sampled. inu's inverse mechanisation is the
    # exact dual of its own forward-Euler mechanisation, which differs from the continuous
    # motion by O(T) (it rotates the Earth and transport rates and the specific force with
    # the attitude at an interval's start); on the finer grid that difference is below
    # the estimator's floor.
    m = max(1, int(round(INTERNAL_HZ / a.rate)))
    t, llh, rpy, Ts = trajectory(a.route, a.rate * m, a.cruise_min)
    T = Ts * m
    f, w = inu.mech_inv(llh, rpy, Ts)  # (3, K) each, body forward-right-down
    # recal's body axes: X forward, Y up, Z right (method.md §2).
    w = np.vstack((w[0], -w[2], w[1]))
    f = np.vstack((f[0], -f[2], f[1]))
    # inu's sample j is forward-Euler's: w_j is the rotation over [t_j, t_j+1] divided by
    # Ts (the mid-interval rate), f_j the velocity change over [t_j+1/2, t_j+3/2] (the force
    # at t_j+1). Point values at the fine grid's t_j: the mean of the two rates about it,
    # and f_j-1.
    wp = 0.5 * (w[:, :-1] + w[:, 1:])  # wp[:, j-1] is the rate at t_j
    fp = f[:, :-1]  # fp[:, j-1] is the force at t_j
    rows = (w.shape[1] - 2) // m  # log rows at fine indices j = m, 2m, ..., rows * m
    idx = np.arange(1, rows + 1) * m
    stamps = t[idx]
    alt = llh[2, idx]
    truth = {"gyro_drift_deg_h": [0.0] * 3, "accel_bias_ug": [0.0] * 3}
    # Over each fine interval [t_l, t_l+1]: the rotation w_l Ts, and the velocity change by
    # the trapezoid of the point forces (the first interval lies in the park: force f_0).
    fpts = np.concatenate((f[:, :1], fp), axis=1)  # the force at t_0, t_1, ...
    dtheta = w[:, : fpts.shape[1] - 1] * Ts
    dv = 0.5 * (fpts[:, :-1] + fpts[:, 1:]) * Ts
    if a.kind == "rate" and m > 1:
        # A rate row is the mean rate over the log period centred on its stamp (what an
        # IMU's output filter gives); summing fine intervals also cancels inu's round-off,
        # which grows as 1/Ts^2 in a force differenced twice from positions.
        rows = min(rows, (dtheta.shape[1] - m // 2) // m)
        idx = idx[:rows]
        stamps, alt = t[idx], llh[2, idx]
        def centred(x):
            c = np.concatenate((np.zeros((3, 1)), np.cumsum(x, axis=1)), axis=1)
            return c[:, idx + m - m // 2] - c[:, idx - m // 2]

        gyro, accel = centred(dtheta) / T, centred(dv) / T
    elif a.kind == "rate":
        gyro, accel = wp[:, idx - 1], fp[:, idx - 1]
    else:
        # The interval ending at t_j.
        gyro = dtheta[:, : rows * m].reshape(3, rows, m).sum(axis=2)
        accel = dv[:, : rows * m].reshape(3, rows, m).sum(axis=2)
    if a.noise_seed is not None:
        rng = np.random.default_rng(a.noise_seed)
        bg = rng.normal(0.0, 0.01, 3)  # deg/h
        ba = rng.normal(0.0, 50.0, 3)  # ug
        arw = 0.002 * math.pi / 180 / 60  # rad/sqrt(s)
        vrw = 10.0 * UG  # m/s^2/sqrt(Hz)
        span = 1.0 if a.kind == "rate" else T
        # White noise of density d: per-sample sigma d/sqrt(T) for rates, d sqrt(T) for
        # increments.
        scale = 1.0 / math.sqrt(T) if a.kind == "rate" else math.sqrt(T)
        gyro = gyro + (bg * DEG_H * span)[:, None] + arw * scale * rng.standard_normal((3, rows))
        accel = accel + (ba * UG * span)[:, None] + vrw * scale * rng.standard_normal((3, rows))
        truth = {"gyro_drift_deg_h": bg.tolist(), "accel_bias_ug": ba.tolist()}
    lat0, lon0 = math.degrees(llh[0, idx[0]]), math.degrees(llh[1, idx[0]])
    header = [
        "# recal-log: 1",
        f"# unit_serial: INU-{a.route.upper()}",
        "# started_at: 2026-12-01T06:00:00Z",
        f"# sample_rate_hz: {a.rate:g}",
        f"# initial_lat_deg: {lat0!r}",
        f"# initial_lon_deg: {lon0!r}",
        "# earth_model: wgs84",
        f"# generator: inu {version('inu')} mech_inv",
    ]
    if a.kind == "rate":
        header.append("t_s,gyro_x_rad_s,gyro_y_rad_s,gyro_z_rad_s,"
                      "accel_x_m_s2,accel_y_m_s2,accel_z_m_s2,baro_alt_m")
    else:
        header.insert(-1, "# sample_kind: increment")
        header.append("t_s,dtheta_x_rad,dtheta_y_rad,dtheta_z_rad,"
                      "dv_x_m_s,dv_y_m_s,dv_z_m_s,baro_alt_m")
    columns = (stamps, *gyro, *accel, alt)
    text = ("\n".join(header) + "\n").encode("ascii")
    # The binary log (docs/log-format.md): magic, header length, header text, then one
    # little-endian binary64 per column, row after row.
    with open(a.out, "wb") as out:
        out.write(b"\x89RLOG\r\n\x1a")
        out.write(struct.pack("<I", len(text)))
        out.write(text)
        np.ascontiguousarray(np.column_stack(columns), dtype="<f8").tofile(out)
    if a.truth:
        truth["final_lat_deg"] = math.degrees(llh[0, idx[-1]])
        truth["final_lon_deg"] = math.degrees(llh[1, idx[-1]])
        with open(a.truth, "w") as out:
            json.dump(truth, out)


if __name__ == "__main__":
    sys.exit(main())
