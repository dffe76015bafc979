"""Trim: steady glide, powered level flight at a given airspeed, steady turn (eq. 37).

A trim is a state x* and input u* with f(x*) + g(x*) u* = 0 for the dynamic
rows of eq. (35).  For the symmetric cases the non-trivial equations are the
four of section 3.1 (forward and downward force, canopy and payload pitching
moment); the steady turn solves all eight dynamic rows with the body rates
of a constant turn about the vertical.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ppg_sitl.model.dynamics import IP, IPHI, IPSPC, IQ, IR, ITHE, ITHPC, IU, IV, IW, N_STATE
from ppg_sitl.model.model import Model


def least_squares(*args, **kw):
    """scipy.optimize.least_squares, imported at the first solve (scipy.optimize costs ~0.5 s to
    import: a vehicle whose start trim comes from the cache never imports it)."""
    from scipy.optimize import least_squares as lsq

    return lsq(*args, **kw)


class TrimError(RuntimeError):
    """No trim exists for the request (e.g. an airspeed the brakes cannot reach)."""


@dataclass(frozen=True)
class Trim:
    X: np.ndarray            #: 16-entry state (position zero, heading 0)
    u: np.ndarray            #: [F_pthX, delta_L, delta_R]
    alt_msl_m: float
    airspeed_m_s: float
    alpha_deg: float
    beta_deg: float
    theta_c_deg: float
    phi_c_deg: float
    theta_pc_deg: float
    psi_pc_deg: float
    gamma_deg: float         #: flight-path angle of the canopy CG (negative descending)
    sink_m_s: float
    turn_rate_deg_s: float
    thrust_N: float
    brake_left: float
    brake_right: float
    residual: float          #: max |x_dot| of the dynamic rows at the solution

    def summary(self) -> dict:
        d = asdict(self)
        d.pop("X")
        d.pop("u")
        return {k: float(v) for k, v in d.items()}


def _state(V, alpha, theta_c, theta_pc, beta=0.0, phi_c=0.0, psi_pc=0.0, rates=(0.0, 0.0, 0.0)):
    X = np.zeros(N_STATE)
    X[IU] = V * math.cos(alpha) * math.cos(beta)
    X[IV] = V * math.sin(beta)
    X[IW] = V * math.sin(alpha) * math.cos(beta)
    X[IP], X[IQ], X[IR] = rates
    X[ITHPC] = theta_pc
    X[IPSPC] = psi_pc
    X[IPHI] = phi_c
    X[ITHE] = theta_c
    return X


def _report(model: Model, X, u, alt, residual) -> Trim:
    V = float(np.linalg.norm(X[0:3]))
    alpha = math.atan2(X[IW], X[IU])
    beta = math.asin(X[IV] / V)
    env = model.env(alt)
    Xd = model.xdot(X, u, env)
    vel_ned = Xd[13:16]
    gamma = math.atan2(-vel_ned[2], math.hypot(vel_ned[0], vel_ned[1]))
    return Trim(
        X=X, u=np.asarray(u, float), alt_msl_m=alt, airspeed_m_s=V,
        alpha_deg=math.degrees(alpha), beta_deg=math.degrees(beta),
        theta_c_deg=math.degrees(X[ITHE]), phi_c_deg=math.degrees(X[IPHI]),
        theta_pc_deg=math.degrees(X[ITHPC]), psi_pc_deg=math.degrees(X[IPSPC]),
        gamma_deg=math.degrees(gamma), sink_m_s=float(vel_ned[2]),
        turn_rate_deg_s=math.degrees(Xd[12]), thrust_N=float(u[0]),
        brake_left=float(u[1]), brake_right=float(u[2]), residual=float(residual),
    )


_LONG_ROWS = [IU, IW, IQ, 6]  # u_dot, w_dot, q_dot, q_pc_dot


def trim_glide(model: Model, brake: float = 0.0, thrust_N: float = 0.0, alt_msl_m: float = 0.0,
               guess=(9.5, 0.26, 0.06, -0.08), cache: bool = False) -> Trim:
    """Steady straight flight for given symmetric brake and thrust: solves (V, alpha, theta_c, theta_pc).

    ``cache``: take the solution from ~/.cache/ppg-sitl/trim (or $XDG_CACHE_HOME) when this
    very solve was done before, else solve and store it (the vehicle's start: the solve's
    bits, without the ~0.5 s of importing scipy.optimize)."""
    env = model.env(alt_msl_m)
    u = np.array([thrust_N, brake, brake], float)

    def resid(z):
        X = _state(z[0], z[1], z[2], z[3])
        return model.xdot(X, u, env)[_LONG_ROWS]

    path = _glide_cache_path(model, u, alt_msl_m, guess) if cache else None
    got = _cache_read(path) if path is not None else None
    if got is not None:
        z, res = got
    else:
        sol = least_squares(resid, np.array(guess, float), xtol=1e-14, ftol=1e-14, gtol=1e-14,
                            bounds=([0.5, -0.5, -1.2, -1.2], [60.0, 1.2, 1.2, 1.2]))
        z, res = [float(v) for v in sol.x], float(np.max(np.abs(sol.fun)))
        if path is not None and res <= 1e-6:
            _cache_write(path, z, res)
    if res > 1e-6:
        raise TrimError(f"no steady glide found (residual {res:.2e}) for brake {brake}, thrust {thrust_N} N")
    X = _state(*z)
    return _report(model, X, u, alt_msl_m, res)


TRIM_CACHE_KEEP = 32  #: cached glide trims kept (the newest)


def _trim_cache_dir() -> Path:
    import ppg_sitl

    return ppg_sitl.cache_root() / "trim"


def _glide_cache_path(model: Model, u, alt_msl_m: float, guess) -> Path | None:
    """Where the solution of this glide trim is cached: a hash of everything the solve depends
    on (the model's parameter vectors, the inputs, the altitude, the guess, the sources of this
    module and of the model it imports, numpy / scipy / numba versions, the JIT switch)."""
    import hashlib
    from importlib import metadata

    import ppg_sitl

    try:
        versions = [metadata.version(d) for d in ("numpy", "scipy", "numba")]
    except metadata.PackageNotFoundError:
        return None
    h = hashlib.sha256()
    for part in (ppg_sitl.module_cache_key(__name__), *versions,
                 os.environ.get("NUMBA_DISABLE_JIT", ""), repr(float(alt_msl_m)),
                 repr([float(g) for g in guess])):
        h.update(str(part).encode() + b"\0")
    for a in (model.P, model.extra, u):
        h.update(np.ascontiguousarray(a, dtype=float).tobytes())
    try:
        return _trim_cache_dir() / f"glide-{h.hexdigest()[:24]}.json"
    except (RuntimeError, KeyError):  # no home directory: solve every time
        return None


def _cache_read(path: Path):
    try:
        d = json.loads(path.read_text())
        z, res = [float(v) for v in d["x"]], float(d["residual"])
    except (OSError, ValueError, KeyError, TypeError):
        return None
    if len(z) != 4 or not all(math.isfinite(v) for v in (*z, res)):
        return None
    return z, res


def _cache_write(path: Path, z, res: float) -> None:
    """Write atomically (another vehicle may be starting too); keep the TRIM_CACHE_KEEP newest."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
        tmp.write_text(json.dumps({"x": z, "residual": res}))  # repr: exact round trip
        os.replace(tmp, path)
        old = sorted(path.parent.glob("glide-*.json"), key=lambda q: q.stat().st_mtime)
        for q in old[:max(0, len(old) - TRIM_CACHE_KEEP)]:
            q.unlink(missing_ok=True)
    except OSError:
        pass


