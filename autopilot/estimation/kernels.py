"""The estimator's arithmetic as compiled kernels on float64 arrays (docs/estimator.md).

The single implementation of the filters' equations (``autopilot.jit``: compiled by numba when
it is present, else these very functions run as plain Python with the same results).

**Filter blocks.** A 3-state filter lives in 12 consecutive floats of a float64 array ``S`` from
an offset ``o``: the state ``x = S[o:o+3]`` and the covariance ``P = S[o+3:o+12]`` (row-major,
all 9 entries kept). The pose KF's block holds ``eta = [x, y, psi]`` (NED; m, m, rad; psi kept in
[-pi, pi)), the velocity EKF's ``nu = [u, v, r]`` (body FRD; m/s, m/s, rad/s). A
``StateEstimator`` keeps both filters and the acting wrench in the first ``STATE_SIZE`` floats
of one array: the KF at ``KIN``, the EKF at ``DYN``, the wrench ``(X, Y, N)`` (N, N, N m) acting
at the filter time (thruster lag) at ``THRUST``; ``estimate``'s scratch copy follows.

**Config.** ``C`` (``N_CONFIG`` floats): the model's parameters (``autopilot.vehicle.kernels``,
``model_params``; ``C[:10]``), the pose and velocity process variances per second (``q / T0``),
the KF's input-error correlation time ``tau_c`` (s), the thruster lag T (s; 0 = none), the
longest sub-step (s), the initial velocity variances and the pose variances a KF reset returns
to (see the index constants).

**Input schedule.** ``sched`` (rows ``[t, X, Y, N]``, the first ``n`` in use): the body wrench
(N, N, N m) applied from vehicle time t (s) on, times strictly increasing, row 0 from -inf.

Equations (docs/estimator.md): the EKF's mean is one RK4 step of ``M nu_dot = tau - C nu - D nu``
(Fossen 2011 eq. 6.2; the paper's eq. 3-5 decoupled) and F its exact Jacobian
(``vehicle.kernels.rk4_with_transition``), ``P' = F P F^T + q_nu h / T0``; the KF's mean the
midpoint step of ``eta_dot = J(psi) nu`` (paper eq. 2), ``F = I + h d(J nu_m)/d psi e_psi^T``,
``Q = q_eta h / T0 + 2 tau_c h J P_nu J^T``; measurements ``z = H x + v`` with H rows of the
identity, filterpy's Joseph update ``P' = (I - K H) P (I - K H)^T + K R K^T``; the gate's squared
Mahalanobis distance ``y^T S^-1 y`` (Bar-Shalom et al. 2001, §5.4.2). Every function performs
the operations of the float code it replaced in the same order, so the numbers are identical.

Kernels never raise: overflow gives inf/nan, which the health checks catch (status codes).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from autopilot.jit import jit
from autopilot.vehicle.kernels import acceleration, rk4, rk4_with_transition, wrap_angle

Array = NDArray[np.float64]

KIN = 0
"""Offset of the pose KF's block in an estimator's state array."""
DYN = 12
"""Offset of the velocity EKF's block."""
THRUST = 24
"""Offset of the wrench acting at the filter time (N, N, N m)."""
STATE_SIZE = 27
BLOCK_SIZE = 12

# Indices into the config array C (C[:10] is the model's parameter array).
Q_KIN = 10      # pose process variance per second: x, y (m^2/s), psi (rad^2/s)
Q_DYN = 13      # velocity process variance per second: u, v ((m/s)^2/s), r ((rad/s)^2/s)
TAU_C = 16      # the KF's velocity-error correlation time (s)
LAG = 17        # thruster time constant (s), 0 = none
MAX_STEP = 18   # longest prediction sub-step (s)
VEL_VAR0 = 19   # initial velocity variances (EKF reset)
POSE_VAR0 = 22  # pose variances of a KF reset: position x, y (m^2), heading (rad^2)
N_CONFIG = 25

SCHEDULE_COLUMNS = 4


# ---- small helpers ------------------------------------------------------------------------------


