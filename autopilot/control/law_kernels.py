"""The hybrid control law's step as compiled kernels over N vehicles (docs/control-law.md).

The single implementation of the planar law's equations: the kinematic laws CB / BB (paper
eq. 8 / 11, with the shunting model of eq. 7 stepped exactly, autopilot/control/shunting.py),
V_c_dot (``analytic``: the chain rule of the law; ``filtered``: a low-pass of the difference of
successive V_c), the dynamic laws SMC / SAT / BSMC (sliding surface eq. 12, equivalent control
eq. 16, switching term eq. chat / sat / 18), the soft start, the conditional anti-windup and
the three sources of V_a_dot (``estimate``, ``model``, ``filtered``). The classes of
kinematic.py, dynamic.py and hybrid.py are the Python wrappers: they validate, shape the inputs
and hand out views of the output block; autopilot/jit.py compiles these kernels with numba, or
runs them as plain Python (the same code, the same values).

Frames and units: NED pose ``eta = (x, y, psi)`` (m, m, rad), body FRD velocity
``nu = (u, v, r)`` (m/s, m/s, rad/s), body wrench ``tau = (X, Y, N)`` (N, N, N m); SI throughout.

Data layout. Every input vector is a flat C-ordered float64 array of 3 R values (R rows of
(x, y, z)); R is either N (one row per vehicle) or 1 (one row shared by all: a reference for a
whole batch). The outputs go to one block ``out`` of shape ``(ROWS N, 3)`` (a ``(ROWS, N, 3)``
block seen as rows of 3: row ``j`` of vehicle ``i`` is ``out[j N + i]``): rows ``VC`` ..
``L_DYN`` are what the step hands out (V_c, tau and the internals), rows ``KIN_STATE`` (3 rows:
L, previous V_c, filtered V_c_dot) and ``DYN_STATE`` (5 rows: integral, tau, previous nu,
filtered V_a_dot, L_4) the state after the step, which the wrappers keep privately (and commit
only when the step succeeds). The state before the step is read from ``kin_old`` (3 N, 3) and
``dyn_old`` (5 N, 3), laid out alike; the kernels never write to their inputs. A row a law does
not use (L for CB, L_4 for SMC and SAT, the filter memories while a filter is off) is not
written.

Parameters: ``kp`` (``KP_*``) for the kinematic law, ``dp`` (``DP_*``; its first
``N_PARAMS`` entries are autopilot/vehicle/kernels.py's model parameters) for the dynamic law,
built by the wrappers from the validated gains. ``flags`` (``F_*``) say what the step has: a
filter memory, a previous dynamic step, the estimator's acceleration, the allocator's achieved
wrench, a hydrodynamic force computed by the caller (a model other than ``VehicleModel``).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from autopilot.control.shunting import shunting_derivative, shunting_exact
from autopilot.jit import ENABLED, jit
from autopilot.vehicle.kernels import N_PARAMS, hydrodynamic, wrap_angle

Array = NDArray[np.float64]

# -- rows of the output block -----------------------------------------------------------------
VC, TAU, E_NED, L_KIN, VC_DOT = 0, 1, 2, 3, 4
S, E_VEL, E_VEL_DOT, INTEGRAL, TAU_EQ, TAU_RAW = 5, 6, 7, 8, 9, 10
TAU_FF, TAU_ACCEL, TAU_E, TAU_HYDRO, TAU_SWITCH, L_DYN = 11, 12, 13, 14, 15, 16
N_OUT = 17
KIN_STATE = 17   # L, previous V_c, filtered V_c_dot
N_KIN_STATE = 3
DYN_STATE = 20   # integral of e, tau sent, previous nu, filtered V_a_dot, L_4
N_DYN_STATE = 5
ROWS = 25

# -- kinematic parameters kp ------------------------------------------------------------------
KP_KA, KP_KB, KP_BIO, KP_FILTERED, KP_TC = 0, 1, 2, 3, 4
KP_A, KP_B, KP_D = 5, 8, 11   # 3 each: BB's shunting model
N_KP = 14

# -- dynamic parameters dp (after the model's N_PARAMS) ---------------------------------------
DP_M = N_PARAMS              # M's diagonal (kg, kg, kg m^2)
DP_TWO_GAMMA = DP_M + 3      # 2 Gamma
DP_GAMMA_SQ = DP_M + 6       # Gamma^2
DP_EQ_GAIN = DP_M + 9        # k_s / (2 Gamma)
DP_HALF_GAMMA = DP_M + 12    # Gamma / 2
DP_FF = DP_M + 15            # M (1 + k_s / (2 Gamma))
DP_ACCEL = DP_M + 18         # -M k_s / (2 Gamma)
DP_E_GAIN = DP_M + 21        # M Gamma / 2
DP_SW1 = DP_M + 24           # SMC: k; SAT: k_sat; BSMC: A_4
DP_SW2 = DP_M + 27           # SAT: -limit; BSMC: B_4
DP_SW3 = DP_M + 30           # SAT: limit; BSMC: D_4
DP_KIND = DP_M + 33          # 0 SMC, 1 SAT, 2 BSMC
DP_SIGMA = DP_M + 34         # soft start (s; 0 = off)
DP_ACCEL_SOURCE = DP_M + 35  # 0 estimate, 1 model, 2 filtered
DP_ACCEL_TC = DP_M + 36      # s
DP_CONDITIONAL = DP_M + 37   # 1.0 conditional anti-windup, 0.0 off
DP_TOLERANCE = DP_M + 38
N_DP = DP_M + 39

SMC, SAT, BSMC = 0, 1, 2
ACCEL_ESTIMATE, ACCEL_MODEL, ACCEL_FILTERED = 0, 1, 2

# -- flags ------------------------------------------------------------------------------------
F_FILTER = 1       # the V_c_dot filter has a memory (a "filtered" step happened since reset)
F_STARTED = 2      # the dynamic law has stepped since reset (previous tau, integral, ...)
F_NU_DOT = 4       # nu_dot holds the estimator's acceleration (accel_source "estimate")
F_ACHIEVED = 8     # achieved holds the wrench the allocator achieved for the previous command
F_HYDRO = 16       # hydro holds C(nu) nu + D(nu) nu computed by the caller
F_ACCEL = 32       # the V_a_dot filter has a memory (the previous step was a "filtered" one)

@jit
def _row(x: Array, i: int) -> int:
    """Offset of vehicle i's row in the flat input x (its only row when x holds one)."""
    return 3 * i if x.shape[0] > 3 else 0


