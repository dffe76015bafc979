"""The sensor schedule: the vehicle's sensors sampled at their own rates, whoever reads them.

At every IMU tick (every ``imu_every`` physics steps, from the vehicle's
``sensors.imu_rate_hz``) the schedule takes the tick's noise from the sensor
model's random stream, and on a GPS feed step (see :func:`gps_feed_steps`)
it hands the GPS model the truth, which returns a fix when one is due.  The
random stream therefore advances with simulated time only: what a ground
station asks for (the rate of HIGHRES_IMU, a REQUEST_MESSAGE) does not change
the noise the autopilot slot sees.

An IMU sample is computed at its tick when somebody may read it before the
next tick (``want(k)``: an autopilot control step or a due HIGHRES_IMU /
HIL_SENSOR); otherwise only its noise is kept and :meth:`SensorSchedule.latest_imu`
computes it on demand from the truth at the time of the read, with the
tick's noise (a read between ticks that nobody announced: the value is the
IMU at the read time, the noise the tick's).  Readers get the latest sample,
never a fresh draw.
"""

from __future__ import annotations

import logging
from collections.abc import Callable

log = logging.getLogger(__name__)

GPS_FEED_MIN_HZ = 20.0  #: the GPS model is fed truth at least this often (it interpolates between)


def steps_per(rate_hz: float, dt: float) -> int:
    """Physics steps between samples at ``rate_hz`` (at least 1: at most one sample a step)."""
    return max(1, int(round(1.0 / (rate_hz * dt))))


def gps_feed_steps(gps_rate_hz: float, dt: float) -> int:
    """Physics steps between GPS feeds: the largest divisor of the steps between fixes that keeps
    the feed at GPS_FEED_MIN_HZ or more, so that each fix falls on a feed (no timing jitter) and
    the latency buffer is dense enough for its linear interpolation (at 20 Hz and 1 m/s^2 of
    acceleration the interpolated position is off by 0.3 mm, the velocity by 1 cm/s)."""
    per_fix = steps_per(gps_rate_hz, dt)
    most = max(1, int(1.0 / (GPS_FEED_MIN_HZ * dt) + 1e-9))
    return max(d for d in range(1, min(per_fix, most) + 1) if per_fix % d == 0)


class SensorSchedule:
    """Samples ``sensors`` (:class:`~ppg_sitl.sitl.contracts.Sensors`) on the
    physics-step grid of ``dt``; :attr:`gps` is the latest fix, :meth:`latest_imu` the latest IMU
    sample.  ``imu_count`` and ``gps_count`` count the ticks and the fixes."""

    def __init__(self, sensors, dt: float, imu_rate_hz: float, gps_rate_hz: float):
        self.sensors = sensors
        self.dt = float(dt)
        self.imu_every = steps_per(imu_rate_hz, self.dt)
        self.gps_every = gps_feed_steps(gps_rate_hz, self.dt)
        self.imu = None  #: the latest computed IMU sample
        self.gps = None  #: the latest GPS fix
        self.imu_count = 0
        self.gps_count = 0
        self._noise = None  #: the latest tick's noise while its sample is not computed
        self.started = False

    def set_gps_rate(self, hz: float) -> None:
        self.sensors.gps_rate_hz = float(hz)
        self.gps_every = gps_feed_steps(hz, self.dt)

    def set_imu_rate(self, hz: float) -> None:
        self.imu_every = steps_per(hz, self.dt)

    def tick(self, k: int, truth: Callable, want: Callable[[int], bool]) -> None:
        """After the physics step that made the clock ``k`` steps: feed the GPS, sample the IMU
        when due.  ``truth()`` gives the present truth; ``want(k)``: read before the next tick."""
        self.started = True
        if k % self.gps_every == 0:
            try:
                g = self.sensors.gps(truth())
            except Exception as exc:  # noqa: BLE001 - a bad sensor setting must not stop the vehicle
                log.debug("gps sample failed: %s", exc)
                g = None
            if g is not None:
                self.gps = g
                self.gps_count += 1
        if k % self.imu_every == 0:
            self.imu_count += 1
            try:
                noise = self.sensors.draw_imu_noise()
            except Exception as exc:  # noqa: BLE001
                log.debug("imu noise draw failed: %s", exc)
                return
            if want(k):
                self._sample(truth, noise)
            else:
                self._noise = noise

    def _sample(self, truth: Callable, noise) -> None:
        self._noise = None
        try:
            self.imu = self.sensors.imu(truth(), noise)
        except Exception as exc:  # noqa: BLE001
            log.debug("imu sample failed: %s", exc)

    def latest_imu(self, truth: Callable):
        """The latest IMU sample (computed now if its tick only kept the noise); None before the
        first tick."""
        if self._noise is not None:
            self._sample(truth, self._noise)
        return self.imu
