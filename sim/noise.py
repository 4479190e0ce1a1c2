"""The paper's process and measurement noise (paper §4.3, docs/estimator.md), seeded.

Per sampling step k (dt = 0.01 s in the paper), with ``x = [x, y, psi, u, v, r]`` (NED pose m, m,
rad; body FRD velocity m/s, m/s, rad/s):

- **process noise**, added to the plant after each RK4 step (the discrete-time model the paper's
  KF/EKF assume): ``x[k+1] = rk4(x[k], tau[k], dt) + w[k]``, ``w[k] ~ N(0, diag(Q))`` with
  ``Q = [1e-5, 1e-5, 1e-6]`` on the pose and ``[1e-3, 1e-3, 1e-4]`` on the velocity. The variances
  are per paper sampling period (``period`` = 0.01 s: they are the filters' Q, as the paper prints
  them), and scale as a random walk, ``Q dt / period``, when the step dt differs (the convention of
  ``config/estimator.yaml``, so plant and filter agree).
- **measurement noise**, ten times the process variances, added to what the sensors report at
  every step: ``z[k] = x[k] + v[k]``, ``v[k] ~ N(0, 10 diag(Q))``, heading wrapped to [-pi, pi).
  The sensors are a position fix ``[x, y]``, a heading ``psi``, a body velocity ``[u, v]`` (DVL)
  and a yaw rate ``r`` (gyro), all at every step.

``process_scale`` scales the process noise the plant gets (1: the paper's; 0: none, measurement
noise only, as the SITL's ``--noise paper`` adds it to what the vehicle reports while its plant
stays noiseless: ``SITL_NOISE``, the offline reference of a noisy demo flight). The filters' Q and
the measurement variances do not depend on it.

Randomness comes only from the ``numpy.random.Generator`` passed in (``make_rng(seed)``), so a
run is reproducible from its seed; nothing here keeps state.

**A vehicle's sensors** (``SensorModel``, ``sim --noise bluerov2``, ``demo --noise bluerov2``): what
a BlueROV2's companion receives is ArduSub's EKF output, not raw sensors. The model adds to the
true state the errors of that output with a DVL, a USBL, a compass, a gyro and a Bar30: white
noise, random-walk drift and fix jumps, each changing only at its sensor's update (zero-order
hold between updates, whatever the stream rate). The figures and their sources are in
``config/sensors/bluerov2.yaml`` (``load_sensor_figures``); docs/smoothness.md describes the model.
Its draws are pure functions of (seed, channel, update index), so the SITL and the offline
runner's schedule (``sim.schedule``) see the same errors at the same times; it keeps its
cumulative channels (dead reckoning, compass bias) as they grow.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from autopilot.estimation.measurements import Measurement, MeasurementKind
from autopilot.vehicle.model import wrap_angle, wrap_angle_float

Array = NDArray[np.float64]


@dataclass(frozen=True)
class NoiseModel:
    """Variances per sampling step of the additive Gaussian noises (see module doc).

    ``process_position_var`` is on ``[x (m^2), y (m^2), psi (rad^2)]``, ``process_velocity_var`` on
    ``[u (m^2/s^2), v (m^2/s^2), r (rad^2/s^2)]``; the measurement variances are
    ``measurement_factor`` times these.
    """

    process_position_var: tuple[float, float, float] = (1e-5, 1e-5, 1e-6)
    process_velocity_var: tuple[float, float, float] = (1e-3, 1e-3, 1e-4)
    measurement_factor: float = 10.0
    period: float = 0.01
    process_scale: float = 1.0

    def __post_init__(self) -> None:
        values = (*self.process_position_var, *self.process_velocity_var, self.measurement_factor,
                  self.process_scale)
        if (len(self.process_position_var) != 3 or len(self.process_velocity_var) != 3
                or not all(np.isfinite(values)) or min(values) < 0):
            raise ValueError(f"noise variances must be 3 + 3 finite numbers >= 0 and factors >= 0, "
                             f"got {self}")
        if not (np.isfinite(self.period) and self.period > 0):
            raise ValueError(f"noise period must be > 0 s, got {self.period}")

    @property
    def process_var(self) -> Array:
        """Diagonal of the process covariance per ``period`` on ``[x, y, psi, u, v, r]``."""
        return np.array([*self.process_position_var, *self.process_velocity_var], dtype=float)

    @property
    def measurement_var(self) -> Array:
        """Diagonal of the measurement covariance on ``[x, y, psi, u, v, r]`` (factor x process)."""
        return self.measurement_factor * self.process_var

    def as_json(self) -> dict[str, list[float] | float | str]:
        """The settings and how they are applied, for a study's JSON record."""
        return {"process_position_var": list(self.process_position_var),
                "process_velocity_var": list(self.process_velocity_var),
                "measurement_factor": self.measurement_factor, "period_s": self.period,
                "process_scale": self.process_scale,
                "applied": "additive Gaussian: process after each RK4 step (variance x process_scale "
                           "x dt / period), measurement on every sensor sample at every step"}