@jit
def _vec3(p: Array, offset: int) -> tuple[float, float, float]:
    """``p[offset:offset + 3]`` as a tuple (local values)."""
    return p[offset], p[offset + 1], p[offset + 2]


@jit
def _all_finite(x: Array) -> bool:
    for j in range(x.shape[0]):  # noqa: SIM110 (a loop numba compiles)
        if not math.isfinite(x[j]):
            return False
    return True


@jit
def _kinematic_rows(kp: Array, eta: Array, nu: Array, r_eta: Array, r_dot: Array,
                    r_ddot: Array, dt: float, flags: int, old: Array, out: Array) -> None:
    """The kinematic law (eq. 8 / 11) and V_c_dot of every vehicle i, into out's rows VC,
    VC_DOT, E_NED, L_KIN (BB) and KIN_STATE (module docstring). The loop over the vehicles is
    inside: a call per vehicle would pay numba's reference counting of every array argument."""
    k_a, k_b, tc = kp[KP_KA], kp[KP_KB], kp[KP_TC]  # local values, read once (see _dynamic_rows)
    bio = kp[KP_BIO] != 0.0
    filtered = kp[KP_FILTERED] != 0.0
    A, B, D = _vec3(kp, KP_A), _vec3(kp, KP_B), _vec3(kp, KP_D)
    n = out.shape[0] // ROWS
    for i in range(n):  # pass 1: the error and BB's neurons
        a, b = _row(eta, i), _row(r_eta, i)
        psi = eta[a + 2]
        psi_r = r_eta[b + 2]
        # e = eta_r - eta (NED), the heading error wrapped
        e0 = r_eta[b] - eta[a]
        e1 = r_eta[b + 1] - eta[a + 1]
        e_psi = wrap_angle(psi_r - psi)
        out[E_NED * n + i, 0] = e0
        out[E_NED * n + i, 1] = e1
        out[E_NED * n + i, 2] = e_psi
        if bio:  # BB: q = L, each neuron stepped exactly over dt with the current error held (eq. 7)
            q1 = shunting_exact(old[i, 0], e0, A[0], B[0], D[0], dt)
            q2 = shunting_exact(old[i, 1], e1, A[1], B[1], D[1], dt)
            q3 = shunting_exact(old[i, 2], e_psi, A[2], B[2], D[2], dt)
            out[L_KIN * n + i, 0] = q1
            out[L_KIN * n + i, 1] = q2
            out[L_KIN * n + i, 2] = q3
            out[KIN_STATE * n + i, 0] = q1
            out[KIN_STATE * n + i, 1] = q2
            out[KIN_STATE * n + i, 2] = q3
    for i in range(n):  # pass 2: V_c and V_c_dot (two short chains run faster than one long)
        a, b, c, d = _row(eta, i), _row(r_eta, i), _row(r_dot, i), _row(nu, i)
        psi = eta[a + 2]
        psi_r = r_eta[b + 2]
        e0, e1, e_psi = out[E_NED * n + i, 0], out[E_NED * n + i, 1], out[E_NED * n + i, 2]
        if bio:
            q1, q2, q3 = out[L_KIN * n + i, 0], out[L_KIN * n + i, 1], out[L_KIN * n + i, 2]
        else:    # CB: q = e (no L: rows L_KIN and L not written)
            q1, q2, q3 = e0, e1, e_psi
        cp, sp = math.cos(psi), math.sin(psi)
        ce, se = math.cos(e_psi), math.sin(e_psi)
        cr, sr = math.cos(psi_r), math.sin(psi_r)
        xd, yd, r_r = r_dot[c], r_dot[c + 1], r_dot[c + 2]
        # V_r = J(psi_r)^T eta_r_dot, and R(e_psi) V_r
        u_r = cr * xd + sr * yd
        v_r = -sr * xd + cr * yd
        ref_u = u_r * ce - v_r * se
        ref_v = u_r * se + v_r * ce
        vc0 = k_a * (q1 * cp + q2 * sp) + ref_u
        vc1 = k_a * (-q1 * sp + q2 * cp) + ref_v
        vc2 = r_r + k_b * q3
        out[VC * n + i, 0] = vc0
        out[VC * n + i, 1] = vc1
        out[VC * n + i, 2] = vc2

        if filtered:  # low-pass of the difference of successive V_c; 0 after reset
            if flags & F_FILTER:
                alpha = dt / (tc + dt)
                vd0 = old[2 * n + i, 0] + alpha * ((vc0 - old[n + i, 0]) / dt - old[2 * n + i, 0])
                vd1 = old[2 * n + i, 1] + alpha * ((vc1 - old[n + i, 1]) / dt - old[2 * n + i, 1])
                vd2 = old[2 * n + i, 2] + alpha * ((vc2 - old[n + i, 2]) / dt - old[2 * n + i, 2])
            else:
                vd0 = vd1 = vd2 = 0.0
            out[(KIN_STATE + 1) * n + i, 0] = vc0
            out[(KIN_STATE + 1) * n + i, 1] = vc1
            out[(KIN_STATE + 1) * n + i, 2] = vc2
            out[(KIN_STATE + 2) * n + i, 0] = vd0
            out[(KIN_STATE + 2) * n + i, 1] = vd1
            out[(KIN_STATE + 2) * n + i, 2] = vd2
        else:  # analytic: the chain rule of the law, psi_dot = r; the filter memory carried over
            u, v, r = nu[d], nu[d + 1], nu[d + 2]
            if bio:  # L_dot from the ODE at the new L and the current error
                q1d = shunting_derivative(q1, e0, A[0], B[0], D[0])
                q2d = shunting_derivative(q2, e1, A[1], B[1], D[1])
                q3d = shunting_derivative(q3, e_psi, A[2], B[2], D[2])
            else:    # e_dot = eta_r_dot - J(psi) nu
                q1d = xd - (cp * u - sp * v)
                q2d = yd - (sp * u + cp * v)
                q3d = r_r - r
            f = _row(r_ddot, i)
            xdd, ydd, psi_r_ddot = r_ddot[f], r_ddot[f + 1], r_ddot[f + 2]
            u_r_dot = cr * xdd + sr * ydd + r_r * v_r
            v_r_dot = -sr * xdd + cr * ydd - r_r * u_r
            e_psi_dot = r_r - r
            vd0 = (k_a * (q1d * cp + q2d * sp + r * (-q1 * sp + q2 * cp))
                   + u_r_dot * ce - v_r_dot * se - e_psi_dot * ref_v)
            vd1 = (k_a * (-q1d * sp + q2d * cp - r * (q1 * cp + q2 * sp))
                   + u_r_dot * se + v_r_dot * ce + e_psi_dot * ref_u)
            vd2 = psi_r_ddot + k_b * q3d
            if flags & F_FILTER:  # (without a filter memory the rows are never read)
                for k in range(3):
                    out[(KIN_STATE + 1) * n + i, k] = old[n + i, k]
                    out[(KIN_STATE + 2) * n + i, k] = old[2 * n + i, k]
        out[VC_DOT * n + i, 0] = vd0
        out[VC_DOT * n + i, 1] = vd1
        out[VC_DOT * n + i, 2] = vd2


