"""The study's metrics (docs/control-law.md, "What the study measures").

Pure functions on logged arrays. Time is always axis 0: a signal is ``(n,)``, ``(n, 3)`` or
``(n, N, 3)`` (a batch of N vehicles), sampled at the times ``t`` (s, shape ``(n,)``, strictly
increasing). Per-axis metrics return the trailing shape without the time axis (``(3,)`` for
``[u, v, r]`` or ``[X, Y, N]``); position metrics return one number per vehicle.

Frames and units: ``V_c`` is the commanded body FRD velocity ``[u (m/s), v (m/s), r (rad/s)]``,
``tau`` the body wrench ``[X (N), Y (N), N (N m)]``, positions ``[x, y]`` are NED (m).

- ``vc_initial``: V_c at engage (the first sample), with the vehicle at rest. Because the vehicle
  starts at rest this *is* the speed jump the kinematic law asks for (paper Figs. 5 and 9). Signed.
- ``vc_jump_max``: the largest one-step change ``max_k |V_c[k+1] - V_c[k]|``.
- ``tau_tv_per_s``: the total variation ``sum_k |tau[k+1] - tau[k]|`` divided by the logged
  duration ``t[-1] - t[0]`` (N/s, N/s, N m/s): how much work the actuator's set point does.
- ``tau_reversals_per_s``: chattering, counted as sign changes of the step-to-step increment
  ``tau[k+1] - tau[k]`` per second. Increments with ``|increment| <= REVERSAL_RTOL * peak |tau|``
  of that axis (or ``<= REVERSAL_ATOL``, whichever is larger) are dropped before counting, so the
  rounding noise of a converged, constant torque (about 1e-13 relative) is not counted; a real
  oscillation, however small for a thruster, is far above a millionth of the peak.
- ``tau_peak``: ``max_k |tau[k]|``.
- ``pos_rmse_after_settle``: RMS of the horizontal position error ``|[x_r - x, y_r - y]|`` over
  the samples with ``t >= t[0] + settle`` (default 20 s: after the engage transient).
- ``pos_err_final``: the horizontal position error at the last sample.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]

REVERSAL_RTOL = 1e-6
"""Increments of tau below this fraction of the axis's peak |tau| are ignored by the reversal count."""
REVERSAL_ATOL = 1e-9
"""Absolute floor (N or N m) of the reversal tolerance, for an axis whose torque stays ~0."""
DEFAULT_SETTLE_S = 20.0
"""Default end of the transient for ``pos_rmse_after_settle`` (s after engage)."""


def _times(t: ArrayLike) -> Array:
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.size < 2:
        raise ValueError(f"t must be a 1-D array of at least 2 samples, got shape {t.shape}")
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise ValueError("t must be finite and strictly increasing")
    return t


def _signal(name: str, x: ArrayLike, n: int | None = None) -> Array:
    x = np.asarray(x, dtype=float)
    if x.ndim < 1 or x.shape[0] < 1:
        raise ValueError(f"{name} must have a time axis first, got shape {x.shape}")
    if n is not None and x.shape[0] != n:
        raise ValueError(f"{name} has {x.shape[0]} samples but t has {n}")
    return x


def vc_initial(velocity_command: ArrayLike) -> Array:
    """V_c at engage, ``(..., 3)``: the speed jump commanded to a vehicle at rest (m/s, m/s, rad/s)."""
    return _signal("velocity_command", velocity_command)[0].copy()


def vc_jump_max(velocity_command: ArrayLike) -> Array:
    """Largest one-step change of V_c per axis, ``max_k |V_c[k+1] - V_c[k]|`` (m/s, m/s, rad/s)."""
    vc = _signal("velocity_command", velocity_command)
    if vc.shape[0] < 2:
        return np.zeros(vc.shape[1:])
    return np.max(np.abs(np.diff(vc, axis=0)), axis=0)


def total_variation_per_s(t: ArrayLike, x: ArrayLike) -> Array:
    """``sum_k |x[k+1] - x[k]| / (t[-1] - t[0])`` per axis: the total variation per second of a signal."""
    t = _times(t)
    arr = _signal("signal", x, t.size)
    return np.sum(np.abs(np.diff(arr, axis=0)), axis=0) / (t[-1] - t[0])


def tau_tv_per_s(t: ArrayLike, tau: ArrayLike) -> Array:
    """Total variation of tau per second of log, per axis (N/s, N/s, N m/s)."""
    return total_variation_per_s(t, tau)


def reversal_tolerance(tau: ArrayLike) -> Array:
    """The per-axis increment below which ``tau_reversals_per_s`` ignores a step (see module doc)."""
    x = _signal("tau", tau)
    return np.maximum(REVERSAL_RTOL * np.max(np.abs(x), axis=0), REVERSAL_ATOL)