PAPER_NOISE = NoiseModel()
"""The paper's values (§4.3)."""

SITL_NOISE = NoiseModel(process_scale=0.0)
"""What ``uuv-autopilot sim --noise paper`` does: the paper's measurement noise on what the
vehicle reports, no process noise on its plant."""


def make_rng(seed: int) -> np.random.Generator:
    """The one source of randomness of a run (PCG64 seeded with ``seed``)."""
    return np.random.default_rng(seed)


def process_sigma(noise: NoiseModel, dt: float) -> Array:
    """The process noise's standard deviations ``sqrt(diag(Q) x process_scale x dt / period)`` on
    ``[x, y, psi, u, v, r]`` for a plant step of dt (s): what :func:`process_noise` scales its
    draws by."""
    scale = noise.process_scale * dt / noise.period
    sigma: Array = np.sqrt(noise.process_var * scale)
    return sigma


def process_noise(noise: NoiseModel, rng: np.random.Generator, dt: float,
                  shape: tuple[int, ...] = ()) -> Array:
    """One step's process noise ``w ~ N(0, diag(Q) dt / period)``, shape ``(*shape, 6)``, to add to
    the state after a plant step of dt (s)."""
    return rng.standard_normal((*shape, 6)) * process_sigma(noise, dt)


def measured_state(state: Array, noise: NoiseModel, rng: np.random.Generator) -> Array:
    """``z = x + v``, ``v ~ N(0, R)``, shape of ``state`` ``(..., 6)``; heading wrapped to [-pi, pi)."""
    return measure(np.asarray(state, dtype=float), np.sqrt(noise.measurement_var), rng)


def measure(state: Array, sigma: Array, rng: np.random.Generator) -> Array:
    """:func:`measured_state` with the measurement noise's standard deviations ``sigma`` =
    ``sqrt(diag(R))`` (6,) given (a run computes them once): ``z = x + sigma n``, ``n ~ N(0, 1)``
    drawn in the same order, heading wrapped to [-pi, pi) (``wrap_angle``)."""
    z: Array = state + rng.standard_normal(state.shape) * sigma
    if z.size <= 48:  # a few vehicles: the float wrap (equal to wrap_angle's, and cheaper)
        rows = z.reshape(-1, 6)
        for row in rows:
            row[2] = wrap_angle_float(float(row[2]))
    else:
        z[..., 2] = wrap_angle(z[..., 2])
    return z


def sensor_variances(noise: NoiseModel) -> tuple[Array, Array, Array, Array]:
    """The four sensors' measurement variances (``noise.measurement_var`` split as
    :func:`sensor_measurements` splits a sample: ``[x, y]`` m^2, ``[psi]`` rad^2, ``[u, v]``
    m^2/s^2, ``[r]`` rad^2/s^2), read-only, to compute once per run."""
    r = noise.measurement_var
    parts = (r[0:2].copy(), r[2:3].copy(), r[3:5].copy(), r[5:6].copy())
    for part in parts:
        part.setflags(write=False)
    return parts


def sensor_measurements(z: Array, t: float, noise: NoiseModel, source: str = "sim",
                        variance: tuple[Array, Array, Array, Array] | None = None) -> list[Measurement]:
    """One vehicle's noisy sample ``z`` (6,) split into the four sensors' measurements at time t (s).

    Each carries its variance (``noise.measurement_var``, or the same split given once as
    ``variance``: :func:`sensor_variances`, shared read-only), so an estimator can weigh it.
    """
    z = np.asarray(z, dtype=float)
    if z.shape != (6,):
        raise ValueError(f"sensor_measurements takes one vehicle's sample (6,), got {z.shape}")
    r_pos, r_psi, r_vel, r_rate = variance if variance is not None else sensor_variances(noise)
    return [
        Measurement(MeasurementKind.POSITION, t, z[0:2].copy(), r_pos, source),
        Measurement(MeasurementKind.HEADING, t, z[2:3].copy(), r_psi, source),
        Measurement(MeasurementKind.BODY_VELOCITY, t, z[3:5].copy(), r_vel, source),
        Measurement(MeasurementKind.YAW_RATE, t, z[5:6].copy(), r_rate, source),
    ]