@jit
def finite3(a: float, b: float, c: float) -> bool:
    """True if the three values are finite (their sum is: a sum that overflows counts as broken)."""
    return math.isfinite(a + b + c)


@jit
def healthy(S: Array, o: int) -> bool:
    """The covariance of the block at ``o`` is finite and positive definite (Sylvester's criterion
    on the 3 x 3 leading minors)."""
    p = o + 3
    a, b, c = S[p], S[p + 1], S[p + 2]
    d, e, f = S[p + 3], S[p + 4], S[p + 5]
    g, h, i = S[p + 6], S[p + 7], S[p + 8]
    if not math.isfinite(a + b + c + d + e + f + g + h + i):
        return False
    m3 = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)
    return bool(a > 0 and a * e - b * d > 0 and m3 > 0)


@jit
def _store_symmetric(S: Array, p: int, p00: float, p01: float, p02: float, p11: float, p12: float,
                     p22: float) -> None:
    """Write the symmetric 3 x 3 matrix of that upper triangle at ``S[p:p+9]``."""
    S[p], S[p + 1], S[p + 2] = p00, p01, p02
    S[p + 3], S[p + 4], S[p + 5] = p01, p11, p12
    S[p + 6], S[p + 7], S[p + 8] = p02, p12, p22


@jit
def _sandwich(a00: float, a01: float, a02: float, a10: float, a11: float, a12: float, a20: float,
              a21: float, a22: float, S: Array,
              p: int) -> tuple[float, float, float, float, float, float]:
    """The upper triangle (00, 01, 02, 11, 12, 22) of ``A P A^T``, P the 3 x 3 at ``S[p:p+9]``."""
    p00, p01, p02 = S[p], S[p + 1], S[p + 2]
    p10, p11, p12 = S[p + 3], S[p + 4], S[p + 5]
    p20, p21, p22 = S[p + 6], S[p + 7], S[p + 8]
    b00 = a00 * p00 + a01 * p10 + a02 * p20
    b01 = a00 * p01 + a01 * p11 + a02 * p21
    b02 = a00 * p02 + a01 * p12 + a02 * p22
    b10 = a10 * p00 + a11 * p10 + a12 * p20
    b11 = a10 * p01 + a11 * p11 + a12 * p21
    b12 = a10 * p02 + a11 * p12 + a12 * p22
    b20 = a20 * p00 + a21 * p10 + a22 * p20
    b21 = a20 * p01 + a21 * p11 + a22 * p21
    b22 = a20 * p02 + a21 * p12 + a22 * p22
    return (b00 * a00 + b01 * a01 + b02 * a02,
            b00 * a10 + b01 * a11 + b02 * a12,
            b00 * a20 + b01 * a21 + b02 * a22,
            b10 * a10 + b11 * a11 + b12 * a12,
            b10 * a20 + b11 * a21 + b12 * a22,
            b20 * a20 + b21 * a21 + b22 * a22)


# ---- the velocity EKF's prediction ---------------------------------------------------------------


@jit
def ekf_predict(S: Array, o: int, params: Array, q0: float, q1: float, q2: float, h: float,
                X: float, Y: float, N: float) -> None:
    """The EKF block at ``o`` over ``h`` s with the body wrench ``(X, Y, N)`` (N, N, N m) held:
    ``nu' = RK4(nu)``, ``P' = F P F^T + diag(q h)``, F the step's exact Jacobian; ``q`` the velocity
    process variances per second (docs/estimator.md, dynamic EKF)."""
    f = rk4_with_transition(params, S[o], S[o + 1], S[o + 2], X, Y, N, h)
    s00, s01, s02, s11, s12, s22 = _sandwich(f[3], f[4], f[5], f[6], f[7], f[8], f[9], f[10], f[11],
                                             S, o + 3)
    S[o], S[o + 1], S[o + 2] = f[0], f[1], f[2]
    _store_symmetric(S, o + 3, s00 + q0 * h, s01, s02, s11 + q1 * h, s12, s22 + q2 * h)


# ---- the pose KF's prediction --------------------------------------------------------------------