@jit
def _dynamic_rows(dp: Array, nu: Array, nu_dot: Array, achieved: Array, hydro: Array,
                  flags: int, dt: float, ramp: float, old: Array, out: Array) -> None:
    """The dynamic law of every vehicle i for the V_c, V_c_dot in out's rows VC, VC_DOT: e,
    V_a_dot, the integral with anti-windup, S (eq. 12), tau_eq (eq. 16), the switching term
    (eq. chat / sat / 18), tau_raw and tau = ramp tau_raw (``ramp`` the soft start's
    1 - exp(-t / sigma), or 1), into the rows TAU .. L_DYN and DYN_STATE. Two passes over the
    vehicles, each a shorter chain of dependent operations (about 1.3x faster than one long
    one: more vehicles in flight)."""
    # The parameters as local values, read once (the compiler cannot know that out does not
    # overlap dp, so it would read them again after every store).
    started = (flags & F_STARTED) != 0
    has_achieved = (flags & F_ACHIEVED) != 0
    source = int(dp[DP_ACCEL_SOURCE])
    kind = int(dp[DP_KIND])
    conditional = dp[DP_CONDITIONAL] != 0.0 and has_achieved and started
    tol = dp[DP_TOLERANCE]
    alpha = dt / (dp[DP_ACCEL_TC] + dt)
    soft = dp[DP_SIGMA] > 0.0
    Ms, two_gamma, gamma_sq = _vec3(dp, DP_M), _vec3(dp, DP_TWO_GAMMA), _vec3(dp, DP_GAMMA_SQ)
    eq_gain, half_gamma = _vec3(dp, DP_EQ_GAIN), _vec3(dp, DP_HALF_GAMMA)
    ff_gain, accel_gain, e_gain = _vec3(dp, DP_FF), _vec3(dp, DP_ACCEL), _vec3(dp, DP_E_GAIN)
    sw1, sw2, sw3 = _vec3(dp, DP_SW1), _vec3(dp, DP_SW2), _vec3(dp, DP_SW3)
    n = out.shape[0] // ROWS
    for i in range(n):  # pass 1: e, V_a_dot, the integral, S and tau_eq
        a = _row(nu, i)
        u, v, r = nu[a], nu[a + 1], nu[a + 2]
        if flags & F_HYDRO:
            h = _row(hydro, i)
            hx, hy, hz = hydro[h], hydro[h + 1], hydro[h + 2]
        else:  # C(V_a) V_a + D(V_a) V_a of the vehicle model (autopilot/vehicle/kernels.py)
            hx, hy, hz = hydrodynamic(dp, u, v, r)  # dp starts with its parameters
        hs = (hx, hy, hz)
        g = _row(achieved, i)
        nd = _row(nu_dot, i)
        for k in range(3):
            nu_k = nu[a + k]
            hk = hs[k]
            M = Ms[k]
            e = out[VC * n + i, k] - nu_k
            vc_dot = out[VC_DOT * n + i, k]
            # V_a_dot by accel_source
            if source == ACCEL_FILTERED:  # low-pass of the velocity's difference, 0 after reset
                if started:  # the filter's memory is 0 after a step with another source
                    acc = old[3 * n + i, k] if flags & F_ACCEL else 0.0
                    va = acc + alpha * ((nu_k - old[2 * n + i, k]) / dt - acc)
                else:
                    va = 0.0
            elif source == ACCEL_ESTIMATE and (flags & F_NU_DOT):
                va = nu_dot[nd + k]
            elif has_achieved:  # the model with the wrench acting now: the allocator's achieved ...
                va = (achieved[g + k] - hk) / M
            elif started:       # ... else the previous command ...
                va = (old[n + i, k] - hk) / M
            else:               # ... and no wrench at engage
                va = -hk / M
            e_dot = vc_dot - va
            increment = e * dt
            if conditional:  # frozen on an axis the allocator fell short on, while e winds it up
                previous = old[n + i, k]
                shortfall = previous - achieved[g + k]
                if abs(shortfall) > tol * (1.0 + abs(previous)) and e * shortfall > 0.0:
                    increment = 0.0
            integral = (old[i, k] if started else 0.0) + increment
            s = e_dot + two_gamma[k] * e + gamma_sq[k] * integral
            tau_eq = M * (vc_dot + eq_gain[k] * e_dot + half_gamma[k] * e) + hk
            out[S * n + i, k] = s
            out[E_VEL * n + i, k] = e
            out[E_VEL_DOT * n + i, k] = e_dot
            out[INTEGRAL * n + i, k] = integral
            out[TAU_EQ * n + i, k] = tau_eq
            # tau_eq written out in V_c_dot, V_a_dot, e and C + D, then the switching term
            out[TAU_FF * n + i, k] = ff_gain[k] * vc_dot
            out[TAU_ACCEL * n + i, k] = accel_gain[k] * va
            out[TAU_E * n + i, k] = e_gain[k] * e
            out[TAU_HYDRO * n + i, k] = hk
            out[DYN_STATE * n + i, k] = integral
            out[(DYN_STATE + 2) * n + i, k] = nu_k
            if source == ACCEL_FILTERED:  # else the memory is 0 (F_ACCEL unset next step)
                out[(DYN_STATE + 3) * n + i, k] = va
    for i in range(n):  # pass 2: the switching term, tau_raw and the soft-started tau
        for k in range(3):
            s = out[S * n + i, k]
            L4 = 0.0
            if kind == SMC:    # k sgn(S)
                sign = 1.0 if s > 0.0 else (-1.0 if s < 0.0 else s * 0.0)
                term = sw1[k] * sign
            elif kind == SAT:  # clip(k_sat S, -limit, limit)
                term = min(max(sw1[k] * s, sw2[k]), sw3[k])
            else:              # L_4: the shunting model driven by S, stepped exactly over dt
                L4 = shunting_exact(old[4 * n + i, k] if started else 0.0, s, sw1[k], sw2[k], sw3[k], dt)
                term = L4
            tau_raw = out[TAU_EQ * n + i, k] + term
            tau = tau_raw * ramp if soft else tau_raw
            out[TAU * n + i, k] = tau
            out[TAU_RAW * n + i, k] = tau_raw
            out[TAU_SWITCH * n + i, k] = term
            out[(DYN_STATE + 1) * n + i, k] = tau
            if kind == BSMC:
                out[L_DYN * n + i, k] = L4
                out[(DYN_STATE + 4) * n + i, k] = L4