# ---------------------------------------------------------------------------------------------
# A BlueROV2's sensors as its companion sees them (``sim --noise bluerov2``)
# ---------------------------------------------------------------------------------------------

SENSOR_MODELS_FOLDER = "sensors"
"""Config folder of the sensor models (``config/sensors/<name>.yaml``)."""

# Seeded streams: one per channel, each draw a pure function of (seed, channel, update index).
_VELOCITY, _FIX, _HEADING, _HEADING_WALK, _YAW_RATE, _DEPTH, _CONSTANTS = range(7)
_GYRO_ENBW = 1.11
"""Noise-equivalent bandwidth of ArduPilot's 2nd-order gyro low-pass, per Hz of cut-off."""


@dataclass(frozen=True)
class SensorFigures:
    """The figures of a :class:`SensorModel`, in SI units (rad, rad/s; see
    ``config/sensors/bluerov2.yaml`` for each one's source).

    Velocity (DVL): ``velocity_rate`` Hz, white ``velocity_white`` m/s per update, a constant bias
    of std ``velocity_bias`` m/s per axis. Position: ``position_source`` "usbl" (dead reckoning
    corrected at ``fix_rate`` Hz by fixes of std ``fix_sigma`` m) or "dvl" (dead reckoning alone),
    a dead-reckoning drift of std ``position_drift`` m/s per axis. Heading: ``heading_rate`` Hz,
    white ``heading_white`` rad, a bias starting at std ``heading_bias`` rad and wandering by
    ``heading_walk`` rad/sqrt(s). Yaw rate: ``yaw_rate_rate`` Hz, white ``yaw_rate_white`` rad/s,
    constant bias std ``yaw_rate_bias``. Depth: ``depth_rate`` Hz, white ``depth_white`` m.
    """

    name: str = "bluerov2-dvl-usbl"
    velocity_rate: float = 5.0
    velocity_white: float = 0.005
    velocity_bias: float = 0.001
    position_source: str = "usbl"
    position_drift: float = 0.003
    fix_rate: float = 2.0
    fix_sigma: float = 0.10
    heading_rate: float = 10.0
    heading_white: float = float(np.radians(0.5))
    heading_bias: float = float(np.radians(1.0))
    heading_walk: float = float(np.radians(0.065))
    yaw_rate_rate: float = 400.0
    yaw_rate_white: float = float(np.radians(0.004) * np.sqrt(_GYRO_ENBW * 20.0))
    yaw_rate_bias: float = float(np.radians(0.01))
    depth_rate: float = 20.0
    depth_white: float = 20.0 / (997.0 * 9.80665)

    def __post_init__(self) -> None:
        rates = (self.velocity_rate, self.fix_rate, self.heading_rate, self.yaw_rate_rate, self.depth_rate)
        sigmas = (self.velocity_white, self.velocity_bias, self.position_drift, self.fix_sigma,
                  self.heading_white, self.heading_bias, self.heading_walk, self.yaw_rate_white,
                  self.yaw_rate_bias, self.depth_white)
        if not all(np.isfinite(r) and r > 0 for r in rates):
            raise ValueError(f"sensor rates must be finite and > 0 Hz, got {rates}")
        if not all(np.isfinite(s) and s >= 0 for s in sigmas):
            raise ValueError(f"sensor standard deviations must be finite and >= 0, got {sigmas}")
        if self.position_source not in ("usbl", "dvl"):
            raise ValueError(f"position source must be usbl or dvl, got {self.position_source!r}")

    @property
    def dead_reckoning_rate(self) -> float:
        """Variance (m^2/s) per second per axis of the dead reckoning's random walk: the DVL's
        white error integrated, ``velocity_white^2 / velocity_rate``."""
        return self.velocity_white ** 2 / self.velocity_rate

    @property
    def fix_gain(self) -> float:
        """The EKF's steady-state gain K at a USBL fix (0 without fixes): a scalar Kalman filter of
        a random walk of variance ``dead_reckoning_rate / fix_rate`` per fix against ``fix_sigma^2``."""
        if self.position_source != "usbl":
            return 0.0
        q, r = self.dead_reckoning_rate / self.fix_rate, self.fix_sigma ** 2
        if r == 0:
            return 1.0
        p_prior = (q + np.sqrt(q * q + 4.0 * q * r)) / 2.0
        return float(p_prior / (p_prior + r))

    @property
    def variance(self) -> tuple[float, float, float, float, float, float]:
        """The reported variances ``[x, y, psi, u, v, r]`` (ODOMETRY's covariances): the EKF's
        steady-state position variance after a fix (without fixes: a minute of dead reckoning),
        and each other channel's white plus bias variance."""
        if self.position_source == "usbl":
            k = self.fix_gain
            pos = k * self.fix_sigma ** 2 if k < 1.0 else self.fix_sigma ** 2
        else:
            pos = self.dead_reckoning_rate * 60.0 + (self.position_drift * 60.0) ** 2
        pos = max(pos, 1e-12)
        psi = self.heading_white ** 2 + self.heading_bias ** 2
        vel = self.velocity_white ** 2 + self.velocity_bias ** 2
        r = self.yaw_rate_white ** 2 + self.yaw_rate_bias ** 2
        return (pos, pos, max(psi, 1e-12), max(vel, 1e-12), max(vel, 1e-12), max(r, 1e-12))

    def as_json(self) -> dict[str, float | str]:
        """The figures (SI) and how they are applied, for a report's JSON."""
        out: dict[str, float | str] = {f: getattr(self, f) for f in self.__dataclass_fields__}
        out["fix_gain"] = self.fix_gain
        out["applied"] = ("EKF-output errors held between sensor updates: DVL white + bias on u, v; "
                          "dead-reckoned position (random walk + drift) pulled by K at each USBL fix; "
                          "heading white + wandering bias; gyro white + bias on r; baro white on z")
        return out