@jit
def _midpoint(psi: float, u0: float, v0: float, r0: float, u1: float, v1: float, r1: float,
              h: float) -> tuple[float, float, float, float, float]:
    """``(u_m, v_m, r_m, cos psi_m, sin psi_m)`` of the midpoint step (nan if psi_m is not finite)."""
    um = 0.5 * (u0 + u1)
    vm = 0.5 * (v0 + v1)
    rm = 0.5 * (r0 + r1)
    psi_m = psi + 0.5 * h * rm
    if not math.isfinite(psi_m):  # math.cos would raise in plain Python
        return um, vm, rm, math.nan, math.nan
    return um, vm, rm, math.cos(psi_m), math.sin(psi_m)


@jit
def pose_step(x: float, y: float, psi: float, u0: float, v0: float, r0: float, u1: float,
              v1: float, r1: float, h: float) -> tuple[float, float, float]:
    """The NED pose (m, m, rad; heading not wrapped) after ``h`` s with the body FRD velocity going
    linearly from ``(u0, v0, r0)`` to ``(u1, v1, r1)``: the midpoint step
    ``eta' = eta + h J(psi + h r_m / 2) nu_m`` (paper eq. 2 integrated, docs/estimator.md)."""
    um, vm, rm, c, s = _midpoint(psi, u0, v0, r0, u1, v1, r1, h)
    return x + h * (c * um - s * vm), y + h * (s * um + c * vm), psi + h * rm


@jit
def kf_predict(S: Array, o: int, Pn: Array, pn: int, q0: float, q1: float, q2: float, tau_c: float,
               h: float, u0: float, v0: float, r0: float, u1: float, v1: float, r1: float) -> None:
    """The KF block at ``o`` over ``h`` s given the EKF velocity at both ends and its covariance
    ``P_nu = Pn[pn:pn+9]``: the midpoint step, ``P' = F P F^T + Q`` with ``F = I + g e_psi^T`` and
    ``Q = diag(q h) + 2 tau_c h G P_nu G^T``, ``G = J(psi_m)`` (docs/estimator.md, kinematic KF);
    the heading stored wrapped to [-pi, pi)."""
    um, vm, rm, c, s = _midpoint(S[o + 2], u0, v0, r0, u1, v1, r1, h)
    x_next = S[o] + h * (c * um - s * vm)
    y_next = S[o + 1] + h * (s * um + c * vm)
    psi_next = S[o + 2] + h * rm
    # F P F^T = P + g p^T + p g^T + p22 g g^T with p = P e_psi (P symmetric).
    g0 = h * (-s * um - c * vm)
    g1 = h * (c * um - s * vm)
    p = o + 3
    p00, p01, p02, p11, p12, p22 = S[p], S[p + 1], S[p + 2], S[p + 4], S[p + 5], S[p + 8]
    a, b, d, e, f, i = Pn[pn], Pn[pn + 1], Pn[pn + 2], Pn[pn + 4], Pn[pn + 5], Pn[pn + 8]
    cs, cc, ss = c * s, c * c, s * s
    w = 2.0 * tau_c * h
    S[o], S[o + 1], S[o + 2] = x_next, y_next, wrap_angle(psi_next)
    _store_symmetric(
        S, p,
        p00 + 2.0 * g0 * p02 + g0 * g0 * p22 + q0 * h + w * (cc * a - 2.0 * cs * b + ss * e),
        p01 + g0 * p12 + g1 * p02 + g0 * g1 * p22 + w * (cs * (a - e) + (cc - ss) * b),
        p02 + g0 * p22 + w * (c * d - s * f),
        p11 + 2.0 * g1 * p12 + g1 * g1 * p22 + q1 * h + w * (ss * a + 2.0 * cs * b + cc * e),
        p12 + g1 * p22 + w * (s * d + c * f),
        p22 + q2 * h + w * i,
    )


# ---- measurements -------------------------------------------------------------------------------


