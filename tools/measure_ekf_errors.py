"""Measure PX4 EKF2-on-SIH estimate errors against SIH truth (issue 8).

Reads the px4-sih-responses recordings (``<dir>/<airframe>/flight.tlog`` with
HIL_STATE_QUATERNION = SIH truth, ATTITUDE / LOCAL_POSITION_NED = EKF2) and prints, per
airframe, the statistics that ``sim_bridge.autopilot.estimator`` reproduces:

* attitude error (estimate - truth) roll/pitch/yaw: mean, rms, slow part (1 s moving
  average) std, fast residual std, correlation time of the slow part (1/e of its
  autocorrelation), and the estimate's delay (cross-correlation peak against truth);
* velocity error (LOCAL_POSITION_NED v - truth v, NED): same figures;
* position drift: LOCAL_POSITION_NED minus truth (lat/lon/alt), offset removed: std.

Airborne samples only (between the first and last segment after 'climb').

    python tools/measure_ekf_errors.py [/work/shared/reference/px4-sih-responses]
"""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
from pymavlink import mavutil


def _euler(q):
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def read(tlog: Path, t_lo: float, t_hi: float):
    """Read vehicle 1's ATTITUDE, SIH truth and LOCAL_POSITION_NED between t_lo and t_hi [s]."""
    log = mavutil.mavlink_connection(str(tlog), dialect="common")
    att, truth, lpn = [], [], []
    last_att_ms = None
    while (m := log.recv_match(type=["ATTITUDE", "HIL_STATE_QUATERNION", "LOCAL_POSITION_NED"])) is not None:
        if m.get_srcSystem() != 1 or not (t_lo <= m._timestamp <= t_hi):
            continue
        k = m.get_type()
        if k == "ATTITUDE":
            last_att_ms = m.time_boot_ms
            att.append((m.time_boot_ms / 1e3, m.roll, m.pitch, m.yaw))
        elif k == "HIL_STATE_QUATERNION" and last_att_ms is not None:
            r, p, y = _euler(m.attitude_quaternion)
            truth.append((last_att_ms / 1e3, r, p, y, m.vx / 100, m.vy / 100, m.vz / 100,
                          m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3))
        elif k == "LOCAL_POSITION_NED":
            lpn.append((m.time_boot_ms / 1e3, m.x, m.y, m.z, m.vx, m.vy, m.vz))
    return np.array(att), np.array(truth), np.array(lpn)


def _uniq(a):
    _, i = np.unique(a[:, 0], return_index=True)
    return a[i]


def _resample(t, tt, v):
    return np.interp(t, tt, v)


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def corr_time(x, dt):
    """Return the correlation time [s] of ``x``: where its autocorrelation falls below 1/e."""
    x = x - x.mean()
    if x.std() == 0:
        return 0.0
    n = len(x)
    f = np.fft.rfft(x, 2 * n)
    ac = np.fft.irfft(f * np.conj(f))[:n]
    ac /= ac[0]
    below = np.nonzero(ac < math.exp(-1))[0]
    return below[0] * dt if len(below) else n * dt


def delay(est, tru, dt, max_lag_s=0.3):
    """Lag (s) that maximises corr(est(t), tru(t - lag)), on the derivative (drops offsets)."""
    e, r = np.diff(est), np.diff(tru)
    best, best_lag = -2.0, 0
    for lag in range(0, int(max_lag_s / dt) + 1):
        c = np.corrcoef(e[lag:], r[:len(r) - lag])[0, 1]
        if c > best:
            best, best_lag = c, lag
    return best_lag * dt


def figures(err, dt, win_s=1.0):
    """Return an error's statistics: mean, rms, slow / fast parts' std, slow correlation time."""
    k = max(1, int(win_s / dt))
    slow = np.convolve(err, np.ones(k) / k, mode="same")
    fast = err - slow
    k2 = max(1, int(0.2 / dt))
    short = err - np.convolve(err, np.ones(k2) / k2, mode="same")
    return dict(mean=err.mean(), rms=math.sqrt(np.mean(err ** 2)), slow_std=(slow - slow.mean()).std(),
                fast_std=fast[k:-k].std(), tau_slow=corr_time(slow, dt), max=np.abs(err).max(),
                res02=short[k2:-k2].std())