def load_sensor_figures(name_or_path: str = "bluerov2") -> SensorFigures:
    """The figures of ``config/sensors/<name>.yaml`` (or a YAML path), degrees and mbar converted
    to SI. Unknown keys are errors (ConfigError names the file and key)."""
    from pathlib import Path

    from autopilot.config import ConfigError, config_file, load_yaml

    path = Path(name_or_path) if name_or_path.endswith((".yaml", ".yml")) else config_file(
        SENSOR_MODELS_FOLDER, f"{name_or_path}.yaml")
    data = load_yaml(path)
    src = str(path)
    known = {"name": None, "velocity": {"rate", "white_sigma", "bias_sigma"},
             "position": {"source", "drift_sigma", "fix_rate", "fix_sigma"},
             "heading": {"rate", "white_sigma", "bias_sigma", "bias_walk"},
             "yaw_rate": {"rate", "noise_density", "bandwidth", "bias_sigma"},
             "depth": {"rate", "white_sigma_mbar"}}
    for key, value in data.items():
        if key not in known:
            raise ConfigError(src, key, f"unknown key (expected one of {', '.join(known)})")
        fields = known[key]
        if fields is None:
            continue
        if not isinstance(value, dict):
            raise ConfigError(src, key, "expected a mapping")
        for sub in value:
            if sub not in fields:
                raise ConfigError(src, f"{key}.{sub}",
                                  f"unknown key (expected one of {', '.join(sorted(fields))})")

    def num(section: str, key: str) -> float:
        try:
            v = float(data[section][key])
        except KeyError:
            raise ConfigError(src, f"{section}.{key}", "missing") from None
        except (TypeError, ValueError):
            raise ConfigError(src, f"{section}.{key}",
                              f"expected a number, got {data[section][key]!r}") from None
        if not np.isfinite(v) or v < 0:
            raise ConfigError(src, f"{section}.{key}", f"expected a finite number >= 0, got {v!r}")
        return v

    rad = float(np.pi / 180.0)
    try:
        return SensorFigures(
            name=str(data.get("name", path.stem)),
            velocity_rate=num("velocity", "rate"), velocity_white=num("velocity", "white_sigma"),
            velocity_bias=num("velocity", "bias_sigma"),
            position_source=str(data["position"].get("source", "usbl")),
            position_drift=num("position", "drift_sigma"), fix_rate=num("position", "fix_rate"),
            fix_sigma=num("position", "fix_sigma"),
            heading_rate=num("heading", "rate"), heading_white=num("heading", "white_sigma") * rad,
            heading_bias=num("heading", "bias_sigma") * rad, heading_walk=num("heading", "bias_walk") * rad,
            yaw_rate_rate=num("yaw_rate", "rate"),
            yaw_rate_white=num("yaw_rate", "noise_density") * rad * float(
                np.sqrt(_GYRO_ENBW * num("yaw_rate", "bandwidth"))),
            yaw_rate_bias=num("yaw_rate", "bias_sigma") * rad,
            depth_rate=num("depth", "rate"),
            depth_white=num("depth", "white_sigma_mbar") * 100.0 / (997.0 * 9.80665))
    except KeyError as exc:
        raise ConfigError(src, str(exc.args[0]), "missing section") from None
    except ValueError as exc:
        raise ConfigError(src, "<figures>", str(exc)) from None