@jit
def innovation(S: Array, o: int, i: int, j: int, n: int, z0: float, z1: float, r00: float,
               r01: float, r10: float, r11: float,
               wrap: bool) -> tuple[float, float, float, float, float, float]:
    """``(y0, y1, S00, S01, S10, S11)``: ``y = z - H x`` and ``S = H P H^T + R`` of a measurement
    of the ``n`` (1 or 2) state components ``i`` (and ``j``) of the block at ``o``, noise covariance
    ``R = [[r00, r01], [r10, r11]]``; the unused entries 0 when n = 1. ``wrap``: a 1-component
    innovation is an angle, wrapped to [-pi, pi) (the heading)."""
    p = o + 3
    if n == 1:
        y0 = z0 - S[o + i]
        if wrap:
            y0 = wrap_angle(y0)
        return y0, 0.0, S[p + 4 * i] + r00, 0.0, 0.0, 0.0
    return (z0 - S[o + i], z1 - S[o + j], S[p + 4 * i] + r00, S[p + 3 * i + j] + r01,
            S[p + 3 * j + i] + r10, S[p + 4 * j] + r11)


@jit
def squared_distance(n: int, y0: float, y1: float, s00: float, s01: float, s10: float,
                     s11: float) -> float:
    """``y^T S^-1 y`` of an ``n``-component innovation (closed forms); ``inf`` when S is not
    positive definite or the result is not finite, so a broken covariance never passes a gate."""
    if n == 1:
        d2 = y0 * y0 / s00 if s00 > 0 else math.inf
    else:
        det = s00 * s11 - s01 * s10
        d2 = ((s11 * y0 * y0 - (s01 + s10) * y0 * y1 + s00 * y1 * y1) / det if det > 0
              else math.inf)
    return d2 if math.isfinite(d2) and d2 >= 0.0 else math.inf


@jit
def _a(r: int, c: int, i: int, j: int, n: int, k0: float, k1: float) -> float:
    """Entry (r, c) of ``I - K H``, ``K``'s row r being ``(k0, k1)``."""
    v = 1.0 if r == c else 0.0
    if c == i:
        v -= k0
    elif n == 2 and c == j:
        v -= k1
    return v


@jit
def joseph_update(S: Array, o: int, i: int, j: int, n: int, y0: float, y1: float, s00: float,
                  s01: float, s10: float, s11: float, r00: float, r01: float, r10: float,
                  r11: float, wrap: bool) -> None:
    """filterpy's Kalman update in Joseph form of the block at ``o`` for the innovation ``(y, S)``
    of ``innovation`` (S positive definite: the gate checked it): ``K = P H^T S^-1``,
    ``x' = x + K y``, ``P' = (I - K H) P (I - K H)^T + K R K^T`` (exactly symmetric); ``wrap``:
    the heading (component 2) stored wrapped."""
    p = o + 3
    if n == 1:
        k0, k1, k2 = S[p + i] / s00, S[p + 3 + i] / s00, S[p + 6 + i] / s00
        l0 = l1 = l2 = 0.0
        x0, x1, x2 = S[o] + k0 * y0, S[o + 1] + k1 * y0, S[o + 2] + k2 * y0
        q0, q1, q2 = r00 * k0, r00 * k1, r00 * k2
        krk = (q0 * k0, q0 * k1, q0 * k2, q1 * k1, q1 * k2, q2 * k2)
    else:
        det = s00 * s11 - s01 * s10
        t00, t01, t10, t11 = s11 / det, -s01 / det, -s10 / det, s00 / det  # S^-1
        k0 = S[p + i] * t00 + S[p + j] * t10
        l0 = S[p + i] * t01 + S[p + j] * t11
        k1 = S[p + 3 + i] * t00 + S[p + 3 + j] * t10
        l1 = S[p + 3 + i] * t01 + S[p + 3 + j] * t11
        k2 = S[p + 6 + i] * t00 + S[p + 6 + j] * t10
        l2 = S[p + 6 + i] * t01 + S[p + 6 + j] * t11
        x0 = S[o] + (k0 * y0 + l0 * y1)
        x1 = S[o + 1] + (k1 * y0 + l1 * y1)
        x2 = S[o + 2] + (k2 * y0 + l2 * y1)
        # K R, then its products with the rows of K
        m00, m01 = k0 * r00 + l0 * r10, k0 * r01 + l0 * r11
        m10, m11 = k1 * r00 + l1 * r10, k1 * r01 + l1 * r11
        m20, m21 = k2 * r00 + l2 * r10, k2 * r01 + l2 * r11
        krk = (m00 * k0 + m01 * l0, m00 * k1 + m01 * l1, m00 * k2 + m01 * l2,
               m10 * k1 + m11 * l1, m10 * k2 + m11 * l2, m20 * k2 + m21 * l2)
    a = _sandwich(_a(0, 0, i, j, n, k0, l0), _a(0, 1, i, j, n, k0, l0), _a(0, 2, i, j, n, k0, l0),
                  _a(1, 0, i, j, n, k1, l1), _a(1, 1, i, j, n, k1, l1), _a(1, 2, i, j, n, k1, l1),
                  _a(2, 0, i, j, n, k2, l2), _a(2, 1, i, j, n, k2, l2), _a(2, 2, i, j, n, k2, l2),
                  S, p)
    S[o], S[o + 1], S[o + 2] = x0, x1, wrap_angle(x2) if wrap else x2
    _store_symmetric(S, p, a[0] + krk[0], a[1] + krk[1], a[2] + krk[2], a[3] + krk[3],
                     a[4] + krk[4], a[5] + krk[5])