def trim_level(model: Model, airspeed_m_s: float, alt_msl_m: float = 0.0, max_brake: float | None = None) -> Trim:
    """Powered level flight at an airspeed: solves (alpha, theta_c, theta_pc, thrust, symmetric brake).

    Brakes cannot push (deflection >= 0), so an airspeed above the unbraked
    powered trim speed has no solution and raises :class:`TrimError`.
    """
    if not (math.isfinite(airspeed_m_s) and airspeed_m_s > 0):
        raise TrimError(f"airspeed must be a positive number, got {airspeed_m_s}")
    env = model.env(alt_msl_m)
    if max_brake is None:
        max_brake = model.vehicle.brakes.max_deflection

    def resid(z):
        alpha, theta_c, theta_pc, thrust, brake = z
        X = _state(airspeed_m_s, alpha, theta_c, theta_pc)
        u = np.array([thrust, brake, brake])
        r = model.xdot(X, u, env)
        # level: the canopy CG velocity is horizontal
        return np.append(r[_LONG_ROWS], r[15] * 0.1)

    best = None
    for b0 in (0.05, 0.2, 0.5):
        sol = least_squares(resid, np.array([0.3, 0.2, -0.1, 150.0, b0]), xtol=1e-14, ftol=1e-14,
                            gtol=1e-14, x_scale=[0.1, 0.1, 0.1, 100.0, 0.1],
                            bounds=([-0.5, -1.2, -1.2, -2000.0, -1.0], [1.2, 1.2, 1.2, 5000.0, 3.0]))
        if best is None or sol.cost < best.cost:
            best = sol
    alpha, theta_c, theta_pc, thrust, brake = best.x
    res = float(np.max(np.abs(best.fun)))
    if res > 1e-6:
        raise TrimError(f"no level flight found at {airspeed_m_s} m/s (residual {res:.2e})")
    if brake < -1e-9:
        raise TrimError(
            f"level flight at {airspeed_m_s} m/s needs a negative brake ({brake:.3f}): "
            "faster than the canopy flies with brakes released")
    if brake > max_brake + 1e-9:
        raise TrimError(f"level flight at {airspeed_m_s} m/s needs brake {brake:.3f} > max {max_brake}")
    if thrust < 0:
        raise TrimError(f"level flight at {airspeed_m_s} m/s needs negative thrust ({thrust:.1f} N)")
    u = np.array([thrust, max(brake, 0.0), max(brake, 0.0)])
    X = _state(airspeed_m_s, alpha, theta_c, theta_pc)
    return _report(model, X, u, alt_msl_m, res)


