"""The wind the vehicle flies in.

:class:`WindField`
    Steady wind + Dryden turbulence (MIL-F-8785C section 3.7.2 and
    MIL-HDBK-1797 appendix A, low-altitude model) + discrete 1-cosine gusts
    (MIL-F-8785C 3.7.3 / MIL-HDBK-1797 figure 268).  The standard atmosphere
    itself is :mod:`ppg_sitl.model.isa`.
"""

from __future__ import annotations

import math

import numpy as np

# ---------------------------------------------------------------------------
# Wind

FT = 0.3048  #: metres per foot
#: Default blend time of a steady-wind change made through a parameter (SIM_WIND_RAMP), s.  A
#: sharp-edged 6 m/s step across the flight path takes the model out of its domain within 5-7 s
#: (docs/wind-step.md); blended in over 15 s, more than twice the period of the slowest
#: oscillation (canopy pitching, 6.4 s) and eight time constants of the slowest aperiodic mode
#: (1.8 s), the vehicle follows the air mass quasi-statically.
WIND_RAMP_S = 15.0
_SQRT3 = math.sqrt(3.0)


def dryden_scale_lengths(alt_agl_m: float) -> tuple[float, float, float]:
    """Dryden scale lengths (L_u, L_v, L_w) in metres at a height above ground.

    MIL-F-8785C 3.7.2.3 / MIL-HDBK-1797 A.4.7.1 (h in feet):

    * low altitude, h < 1000 ft: L_w = h, L_u = L_v = h / (0.177 + 0.000823 h)^1.2
    * medium/high altitude, h > 2000 ft: L_u = L_v = L_w = 1750 ft
    * in between: linear interpolation in h (the handbook's recommendation).

    h is clamped to at least 10 ft (the handbook gives no data closer to the
    ground).  These are the MIL-F-8785C lengths; MIL-HDBK-1797 writes the
    same model with L_u = 2 L_v, h = 2 L_w and its lateral/vertical spectra in
    terms of 2L, which is identical.  The spectra in :class:`WindField` use
    the MIL-F-8785C form.
    """
    h = max(alt_agl_m / FT, 10.0)
    if h <= 1000.0:
        lw = h
        lu = h / (0.177 + 0.000823 * h) ** 1.2
        return lu * FT, lu * FT, lw * FT
    if h >= 2000.0:
        return 1750.0 * FT, 1750.0 * FT, 1750.0 * FT
    f = (h - 1000.0) / 1000.0
    l_lo = 1000.0  # both formulas give 1000 ft at h = 1000 ft
    l = l_lo + f * (1750.0 - l_lo)
    return l * FT, l * FT, l * FT


def dryden_intensities(alt_agl_m: float, sigma_w_m_s: float) -> tuple[float, float, float]:
    """Turbulence intensities (sigma_u, sigma_v, sigma_w), m/s.

    ``sigma_w_m_s`` is the vertical intensity, which at low altitude the
    handbook ties to the wind at 20 ft: sigma_w = 0.1 W_20 (light turbulence:
    W_20 = 15 kt, moderate 30 kt, severe 45 kt).  Below 1000 ft
    sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4 (h in ft, >= 10 ft);
    above 1000 ft the field is taken isotropic, sigma_u = sigma_v = sigma_w
    (the two forms agree at 1000 ft).  The handbook's high-altitude intensities
    come from an exceedance-probability chart; here the caller's sigma is kept.
    """
    h = max(alt_agl_m / FT, 10.0)
    if h < 1000.0:
        s = sigma_w_m_s / (0.177 + 0.000823 * h) ** 0.4
        return s, s, sigma_w_m_s
    return sigma_w_m_s, sigma_w_m_s, sigma_w_m_s