@jit
def reinitialise(S: Array, o: int, i: int, j: int, n: int, z0: float, z1: float, r00: float,
                 r01: float, r10: float, r11: float, wrap: bool) -> None:
    """Set the measured components ``i`` (and ``j``) of the block at ``o`` to ``z`` with covariance
    ``R``, their cross-covariances with the others to 0 (``wrap``: the heading stored wrapped)."""
    p = o + 3
    for r in range(3):
        ar = 0 if r == i else (1 if n == 2 and r == j else -1)
        if ar == 0:
            S[o + r] = z0
        elif ar == 1:
            S[o + r] = z1
        for c in range(3):
            ac = 0 if c == i else (1 if n == 2 and c == j else -1)
            if ar >= 0:
                if ac < 0:
                    S[p + 3 * r + c] = 0.0
                elif ar == 0:
                    S[p + 3 * r + c] = r00 if ac == 0 else r01
                else:
                    S[p + 3 * r + c] = r10 if ac == 0 else r11
            elif ac >= 0:
                S[p + 3 * r + c] = 0.0
    if wrap:
        S[o + 2] = wrap_angle(S[o + 2])


# ---- the estimator: health, input schedule, prediction with sub-steps ---------------------------


@jit
def kin_health(S: Array, C: Array) -> int:
    """Check the pose KF: 0 healthy; 1 its covariance broken (reset to ``diag(C[POSE_VAR0:])``, the
    pose kept, its heading wrapped again as a set state is); 2 its pose not finite (left: the
    estimator waits for new fixes)."""
    if healthy(S, KIN) and finite3(S[KIN], S[KIN + 1], S[KIN + 2]):
        return 0
    if not finite3(S[KIN], S[KIN + 1], S[KIN + 2]):
        return 2
    S[KIN + 2] = wrap_angle(S[KIN + 2])
    p = KIN + 3
    _store_symmetric(S, p, C[POSE_VAR0], 0.0, 0.0, C[POSE_VAR0 + 1], 0.0, C[POSE_VAR0 + 2])
    return 1


@jit
def dyn_health(S: Array, C: Array) -> int:
    """Check the velocity EKF: 0 healthy; 1 its state or covariance was broken and it was reset
    (the velocity kept if finite, else 0; the covariance ``diag(C[VEL_VAR0:])``)."""
    if healthy(S, DYN) and finite3(S[DYN], S[DYN + 1], S[DYN + 2]):
        return 0
    if not finite3(S[DYN], S[DYN + 1], S[DYN + 2]):
        S[DYN], S[DYN + 1], S[DYN + 2] = 0.0, 0.0, 0.0
    _store_symmetric(S, DYN + 3, C[VEL_VAR0], 0.0, 0.0, C[VEL_VAR0 + 1], 0.0, C[VEL_VAR0 + 2])
    return 1


