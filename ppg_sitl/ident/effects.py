"""The library of model extensions the diagnosis can name, each with its parameters and signature.

Every effect implements the :class:`Effect` protocol: a name, parameter names with
bounds, nominal values (the paper's model) and prior scales, the channels where it
shows (its signature), the channels without which it cannot be seen at all, and
``apply``, which writes parameter values into a :class:`Variant` (the packed
vehicle, the compiled replay's extension vector, the wind, the gust scale and an
output transform for sensor errors).

Effects whose ``simulate`` is False change only the sensor outputs, so the
diagnosis fits them on the nominal replay without re-running the model.

``relative_roll`` (``k_roll``, ``c_roll``) selects the 9-DOF model through
``Variant.roll``; the replay steps such variants with :mod:`ppg_sitl.ident.kernel9`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from ppg_sitl.model import packing as pk

# replay extension-vector slots (mirror ppg_sitl.ident.kernel, kept here to avoid importing it)
XP_BRAKE_TAU, XP_MOTOR_TAU, XP_THR_OFFSET, XP_THR_ANGLE = 0, 1, 2, 3
XP_MOTOR_STATIC, XP_MOTOR_V0, XP_MOTOR_SPOOL_TAU, XP_BRAKE_RATE, XP_GUST = 4, 5, 6, 7, 8
N_XP = 9

IMU_CH = ("gyro_x", "gyro_y", "gyro_z", "acc_x", "acc_y", "acc_z")


@dataclass
class Variant:
    """One model variant to replay: what an effect may change."""

    P: np.ndarray
    xp: np.ndarray
    wind: np.ndarray = field(default_factory=lambda: np.zeros(3))
    gyro_bias: np.ndarray = field(default_factory=lambda: np.zeros(3))
    acc_bias: np.ndarray = field(default_factory=lambda: np.zeros(3))
    imu_rot: np.ndarray = field(default_factory=lambda: np.eye(3))  #: payload -> IMU axes
    #: (k_roll, c_roll) of the 9-DOF relative-roll model (ppg_sitl.model.dynamics9); None: 8-DOF
    roll: np.ndarray | None = None

    def copy(self) -> Variant:
        return Variant(self.P.copy(), self.xp.copy(), self.wind.copy(), self.gyro_bias.copy(),
                       self.acc_bias.copy(), self.imu_rot.copy(),
                       None if self.roll is None else self.roll.copy())


def nominal_variant(model, brake_rate: float = 0.0, extensions: bool = True) -> Variant:
    """The replay variant of ``model`` as its vehicle file describes it: the packed vehicle (which
    already holds the mass, joint and apparent-mass sections) and, unless ``extensions`` is False,
    the vehicle's ``extensions`` section (:func:`apply_extensions`; an overlay written by the
    diagnosis replays as the model that flies it).  The extension effects' parameters are changes
    on top of this variant (their nominal values leave it as it is)."""
    xp = np.zeros(N_XP)
    m = model.vehicle.motor
    xp[XP_MOTOR_STATIC] = m.static_thrust_N
    xp[XP_MOTOR_V0] = m.zero_thrust_airspeed_m_s
    xp[XP_MOTOR_SPOOL_TAU] = m.time_constant_s
    xp[XP_BRAKE_RATE] = brake_rate
    v = Variant(model.P.copy(), xp)
    return apply_extensions(model, v) if extensions else v


def extension_values(ext) -> dict[str, dict[str, float]]:
    """The effects a vehicle's ``extensions`` section turns on, each with its parameter values
    (the inverse of :func:`ppg_sitl.ident.overlay.overlay_mapping` for that section; all zero:
    none)."""
    out: dict[str, dict[str, float]] = {}
    if ext.wind_n_m_s or ext.wind_e_m_s or ext.wind_d_m_s:
        out["wind"] = {"wind_n_m_s": ext.wind_n_m_s, "wind_e_m_s": ext.wind_e_m_s,
                       "wind_d_m_s": ext.wind_d_m_s}
    if ext.turbulence_sigma_m_s > 0.0:
        out["turbulence"] = {"sigma_m_s": ext.turbulence_sigma_m_s, "length_m": ext.turbulence_length_m}
    if ext.brake_tau_s > 0.0 or ext.motor_tau_s > 0.0:
        out["actuator_lag"] = {"brake_tau_s": ext.brake_tau_s, "motor_tau_s": ext.motor_tau_s}
    if ext.thrust_offset_m or ext.thrust_angle_deg:
        out["thrust_line"] = {"offset_m": ext.thrust_offset_m, "angle_deg": ext.thrust_angle_deg}
    if any(ext.gyro_bias_rad_s) or any(ext.acc_bias_m_s2):
        out["imu_bias"] = {**{f"gyro_bias_{a}": b for a, b in zip("xyz", ext.gyro_bias_rad_s)},
                           **{f"acc_bias_{a}": b for a, b in zip("xyz", ext.acc_bias_m_s2)}}
    if any(ext.imu_misalignment_deg):
        out["imu_misalignment"] = dict(zip(("roll_deg", "pitch_deg", "yaw_deg"), ext.imu_misalignment_deg))
    if ext.k_roll > 0.0:
        out["relative_roll"] = {"k_roll": ext.k_roll, "c_roll": ext.c_roll}
    return out


def apply_extensions(model, v: Variant) -> Variant:
    """Put the vehicle's ``extensions`` into the replay variant ``v`` with the effects' own
    ``apply`` (the turbulence, a random field, is left out: the replay is its mean).  Returns ``v``."""
    for name, vals in extension_values(model.vehicle.extensions).items():
        if name != "turbulence":
            e = get(name)
            e.apply(v, values_of(e, model, vals))
    return v


@runtime_checkable
class Effect(Protocol):
    name: str
    params: tuple[str, ...]
    simulate: bool          #: True: changes the dynamics (needs a replay); False: sensor outputs only
    signature: tuple[str, ...]
    needs: tuple[tuple[str, ...], ...]  #: any one of these channel sets must be present

    def nominal(self, model) -> np.ndarray: ...
    def bounds(self, model) -> tuple[np.ndarray, np.ndarray]: ...
    def prior_scale(self, model) -> np.ndarray: ...
    def step(self, model) -> np.ndarray: ...
    def resolution(self, model) -> np.ndarray: ...
    def grid(self, model) -> list: ...
    def visible(self, present) -> bool: ...
    def apply(self, v: Variant, values: np.ndarray) -> None: ...
    def random(self, model, rng) -> dict[str, float]: ...


class _Base:
    name = ""
    params: tuple[str, ...] = ()
    simulate = True
    signature: tuple[str, ...] = IMU_CH
    needs: tuple[tuple[str, ...], ...] = (IMU_CH,)
    description = ""

    def nominal(self, model) -> np.ndarray:
        return np.zeros(len(self.params))

    def step(self, model) -> np.ndarray:
        return 1e-3 * np.maximum(self.prior_scale(model), 1e-6)

    def prior_scale(self, model) -> np.ndarray:
        return np.ones(len(self.params))

    def bounds(self, model):
        n = len(self.params)
        return np.full(n, -np.inf), np.full(n, np.inf)

    def resolution(self, model) -> np.ndarray:
        """Systematic floor of the stated uncertainty, added in quadrature to the statistical one:
        what the replay's own approximations (heading and initial-condition anchoring from noisy
        samples) leave in the estimate."""
        return np.zeros(len(self.params))

    def grid(self, model) -> list:
        """Start points of the global stage (empty: start at the nominal values)."""
        return []

    def visible(self, present) -> bool:
        return any(all(c in present for c in s) for s in self.needs)


class Wind(_Base):
    name = "wind"
    params = ("wind_n_m_s", "wind_e_m_s", "wind_d_m_s")
    signature = ("vn", "ve", "vd", "airspeed", "north_m", "east_m", "down_m", "baro_alt_m")
    needs = (("vn", "ve", "airspeed"), ("north_m", "east_m", "airspeed"))
    description = "steady wind (velocity of the air, NED)"

    def prior_scale(self, model):
        return np.array([5.0, 5.0, 1.0])

    def step(self, model):
        return np.array([0.005, 0.005, 0.002])

    def bounds(self, model):
        return np.array([-20.0, -20.0, -3.0]), np.array([20.0, 20.0, 3.0])

    def resolution(self, model):
        # heading anchored to ~1 mrad at ~10 m/s airspeed, initial velocity to ~0.05 m/s; on
        # `ppg-sitl run` tlogs (a navigation filter's velocity and attitude at 10 Hz, servo reports
        # at 4 Hz) the fitted horizontal wind scatters 0.05-0.06 m/s about the truth over seeds
        # (a flight-dependent replay error the residual's colour does not show)
        return np.array([0.05, 0.05, 0.01])

    def apply(self, v, x):
        v.wind = v.wind + np.asarray(x, float)

    def random(self, model, rng):
        s, d = rng.uniform(2.0, 6.0), rng.uniform(0, 2 * math.pi)
        return {"wind_n_m_s": -s * math.cos(d), "wind_e_m_s": -s * math.sin(d), "wind_d_m_s": 0.0}


class Turbulence(_Base):
    """Dryden-like gusts: only their statistics are identifiable (see the diagnosis)."""

    name = "turbulence"
    params = ("sigma_m_s", "length_m")
    signature = IMU_CH + ("airspeed",)
    description = "random gusts (sigma, length scale)"
    stochastic = True

    def nominal(self, model):
        return np.array([0.0, 50.0])

    def prior_scale(self, model):
        return np.array([1.0, 50.0])

    def bounds(self, model):
        return np.array([0.0, 5.0]), np.array([5.0, 500.0])

    def apply(self, v, x):
        v.xp[XP_GUST] = float(x[0])

    def random(self, model, rng):
        return {"sigma_m_s": rng.uniform(0.7, 1.5), "length_m": rng.uniform(25.0, 50.0)}


#: the lag parameters: none is resolved below the interval of the log's input samples
#: (:meth:`ppg_sitl.ident.logs.Log.input_floor_s`; the diagnosis's identifiability floor)
LAG_PARAMS = ("brake_tau_s", "motor_tau_s")


def _own_lags(model) -> np.ndarray:
    x = model.vehicle.extensions
    return np.array([x.brake_tau_s, x.motor_tau_s], float)


class ActuatorLag(_Base):
    """The parameters are changes of the vehicle's own lags (its ``extensions``; none on a plain
    vehicle): against an overlay the fit may shorten them, to any total lag >= 0."""

    name = "actuator_lag"
    params = LAG_PARAMS
    signature = IMU_CH + ("roll", "pitch", "yaw")
    description = "first-order lag between the logged and the applied inputs"

    def prior_scale(self, model):
        return np.array([0.2, 0.5])

    def step(self, model):
        return np.array([0.002, 0.004])

    def bounds(self, model):
        return 0.0 - _own_lags(model), np.array([2.0, 5.0])  # (0 - 0: no -0.0 in the report)

    def grid(self, model):
        own_b, own_m = _own_lags(model)
        bs = sorted({0.0, 0.1, 0.2, 0.35, 0.6, -own_b, -0.5 * own_b})
        ms = sorted({0.0, 0.4, 1.0, -own_m, -0.5 * own_m})
        return [(b, m) for b in bs for m in ms]

    def apply(self, v, x):
        v.xp[XP_BRAKE_TAU] = max(v.xp[XP_BRAKE_TAU] + float(x[0]), 0.0)
        v.xp[XP_MOTOR_TAU] = max(v.xp[XP_MOTOR_TAU] + float(x[1]), 0.0)

    def random(self, model, rng):
        return {"brake_tau_s": rng.uniform(0.15, 0.5), "motor_tau_s": rng.uniform(0.3, 1.0)}


class ImuBias(_Base):
    name = "imu_bias"
    params = ("gyro_bias_x", "gyro_bias_y", "gyro_bias_z", "acc_bias_x", "acc_bias_y", "acc_bias_z")
    simulate = False
    description = "constant gyro and accelerometer biases"

    def prior_scale(self, model):
        return np.array([0.01, 0.01, 0.01, 0.2, 0.2, 0.2])

    def apply(self, v, x):
        v.gyro_bias = v.gyro_bias + np.asarray(x[0:3], float)
        v.acc_bias = v.acc_bias + np.asarray(x[3:6], float)

    def random(self, model, rng):
        g = rng.uniform(0.005, 0.02, 3) * rng.choice([-1, 1], 3)
        a = rng.uniform(0.1, 0.4, 3) * rng.choice([-1, 1], 3)
        return dict(zip(self.params, [*g, *a]))


def rot_xyz_deg(roll, pitch, yaw) -> np.ndarray:
    """Payload -> IMU axes for an IMU mounted rotated by (roll, pitch, yaw) deg, 3-2-1."""
    from ppg_sitl.model.frames import C_bn

    return C_bn(math.radians(roll), math.radians(pitch), math.radians(yaw))


class ImuMisalignment(_Base):
    name = "imu_misalignment"
    params = ("roll_deg", "pitch_deg", "yaw_deg")
    simulate = False
    description = "IMU axes rotated from the payload axes"

    def prior_scale(self, model):
        return np.array([3.0, 3.0, 3.0])

    def step(self, model):
        return np.array([0.01, 0.01, 0.01])

    def bounds(self, model):
        return np.full(3, -20.0), np.full(3, 20.0)

    def apply(self, v, x):
        v.imu_rot = rot_xyz_deg(*x) @ v.imu_rot

    def random(self, model, rng):
        return dict(zip(self.params, rng.uniform(1.5, 4.0, 3) * rng.choice([-1, 1], 3)))


class ThrustLine(_Base):
    name = "thrust_line"
    params = ("offset_m", "angle_deg")
    signature = IMU_CH + ("pitch", "airspeed", "vd")  # pitch plane, and the payload yaw mode it excites
    description = "thrust line below the payload CG by offset_m, tilted up by angle_deg"

    def prior_scale(self, model):
        return np.array([0.2, 5.0])

    def step(self, model):
        return np.array([0.001, 0.02])

    def bounds(self, model):
        return np.array([-1.0, -30.0]), np.array([1.0, 30.0])

    def grid(self, model):
        return [(o, a) for o in (-0.3, -0.1, 0.0, 0.1, 0.3) for a in (-10.0, -4.0, 0.0, 4.0, 10.0)]

    def apply(self, v, x):
        v.xp[XP_THR_OFFSET] += float(x[0])
        v.xp[XP_THR_ANGLE] += math.radians(float(x[1]))

    def random(self, model, rng):
        return {"offset_m": rng.uniform(0.15, 0.4) * rng.choice([-1, 1]),
                "angle_deg": rng.uniform(5.0, 12.0) * rng.choice([-1, 1])}


class MassError(_Base):
    name = "mass_error"
    params = ("payload_mass_kg", "payload_inertia_scale")
    signature = IMU_CH + ("vd", "airspeed", "pitch")
    description = "payload mass and inertia other than the vehicle file's"

    def nominal(self, model):
        return np.array([model.P[pk.M_P], 1.0])

    def prior_scale(self, model):
        return np.array([0.2 * model.P[pk.M_P], 0.3])

    def step(self, model):
        return np.array([0.02, 0.001])

    def bounds(self, model):
        m = model.P[pk.M_P]
        return np.array([0.3 * m, 0.2]), np.array([3.0 * m, 5.0])

    def grid(self, model):
        m = model.P[pk.M_P]
        return [(m * f, s) for f in (0.8, 0.9, 1.0, 1.1, 1.2, 1.3) for s in (0.5, 0.75, 1.0, 1.5, 2.0, 2.6)]

    def apply(self, v, x):
        v.P[pk.M_P] = float(x[0])
        v.P[pk.J_P:pk.J_P + 9] = v.P[pk.J_P:pk.J_P + 9] * float(x[1])

    def random(self, model, rng):
        m = model.P[pk.M_P]
        return {"payload_mass_kg": m * rng.uniform(1.15, 1.35), "payload_inertia_scale": rng.uniform(1.5, 2.5)}


class LineTwist(_Base):
    name = "line_twist"
    params = ("k", "c")
    signature = ("gyro_z", "gyro_x", "acc_y", "yaw", "roll")
    description = "relative-yaw spring and damper of the suspension lines (eq. 28)"

    def nominal(self, model):
        return np.array([model.P[pk.K_YAW], model.P[pk.C_YAW]])

    def prior_scale(self, model):
        return np.array([0.5 * model.P[pk.K_YAW], 0.5 * model.P[pk.C_YAW]])

    def step(self, model):
        return np.array([1e-4 * model.P[pk.K_YAW], 1e-4 * model.P[pk.C_YAW]])

    def bounds(self, model):
        return np.array([0.05 * model.P[pk.K_YAW], 0.05 * model.P[pk.C_YAW]]), \
            np.array([10.0 * model.P[pk.K_YAW], 10.0 * model.P[pk.C_YAW]])

    def grid(self, model):
        k, c = model.P[pk.K_YAW], model.P[pk.C_YAW]
        return [(k * a, c * b) for a in (0.3, 0.5, 0.7, 1.0, 1.5, 2.5) for b in (0.5, 1.0, 2.0, 3.0, 5.0)]

    def apply(self, v, x):
        v.P[pk.K_YAW] = float(x[0])
        v.P[pk.C_YAW] = float(x[1])

    def random(self, model, rng):
        return {"k": model.P[pk.K_YAW] * rng.uniform(0.4, 0.6), "c": model.P[pk.C_YAW] * rng.uniform(2.0, 3.0)}

    def mode_hz(self, model, x, X, u, env) -> float:
        """Damped frequency (Hz) of the relative-yaw mode the line twist (k, c = x) sets: the
        eigenvalue of the 8-DOF model linearised about the glide (X, u, env) whose eigenvector is
        mostly relative yaw (the default vehicle: 0.77 Hz, the payload's 1.3 s yaw ripple)."""
        from ppg_sitl.model import dynamics as d8

        P = model.P.copy()
        P[pk.K_YAW], P[pk.C_YAW] = float(x[0]), float(x[1])
        u = np.asarray(u, float)
        return _joint_mode_hz(lambda Xs: d8.derivatives(Xs, u, env, P, model.extra),
                              np.asarray(X[:16], float).copy(), (d8.IPSI, d8.IN, d8.IE, d8.ID),
                              d8.IPSPC, d8.IRPC)


class ApparentMassScale(_Base):
    name = "apparent_mass"
    params = ("scale",)
    signature = IMU_CH
    description = "apparent (added) mass of the canopy scaled"

    def nominal(self, model):
        return np.array([1.0])

    def prior_scale(self, model):
        return np.array([0.5])

    def step(self, model):
        return np.array([0.001])

    def bounds(self, model):
        return np.array([0.1]), np.array([4.0])

    def grid(self, model):
        return [(s,) for s in (0.4, 0.6, 0.8, 1.0, 1.3, 1.6, 2.0, 2.5)]

    def apply(self, v, x):
        v.P[pk.A_AM:pk.A_AM + 36] = v.P[pk.A_AM:pk.A_AM + 36] * float(x[0])

    def random(self, model, rng):
        return {"scale": rng.choice([rng.uniform(0.75, 0.85), rng.uniform(1.3, 1.7)])}


#: a roll joint at least this stiff (N m/rad) is the 8-DOF model's rigid roll
K_ROLL_RIGID = 1.0e5


class RelativeRoll(_Base):
    """A canopy-payload roll joint (the paper's missed high-frequency roll-rate oscillation):
    the 9-DOF model of :mod:`ppg_sitl.model.dynamics9`, roll spring ``k_roll`` and damper
    ``c_roll`` about X_p through the joint midpoint.  ``k_roll`` >= K_ROLL_RIGID is the 8-DOF."""

    name = "relative_roll"
    params = ("k_roll", "c_roll")
    signature = ("gyro_x", "acc_y", "roll", "gyro_z")
    description = "relative roll between canopy and payload (roll spring and damper at the joint)"

    def nominal(self, model):
        return np.array([K_ROLL_RIGID, 0.0])

    def prior_scale(self, model):
        return np.array([1.0e6, 1.0e4])

    def step(self, model):
        return np.array([1.0, 0.02])

    def bounds(self, model):
        return np.array([50.0, 0.0]), np.array([K_ROLL_RIGID, 5000.0])

    def grid(self, model):
        return [(kr, cr) for kr in (400.0, 1000.0, 2500.0, 6000.0) for cr in (5.0, 25.0, 100.0)]

    def apply(self, v, x):
        kr, cr = float(x[0]), max(float(x[1]), 0.0)
        if kr < K_ROLL_RIGID:
            v.roll = np.array([kr, cr])

    def random(self, model, rng):
        return {"k_roll": rng.uniform(800.0, 3000.0), "c_roll": rng.uniform(10.0, 40.0)}

    #: k_roll range quoted when no fit pins it (that of :meth:`random`: 2.2-3.8 Hz modes)
    TYPICAL_K = (800.0, 3000.0)

    def mode_hz(self, model, k_roll: float, c_roll: float = 0.0, X=None, u=None, env=None) -> float:
        """Damped frequency (Hz) of the roll joint's mode: the eigenvalue of the 9-DOF model
        linearised about a glide (X, u, env; default the trim at 1000 m) whose eigenvector is
        mostly relative roll.  The default vehicle: 2.84 Hz at k_roll 1500, c_roll 10 (the
        ringing a ``ppg-sitl run`` of that overlay shows, 2.8 Hz)."""
        from ppg_sitl.model import dynamics9 as d9

        if X is None or u is None or env is None:
            from ppg_sitl.analysis.trim import trim_glide

            tr = trim_glide(model, alt_msl_m=1000.0)
            X, u, env = tr.X, tr.u, model.env(1000.0)
        P9 = d9.pack9(model.P, float(k_roll), float(c_roll))
        u = np.asarray(u, float)
        return _joint_mode_hz(lambda Xs: d9.derivatives9(Xs, u, env, P9, model.extra),
                              d9.state9(np.asarray(X[:16], float)), (12, 13, 14, 15),  # yaw, position
                              d9.IPHPC, d9.IPPC)


def _joint_mode_hz(derivatives, X0, neutral, angle: int, rate: int) -> float:
    """Damped frequency (Hz) of a joint's mode: of the eigenvalues of d(derivatives)/dX at ``X0``
    (central differences, steps 1e-6 max(1, |x|); the ``neutral`` states, heading and position,
    left out), the oscillatory one whose eigenvector is mostly the joint's ``angle`` and ``rate``
    (the rate divided by |lambda|, so that both weigh as angles)."""
    from ppg_sitl.analysis.linear import central_jacobian

    keep = [i for i in range(len(X0)) if i not in neutral]

    def reduced(xk):
        Xs = X0.copy()
        Xs[keep] = xk
        return derivatives(Xs)[keep]

    A = central_jacobian(reduced, X0[keep], [1e-6 * max(1.0, abs(X0[s])) for s in keep])
    lam, V = np.linalg.eig(A)
    V = np.abs(V) / np.linalg.norm(V, axis=0)
    share = V[keep.index(angle)] + V[keep.index(rate)] / np.maximum(np.abs(lam), 1e-9)
    share = np.where(np.abs(lam.imag) > 0.0, share, 0.0)
    return float(abs(lam[int(np.argmax(share))].imag) / (2.0 * math.pi))


LIBRARY: dict[str, Effect] = {e.name: e for e in (
    Wind(), Turbulence(), ActuatorLag(), ImuBias(), ImuMisalignment(), ThrustLine(), MassError(),
    LineTwist(), ApparentMassScale(), RelativeRoll())}


def get(name: str) -> Effect:
    if name not in LIBRARY:
        raise ValueError(f"unknown effect {name!r} (known: {', '.join(LIBRARY)})")
    return LIBRARY[name]


def values_of(effect: Effect, model, given: dict[str, float]) -> np.ndarray:
    """Parameter vector from a (partial) mapping; unnamed parameters take their nominal values."""
    x = effect.nominal(model).astype(float).copy()
    for k, val in given.items():
        if k not in effect.params:
            raise ValueError(f"{effect.name} has no parameter {k!r} (its parameters: "
                             f"{', '.join(effect.params)})")
        x[effect.params.index(k)] = float(val)
    return x


def parse_hides(text: str) -> list[tuple[str, dict[str, float]]]:
    """``EFFECT[:PARAM=VALUE,...][,EFFECT[:PARAM=VALUE,...]]...`` -> [(name, {param: value})].

    A comma-separated item that is an effect's name, or ``EFFECT:PARAM=VALUE``, starts the next
    effect (parameter names never contain ':' and no parameter is named like an effect), e.g.
    ``wind:wind_n_m_s=-3,relative_roll:k_roll=1500,c_roll=20``; ``none`` alone hides nothing."""
    items = [s.strip() for s in text.split(",")]
    groups: list[list[str]] = []
    for item in items:
        head = item.partition("=")[0]
        if not groups or ":" in head or (not item.partition("=")[1] and item in LIBRARY):
            groups.append([item])
        else:
            groups[-1].append(item)
    out = [parse_hide(",".join(g)) for g in groups]
    names = [n for n, _ in out]
    if len(out) > 1 and "none" in names:
        raise ValueError(f"--hide {text!r}: none hides nothing and combines with no effect")
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ValueError(f"--hide {text!r}: {', '.join(dup)} named more than once")
    return out


def parse_hide(text: str) -> tuple[str, dict[str, float]]:
    """``EFFECT[:PARAM=VALUE,...]`` -> (name, {param: value})."""
    name, _, rest = text.partition(":")
    name = name.strip()
    vals = {}
    if rest.strip():
        for item in rest.split(","):
            k, eq, val = item.partition("=")
            if not eq:
                raise ValueError(f"--hide {text!r}: expected PARAM=VALUE, got {item!r}")
            try:
                vals[k.strip()] = float(val)
            except ValueError:
                raise ValueError(f"--hide {text!r}: {val!r} is not a number") from None
            if not math.isfinite(vals[k.strip()]):
                raise ValueError(f"--hide {text!r}: {k.strip()} must be finite")
    return name, vals
