"""Calibration of the unknown coefficients to the paper's trim, Appendix 2 matrices and Table 1.

The paper does not print its aerodynamic derivatives, inertias, l_c, l_p,
b_p, k, c, k_m, c_m or apparent mass.  This module fits them:

1. ``l_c`` and ``l_p`` follow from the printed T (see docs/paper-notes.md): they are
   fixed, not fitted.
2. The trim is imposed exactly at :data:`ppg_sitl.analysis.paper.TRIM_STATE`: for any
   candidate set of the other parameters, the four non-trivial trim equations
   of section 3.1 are affine in (C_L0, C_D0, C_m0, payload C_D S) and are
   solved for them, so every candidate flies the published trim.
3. The other parameters minimise, by non-linear least squares, the relative
   error of every dynamic entry of A_long, B_long, A_lat, B_lat (the rows of
   eq. 39-40 that are not kinematics) and of the Table 1 eigenvalues
   (natural frequency and damping), with a weak prior pulling each parameter
   towards its physical estimate (geometry-based inertias and the
   Lissaman-Brown apparent mass) so that directions the data cannot see stay
   physical.

``ppg-sitl calibrate`` runs this from the initial guesses in the vehicle
file and writes the calibrated vehicle YAML; the run is deterministic.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from ppg_sitl.analysis.linear import LAT_IDX, LONG_IDX, jacobians
from ppg_sitl.analysis.paper import TRIM_STATE, matrices, table1
from ppg_sitl.config.schema import to_mapping
from ppg_sitl.config.vehicle import Vehicle, vehicle_from_mapping
from ppg_sitl.model import packing as pk
from ppg_sitl.model.apparent_mass import lissaman_brown
from ppg_sitl.model.dynamics import N_STATE, derivatives


@dataclass(frozen=True)
class Free:
    name: str          # dotted path in the vehicle mapping, or 'apparent_mass.k' for a scale
    index: int         # slot in P
    log: bool          # fit log(value) (positive quantities)
    prior: float       # physical estimate (in value units)
    sigma: float       # prior width in fitted units (log units when log)


def _state_at_trim() -> np.ndarray:
    V = TRIM_STATE["airspeed_m_s"]
    a = TRIM_STATE["alpha_rad"]
    X = np.zeros(N_STATE)
    X[0] = V * math.cos(a)
    X[2] = V * math.sin(a)
    X[8] = TRIM_STATE["theta_pc_rad"]
    X[11] = TRIM_STATE["theta_c_rad"]
    return X


def free_parameters(vehicle: Vehicle) -> list[Free]:
    """The fitted parameters with their priors (physical estimates)."""
    g, m = vehicle.geometry, vehicle.mass
    b, c = g.span_m, g.chord_m
    A, B, C, IA, IB, IC = lissaman_brown(b, c, g.thickness_ratio, g.arc_height_m, pk.RHO0)
    air = pk.RHO0 * m.enclosed_air_volume_m3
    # a thin arched shell plus the air it holds: about m b^2 / 12 in roll and yaw
    Jc_roll = (m.canopy_kg + air) * b * b / 12.0
    Jc_pitch = (m.canopy_kg + air) * c * c / 12.0
    lin = [
        ("aerodynamics.C_L_alpha", pk.CLA, 2.5, 2.0), ("aerodynamics.C_L_alphadot", pk.CLAD, 0.0, 2.0),
        ("aerodynamics.C_L_q", pk.CLQ, 0.0, 3.0), ("aerodynamics.C_L_de", pk.CLDE, 0.3, 3.0),
        ("aerodynamics.C_D_alpha2", pk.CDA2, 0.5, 2.0), ("aerodynamics.C_D_de", pk.CDDE, 0.3, 3.0),
        ("aerodynamics.C_m_alpha", pk.CMA, -0.3, 2.0), ("aerodynamics.C_m_q", pk.CMQ, -1.0, 5.0),
        ("aerodynamics.C_m_de", pk.CMDE, 0.1, 3.0),
        ("aerodynamics.C_Y_beta", pk.CYB, -0.2, 2.0), ("aerodynamics.C_Y_p", pk.CYP, 0.0, 2.0),
        ("aerodynamics.C_Y_r", pk.CYR, 0.0, 2.0), ("aerodynamics.C_Y_dr", pk.CYDR, 0.0, 2.0),
        ("aerodynamics.C_l_beta", pk.ClB, -0.05, 2.0), ("aerodynamics.C_l_p", pk.ClP, -0.3, 3.0),
        ("aerodynamics.C_l_r", pk.ClR, 0.05, 3.0), ("aerodynamics.C_l_dr", pk.ClDR, 0.0, 3.0),
        ("aerodynamics.C_n_beta", pk.CNB, 0.05, 2.0), ("aerodynamics.C_n_p", pk.CNP, -0.05, 5.0),
        ("aerodynamics.C_n_r", pk.CNR, -0.2, 5.0), ("aerodynamics.C_n_dr", pk.CNDR, 0.05, 5.0),
        ("mass.canopy_inertia.xz", pk.J_C + 2, 0.0, 20.0),
    ]
    logs = [
        ("mass.canopy_inertia.xx", pk.J_C + 0, Jc_roll, 1.0),
        ("mass.canopy_inertia.yy", pk.J_C + 4, Jc_pitch, 1.0),
        ("mass.canopy_inertia.zz", pk.J_C + 8, Jc_roll + Jc_pitch, 1.0),
        ("mass.payload_inertia.xx", pk.J_P + 0, 10.0, 1.0),
        ("mass.payload_inertia.yy", pk.J_P + 4, 10.0, 1.0),
        ("mass.payload_inertia.zz", pk.J_P + 8, 5.0, 1.0),
        ("apparent_mass.A", pk.A_AM + 0, A, 1.0),
        ("apparent_mass.B", pk.A_AM + 7, B, 1.0),
        ("apparent_mass.C", pk.A_AM + 14, C, 1.0),
        ("apparent_mass.IA", pk.A_AM + 21, IA, 1.0),
        ("apparent_mass.IB", pk.A_AM + 28, IB, 1.0),
        ("apparent_mass.IC", pk.A_AM + 35, IC, 1.0),
        ("mass.enclosed_air_volume_m3", pk.V_AIR, m.enclosed_air_volume_m3, 0.5),
        ("geometry.b_p_m", pk.B_P, 0.45, 0.5),
        ("joints.k", pk.K_YAW, 0.15, 2.0),
        ("joints.c", pk.C_YAW, 2.0, 2.0),
        ("joints.k_m", pk.K_M, 50.0, 3.0),
        ("joints.c_m", pk.C_M, 20.0, 3.0),
    ]
    out = [Free(n, i, False, p, s) for n, i, p, s in lin]
    out += [Free(n, i, True, p, s) for n, i, p, s in logs]
    return out


TRIM_SOLVED = [("aerodynamics.C_L0", pk.CL0), ("aerodynamics.C_D0", pk.CD0),
               ("aerodynamics.C_m0", pk.CM0), ("aerodynamics.payload_drag_area_m2", pk.CDS_P)]
_TRIM_ROWS = [0, 2, 4, 6]


class Calibration:
    """Residuals of a parameter vector against the published figures."""

    def __init__(self, vehicle: Vehicle, prior_weight: float = 0.05, eigen_tol: float = 0.002):
        self.vehicle = vehicle
        self.P0 = pk.pack(vehicle)
        self.free = free_parameters(vehicle)
        self.prior_weight = prior_weight
        self.eigen_tol = eigen_tol
        self.X = _state_at_trim()
        self.env = np.array([pk.RHO0, 0, 0, 0, 0, 0, 0], float)
        self.extra = np.zeros(12)
        self.u0 = np.zeros(3)
        ref = matrices()
        self.A_long, self.B_long = ref["A_long"], ref["B_long"]
        self.A_lat, self.B_lat = ref["A_lat"], ref["B_lat"]
        self.modes = [m for m in table1() if not (m["name"] == "first-order" and m["eigenvalue"] == 0)]

    # --- parameter vector <-> P ------------------------------------------
    def theta0(self) -> np.ndarray:
        out = []
        for f in self.free:
            v = self.P0[f.index]
            if f.index == pk.J_C + 2:
                v = -v  # the slot holds -xz
            out.append(math.log(v) if f.log else v)
        return np.array(out)

    def P_of(self, theta) -> np.ndarray:
        P = self.P0.copy()
        for f, t in zip(self.free, theta):
            v = math.exp(t) if f.log else t
            P[f.index] = v
            if f.index == pk.J_C + 2:       # product of inertia enters as -xz symmetrically
                P[pk.J_C + 2] = -v
                P[pk.J_C + 6] = -v
        self._solve_trim(P)
        return P

    def _f(self, P, X, u):
        return derivatives(X, u, self.env, P, self.extra)

    def _solve_trim(self, P) -> None:
        """Impose the published trim: solve the affine trim equations for C_L0, C_D0, C_m0, CDS_p."""
        for _, i in TRIM_SOLVED:
            P[i] = 0.0
        f0 = self._f(P, self.X, self.u0)[_TRIM_ROWS]
        M = np.zeros((4, 4))
        for j, (_, i) in enumerate(TRIM_SOLVED):
            P[i] = 1.0
            M[:, j] = self._f(P, self.X, self.u0)[_TRIM_ROWS] - f0
            P[i] = 0.0
        sol = np.linalg.solve(M, -f0)
        for (_, i), v in zip(TRIM_SOLVED, sol):
            P[i] = v

    def linear(self, P, rel_step: float = 1e-6):
        """A (13x13), B (13x3, paper inputs) at the imposed trim."""
        return jacobians(lambda X, u: self._f(P, X, u), self.X, np.zeros(3), rel_step,
                         u_steps=(1.0, 1e-6, 1e-6))

    def blocks(self, P):
        A, B = self.linear(P)
        lon = (A[np.ix_(LONG_IDX, LONG_IDX)], B[np.ix_(LONG_IDX, [0, 1])])
        lat = (A[np.ix_(LAT_IDX, LAT_IDX)], B[np.ix_(LAT_IDX, [2])])
        return lon, lat

    # --- residuals ---------------------------------------------------------
    @staticmethod
    def _entry_residuals(M, R, rows):
        out = []
        for i in rows:
            scale = 0.1 * math.sqrt(np.mean(R[i] ** 2)) + 1e-12
            out.append((M[i] - R[i]) / (np.abs(R[i]) + scale))
        return np.concatenate(out)

    def eigen_residuals(self, lon, lat, tol: float = 0.01):
        """Smooth, assignment-free residuals that vanish when every Table 1 eigenvalue is one of A's.

        For each published eigenvalue l_j the characteristic polynomial of the
        model, det(l_j I - A), is divided by prod_(i != j) (l_j - l_i) over the
        published set: near a match this is the model eigenvalue's offset from
        l_j.  It is made relative to |l_j| and divided by ``tol``.
        """
        out = []
        for blk, A in (("longitudinal", lon[0]), ("lateral", lat[0])):
            ref = []
            for m in table1():
                if m["block"] != blk:
                    continue
                lam = m["eigenvalue"]
                ref.append(lam)
                if lam.imag != 0:
                    ref.append(lam.conjugate())
            ref = np.array(ref)
            n = A.shape[0]
            for j, lj in enumerate(ref):
                if lj.imag < 0 or lj == 0:
                    continue
                others = np.delete(ref, j)
                p = np.linalg.det(lj * np.eye(n) - A) / np.prod(lj - others)
                rel = p / abs(lj) / tol
                out.extend([rel.real, rel.imag])
        return np.array(out, float)

    def residuals(self, theta):
        P = self.P_of(theta)
        lon, lat = self.blocks(P)
        r = [
            self._entry_residuals(lon[0], self.A_long, [0, 1, 2, 4]),
            self._entry_residuals(lon[1], self.B_long, [0, 1, 2, 4]),
            self._entry_residuals(lat[0][:, :6], self.A_lat[:, :6], [0, 1, 2, 4]),
            self._entry_residuals(lat[1], self.B_lat, [0, 1, 2, 4]),
            self.eigen_residuals(lon, lat, self.eigen_tol),
        ]
        prior = [(t - (math.log(f.prior) if f.log else f.prior)) / f.sigma for f, t in zip(self.free, theta)]
        r.append(self.prior_weight * np.array(prior))
        # the drag coefficients solved for trim must be physical (C_D0 >= 0.02, CDS_p >= 0)
        r.append(np.array([max(0.0, -P[pk.CDS_P]) * 100.0, max(0.0, 0.02 - P[pk.CD0]) * 300.0]))
        return np.concatenate(r)

    # --- result ------------------------------------------------------------
    def vehicle_of(self, theta) -> Vehicle:
        """The calibrated vehicle: fitted values written back into the file's sections."""
        P = self.P_of(theta)
        data = to_mapping(self.vehicle)
        g = self.vehicle.geometry
        terms = lissaman_brown(g.span_m, g.chord_m, g.thickness_ratio, g.arc_height_m, pk.RHO0)
        am_idx = {"A": 0, "B": 1, "C": 2, "IA": 3, "IB": 4, "IC": 5}
        st = list(data["apparent_mass"]["scale_translation"])
        sr = list(data["apparent_mass"]["scale_rotation"])
        for f in self.free:
            v = float(P[f.index])
            if f.index == pk.J_C + 2:
                v = -v
            if f.name.startswith("apparent_mass."):
                key = f.name.split(".")[1]
                i = am_idx[key]
                s = v / terms[i]
                (st if i < 3 else sr)[i % 3] = s
                continue
            _set(data, f.name, v)
        for name, i in TRIM_SOLVED:
            _set(data, name, float(P[i]))
        data["apparent_mass"]["scale_translation"] = st
        data["apparent_mass"]["scale_rotation"] = sr
        return vehicle_from_mapping(data, source="calibration")