@jit
def health(S: Array, C: Array, o: int) -> int:
    """``kin_health`` or ``dyn_health`` of the block at ``o``."""
    return kin_health(S, C) if o == KIN else dyn_health(S, C)


@jit
def both_healthy(S: Array) -> bool:
    """Both covariances of an estimator's state are finite and positive definite."""
    return healthy(S, KIN) and healthy(S, DYN)


@jit
def input_index(sched: Array, n: int, t: float) -> int:
    """The row of the input in force at ``t`` (s): the last one from at or before t (else row 0)."""
    lo, hi = 0, n
    while lo < hi:  # bisect_right
        mid = (lo + hi) // 2
        if t < sched[mid, 0]:
            hi = mid
        else:
            lo = mid + 1
    return max(lo - 1, 0)


@jit
def _drop_rows(sched: Array, n: int, k: int) -> int:
    """Drop rows 0..k-1 of the schedule's ``n``; the new count."""
    for r in range(k, n):
        for c in range(SCHEDULE_COLUMNS):
            sched[r - k, c] = sched[r, c]
    return n - k


@jit
def schedule_set(sched: Array, n: int, t: float, X: float, Y: float, N: float,
                 max_gap: float) -> int:
    """Schedule the wrench ``(X, Y, N)`` from ``t`` (s) on: the rows from t on are replaced, the
    rows no longer needed ``max_gap`` s before t dropped; the new count, -1 if ``sched`` is full
    (nothing changed: grow it and call again)."""
    lo, hi = 0, n
    while lo < hi:  # bisect_left
        mid = (lo + hi) // 2
        if sched[mid, 0] < t:
            lo = mid + 1
        else:
            hi = mid
    if lo >= sched.shape[0]:
        return -1
    sched[lo, 0], sched[lo, 1], sched[lo, 2], sched[lo, 3] = t, X, Y, N
    n = lo + 1
    oldest = input_index(sched, n, t - max_gap)
    return _drop_rows(sched, n, oldest) if oldest > 0 else n


@jit
def prune(sched: Array, n: int, t: float) -> int:
    """Keep the input in force at ``t`` and the ones after it; the new count."""
    current = input_index(sched, n, t)
    return _drop_rows(sched, n, current) if current > 0 else n


@jit
def _substep(W: Array, C: Array, h: float, X: float, Y: float, N: float, full: bool) -> int:
    """One sub-step of ``h`` s of an estimator's state ``W`` under the command ``(X, Y, N)``; 1 if
    the EKF had to be reset, else 0.

    The thrusters follow the command as a first-order lag of ``C[LAG]`` s (0: at once),
    ``f(s) = c + (f0 - c) exp(-s / T)``: the EKF holds its mean over the sub-step,
    ``c + (f0 - c) T (1 - exp(-h / T)) / h``, and the wrench at its end is stored. ``full``:
    means and covariances (the EKF, its health check, then the KF on its velocity); else the
    means only, the heading not wrapped (``estimate_at``)."""
    t0, t1, t2 = W[THRUST], W[THRUST + 1], W[THRUST + 2]
    lag = C[LAG]
    if lag <= 0.0 or h <= 0.0:
        hX, hY, hN = X, Y, N
        W[THRUST], W[THRUST + 1], W[THRUST + 2] = X, Y, N
    else:
        a = math.exp(-h / lag)
        w = lag * (1.0 - a) / h
        d0, d1, d2 = t0 - X, t1 - Y, t2 - N
        hX, hY, hN = X + w * d0, Y + w * d1, N + w * d2
        W[THRUST], W[THRUST + 1], W[THRUST + 2] = X + a * d0, Y + a * d1, N + a * d2
    u0, v0, r0 = W[DYN], W[DYN + 1], W[DYN + 2]
    if not full:
        u1, v1, r1 = rk4(C, u0, v0, r0, hX, hY, hN, h)
        W[KIN], W[KIN + 1], W[KIN + 2] = pose_step(W[KIN], W[KIN + 1], W[KIN + 2], u0, v0, r0,
                                                   u1, v1, r1, h)
        W[DYN], W[DYN + 1], W[DYN + 2] = u1, v1, r1
        return 0
    ekf_predict(W, DYN, C, C[Q_DYN], C[Q_DYN + 1], C[Q_DYN + 2], h, hX, hY, hN)
    reset = dyn_health(W, C)  # before the KF takes its velocity
    kf_predict(W, KIN, W, DYN + 3, C[Q_KIN], C[Q_KIN + 1], C[Q_KIN + 2], C[TAU_C], h, u0, v0, r0,
               W[DYN], W[DYN + 1], W[DYN + 2])
    return reset