class _Gust:
    __slots__ = ("t0", "dur", "amp", "ramp")

    def __init__(self, t0: float, dur: float, amp: np.ndarray, ramp: bool):
        self.t0, self.dur, self.amp, self.ramp = t0, dur, amp, ramp

    def value_rate(self, t: float) -> tuple[float, float]:
        """Shape factor f(t) in 0..1 and its time derivative, 1/s."""
        x = t - self.t0
        if x <= 0.0:
            return 0.0, 0.0
        if self.ramp:
            # MIL-F-8785C: v = V_m/2 (1 - cos(pi x / d_m)) for x <= d_m, then V_m
            if x >= self.dur:
                return 1.0, 0.0
            w = math.pi / self.dur
            return 0.5 * (1.0 - math.cos(w * x)), 0.5 * w * math.sin(w * x)
        if x >= self.dur:
            return 0.0, 0.0
        # full 1-cosine: rises and returns to zero over the duration
        w = 2.0 * math.pi / self.dur
        return 0.5 * (1.0 - math.cos(w * x)), 0.5 * w * math.sin(w * x)


class WindField:
    """Wind at the vehicle: steady wind + Dryden turbulence + discrete gusts.

    Conventions
        * ``speed_m_s``: horizontal steady wind speed, m/s.
        * ``from_deg``: meteorological direction the wind blows FROM,
          degrees clockwise from true north; wind from the north (0) has NED
          velocity ``[-speed, 0, 0]``.
        * ``vertical_m_s``: steady vertical air velocity, m/s, **positive up**
          (a thermal / updraft); its NED down component is ``-vertical_m_s``.
        * ``turbulence_sigma_m_s``: the vertical Dryden intensity sigma_w,
          m/s (0.1 * W_20); see :func:`dryden_intensities`.

        All four are plain attributes, read at every :meth:`sample`, so a
        change takes effect at once: a sharp-edged step.  :meth:`change_steady`
        changes the steady part smoothly instead, blending from the wind
        of the moment to the new one over a given time (what the
        ``SIM_WIND_*`` parameters use, over ``SIM_WIND_RAMP`` seconds).

    Ramp
        The difference d = (wind before) - (wind after) of a
        :meth:`change_steady` decays as d (1 + cos(pi x / T)) / 2 over the ramp
        time T (x the time since the change): the wind and its rate are
        continuous, the rate peaks at pi |d| / (2 T).  The blend is of the
        NED vectors, so a change of direction alone passes inside the circle
        (a reversal passes through calm).  A direct attribute change during
        a ramp still steps; the remaining part of the ramp decays on top.

    Turbulence
        MIL-F-8785C Dryden forms, frozen turbulence convected past the
        vehicle at ``V = max(airspeed, steady wind speed, 1 m/s)`` (the floor
        keeps the field varying while parked):

        * u (along the mean wind): Phi_u = sigma_u^2 2L_u/pi / (1 + (L_u Omega)^2),
          H_u(s) = sigma_u sqrt(2 L_u / (pi V)) / (1 + (L_u/V) s);
        * v (horizontal, 90 deg right of the mean wind) and w (down):
          Phi = sigma^2 L/pi (1 + 3 (L Omega)^2) / (1 + (L Omega)^2)^2,
          H(s) = sigma sqrt(L/(pi V)) (1 + sqrt(3) (L/V) s) / (1 + (L/V) s)^2.

        The filters are written in travelled distance over scale length,
        xi = V t / L, with unit output variance, and discretised exactly:
        x_{k+1} = Phi(h) x_k + chol(Q(h)) n_k with h = V dt / L,
        Phi = expm(A h) and Q = P - Phi P Phi^T (P the stationary
        covariance).  The output is multiplied by the present sigma, so a
        change of intensity is immediate, and sigma = 0 gives exactly the
        steady wind.  Stationary autocorrelations: R_u = sigma^2 exp(-xi),
        R_v = R_w = sigma^2 (1 - xi/2) exp(-xi).  The three components are
        rotated from the mean-wind frame (u along the direction the wind
        blows toward, v to its right, w down) into NED.

    Wind rate
        ``sample`` returns d(wind)/dt for the apparent-mass terms: the exact
        derivative of the gusts plus the turbulence increment of this step
        divided by dt (the forming filters' output has no finite derivative
        -- their numerator is one order below the denominator -- so the
        step-average is used; it integrates exactly to the change of wind).
        Changes of the steady attributes are steps and contribute no rate.
        That step average grows like 1/sqrt(dt) (about
        sigma*sqrt(6 V/(L dt)) per component).  ``smoothing_length_m`` > 0
        passes the turbulence through a first-order spatial average over that
        length (time constant length/V, e.g. the canopy chord), which removes
        the scales the canopy cannot feel and makes the rate the exact,
        bounded derivative of the smoothed signal; the variance then drops a
        little below sigma^2 (by about length/L for length << L).
    """

    def __init__(
        self,
        speed_m_s: float = 0.0,
        from_deg: float = 0.0,
        turbulence_sigma_m_s: float = 0.0,
        seed: int = 0,
        vertical_m_s: float = 0.0,
        smoothing_length_m: float = 0.0,
    ):
        self.speed_m_s = float(speed_m_s)
        self.from_deg = float(from_deg)
        self.vertical_m_s = float(vertical_m_s)
        self.turbulence_sigma_m_s = float(turbulence_sigma_m_s)
        #: one scale length for all three axes with an isotropic intensity sigma (a fitted
        #: ``turbulence`` overlay); 0: the MIL-F-8785C lengths and intensities by height
        self.turbulence_length_m = 0.0
        self.seed = seed
        self._rng = np.random.default_rng(seed)
        self._noise = np.empty((0, 5))
        self._ni = 0
        # unit-variance filter states, drawn from the stationary distribution
        n = self._rng.standard_normal(5)
        self._xu = float(n[0])
        self._xv = [0.5 * float(n[1]), 0.5 * float(n[2])]  # P = I/4
        self._xw = [0.5 * float(n[3]), 0.5 * float(n[4])]
        self._gusts: list[_Gust] = []
        self._ramp: tuple[float, float, np.ndarray] | None = None  # (t0, T, d) of change_steady
        self.smoothing_length_m = float(smoothing_length_m)
        self._smooth = None  # smoothed unit-free turbulence (NED, at sigma = 1 scale)
        self.turbulence_ned = np.zeros(3)  #: turbulence part of the last sample, NED m/s
        self.gust_ned = np.zeros(3)  #: gust part of the last sample, NED m/s

    # -- steady part ---------------------------------------------------------
    def steady_ned(self) -> np.ndarray:
        """Steady wind velocity in NED, m/s."""
        a = math.radians(self.from_deg)
        return np.array(
            [-self.speed_m_s * math.cos(a), -self.speed_m_s * math.sin(a), -self.vertical_m_s]
        )

    def _steady(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Steady wind (with what is left of a ramp) and its rate at time t, NED."""
        w = self.steady_ned()
        r = self._ramp
        if r is None or t >= r[0] + r[1]:
            return w, np.zeros(3)
        t0, dur, d = r
        x = max(t - t0, 0.0)
        a = math.pi / dur
        return w + (0.5 * (1.0 + math.cos(a * x))) * d, (-0.5 * a * math.sin(a * x)) * d

    def change_steady(self, t_s: float, ramp_s: float, speed_m_s: float | None = None,
                      from_deg: float | None = None, vertical_m_s: float | None = None) -> None:
        """Change the steady wind (the arguments given) at time ``t_s``, blended in over ``ramp_s``
        seconds from the wind of that moment (0: at once, a sharp-edged step).  See "Ramp"."""
        if not (math.isfinite(t_s) and math.isfinite(ramp_s) and ramp_s >= 0.0):
            raise ValueError(f"change time and ramp must be finite, ramp >= 0: {t_s}, {ramp_s}")
        before, _ = self._steady(t_s)
        if speed_m_s is not None:
            self.speed_m_s = float(speed_m_s)
        if from_deg is not None:
            self.from_deg = float(from_deg)
        if vertical_m_s is not None:
            self.vertical_m_s = float(vertical_m_s)
        d = before - self.steady_ned()
        self._ramp = (float(t_s), float(ramp_s), d) if ramp_s > 0.0 and np.any(d != 0.0) else None

    @property
    def ramping(self) -> bool:
        """True while a :meth:`change_steady` blend is in progress."""
        return self._ramp is not None

    @property
    def is_steady(self) -> bool:
        """True when the field is its steady part alone (no turbulence, no gust scheduled, no ramp
        in progress)."""
        return self.turbulence_sigma_m_s == 0.0 and not self._gusts and self._ramp is None

    def value_at(self, t_s: float, alt_agl_m: float) -> np.ndarray:
        """The wind at ``t_s`` as the field stands, NED m/s, without advancing the turbulence or
        changing any state (the starting air mass of a simulation)."""
        w, _ = self._steady(t_s)
        if self.smoothing_length_m > 0.0 and self._smooth is not None:
            w = w + self._smooth
        else:
            w = w + self._turbulence_ned(alt_agl_m)
        for g in self._gusts:
            w = w + g.value_rate(t_s)[0] * g.amp
        return w

    # -- gusts ---------------------------------------------------------------
    def add_gust(self, t_start_s: float, duration_s: float, amplitude_ned, ramp: bool = False) -> None:
        """Schedule a discrete 1-cosine gust.

        :param t_start_s: simulated time the gust starts, s
        :param duration_s: gust duration, s (> 0)
        :param amplitude_ned: peak gust velocity, NED m/s (3-vector)
        :param ramp: False (default): full 1-cosine, (A/2)(1 - cos(2 pi t/T)),
            peak A at mid-duration and back to zero at the end.  True: the
            MIL-F-8785C ramp form, (A/2)(1 - cos(pi t/T)) rising over T and then
            held at A for the rest of the run.
        """
        amp = np.asarray(amplitude_ned, dtype=float).reshape(3)
        if not (duration_s > 0.0 and math.isfinite(duration_s)):
            raise ValueError(f"gust duration must be positive and finite, got {duration_s}")
        if not (np.all(np.isfinite(amp)) and math.isfinite(t_start_s)):
            raise ValueError("gust start and amplitude must be finite")
        self._gusts.append(_Gust(float(t_start_s), float(duration_s), amp, bool(ramp)))

    def clear_gusts(self) -> None:
        self._gusts.clear()

    def _gust(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        v = np.zeros(3)
        r = np.zeros(3)
        keep = []
        for g in self._gusts:
            f, fd = g.value_rate(t)
            v += f * g.amp
            r += fd * g.amp
            if g.ramp or t < g.t0 + g.dur:
                keep.append(g)
        self._gusts = keep
        return v, r

    # -- turbulence ----------------------------------------------------------
    def _draw(self) -> np.ndarray:
        if self._ni >= len(self._noise):
            self._noise = self._rng.standard_normal((1024, 5))
            self._ni = 0
        n = self._noise[self._ni]
        self._ni += 1
        return n

    @staticmethod
    def _step2(x: list, h: float, n1: float, n2: float) -> None:
        """Advance the unit-variance second-order Dryden state by h = V dt / L.

        State (dimensionless time xi): x1' = x2, x2' = -x1 - 2 x2 + white,
        output x1 + sqrt(3) x2; double pole at -1, P = I/4.
        """
        e = math.exp(-h)
        p11, p12, p21, p22 = e * (1.0 + h), e * h, -e * h, e * (1.0 - h)
        x1, x2 = x
        # Q = (I - Phi Phi^T) / 4
        q11 = 0.25 * (1.0 - p11 * p11 - p12 * p12)
        q12 = -0.25 * (p11 * p21 + p12 * p22)
        q22 = 0.25 * (1.0 - p21 * p21 - p22 * p22)
        l11 = math.sqrt(max(q11, 0.0))
        l21 = q12 / l11 if l11 > 0.0 else 0.0
        l22 = math.sqrt(max(q22 - l21 * l21, 0.0))
        x[0] = p11 * x1 + p12 * x2 + l11 * n1
        x[1] = p21 * x1 + p22 * x2 + l21 * n1 + l22 * n2

    def _advance(self, dt: float, alt_agl_m: float, airspeed_m_s: float) -> None:
        L = self.turbulence_length_m
        lu, lv, lw = (L, L, L) if L > 0.0 else dryden_scale_lengths(alt_agl_m)
        v = max(airspeed_m_s, abs(self.speed_m_s), 1.0)
        n = self._draw()
        a = math.exp(-v * dt / lu)
        self._xu = a * self._xu + math.sqrt(max(1.0 - a * a, 0.0)) * float(n[0])
        self._step2(self._xv, v * dt / lv, float(n[1]), float(n[2]))
        self._step2(self._xw, v * dt / lw, float(n[3]), float(n[4]))

    def _turbulence_ned(self, alt_agl_m: float) -> np.ndarray:
        s = self.turbulence_sigma_m_s
        if s == 0.0:
            return np.zeros(3)
        su, sv, sw = (s, s, s) if self.turbulence_length_m > 0.0 else dryden_intensities(alt_agl_m, s)
        u = su * self._xu
        v = sv * (self._xv[0] + _SQRT3 * self._xv[1])
        w = sw * (self._xw[0] + _SQRT3 * self._xw[1])
        chi = math.radians(self.from_deg + 180.0)  # direction the wind blows toward
        c, sn = math.cos(chi), math.sin(chi)
        return np.array([u * c - v * sn, u * sn + v * c, w])

    def _smoothed(self, dt: float, alt: float, airspeed: float) -> tuple[np.ndarray, np.ndarray]:
        """First-order spatial average of the turbulence: y' = (x - y) V / length."""
        if dt > 0.0:
            self._advance(dt, alt, airspeed)
        x = self._turbulence_ned(alt)
        if self._smooth is None:
            self._smooth = x.copy()
        k = max(airspeed, abs(self.speed_m_s), 1.0) / self.smoothing_length_m
        if dt > 0.0:
            self._smooth = x + (self._smooth - x) * math.exp(-k * dt)
        return self._smooth.copy(), (x - self._smooth) * k

    def sample(
        self, t_s: float, dt_s: float, alt_agl_m: float, airspeed_m_s: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """Advance the turbulence by ``dt_s`` and return the wind at ``t_s``.

        :param t_s: simulated time, s (used for the gusts)
        :param dt_s: time since the previous sample, s (0: do not advance)
        :param alt_agl_m: height above ground, m (scale lengths, intensities)
        :param airspeed_m_s: vehicle true airspeed, m/s (frozen-turbulence speed)
        :returns: (wind velocity NED m/s, wind rate NED m/s^2)
        """
        if not (dt_s >= 0.0 and math.isfinite(dt_s)):
            raise ValueError(f"dt must be finite and >= 0, got {dt_s}")
        gust, rate = self._gust(t_s)
        if self.smoothing_length_m > 0.0:
            turb, trate = self._smoothed(dt_s, alt_agl_m, airspeed_m_s)
            rate = rate + trate
        elif dt_s > 0.0:
            # rate from the filter increment at the present sigma and direction,
            # so attribute changes (steps) do not appear as rate spikes
            before = self._turbulence_ned(alt_agl_m)
            self._advance(dt_s, alt_agl_m, airspeed_m_s)
            turb = self._turbulence_ned(alt_agl_m)
            rate = rate + (turb - before) / dt_s
        else:
            turb = self._turbulence_ned(alt_agl_m)
        self.turbulence_ned = turb
        self.gust_ned = gust
        steady, srate = self._steady(t_s)
        if self._ramp is not None and t_s >= self._ramp[0] + self._ramp[1]:
            self._ramp = None
        elif self._ramp is not None:
            rate = rate + srate
        return steady + turb + gust, rate