@jit
def _ramp(dp: Array, elapsed: float) -> float:
    """The soft start's factor 1 - exp(-t / sigma) at t = elapsed (s) since engage (1 when off)."""
    sigma = dp[DP_SIGMA]
    return 1.0 - math.exp(-elapsed / sigma) if sigma > 0.0 else 1.0


@jit
def kinematic_step(kp: Array, eta: Array, nu: Array, r_eta: Array, r_dot: Array, r_ddot: Array,
                   flags: int, dt: float, kin_old: Array, out: Array) -> int:
    """The kinematic law of N = out.shape[0] // ROWS vehicles over dt (s) into ``out`` (module
    docstring). Returns 0."""
    _kinematic_rows(kp, eta, nu, r_eta, r_dot, r_ddot, dt, flags, kin_old, out)
    return 0


@jit
def dynamic_step(dp: Array, nu: Array, vc: Array, vc_dot: Array, nu_dot: Array, achieved: Array,
                 hydro: Array, flags: int, dt: float, elapsed: float, dyn_old: Array,
                 out: Array) -> int:
    """The dynamic law of N = out.shape[0] // ROWS vehicles for the commands (vc, vc_dot) over dt (s),
    ``elapsed`` (s) the time since engage after this step, into ``out``. Returns 0."""
    n = out.shape[0] // ROWS
    for i in range(n):
        b = _row(vc, i)
        c = _row(vc_dot, i)
        for k in range(3):
            out[VC * n + i, k] = vc[b + k]
            out[VC_DOT * n + i, k] = vc_dot[c + k]
    _dynamic_rows(dp, nu, nu_dot, achieved, hydro, flags, dt, _ramp(dp, elapsed), dyn_old, out)
    return 0