@jit
def _segment(W: Array, C: Array, sched: Array, n: int, a: float, b: float, full: bool) -> int:
    """[a, b] (s) under one input, in equal sub-steps of at most ``C[MAX_STEP]``; EKF resets."""
    span = b - a
    if span <= 0.0:
        return 0
    m = max(1, math.ceil(span / C[MAX_STEP] - 1e-9))
    h = span / m
    k = input_index(sched, n, a)
    X, Y, N = sched[k, 1], sched[k, 2], sched[k, 3]
    resets = 0
    for _ in range(m):
        resets += _substep(W, C, h, X, Y, N, full)
    return resets


@jit
def advance(W: Array, C: Array, sched: Array, n: int, t0: float, t1: float, full: bool) -> int:
    """Predict the state ``W`` from ``t0`` to ``t1`` (s): sub-steps split at every input change in
    (t0, t1) and at ``C[MAX_STEP]`` (``_substep``); the number of EKF resets."""
    resets = 0
    a = t0
    for k in range(n):
        tk = sched[k, 0]
        if t0 < tk and tk < t1:
            resets += _segment(W, C, sched, n, a, tk, full)
            a = tk
    return resets + _segment(W, C, sched, n, a, t1, full)


@jit
def predict(S: Array, C: Array, sched: Array, n: int, t0: float,
            t1: float) -> tuple[int, int, int]:
    """Both filters of ``S`` from the filter time ``t0`` to ``t1`` (s) (``advance``), then the
    acting wrench made finite, the schedule pruned to t1 and the KF checked:
    ``(EKF resets, kin_health code, new schedule count)``."""
    resets = advance(S, C, sched, n, t0, t1, True)
    if not finite3(S[THRUST], S[THRUST + 1], S[THRUST + 2]):
        k = input_index(sched, n, t1)
        S[THRUST], S[THRUST + 1], S[THRUST + 2] = sched[k, 1], sched[k, 2], sched[k, 3]
    n = prune(sched, n, t1)
    return resets, kin_health(S, C), n


@jit
def fuse(S: Array, C: Array, sched: Array, n: int, t0: float, t1: float, o: int, i: int, j: int,
         m: int, z0: float, z1: float, r0: float, r1: float, gate: float,
         wrap: bool) -> tuple[int, int, int, float, bool, int]:
    """One measurement at ``t1`` (s) of the ``m`` components ``i`` (and ``j``) of the filter at
    ``o``, value ``z``, variances ``r0`` (and ``r1``): ``predict`` to t1, the innovation and its
    squared Mahalanobis distance d2, and if ``d2 <= gate`` the Joseph update and the filter's
    health check. Returns ``(EKF resets in the prediction, the KF's health code after it, the
    schedule count, d2, accepted, the updated filter's health code (0 if not updated))``."""
    resets, kin_code, n = predict(S, C, sched, n, t0, t1)
    y0, y1, s00, s01, s10, s11 = innovation(S, o, i, j, m, z0, z1, r0, 0.0, 0.0, r1, wrap)
    d2 = squared_distance(m, y0, y1, s00, s01, s10, s11)
    accepted = d2 <= gate
    code = 0
    if accepted:
        joseph_update(S, o, i, j, m, y0, y1, s00, s01, s10, s11, r0, 0.0, 0.0, r1, wrap)
        code = health(S, C, o)
    return resets, kin_code, n, d2, accepted, code


