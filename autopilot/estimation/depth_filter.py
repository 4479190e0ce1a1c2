"""The depth filter: a 2-state Kalman filter on ``[z, w]`` (depth, m, and heave velocity, m/s,
both NED down) with the heave model as its process and the achieved heave force as its input
(docs/control-law.md, heave channel: depth estimate, and eq. H4).

Process (level attitude, so z_dot = w; the damping linearised at the current w each step):

    z_dot = w,   w_dot = (Z - d_w w - d_ww |w| w - n_b) / m_z + noise (``accel_noise``, m/s^2)

integrated over a step h as the exact discretisation of the linearised pair (a = (d_w + 2 d_ww
|w|) / m_z), with the process noise a white acceleration (variance ``accel_noise^2``).

Measurements (:class:`DepthMeasurement`, each stamped on the vehicle's clock):

- ``pressure``: an absolute pressure p (Pa) from SCALED_PRESSURE2 (the Bar30 on ArduSub), turned
  into depth ``z = (p - p_surface) / (rho g)`` with the water density ``rho`` (fresh water 997
  kg/m^3 by default, sea water about 1025) and ``g`` = 9.80665 m/s^2. ``p_surface`` is
  configured, or else learnt from the first ``surface_samples`` pressures, which are not fused:
  the mean of ``p - rho g z`` with z the filter's depth then (from LOCAL_POSITION_NED, so the two
  sources agree), or z = 0 (the vehicle taken to be at the surface) before any depth;
- ``depth``: ``z`` from LOCAL_POSITION_NED (ArduSub's own estimate, itself from the pressure
  sensor: the two are not independent, which the variances should reflect);
- ``heave_rate``: ``w`` from LOCAL_POSITION_NED ``vz``.

A non-finite or out-of-order measurement is rejected and leaves the state untouched; the first
depth (from either source) initialises z with w = 0. :meth:`DepthFilter.estimate_at` predicts to
a time without changing the filter. Deterministic: times are arguments, nothing reads a clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from autopilot.control.heave import HeaveModel
from autopilot.estimation.estimator import Outcome

G = 9.80665                 # m/s^2, standard gravity
RHO_FRESH = 997.0           # kg/m^3, fresh water at 25 degC
HPA = 100.0                 # Pa per hPa (SCALED_PRESSURE2 press_abs unit)

PRESSURE = "pressure"
DEPTH = "depth"
HEAVE_RATE = "heave_rate"
KINDS = (PRESSURE, DEPTH, HEAVE_RATE)


@dataclass(frozen=True, init=False)
class DepthMeasurement:
    """One vertical measurement: ``kind`` in :data:`KINDS`, ``t`` (s, vehicle clock), ``value``
    (Pa for ``pressure``, m NED down for ``depth``, m/s NED down for ``heave_rate``), and an
    optional ``variance`` overriding the configured one (units squared)."""

    kind: str
    t: float
    value: float
    variance: float | None = None
    source: str = ""

    def __init__(self, kind: str, t: float, value: float, variance: float | None = None,
                 source: str = "") -> None:
        # the frozen __init__'s work in one step, as Measurement does (two per position message)
        d = self.__dict__
        d["kind"], d["t"], d["value"], d["variance"], d["source"] = kind, t, value, variance, source


@dataclass(frozen=True)
class DepthFilterConfig:
    """``rho`` (kg/m^3), ``surface_pressure`` (Pa; None: from the first ``surface_samples``),
    measurement standard deviations ``pressure_depth_std`` (m), ``depth_std`` (m),
    ``heave_rate_std`` (m/s), the process ``accel_noise`` (m/s^2), the initial ``w_std`` (m/s)."""

    rho: float = RHO_FRESH
    surface_pressure: float | None = None
    surface_samples: int = 5
    pressure_depth_std: float = 0.02
    depth_std: float = 0.05
    heave_rate_std: float = 0.05
    accel_noise: float = 0.1
    w_std: float = 0.3

    def __post_init__(self) -> None:
        for name in ("rho", "pressure_depth_std", "depth_std", "heave_rate_std", "accel_noise", "w_std"):
            v = float(getattr(self, name))
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"depth filter {name} must be a finite number > 0, got {v!r}")
        if self.surface_pressure is not None and not (math.isfinite(self.surface_pressure)
                                                      and self.surface_pressure > 0.0):
            raise ValueError(f"surface_pressure must be a finite number of Pa > 0, "
                             f"got {self.surface_pressure!r}")
        if self.surface_samples < 1:
            raise ValueError(f"surface_samples must be >= 1, got {self.surface_samples!r}")


@dataclass(frozen=True)
class DepthEstimate:
    """z (m, NED down), w (m/s), w_dot (m/s^2, the model's), their variances, at ``t`` (s)."""

    z: float
    w: float
    w_dot: float
    t: float
    var_z: float
    var_w: float


class DepthFilter:
    """The 2-state depth filter (module docstring) for one vehicle."""

    def __init__(self, model: HeaveModel, config: DepthFilterConfig | None = None) -> None:
        self.model = model
        self.config = config if config is not None else DepthFilterConfig()
        self.reset()

    def reset(self) -> None:
        """Forget everything (after a vehicle restart): uninitialised, surface pressure re-learnt."""
        self._x: tuple[float, float] | None = None
        self._P = (0.0, 0.0, 0.0)  # P00, P01, P11
        self._t = -math.inf
        self._Z = 0.0                                  # the input acting at the filter time
        self._inputs: list[tuple[float, float]] = []   # (from t, Z) scheduled after it
        self._surface = self.config.surface_pressure
        self._surface_sum = 0.0
        self._surface_n = 0
        self.rejected = 0

    @property
    def valid(self) -> bool:
        """True once a depth has initialised the filter."""
        return self._x is not None

    @property
    def surface_pressure(self) -> float | None:
        """The surface pressure in use (Pa), None while it is still being learnt."""
        return self._surface

    def set_input(self, Z: float, t: float) -> None:
        """The heave force (N, body FRD z) the actuators produce from ``t`` (s) on (non-finite: 0).
        It is scheduled, not applied by moving the filter on: a measurement stamped before ``t``
        that arrives later is still fused. A later call with an earlier or equal ``t`` replaces
        the inputs scheduled from ``t`` on; a ``t`` before the filter time applies from it."""
        value = float(Z) if math.isfinite(float(Z)) else 0.0
        t = float(t)
        if not math.isfinite(t) or t <= self._t:
            self._Z = value
            self._inputs = []
            return
        self._inputs = [(ti, zi) for ti, zi in self._inputs if ti < t] + [(t, value)]
        if len(self._inputs) > 64:      # bounded: a stalled measurement stream must not grow it
            self._Z = self._inputs[-65][1]
            self._inputs = self._inputs[-64:]

    def depth_of_pressure(self, pressure: float) -> float | None:
        """Depth (m, NED down) of an absolute pressure (Pa), None before the surface is known."""
        if self._surface is None:
            return None
        return (pressure - self._surface) / (self.config.rho * G)

    # -- the filter ----------------------------------------------------------------------------
    def _predicted(self, t: float) -> tuple[tuple[float, float], tuple[float, float, float]]:
        """The state and covariance at ``t``, through the scheduled inputs (pure)."""
        assert self._x is not None
        x, P, t0, Z = self._x, self._P, self._t, self._Z
        for ti, zi in self._inputs:
            if ti >= t:
                break
            x, P = self._segment(x, P, ti - t0, Z)
            t0, Z = max(t0, ti), zi
        return self._segment(x, P, t - t0, Z)

    def _input_at(self, t: float) -> float:
        Z = self._Z
        for ti, zi in self._inputs:
            if ti > t:
                break
            Z = zi
        return Z

    def _segment(self, x: tuple[float, float], P: tuple[float, float, float], h: float,
                 Z: float) -> tuple[tuple[float, float], tuple[float, float, float]]:
        """One step of length h (s) under input Z (N)."""
        z, w = x
        if h <= 0.0:
            return x, P
        m = self.model
        a = (m.linear_damping + 2.0 * m.quadratic_damping * abs(w)) / m.mass
        w_dot = m.acceleration(w, Z)
        # Exact step of the linearised pair: w' = w_dot0 - a (w - w0); z' = w.
        if a * h > 1e-9:
            ea = math.exp(-a * h)
            phi_ww = ea
            phi_zw = (1.0 - ea) / a
            dw = w_dot * phi_zw
            dz = w * h + w_dot * (h - phi_zw) / a
        else:
            phi_ww, phi_zw = 1.0, h
            dw = w_dot * h
            dz = w * h + 0.5 * w_dot * h * h
        P00, P01, P11 = P
        # P <- F P F^T + Q, F = [[1, phi_zw], [0, phi_ww]], Q of a white acceleration.
        n00 = P00 + 2.0 * phi_zw * P01 + phi_zw * phi_zw * P11
        n01 = phi_ww * (P01 + phi_zw * P11)
        n11 = phi_ww * phi_ww * P11
        q = self.config.accel_noise ** 2
        n00 += q * h ** 3 / 3.0
        n01 += q * h * h / 2.0
        n11 += q * h
        return (z + dz, w + dw), (n00, n01, n11)

    def _advance(self, t: float) -> None:
        self._x, self._P = self._predicted(t)
        self._Z = self._input_at(t)
        self._inputs = [(ti, zi) for ti, zi in self._inputs if ti > t]
        self._t = t

    def estimate_at(self, t: float) -> DepthEstimate | None:
        """The estimate predicted to ``t`` (s) without changing the filter; None before a depth."""
        if self._x is None:
            return None
        t = max(t, self._t)
        (z, w), (P00, _, P11) = self._predicted(t)
        return DepthEstimate(z, w, self.model.acceleration(w, self._input_at(t)), t, P00, P11)

    def add(self, m: DepthMeasurement) -> Outcome:
        """Fuse one measurement (module docstring): ACCEPTED; INVALID (non-finite, unknown kind,
        bad variance); STALE (older than the filter); BUFFERED (a pressure sample spent on
        learning the surface pressure); NOT_INITIALISED (a heave rate before any depth)."""
        t, value = float(m.t), float(m.value)
        if m.kind not in KINDS or not (math.isfinite(t) and math.isfinite(value)):
            self.rejected += 1
            return Outcome.INVALID
        if m.variance is not None and not (math.isfinite(m.variance) and m.variance > 0.0):
            self.rejected += 1
            return Outcome.INVALID
        if self._x is not None and t < self._t:
            self.rejected += 1
            return Outcome.STALE
        cfg = self.config
        if m.kind == PRESSURE:
            if self._surface is None:
                z_now = self._predicted(t)[0][0] if self._x is not None else 0.0
                self._surface_sum += value - cfg.rho * G * z_now
                self._surface_n += 1
                if self._surface_n >= cfg.surface_samples:
                    self._surface = self._surface_sum / self._surface_n
                return Outcome.BUFFERED
            z_meas = (value - self._surface) / (cfg.rho * G)
            var = m.variance / (cfg.rho * G) ** 2 if m.variance is not None else cfg.pressure_depth_std ** 2
            return self._fuse_depth(t, z_meas, var)
        if m.kind == DEPTH:
            var = m.variance if m.variance is not None else cfg.depth_std ** 2
            return self._fuse_depth(t, value, var)
        if self._x is None:
            return Outcome.NOT_INITIALISED   # a rate alone cannot initialise the depth
        var = m.variance if m.variance is not None else cfg.heave_rate_std ** 2
        self._advance(t)
        self._update(1, value, var)
        return Outcome.ACCEPTED

    def _fuse_depth(self, t: float, z_meas: float, var: float) -> Outcome:
        if self._x is None:
            self._x = (z_meas, 0.0)
            self._P = (var, 0.0, self.config.w_std ** 2)
            self._t = t
            return Outcome.ACCEPTED
        self._advance(t)
        self._update(0, z_meas, var)
        return Outcome.ACCEPTED

    def _update(self, index: int, value: float, var: float) -> None:
        """The Kalman update by one scalar measurement of state ``index`` (0: z, 1: w) with
        variance ``var``: H = e_index, K = P H^T / (H P H^T + var), P <- P - K H P."""
        assert self._x is not None
        z, w = self._x
        P00, P01, P11 = self._P
        ph0, ph1 = (P00, P01) if index == 0 else (P01, P11)   # P H^T
        s = (P00 if index == 0 else P11) + var
        k0, k1 = ph0 / s, ph1 / s
        r = value - (z if index == 0 else w)
        self._x = (z + k0 * r, w + k1 * r)
        self._P = (P00 - k0 * ph0, P01 - k0 * ph1, P11 - k1 * ph1)


__all__ = ["DEPTH", "HEAVE_RATE", "KINDS", "PRESSURE", "RHO_FRESH", "DepthEstimate", "DepthFilter",
           "DepthFilterConfig", "DepthMeasurement"]