def main(root: Path) -> None:
    """Print the estimate-error statistics of every airframe's recording under ``root``."""
    dt = 0.01
    for air in ("f450", "default_airframe"):
        segs = json.load(open(root / air / "segments.json"))["segments"]
        names = [s["name"] for s in segs]
        t_lo = segs[names.index("climb") + 1]["t_start"]
        t_hi = segs[names.index("land")]["t_start"]
        att, truth, lpn = (_uniq(a) for a in read(root / air / "flight.tlog", t_lo, t_hi))
        t = np.arange(max(att[0, 0], truth[0, 0], lpn[0, 0]) + 0.1,
                      min(att[-1, 0], truth[-1, 0], lpn[-1, 0]) - 0.1, dt)
        print(f"== {air}: {t[-1] - t[0]:.0f} s airborne, ATTITUDE {len(att)}, truth {len(truth)}, "
              f"LOCAL_POSITION_NED {len(lpn)} samples; resampled at {1 / dt:.0f} Hz")
        print(f"{'signal':10s} {'mean':>8s} {'rms':>8s} {'slow std':>8s} {'fast std':>8s} "
              f"{'tau_slow s':>10s} {'max':>8s} {'delay s':>8s} {'0.2s res':>8s}")
        for j, nm in enumerate(("roll", "pitch", "yaw")):
            tr = np.unwrap(_resample(t, truth[:, 0], np.unwrap(truth[:, 1 + j])))
            es = np.unwrap(_resample(t, att[:, 0], np.unwrap(att[:, 1 + j])))
            f = figures(np.degrees(_wrap(es - tr)), dt)
            d = delay(es, tr, dt)
            print(f"{nm + ' deg':10s} {f['mean']:8.2f} {f['rms']:8.2f} {f['slow_std']:8.2f} "
                  f"{f['fast_std']:8.2f} {f['tau_slow']:10.2f} {f['max']:8.2f} {d:8.3f} {f['res02']:8.3f}")
        for j, nm in enumerate(("vn", "ve", "vd")):
            tr = _resample(t, truth[:, 0], truth[:, 4 + j])
            es = _resample(t, lpn[:, 0], lpn[:, 4 + j])
            f = figures(es - tr, dt)
            d = delay(es, tr, dt)
            print(f"{nm + ' m/s':10s} {f['mean']:8.3f} {f['rms']:8.3f} {f['slow_std']:8.3f} "
                  f"{f['fast_std']:8.3f} {f['tau_slow']:10.2f} {f['max']:8.3f} {d:8.3f} {f['res02']:8.4f}")
        lat0, lon0 = truth[0, 7], truth[0, 8]
        n = np.radians(truth[:, 7] - lat0) * 6378137.0
        e = np.radians(truth[:, 8] - lon0) * 6378137.0 * math.cos(math.radians(lat0))
        dwn = -truth[:, 9]
        for j, (nm, tv) in enumerate((("pn", n), ("pe", e), ("pd", dwn))):
            tr = _resample(t, truth[:, 0], tv)
            es = _resample(t, lpn[:, 0], lpn[:, 1 + j])
            err = es - tr
            err -= err.mean()
            f = figures(err, dt, win_s=1.0)
            print(f"{nm + ' m':10s} {'(offset)':>8s} {f['rms']:8.3f} {f['slow_std']:8.3f} "
                  f"{f['fast_std']:8.3f} {f['tau_slow']:10.2f} {f['max']:8.3f} {'':8s} {f['res02']:8.4f}")


if __name__ == "__main__":
    main(Path(sys.argv[1] if len(sys.argv) > 1 else "/work/shared/reference/px4-sih-responses"))