@jit
def hybrid_step(kp: Array, dp: Array, eta: Array, nu: Array, nu_dot: Array, r_eta: Array,
                r_dot: Array, r_ddot: Array, achieved: Array, hydro: Array, flags: int, dt: float,
                elapsed: float, kin_old: Array, dyn_old: Array, out: Array) -> int:
    """The hybrid step (paper §3, Figure 2) of N = out.shape[0] // ROWS vehicles: the kinematic law,
    then the dynamic law on its V_c and V_c_dot, into ``out``. Checks its inputs first (eta,
    nu, the reference; nu_dot and achieved when flagged) and returns 1, having written nothing,
    when one holds a NaN or an infinity; else 0."""
    if not (_all_finite(eta) and _all_finite(nu) and _all_finite(r_eta) and _all_finite(r_dot)
            and _all_finite(r_ddot)):
        return 1
    if (flags & F_NU_DOT) and not _all_finite(nu_dot):
        return 1
    if (flags & F_ACHIEVED) and not _all_finite(achieved):
        return 1
    _kinematic_rows(kp, eta, nu, r_eta, r_dot, r_ddot, dt, flags, kin_old, out)
    _dynamic_rows(dp, nu, nu_dot, achieved, hydro, flags, dt, _ramp(dp, elapsed), dyn_old, out)
    return 0