class SensorModel:
    """The errors of the EKF outputs a BlueROV2 reports (ATTITUDE, LOCAL_POSITION_NED, ODOMETRY),
    with a DVL, a USBL, a compass, a gyro and a Bar30: the true state plus an error that changes
    only at its sensor's updates (zero-order hold in between, whatever the stream rate).

    Per channel, with update k of a sensor at rate f at t_k = k / f:

    - velocity ``u, v``: ``w_k + b``, w_k ~ N(0, velocity_white^2) per axis, b ~ N(0, velocity_bias^2)
      constant over the run;
    - position ``x, y`` (dead reckoning): at each DVL update ``e += (d + w_k) / f_dvl`` (the same
      w_k the velocity reports, d ~ N(0, position_drift^2) constant): a random walk of variance
      ``velocity_white^2 / f_dvl`` per second plus a drift; with a USBL, at each fix j (at j /
      fix_rate) ``e <- (1 - K) e + K n_j``, n_j ~ N(0, fix_sigma^2), K the EKF's steady-state gain
      (``SensorFigures.fix_gain``): small jumps at the fix rate;
    - heading ``psi``: ``c_k + beta_k``, c_k ~ N(0, heading_white^2), beta a random walk from
      N(0, heading_bias^2) with steps N(0, heading_walk^2 / f);
    - yaw rate ``r``: white N(0, yaw_rate_white^2) at the gyro's rate plus a constant bias;
    - depth ``z``: white N(0, depth_white^2) at the baro's rate.

    Every draw is a pure function of ``(seed, channel, k)``: the same seed gives the same errors at
    the same times, whatever asks and how often (the SITL at its stream rates, the offline runner's
    schedule); the cumulative channels (position, heading bias) are kept as they grow. The errors do
    not depend on the true state. ``measure_at`` adds them (heading wrapped)."""

    is_zero = False

    def __init__(self, figures: SensorFigures | None = None, seed: int = 0) -> None:
        self.figures = figures or SensorFigures()
        self.seed = int(seed)
        f = self.figures
        c = self._rng(_CONSTANTS, 0)
        self._velocity_bias = c.standard_normal(2) * f.velocity_bias
        self._drift = c.standard_normal(2) * f.position_drift
        self._yaw_rate_bias = float(c.standard_normal() * f.yaw_rate_bias)
        self._heading_bias = [float(c.standard_normal() * f.heading_bias)]
        self._pos_t: list[float] = [0.0]
        self._pos_e: list[Array] = [np.zeros(2)]
        self._pos_next = (1, 1)   # next DVL update and next fix index
        self._cache: dict[tuple[int, int], Array] = {}

    @property
    def variance(self) -> tuple[float, float, float, float, float, float]:
        """The variances the vehicle reports (``SensorFigures.variance``)."""
        return self.figures.variance

    def _rng(self, channel: int, k: int) -> np.random.Generator:
        return np.random.default_rng([self.seed, 0x5E5, channel, k])

    def _white(self, channel: int, k: int, size: int, sigma: float) -> Array:
        key = (channel, k)
        v = self._cache.get(key)
        if v is None:
            if len(self._cache) > 64:
                self._cache.clear()
            v = self._rng(channel, k).standard_normal(size) * sigma
            self._cache[key] = v
        return v

    @staticmethod
    def index(t: float, rate: float) -> int:
        """The update in force at t (s) of a sensor at ``rate`` Hz (updates at k / rate from 0)."""
        return max(0, int(np.floor(t * rate + 1e-9)))

    # ---- channels (each the error at time t, s) -------------------------------------------
    def velocity_error(self, t: float) -> Array:
        """[du, dv] (m/s)."""
        f = self.figures
        k = self.index(t, f.velocity_rate)
        return self._white(_VELOCITY, k, 2, f.velocity_white) + self._velocity_bias

    def position_error(self, t: float) -> Array:
        """[dx, dy] (m): dead reckoning, corrected at the fixes (see the class doc)."""
        f = self.figures
        times, errors = self._pos_t, self._pos_e
        usbl = f.position_source == "usbl"
        k_gain = f.fix_gain
        while times[-1] <= t + 1e-9:
            k, j = self._pos_next
            t_dvl, t_fix = k / f.velocity_rate, (j / f.fix_rate if usbl else np.inf)
            e = errors[-1]
            if t_dvl <= t_fix + 1e-12:
                w = self._white(_VELOCITY, k, 2, f.velocity_white)
                e = e + (self._drift + w) / f.velocity_rate
                self._pos_next = (k + 1, j)
                t_event = t_dvl
            else:
                n = self._rng(_FIX, j).standard_normal(2) * f.fix_sigma
                e = (1.0 - k_gain) * e + k_gain * n
                self._pos_next = (k, j + 1)
                t_event = t_fix
            if t_event <= times[-1] + 1e-12:   # two events at once: one update
                errors[-1] = e
            else:
                times.append(float(t_event))
                errors.append(e)
        i = bisect.bisect_right(times, t + 1e-9) - 1
        return errors[max(i, 0)]

    def heading_error(self, t: float) -> float:
        """dpsi (rad): white plus the wandering bias."""
        f = self.figures
        k = self.index(t, f.heading_rate)
        bias = self._heading_bias
        step = f.heading_walk / np.sqrt(f.heading_rate)
        while len(bias) <= k:
            bias.append(bias[-1] + float(self._rng(_HEADING_WALK, len(bias)).standard_normal()) * step)
        return float(self._white(_HEADING, k, 1, f.heading_white)[0]) + bias[k]

    def yaw_rate_error(self, t: float) -> float:
        """dr (rad/s): the gyro's white noise plus its residual bias."""
        f = self.figures
        return float(self._white(_YAW_RATE, self.index(t, f.yaw_rate_rate), 1, f.yaw_rate_white)[0]
                     ) + self._yaw_rate_bias

    def depth_error(self, t: float) -> float:
        """dz (m, down): the baro's white noise."""
        f = self.figures
        return float(self._white(_DEPTH, self.index(t, f.depth_rate), 1, f.depth_white)[0])

    def errors(self, t: float) -> Array:
        """``[dx, dy, dpsi, du, dv, dr]`` at t (s)."""
        p, v = self.position_error(t), self.velocity_error(t)
        return np.array([p[0], p[1], self.heading_error(t), v[0], v[1], self.yaw_rate_error(t)])

    def measure_at(self, eta: Array, nu: Array, t: float) -> tuple[Array, Array]:
        """The reported (eta, nu) at t (s): NED pose (heading wrapped) and body velocity, the true
        ones plus the errors."""
        e = self.errors(t)
        eta_m = np.asarray(eta, dtype=float)[:3] + e[:3]
        eta_m[2] = float(wrap_angle(eta_m[2]))
        return eta_m, np.asarray(nu, dtype=float)[:3] + e[3:]

    def as_json(self) -> dict[str, float | str | int]:
        return {**self.figures.as_json(), "seed": self.seed}


def sensor_model_names() -> list[str]:
    """The sensor models in ``config/sensors`` (``bluerov2``: DVL + USBL; ``bluerov2_dvl``: DVL alone),
    the choices of ``sim --noise`` and ``demo --noise`` beside ``none`` and ``paper``."""
    from autopilot.config import config_names

    return [n for n in config_names(SENSOR_MODELS_FOLDER) if n not in ("none", "paper")]


def sensor_model(name: str, seed: int = 0) -> SensorModel:
    """The sensor model of ``config/sensors/<name>.yaml`` with its seed."""
    return SensorModel(load_sensor_figures(name), seed)