def _set(data: dict, dotted: str, value: float) -> None:
    keys = dotted.split(".")
    d = data
    for k in keys[:-1]:
        d = d[k]
    d[keys[-1]] = value


STAGES = (0.05, 0.002)  # eigenvalue tolerance: first the matrices lead, then Table 1 is enforced
#: continuation of the robust fit: (prior weight as a multiple of the final one, eigenvalue
#: tolerance).  Strong priors first make the problem nearly convex around the physical
#: estimates (every start lands in the same place); relaxing them step by step tracks that
#: minimum to the data's weight; the last stage enforces Table 1.
CONTINUATION = ((20.0, 0.05), (4.0, 0.05), (1.0, 0.05), (1.0, 0.002))


def _lsq_options(max_nfev, verbose):
    # the residuals are themselves central differences (rel. step 1e-6): a Jacobian step well
    # above their round-off keeps the fit's path independent of the last bits of the model
    return dict(method="trf", x_scale=1.0, max_nfev=max_nfev, verbose=verbose, xtol=1e-10,
                ftol=1e-10, jac="3-point", diff_step=1e-5)


def calibrate(vehicle: Vehicle, max_nfev: int = 1500, verbose: int = 0, prior_weight: float = 0.05,
              stages=STAGES, robust: bool = True, progress=None):
    """Fit the free parameters of ``vehicle`` to the paper. Returns (calibrated vehicle, report dict).

    Deterministic: the same initial vehicle gives the same result.  ``robust`` (default): the
    shared fitting core (:func:`ppg_sitl.analysis.fitcore.fit_robust`) runs the
    :data:`CONTINUATION` from two starts, the vehicle file's values and the physical priors
    (geometry-based inertias, Lissaman-Brown apparent mass), and keeps the lower final cost;
    the result does not depend on the file's first guesses.  Otherwise one least-squares fit
    per entry of ``stages`` (the eigenvalue tolerance), each from where the previous ended.
    The report holds each stage's cost and the identifiability of every parameter
    (:func:`identifiability_report`).
    """
    report = {"stages": []}
    opts = _lsq_options(max_nfev, verbose)
    if robust:
        from ppg_sitl.analysis.fitcore import fit_robust

        cals = [Calibration(vehicle, prior_weight=prior_weight * f, eigen_tol=tol)
                for f, tol in CONTINUATION]
        cal = cals[-1]
        prior = np.array([math.log(f.prior) if f.log else f.prior for f in cal.free])
        fit = fit_robust([c.residuals for c in cals], [cal.theta0(), prior], keep=2,
                         progress=progress, **opts)
        th = fit.x
        for (f, tol), st in zip(CONTINUATION, fit.stages):
            report["stages"].append({"eigen_tol": tol, "prior_weight": prior_weight * f, **st})
        report["start"] = ("vehicle file", "priors")[fit.start]
        report["screened"] = {"vehicle file": fit.screened[0], "priors": fit.screened[1]}
        jac = fit.result.jac
    else:
        th = None
        for tol in stages:
            cal = Calibration(vehicle, prior_weight=prior_weight, eigen_tol=tol)
            th0 = cal.theta0() if th is None else th
            sol = least_squares(cal.residuals, th0, **opts)
            th = sol.x
            report["stages"].append({"eigen_tol": tol, "prior_weight": prior_weight,
                                     "cost": float(sol.cost), "nfev": int(sol.nfev),
                                     "message": sol.message})
        jac = sol.jac
    report["identifiability"] = identifiability_report(cal, th, jac)
    report["fit"] = fit_quality(cal, th)
    veh = cal.vehicle_of(th)
    return veh, report