# -- shaping the inputs -------------------------------------------------------------------------
NO_VECTOR: Array = np.zeros(3)
"""The placeholder of an absent input (its flag unset: the kernels never read it)."""


def flat_inputs(values: tuple[object, ...]) -> tuple[tuple[int, ...], list[Array]] | None:
    """The batch shape (leading axes) of ``values`` (vectors with a trailing axis of 3, or
    None) and each as a flat float64 array of 3 N or 3 values, in the kernels' layout; None when
    one has no trailing axis of 3 (the caller's checks then name it). Broadcasting follows
    numpy: a vector with more than one row that does not fill the batch shape is copied out."""
    flats: list[Array] = []
    shapes: list[tuple[int, ...] | None] = []
    for x in values:
        if x is None:
            flats.append(NO_VECTOR)
            shapes.append(None)
            continue
        a = np.asarray(x, dtype=np.float64)
        shape = a.shape
        if not shape or shape[-1] != 3:
            return None
        shapes.append(shape)
        flats.append(a if len(shape) == 1 else a.reshape(-1))
    present = [s for s in shapes if s is not None]
    full = present[0]
    if any(s != full for s in present):
        full = np.broadcast_shapes(*present)
        for j, s in enumerate(shapes):
            if s is not None and s != full and flats[j].shape[0] != 3:
                flats[j] = np.broadcast_to(flats[j].reshape(s), full).reshape(-1)
    return full[:-1], flats


def _usable(a: object) -> object:
    """``a`` as the compiled kernels take it: a number as it is, an array as a C-ordered,
    writable float64 array (copied when it is not one)."""
    if isinstance(a, (int, float)):
        return a
    if isinstance(a, np.ndarray) and (a.flags.c_contiguous and a.flags.writeable
                                      and a.flags.aligned and a.dtype == np.float64):
        return a
    return np.array(a, dtype=np.float64, order="C")


def call(kernel: object, args: tuple[object, ...]) -> int:
    """``kernel(*args)``; an array that the compiled kernel was not built for (read-only, not
    contiguous) is copied and the call repeated, so that nothing compiles in a control cycle."""
    try:
        status: int = kernel(*args)  # type: ignore[operator]
    except TypeError:
        if not ENABLED:
            raise
        status = kernel(*(_usable(a) for a in args))  # type: ignore[operator]
    return status


def _warm() -> None:
    """Compile (or load from numba's cache) each kernel for the one type signature the wrappers
    use, then forbid compiling another (``call`` copies an odd array instead)."""
    kp, dp, v = np.zeros(N_KP), np.ones(N_DP), np.zeros(3)
    kin_old, dyn_old = np.zeros((N_KIN_STATE, 3)), np.zeros((N_DYN_STATE, 3))
    out = np.empty((ROWS, 3))
    kinematic_step(kp, v, v, v, v, v, 0, 0.01, kin_old, out)
    dynamic_step(dp, v, v, v, v, v, v, 0, 0.01, 0.01, dyn_old, out)
    hybrid_step(kp, dp, v, v, v, v, v, v, v, v, 0, 0.01, 0.01, kin_old, dyn_old, out)
    if ENABLED:
        for kernel in (kinematic_step, dynamic_step, hybrid_step):
            kernel.disable_compile()  # type: ignore[union-attr]


_warm()