def trim_turn(model: Model, delta_r: float, brake: float | None = None, thrust_N: float = 0.0,
              alt_msl_m: float = 0.0) -> Trim:
    """Steady turn for a differential brake delta_r = delta_R - delta_L (> 0 turns right).

    ``brake`` is the mean deflection (delta_e / 2); by default |delta_r| / 2,
    so that one line is pulled and the other released.

    Unknowns: V_c (3), phi_c, theta_c, theta_pc, psi_pc and the turn rate
    psi_dot; the body rates are psi_dot [-sin theta, sin phi cos theta, cos phi cos theta].
    """
    env = model.env(alt_msl_m)
    if brake is None:
        brake = 0.5 * abs(delta_r)
    dl = brake - 0.5 * delta_r
    dr = brake + 0.5 * delta_r
    u = np.array([thrust_N, dl, dr])
    g = trim_glide(model, brake=brake, thrust_N=thrust_N, alt_msl_m=alt_msl_m)
    if dl < -1e-12 or dr < -1e-12:
        raise TrimError("each brake deflection must be >= 0")

    def state(z):
        u_, v_, w_, phi, theta, theta_pc, psi_pc, psidot = z
        X = np.zeros(N_STATE)
        X[0:3] = (u_, v_, w_)
        X[IP] = -psidot * math.sin(theta)
        X[IQ] = psidot * math.sin(phi) * math.cos(theta)
        X[IR] = psidot * math.cos(phi) * math.cos(theta)
        X[ITHPC] = theta_pc
        X[IPSPC] = psi_pc
        X[IPHI] = phi
        X[ITHE] = theta
        return X

    def resid(z):
        return model.xdot(state(z), u, env)[0:8]

    z0 = np.array([g.X[IU], 0.0, g.X[IW], 0.0, g.X[ITHE], g.X[ITHPC], 0.0, 0.0])
    sol = least_squares(resid, z0, xtol=1e-14, ftol=1e-14, gtol=1e-14)
    res = float(np.max(np.abs(sol.fun)))
    if res > 1e-6:
        raise TrimError(f"no steady turn found for delta_r {delta_r} (residual {res:.2e})")
    return _report(model, state(sol.x), u, alt_msl_m, res)


def forward_speed(tr: Trim) -> float:
    """The canopy's body-axis velocity u_c of a trim (the speed the paper's speed loop holds)."""
    return float(tr.X[IU])


def trim_forward_speed(model: Model, forward_speed_m_s: float, alt_msl_m: float = 0.0,
                       max_brake: float | None = None, tol: float = 1e-9) -> Trim:
    """Powered level flight at a canopy body-axis velocity u_c: solves for the airspeed.

    u_c = V cos(alpha) cos(beta), and alpha changes with the trim, so the
    airspeed is found by a secant iteration on :func:`trim_level` (u_c grows
    monotonically with V over the flyable range).
    """
    U = float(forward_speed_m_s)
    if not (math.isfinite(U) and U > 0):
        raise TrimError(f"forward speed must be a positive number, got {forward_speed_m_s}")
    V0 = U / math.cos(math.radians(15.0))
    t0 = trim_level(model, V0, alt_msl_m, max_brake)
    f0 = forward_speed(t0) - U
    V1 = V0 - f0 / max(math.cos(math.radians(t0.alpha_deg)), 0.5)
    for _ in range(30):
        t1 = trim_level(model, V1, alt_msl_m, max_brake)
        f1 = forward_speed(t1) - U
        if abs(f1) < tol:
            return t1
        if f1 == f0:
            break
        V0, f0, V1 = V1, f1, V1 - f1 * (V1 - V0) / (f1 - f0)
    raise TrimError(f"no level flight found at forward speed {U} m/s")