def tau_reversals_per_s(t: ArrayLike, tau: ArrayLike) -> Array:
    """Sign changes of the step-to-step increment of tau, per second, per axis (1/s).

    Increments at or below ``reversal_tolerance(tau)`` are dropped first; a reversal is a pair of
    consecutive kept increments of opposite sign (so +, tiny, - counts once).
    """
    t = _times(t)
    x = _signal("tau", tau, t.size)
    inc = np.diff(x, axis=0)
    tol = reversal_tolerance(x)
    sign = np.where(np.abs(inc) > tol, np.sign(inc), 0.0)
    flat = sign.reshape(sign.shape[0], -1)
    counts = np.empty(flat.shape[1])
    for j in range(flat.shape[1]):
        kept = flat[:, j][flat[:, j] != 0.0]
        counts[j] = np.count_nonzero(kept[1:] != kept[:-1])
    return counts.reshape(sign.shape[1:]) / (t[-1] - t[0])


def tau_peak(tau: ArrayLike) -> Array:
    """Peak |tau| per axis (N, N, N m)."""
    return np.max(np.abs(_signal("tau", tau)), axis=0)


def position_error(eta: ArrayLike, eta_ref: ArrayLike) -> Array:
    """Horizontal position error |[x_r - x, y_r - y]| (m) per sample, NED; shape without the last axis."""
    eta = np.asarray(eta, dtype=float)
    ref = np.asarray(eta_ref, dtype=float)
    if eta.shape[-1] < 2 or ref.shape[-1] < 2 or eta.shape[:-1] != ref.shape[:-1]:
        raise ValueError(f"eta {eta.shape} and eta_ref {ref.shape} must match, [x, y, ...] last")
    return np.hypot(ref[..., 0] - eta[..., 0], ref[..., 1] - eta[..., 1])


def pos_rmse_after_settle(t: ArrayLike, eta: ArrayLike, eta_ref: ArrayLike,
                          settle: float = DEFAULT_SETTLE_S) -> Array:
    """RMS horizontal position error (m) over samples with ``t >= t[0] + settle``.

    Raises ValueError if the log ends before the settle time (nothing to average).
    """
    t = _times(t)
    err = position_error(_signal("eta", eta, t.size), _signal("eta_ref", eta_ref, t.size))
    mask = t >= t[0] + settle
    if not np.any(mask):
        raise ValueError(f"settle time {settle} s is beyond the log ({t[-1] - t[0]:.3g} s)")
    return np.sqrt(np.mean(err[mask] ** 2, axis=0))


def pos_err_final(eta: ArrayLike, eta_ref: ArrayLike) -> Array:
    """Horizontal position error (m) at the last sample."""
    return position_error(eta, eta_ref)[-1]


METRIC_NAMES: tuple[str, ...] = ("vc_initial", "vc_jump_max", "tau_tv_per_s", "tau_reversals_per_s",
                                 "tau_peak", "pos_rmse_after_settle", "pos_err_final")
"""The metric keys, in the order of the JSON and the table."""


@dataclass(frozen=True)
class RunMetrics:
    """All metrics of one run (one vehicle): per-axis arrays ``(3,)`` and two scalars (m)."""

    vc_initial: Array
    vc_jump_max: Array
    tau_tv_per_s: Array
    tau_reversals_per_s: Array
    tau_peak: Array
    pos_rmse_after_settle: float
    pos_err_final: float

    def as_json(self) -> dict[str, list[float] | float]:
        """The JSON layout of the ``compare`` study: lists ``[u, v, r]`` / ``[X, Y, N]`` and floats."""
        out: dict[str, list[float] | float] = {}
        for name in METRIC_NAMES:
            value = getattr(self, name)
            out[name] = float(value) if np.ndim(value) == 0 else [float(v) for v in value]
        return out


def compute_metrics(t: ArrayLike, eta: ArrayLike, eta_ref: ArrayLike, velocity_command: ArrayLike,
                    tau: ArrayLike, settle: float = DEFAULT_SETTLE_S) -> RunMetrics:
    """Every metric of one vehicle's run: ``eta``/``eta_ref`` ``(n, 3)`` NED, ``V_c``/``tau`` ``(n, 3)``."""
    t = _times(t)
    vc = _signal("velocity_command", velocity_command, t.size)
    tq = _signal("tau", tau, t.size)
    if vc.ndim != 2 or tq.ndim != 2:
        raise ValueError("compute_metrics takes one vehicle: V_c and tau must be (n, 3)")
    return RunMetrics(
        vc_initial=vc_initial(vc),
        vc_jump_max=vc_jump_max(vc),
        tau_tv_per_s=tau_tv_per_s(t, tq),
        tau_reversals_per_s=tau_reversals_per_s(t, tq),
        tau_peak=tau_peak(tq),
        pos_rmse_after_settle=float(pos_rmse_after_settle(t, eta, eta_ref, settle)),
        pos_err_final=float(pos_err_final(eta, eta_ref)),
    )


def metrics_from_json(data: Mapping[str, object]) -> RunMetrics:
    """Inverse of ``RunMetrics.as_json`` (for tools reading the study's JSON)."""
    missing = [k for k in METRIC_NAMES if k not in data]
    if missing:
        raise ValueError(f"metrics missing keys: {', '.join(missing)}")
    return RunMetrics(**{k: (np.asarray(data[k], dtype=float) if isinstance(data[k], list)
                             else float(data[k])) for k in METRIC_NAMES})  # type: ignore[arg-type]