def fit_quality(cal: Calibration, theta) -> dict:
    """Relative errors of the calibrated model against the paper: ||M - M_paper|| / ||M_paper||
    (Frobenius, the dynamic rows and the fitted columns) of A_long, B_long, A_lat, B_lat."""
    P = cal.P_of(theta)
    lon, lat = cal.blocks(P)
    out = {}
    for name, M, R in (("A_long", lon[0], cal.A_long), ("B_long", lon[1], cal.B_long),
                       ("A_lat", lat[0][:, :6], cal.A_lat[:, :6]), ("B_lat", lat[1], cal.B_lat)):
        rows = [0, 1, 2, 4]
        out[name] = float(np.linalg.norm(M[rows] - R[rows]) / np.linalg.norm(R[rows]))
    r = cal.residuals(theta)
    out["cost"] = float(0.5 * r @ r)
    return out


def identifiability_report(cal: Calibration, theta, jac) -> dict:
    """Each fitted parameter's uncertainty, the strong correlations and the flat directions,
    from the Jacobian of the final stage at the solution (:func:`fitcore.identifiability`).

    Sigmas are in the fitted units: log-fitted (positive) parameters' sigma is relative (0.1 =
    10 %).  The scale s^2 is the reduced misfit of the published figures (not a noise level),
    so the sigmas are the parameter changes that the figures' residual mismatch would allow.
    """
    from ppg_sitl.analysis.fitcore import identifiability

    names = [f.name for f in cal.free]
    k = len(names)
    J = np.asarray(jac)[: -(k + 2)]     # without the prior rows and the two drag penalties
    r = cal.residuals(theta)[: -(k + 2)]
    W = np.array([cal.prior_weight / f.sigma for f in cal.free])
    idf = identifiability(J, r, names, prior_weight=W, flat_rcond=1e-6)
    out = idf.to_json()
    for f, t in zip(cal.free, theta):
        d = out["parameters"][f.name]
        d["value"] = float(math.exp(t) if f.log else t)
        d["fitted"] = "log" if f.log else "linear"
        d["held_by_prior"] = f.name in idf.weak
    return out


def format_identifiability(rep: dict, max_rows: int = 60) -> str:
    """The identifiability report as text (calibrate's output)."""
    lines = ["parameter                           value        sigma   (log: relative)"]
    for name, d in list(rep["parameters"].items())[:max_rows]:
        mark = "  held by its prior" if d.get("held_by_prior") else ""
        lines.append(f"  {name:32s} {d['value']:11.5g}  {d['sigma']:9.3g} {d['fitted'][:3]}{mark}")
    if rep["correlations"]:
        lines.append("strong correlations (|rho| >= 0.9):")
        for c in rep["correlations"][:12]:
            lines.append(f"  {c['a']} ~ {c['b']}: {c['rho']:+.3f}")
    lines.append(f"flat directions (J^T J eigenvalue < 1e-6 of the largest; condition "
                 f"{rep['condition']:.3g}):")
    if not rep["flat_directions"]:
        lines.append("  none")
    for fd in rep["flat_directions"]:
        comp = ", ".join(f"{v:+.2f} {n}" for n, v in fd["direction"].items())
        lines.append(f"  {fd['relative_eigenvalue']:.2e}: {comp}")
    return "\n".join(lines)