@jit
def estimate(SW: Array, C: Array, sched: Array, n: int, t0: float, t1: float, out: Array) -> bool:
    """The means of the state ``S = SW[:STATE_SIZE]`` (filter time ``t0``) predicted to ``t1`` (s)
    in the scratch ``W = SW[STATE_SIZE:]``, S unchanged: ``out = [eta, nu, nu_dot]`` (9), ``eta``
    NED (heading wrapped), ``nu`` body FRD and ``nu_dot`` the model's acceleration
    ``M^-1 (tau - C nu - D nu)`` at ``nu`` and the wrench acting (the lagged one with a thruster
    lag, else the input in force at the time); 0 if that is not finite. False if the prediction
    was not finite: ``out`` is then the estimate at t0."""
    S = SW[:STATE_SIZE]
    W = SW[STATE_SIZE:]
    for k in range(STATE_SIZE):
        W[k] = S[k]
    advance(W, C, sched, n, t0, t1, False)
    ok = finite3(W[KIN], W[KIN + 1], W[KIN + 2]) and finite3(W[DYN], W[DYN + 1], W[DYN + 2])
    t = t1
    if not ok:
        for k in range(STATE_SIZE):
            W[k] = S[k]
        t = t0
    if C[LAG] > 0.0:
        X, Y, N = W[THRUST], W[THRUST + 1], W[THRUST + 2]
    else:
        k = input_index(sched, n, t)
        X, Y, N = sched[k, 1], sched[k, 2], sched[k, 3]
    a0, a1, a2 = acceleration(C, W[DYN], W[DYN + 1], W[DYN + 2], X, Y, N)
    if not finite3(a0, a1, a2):
        a0, a1, a2 = 0.0, 0.0, 0.0
    out[0], out[1], out[2] = W[KIN], W[KIN + 1], wrap_angle(W[KIN + 2])
    out[3], out[4], out[5] = W[DYN], W[DYN + 1], W[DYN + 2]
    out[6], out[7], out[8] = a0, a1, a2
    return ok


@jit
def input_at(sched: Array, n: int, t: float) -> tuple[float, float, float]:
    """The wrench (N, N, N m) in force at ``t`` (s)."""
    k = input_index(sched, n, t)
    return sched[k, 1], sched[k, 2], sched[k, 3]


def _warm() -> None:
    """Compile (or load from numba's cache) every kernel with the argument types the filters use,
    at import: never inside a control cycle."""
    S = np.zeros(STATE_SIZE)
    for o in (KIN, DYN):
        S[o + 3] = S[o + 7] = S[o + 11] = 1.0
    C = np.ones(N_CONFIG)
    sched = np.zeros((4, SCHEDULE_COLUMNS))
    sched[0, 0] = -math.inf
    n = schedule_set(sched, 1, 0.0, 1.0, 2.0, 3.0, 5.0)
    n = prune(sched, n, 0.0)
    input_at(sched, n, 0.0)
    fuse(S, C, sched, n, 0.0, 0.01, KIN, 0, 1, 2, 0.0, 0.0, 1.0, 1.0, 10.0, True)
    fuse(S, C, sched, n, 0.01, 0.02, DYN, 2, -1, 1, 0.0, 0.0, 1.0, 0.0, 10.0, False)
    SW = np.concatenate([S, S])
    estimate(SW, C, sched, n, 0.03, 0.04, np.empty(9))
    reinitialise(S, KIN, 2, -1, 1, 0.1, 0.0, 1.0, 0.0, 0.0, 0.0, True)
    health(S, C, KIN)
    both_healthy(S)
    y = innovation(S, KIN, 0, 1, 2, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0, False)
    squared_distance(2, *y)
    joseph_update(S, KIN, 0, 1, 2, *y, 1.0, 0.0, 0.0, 1.0, False)
    ekf_predict(S, DYN, C, 1.0, 1.0, 1.0, 0.01, 0.0, 0.0, 0.0)
    kf_predict(S, KIN, S, DYN + 3, 1.0, 1.0, 1.0, 0.05, 0.01, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    pose_step(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.01)


_warm()
