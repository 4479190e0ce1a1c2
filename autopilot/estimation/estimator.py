"""The state estimator the controller uses: KF on the kinematics + EKF on the dynamics (paper §4.3).

Frames and units: pose ``eta = [x, y, psi]`` in NED (m, m, rad), body FRD velocity
``nu = [u, v, r]`` (m/s, m/s, rad/s), body wrench ``tau = [X, Y, N]`` (N, N, N m), time ``t`` (s)
on the vehicle clock, taken only from measurements and arguments (no clock is read).

Asynchronous, multi-rate measurements (``Measurement``: kind, time stamp, value). ``add``:

1. rejects a malformed or non-finite measurement (``INVALID``), one whose kind and time stamp
   equal the previous one of that kind (``DUPLICATE``), one older than the filter time
   (``STALE``: never applied backwards);
2. predicts both filters to ``measurement.t``: the EKF (``dynamic_ekf.py``) with the vehicle
   model driven by the input set with ``set_input`` (piecewise constant, change points honoured),
   the KF (``kinematic_kf.py``) with the EKF's velocity through ``J(psi)``;
3. gates the innovation (chi-square, ``gating.py``; heading innovations wrapped to [-pi, pi)):
   inside the gate the filter updates (``ACCEPTED``), outside it does not (``GATED``). After
   ``max_consecutive_rejections`` gated measurements of one kind in a row, the next gated one
   re-initialises the measured components from it, with the measurement variance and zero
   cross-covariance (``REINITIALISED``): a sustained step is believed, a single outlier is not.

A covariance that stops being finite and positive definite resets that filter (logged warning,
counted in ``status.resets``): the state is kept if finite (else the velocity goes to 0 and the
pose waits for a new fix) and the covariance returns to its initial value. A measurement more
than ``max_gap`` s after the filter time resets both filters, which re-initialise from it.

Initialisation: from the first position and heading fixes (velocity 0 with
``initial_velocity_variance``; velocity measurements before that are ``NOT_INITIALISED``), or
explicitly with ``initialize(eta, nu, t)``.

``estimate_at(t)`` is a prediction of the means only; it never changes the filters. Its
``nu_dot`` is the model's acceleration ``M^-1 (tau - C nu - D nu)`` at the estimated velocity and
the current input: the acceleration docs/control-law.md asks for (e_dot from the model, not a difference).

Thruster lag (``prediction.thrust_time_constant`` T, 0 = none, the paper's): the thrusters follow
the input as a first-order lag, so the EKF's model is driven by the wrench *acting*,
``f(s) = c + (f0 - c) exp(-s / T)`` over each sub-step (held at its mean), and ``nu_dot`` is the
model's acceleration at the acting wrench (docs/estimator.md, docs/smoothness.md).
``EstimatorConfig.for_unknown_input`` gives the variances for an output whose wrench is a guess.

Use in a loop (one vehicle)::

    est = StateEstimator(load_vehicle("paper_uuv"))          # config/estimator.yaml
    for m in measurements_up_to(t):  est.add(m)              # any order of kinds, any rates
    if est.valid:
        estimate = est.estimate_at(t)                        # autopilot.state.Estimate
        tau = controller(estimate, reference(t))
    est.set_input(tau, t)                                    # tau applies from t on

Speed: ``add`` and ``estimate_at`` are on the control loop's hot path (100 Hz, and 5x real time
against SITL). Their arithmetic is compiled (``estimation.kernels``, numba through
``autopilot.jit``; the same functions run as plain Python without it): one kernel call per
``add`` after the validation (``kernels.fuse``: the prediction with its sub-steps, input schedule
and thruster lag, both health checks, the innovation, the gate distance and the Joseph update),
one per ``estimate_at`` (``kernels.estimate``) and one per ``set_input``. They work on one float64
array holding both filters and the acting wrench, and one holding the input schedule; this class
keeps what must stay Python: the measurement objects, outcomes, counters, streaks and logging.
The filters' filterpy views (``filterpy_filter``, built on first use) read and write that array.
The tests check the kernels against their plain functions and filterpy's predict/update and the
numpy model (to 1e-9), and that the hot path never compiles (the kernels are warmed at import).
``uuv-autopilot bench estimation`` times them.

Measurement rates matter with the paper's noise: its process variances are per 0.01 s, so
between 5 Hz fixes the state wanders by more than one measurement's noise and no filter can
beat the raw value by much; at the paper's 0.01 s sampling the estimate's RMSE is about half
the raw measurement's (tests/test_estimator.py).
"""

from __future__ import annotations

import dataclasses
import enum
import logging
import math
import os
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from autopilot.config import ConfigError, Section, config_file, load_yaml
from autopilot.estimation import kernels
from autopilot.estimation.dynamic_ekf import COMPONENTS as DYNAMIC_COMPONENTS
from autopilot.estimation.dynamic_ekf import DynamicEKF
from autopilot.estimation.float_kalman import Vector
from autopilot.estimation.gating import RejectionStreaks, consistent
from autopilot.estimation.kinematic_kf import COMPONENTS as KINEMATIC_COMPONENTS
from autopilot.estimation.kinematic_kf import KINEMATIC_KINDS, KinematicKF
from autopilot.estimation.measurements import Measurement, MeasurementKind
from autopilot.state import Estimate
from autopilot.vehicle.kernels import model_params
from autopilot.vehicle.model import VehicleModel, wrap_angle_float

Array = NDArray[np.float64]

log = logging.getLogger(__name__)


# --------------------------------------------------------------------------------------------
# Configuration


@dataclass(frozen=True)
class EstimatorConfig:
    """Estimator settings; defaults are the paper's (§4.3). See ``config/estimator.yaml``.

    Process variances are added per ``process_noise_period`` s (the paper's sample time):
    ``pose_process_variance`` x, y (m^2, NED), psi (rad^2); ``velocity_process_variance`` u, v
    ((m/s)^2, body FRD), r ((rad/s)^2). Measurement variances are per measurement; the gates are
    chi-square thresholds on the innovation's squared Mahalanobis distance.
    """

    process_noise_period: float = 0.01
    pose_process_variance: tuple[float, ...] = (1e-5, 1e-5, 1e-6)
    velocity_process_variance: tuple[float, ...] = (1e-3, 1e-3, 1e-4)
    unknown_input_process_variance: tuple[tuple[float, ...], tuple[float, ...]] | None = None
    """``process_noise.unknown_input`` (``pose``, ``velocity``): the process variances for an
    output that cannot tell the wrench it makes (``ardusub-guided``: ArduSub's own loop makes it,
    the estimator's input is a guess); None: the same as otherwise. See ``for_unknown_input``."""
    position_variance: tuple[float, ...] = (1e-4, 1e-4)
    heading_variance: float = 1e-5
    body_velocity_variance: tuple[float, ...] = (1e-2, 1e-2)
    yaw_rate_variance: float = 1e-3
    gate_position: float = 18.42
    gate_heading: float = 15.13
    gate_body_velocity: float = 18.42
    gate_yaw_rate: float = 15.13
    max_consecutive_rejections: int = 5
    min_reinit_time: float = 1.0
    initial_velocity_variance: tuple[float, ...] = (1.0, 1.0, 0.25)
    max_step: float = 0.05
    max_gap: float = 5.0
    velocity_error_correlation_time: float = 0.05
    thrust_time_constant: float = 0.0
    source: str = "<defaults>"

    def for_unknown_input(self) -> EstimatorConfig:
        """This config for an output whose achieved wrench is a guess: the ``unknown_input``
        process variances, and no thruster lag (there is no known wrench to lag); itself when
        the file gives none."""
        if self.unknown_input_process_variance is None:
            return self
        pose, velocity = self.unknown_input_process_variance
        return dataclasses.replace(self, pose_process_variance=pose, velocity_process_variance=velocity,
                                   thrust_time_constant=0.0)

    def measurement_variance(self, kind: MeasurementKind) -> Array:
        """The configured variance of one measurement of ``kind``, shape (kind.size,)."""
        return np.asarray({
            MeasurementKind.POSITION: self.position_variance,
            MeasurementKind.HEADING: (self.heading_variance,),
            MeasurementKind.BODY_VELOCITY: self.body_velocity_variance,
            MeasurementKind.YAW_RATE: (self.yaw_rate_variance,),
        }[kind], dtype=float)

    def gate(self, kind: MeasurementKind) -> float:
        """The chi-square gate threshold for ``kind``."""
        return {
            MeasurementKind.POSITION: self.gate_position,
            MeasurementKind.HEADING: self.gate_heading,
            MeasurementKind.BODY_VELOCITY: self.gate_body_velocity,
            MeasurementKind.YAW_RATE: self.gate_yaw_rate,
        }[kind]


def estimator_config_from_mapping(mapping: Mapping[str, Any] | None,
                                  source: str = "<mapping>") -> EstimatorConfig:
    """Build the config from a mapping laid out as ``config/estimator.yaml``; unknown keys are errors."""
    d = EstimatorConfig()
    root = Section(mapping, source)
    pn = root.take_section("process_noise")
    period = pn.take_float("period", d.process_noise_period, positive=True)
    pose = pn.take_vector("pose", d.pose_process_variance, length=3, positive=True)
    vel = pn.take_vector("velocity", d.velocity_process_variance, length=3, positive=True)
    unknown: tuple[tuple[float, ...], tuple[float, ...]] | None = None
    if pn.take_raw("unknown_input", None) is not None:
        un = Section(mapping, source).take_section("process_noise").take_section("unknown_input")
        unknown = (un.take_vector("pose", length=3, positive=True),
                   un.take_vector("velocity", length=3, positive=True))
        un.done()
    pn.done()
    mn = root.take_section("measurement_noise")
    pos_var = mn.take_vector("position", d.position_variance, length=2, positive=True)
    head_var = mn.take_float("heading", d.heading_variance, positive=True)
    dvl_var = mn.take_vector("body_velocity", d.body_velocity_variance, length=2, positive=True)
    rate_var = mn.take_float("yaw_rate", d.yaw_rate_variance, positive=True)
    mn.done()
    g = root.take_section("gating")
    gates = [g.take_float(name, default, positive=True) for name, default in (
        ("position", d.gate_position), ("heading", d.gate_heading),
        ("body_velocity", d.gate_body_velocity), ("yaw_rate", d.gate_yaw_rate))]
    max_rej = g.take_int("max_consecutive_rejections", d.max_consecutive_rejections, min=1)
    min_reinit = g.take_float("min_reinit_time", d.min_reinit_time, min=0.0, max=60.0)
    g.done()
    ini = root.take_section("initial")
    vel0 = ini.take_vector("velocity_variance", d.initial_velocity_variance, length=3, positive=True)
    ini.done()
    pr = root.take_section("prediction")
    max_step = pr.take_float("max_step", d.max_step, positive=True)
    max_gap = pr.take_float("max_gap", d.max_gap, positive=True)
    tau_c = pr.take_float("velocity_error_correlation_time", d.velocity_error_correlation_time, min=0.0)
    lag = pr.take_float("thrust_time_constant", d.thrust_time_constant, min=0.0, max=10.0)
    pr.done()
    root.done()
    return EstimatorConfig(
        process_noise_period=period, pose_process_variance=pose, velocity_process_variance=vel,
        unknown_input_process_variance=unknown,
        position_variance=pos_var, heading_variance=head_var, body_velocity_variance=dvl_var,
        yaw_rate_variance=rate_var, gate_position=gates[0], gate_heading=gates[1],
        gate_body_velocity=gates[2], gate_yaw_rate=gates[3], max_consecutive_rejections=max_rej,
        min_reinit_time=min_reinit,
        initial_velocity_variance=vel0, max_step=max_step, max_gap=max_gap,
        velocity_error_correlation_time=tau_c, thrust_time_constant=lag, source=source,
    )


def load_estimator_config(path: str | os.PathLike[str] | None = None) -> EstimatorConfig:
    """Read ``config/estimator.yaml`` (or ``path``); a bad or unknown key raises ConfigError."""
    p = Path(path) if path is not None else config_file("estimator.yaml")
    if path is None and not p.exists():
        return EstimatorConfig()
    return estimator_config_from_mapping(load_yaml(p), str(p))


# --------------------------------------------------------------------------------------------
# Outcomes and status


class Outcome(enum.Enum):
    """What ``StateEstimator.add`` did with a measurement."""

    ACCEPTED = "accepted"              # fused
    GATED = "gated"                    # outside the innovation gate: not fused
    REINITIALISED = "reinitialised"    # gated once too often in a row: that part of the state reset to it
    BUFFERED = "buffered"              # kept to initialise the pose (waiting for position + heading)
    INITIALISED = "initialised"        # completed the initialisation
    NOT_INITIALISED = "not_initialised"  # a velocity measurement before the pose was known: dropped
    STALE = "stale"                    # older than the filter time: dropped
    DUPLICATE = "duplicate"            # same kind and time stamp as the previous one: dropped
    INVALID = "invalid"                # malformed, NaN or infinite: dropped

    __hash__ = object.__hash__  # counters key on outcomes: a C hash (see MeasurementKind)


@dataclass(frozen=True)
class EstimatorStatus:
    """A snapshot of the estimator's health and history (for telemetry and tests).

    ``counts[kind][outcome]`` (kind and outcome by their ``value`` strings; ``"unknown"`` for an
    object that is not a measurement of a known kind) counts every measurement ever added;
    ``resets`` counts filter resets by cause (``"kinematic"``, ``"dynamic"``: state or covariance
    not finite / not positive definite; ``"time_gap"``); ``invalid_inputs`` counts refused
    ``set_input`` calls;
    ``last_update_t`` (s) is the time of the last fused measurement; the covariance traces are in
    mixed units (m^2 + rad^2, (m/s)^2 + (rad/s)^2) and ``nan`` before initialisation.
    """

    initialised: bool
    time: float | None
    last_update_t: float | None
    counts: dict[str, dict[str, int]]
    resets: dict[str, int]
    invalid_inputs: int
    pose_covariance_trace: float
    velocity_covariance_trace: float

    def total(self, outcome: Outcome) -> int:
        """Measurements of every kind that had ``outcome``."""
        return sum(per_kind.get(outcome.value, 0) for per_kind in self.counts.values())

    def count(self, kind: MeasurementKind, outcome: Outcome) -> int:
        """Measurements of ``kind`` that had ``outcome``."""
        return self.counts.get(kind.value, {}).get(outcome.value, 0)

    @property
    def accepted(self) -> int:
        """Measurements fused, all kinds."""
        return self.total(Outcome.ACCEPTED)

    @property
    def gated(self) -> int:
        """Measurements rejected by the innovation gate, all kinds."""
        return self.total(Outcome.GATED)

    @property
    def stale(self) -> int:
        """Measurements older than the filter time, all kinds."""
        return self.total(Outcome.STALE)

    @property
    def duplicate(self) -> int:
        """Measurements repeating the previous time stamp of their kind."""
        return self.total(Outcome.DUPLICATE)

    @property
    def invalid(self) -> int:
        """Malformed or non-finite measurements, all kinds."""
        return self.total(Outcome.INVALID)

    @property
    def total_resets(self) -> int:
        """Filter resets, all causes."""
        return sum(self.resets.values())


class EstimatorNotInitialisedError(RuntimeError):
    """``estimate_at`` was asked before the estimator had a pose (check ``estimator.valid``)."""


# --------------------------------------------------------------------------------------------
# The estimator


_SCHEDULE_CAPACITY = 16  # rows of the input schedule to start with (grown when needed)


@dataclass(frozen=True, slots=True)
class _KindSettings:
    """What the estimator needs per measurement kind (looked up once per measurement)."""

    size: int          # components measured
    variance: Vector   # configured measurement variances (R diagonal)
    gate: float        # chi-square threshold on d2
    kinematic: bool    # fused by the pose KF (else by the velocity EKF)
    offset: int        # the filter's block in the state array (kernels.KIN / kernels.DYN)
    i: int             # the state components measured (j = -1 for one)
    j: int
    wrap: bool         # the filter keeps an angle (the pose KF: heading wrapped)


class StateEstimator:
    """KF (pose, NED) + EKF (body FRD velocity) fusing asynchronous measurements; see the module doc.

    ``model`` is the vehicle model of the process (paper eq. 1, decoupled eq. 3-5 / Fossen form); ``config``
    defaults to ``load_estimator_config()``.

    Both filters and the wrench acting at the filter time live in one float64 array (the layout
    of ``estimation.kernels``), the input schedule in another (rows ``[t, X, Y, N]``); the
    compiled kernels do the arithmetic of ``add`` and ``estimate_at`` on them, this class the
    validation, outcomes, counters, streaks and logging.
    """

    def __init__(self, model: VehicleModel, config: EstimatorConfig | None = None) -> None:
        self.model = model
        self.config = config if config is not None else load_estimator_config()
        c = self.config
        # The state (kernels' layout) in [:STATE_SIZE], estimate_at's scratch copy of it after it:
        # one array and no views of it kept, so that a deepcopy or a pickle stays one state.
        self._S = np.zeros(2 * kernels.STATE_SIZE)
        self._kin = KinematicKF(c.pose_process_variance, c.process_noise_period,
                                c.velocity_error_correlation_time, buffer=self._S, offset=kernels.KIN)
        self._dyn = DynamicEKF(model, c.velocity_process_variance, c.process_noise_period,
                               buffer=self._S, offset=kernels.DYN)
        self._C = np.concatenate([
            model_params(model), self._kin._q_rate, self._dyn._q_rate,
            [c.velocity_error_correlation_time, c.thrust_time_constant, c.max_step],
            c.initial_velocity_variance, [*c.position_variance, c.heading_variance]]).astype(np.float64)
        assert self._C.shape == (kernels.N_CONFIG,)
        self._max_gap = float(c.max_gap)  # floats only into the kernels: no compile in a cycle
        # The input schedule: rows (time from which it applies, X, Y, N), strictly increasing
        # times, never empty (row 0 from -inf).
        self._sched = np.zeros((_SCHEDULE_CAPACITY, kernels.SCHEDULE_COLUMNS))
        self._sched[0, 0] = -math.inf
        self._n_inputs = 1
        self._counts: Counter[tuple[MeasurementKind | None, Outcome]] = Counter()
        self._resets: Counter[str] = Counter()
        self._invalid_inputs = 0
        self._kinds = {kind: _make_settings(kind, c) for kind in MeasurementKind}
        self._clear_state()

    def _clear_state(self) -> None:
        self._t: float | None = None
        self._initialised = False
        self._pending: dict[MeasurementKind, tuple[float, Vector, Vector]] = {}
        self._last_t: dict[MeasurementKind, float] = {}
        self._streaks = RejectionStreaks()
        self._last_update_t: float | None = None
        # the wrench acting at the filter time (thruster lag)
        self._S[kernels.THRUST:kernels.THRUST + 3] = 0.0
        self.last_innovation: tuple[MeasurementKind, float, Outcome] | None = None
        """The latest gated measurement's kind, its innovation's squared Mahalanobis distance
        (the NIS: chi-square with ``kind.size`` degrees of freedom when the filter is consistent)
        and what was done with it; None before the first (sim.tune_estimator reads it)."""

    # ---- public API ------------------------------------------------------------------------

    @property
    def valid(self) -> bool:
        """True when initialised and both covariances are finite and positive definite."""
        return self._initialised and bool(kernels.both_healthy(self._S))

    @property
    def time(self) -> float | None:
        """The filters' time (s): the latest fused or predicted-to measurement time; None before init."""
        return self._t

    @property
    def pose_covariance(self) -> Array:
        """Covariance of ``[x, y, psi]`` (m^2, rad^2, NED) at ``time``, a copy."""
        return self._kin.P

    @property
    def velocity_covariance(self) -> Array:
        """Covariance of ``[u, v, r]`` ((m/s)^2, (rad/s)^2, body FRD) at ``time``, a copy."""
        return self._dyn.P

    @property
    def status(self) -> EstimatorStatus:
        """A snapshot of the counters, resets and covariance traces (a new object)."""
        counts: dict[str, dict[str, int]] = {k.value: {} for k in MeasurementKind}
        for (kind, outcome), n in self._counts.items():
            counts.setdefault(kind.value if kind is not None else "unknown", {})[outcome.value] = n
        init = self._initialised
        return EstimatorStatus(
            initialised=init, time=self._t, last_update_t=self._last_update_t, counts=counts,
            resets=dict(self._resets), invalid_inputs=self._invalid_inputs,
            pose_covariance_trace=float(np.trace(self._kin.P)) if init else math.nan,
            velocity_covariance_trace=float(np.trace(self._dyn.P)) if init else math.nan,
        )

    def set_input(self, tau: ArrayLike, t: float) -> bool:
        """The body wrench ``tau`` (N, N, N m, body FRD) applied from time ``t`` (s) on.

        It drives the EKF's process model ``M nu_dot = tau - C nu - D nu``. A later call with an
        earlier or equal ``t`` replaces the inputs scheduled from ``t`` on; a ``t`` before the
        filter time applies from the filter time (the past is not rewritten). A non-finite or
        malformed ``tau`` (or ``t``) is refused with a warning and counted; returns False then.
        """
        try:
            if type(tau) is np.ndarray and tau.shape == (3,) and tau.dtype == np.float64:
                X, Y, N = tau.tolist()  # the usual case
            else:
                X, Y, N = np.asarray(tau, dtype=float).reshape(3).tolist()
            t = float(t)
        except (TypeError, ValueError):
            X = Y = N = t = math.nan
        if not (math.isfinite(X) and math.isfinite(Y) and math.isfinite(N) and math.isfinite(t)):
            self._invalid_inputs += 1
            log.warning("estimator: refused input tau=%r at t=%r (not finite / not 3 numbers)", tau, t)
            return False
        if self._t is not None:
            t = max(t, self._t)
        max_gap = self._max_gap
        n = kernels.schedule_set(self._sched, self._n_inputs, t, X, Y, N, max_gap)
        while n < 0:  # full: twice the rows, and again
            grown = np.zeros((2 * self._sched.shape[0], kernels.SCHEDULE_COLUMNS))
            grown[:self._n_inputs] = self._sched[:self._n_inputs]
            self._sched = grown
            n = kernels.schedule_set(self._sched, self._n_inputs, t, X, Y, N, max_gap)
        self._n_inputs = n
        return True

    @property
    def input_schedule(self) -> tuple[tuple[float, Array], ...]:
        """The inputs kept: (time from which it applies (s), body wrench (N, N, N m)), oldest first."""
        rows = self._sched[:self._n_inputs]
        return tuple((float(row[0]), row[1:4].copy()) for row in rows)

    def input_at(self, t: float) -> Array:
        """The body wrench (N, N, N m) the estimator assumes at time ``t``, a new array."""
        return np.array(self._input_floats_at(float(t)))

    def initialize(self, eta: ArrayLike, nu: ArrayLike, t: float,
                   pose_variance: ArrayLike | None = None,
                   velocity_variance: ArrayLike | None = None) -> None:
        """Start from a known pose ``eta`` (NED) and body velocity ``nu`` (FRD) at time ``t`` (s).

        Variances default to the measurement variances (pose) and the initial velocity variance.
        Raises ValueError for non-finite values (an explicit call is a programming interface).
        """
        eta = np.asarray(eta, dtype=float).reshape(3)
        nu = np.asarray(nu, dtype=float).reshape(3)
        c = self.config
        pv = (np.concatenate([c.position_variance, [c.heading_variance]]) if pose_variance is None
              else np.asarray(pose_variance, dtype=float).reshape(3))
        vv = (np.asarray(c.initial_velocity_variance) if velocity_variance is None
              else np.asarray(velocity_variance, dtype=float).reshape(3))
        values = np.concatenate([eta, nu, pv, vv, [float(t)]])
        if not np.all(np.isfinite(values)) or np.any(pv <= 0) or np.any(vv <= 0):
            raise ValueError(f"initialize: need finite values and positive variances, got "
                             f"eta={eta}, nu={nu}, t={t}, variances={pv}, {vv}")
        self._kin.set_state(eta, np.diag(pv))
        self._dyn.set_state(nu, np.diag(vv))
        self._t = float(t)
        self._S[kernels.THRUST:kernels.THRUST + 3] = self._input_floats_at(self._t)
        self._initialised = True
        self._pending = {}
        self._streaks = RejectionStreaks()
        self._last_update_t = float(t)
        self._n_inputs = kernels.prune(self._sched, self._n_inputs, self._t)

    def reset(self) -> None:
        """Forget the state (not the counters nor the input): initialise again from the next fixes."""
        self._clear_state()

    def add(self, measurement: Measurement) -> Outcome:
        """Fuse one measurement (predict to its time, gate, update); see the module doc. Never raises."""
        kind = getattr(measurement, "kind", None)
        if not isinstance(kind, MeasurementKind):
            log.warning("estimator: not a measurement of a known kind, dropped: %r", measurement)
            self._counts[(None, Outcome.INVALID)] += 1
            return Outcome.INVALID
        outcome = self._add(measurement)
        self._counts[(kind, outcome)] += 1
        return outcome

    def estimate_at(self, t: float) -> Estimate:
        """The predicted estimate at ``t`` (s); the filters are not changed.

        ``eta`` NED (heading in [-pi, pi)), ``nu`` body FRD, ``nu_dot`` the model acceleration at
        ``nu`` under the input at that time (zero if that is not finite, e.g. an absurd input).
        A ``t`` before the filter time gives the estimate at the filter time; the horizon is at
        most ``max_gap`` s: the returned ``Estimate.t`` is the time actually predicted to.
        Raises EstimatorNotInitialisedError before initialisation (check ``valid``).
        """
        t_now = self._t
        if not self._initialised or t_now is None:
            raise EstimatorNotInitialisedError("no estimate yet: waiting for a position and a heading fix")
        t_asked = float(t)
        t_end = t_asked if math.isfinite(t_asked) else t_now
        if t_now > t_end:  # t_end = min(max(t_end, t_now), t_now + max_gap)
            t_end = t_now
        limit = t_now + self._max_gap
        if limit < t_end:
            t_end = limit
        out = np.empty(9)
        if not kernels.estimate(self._S, self._C, self._sched, self._n_inputs, t_now, t_end, out):
            log.warning("estimator: prediction to t=%.3f not finite; returning the estimate at t=%.3f",
                        t_end, t_now)
            t_end = t_now
        return Estimate(eta=out[0:3], nu=out[3:6], nu_dot=out[6:9], t=t_end)

    # ---- internals -------------------------------------------------------------------------

    def _validated(self, m: Measurement, settings: _KindSettings) -> tuple[float, Vector, Vector] | None:
        """(t, z, variances) of a well-formed measurement, else None. Heading values wrapped to
        [-pi, pi)."""
        try:
            t = float(m.t)
            value = m.value
            shape = (settings.size,)
            if type(value) is np.ndarray and value.dtype is _F64 and value.shape == shape:
                z = tuple(value.tolist())  # the usual case: a float array of the right size
            else:
                z = tuple(np.asarray(value, dtype=float).reshape(settings.size).tolist())
            variance = m.variance
            if variance is None:
                var: Vector | None = settings.variance
            else:
                if type(variance) is np.ndarray and variance.dtype is _F64 and variance.shape == shape:
                    given = tuple(variance.tolist())  # the usual case, as for the value
                else:
                    given = tuple(np.asarray(variance, dtype=float).reshape(settings.size).tolist())
                var = given if math.isfinite(sum(given)) and min(given) > 0 else None
        except (TypeError, ValueError, AttributeError):
            return None
        if var is None or not (math.isfinite(t) and math.isfinite(sum(z))):
            return None
        if m.kind is MeasurementKind.HEADING:
            z = (wrap_angle_float(z[0]),)
        return t, z, var

    def _add(self, m: Measurement) -> Outcome:
        kind = m.kind
        settings = self._kinds[kind]
        checked = self._validated(m, settings)
        if checked is None:
            level = logging.WARNING if self._counts[(kind, Outcome.INVALID)] == 0 else logging.DEBUG
            log.log(level, "estimator: invalid measurement dropped: %r", m)
            return Outcome.INVALID
        t, z, var = checked
        last_t = self._last_t
        if last_t.get(kind) == t:
            return Outcome.DUPLICATE
        t_now = self._t
        if t_now is not None and t < t_now:
            return Outcome.STALE
        if self._initialised and t_now is not None and t - t_now > self._max_gap:
            log.warning("estimator: %.3f s without measurements (> max_gap %.3f s): filters reset",
                        t - t_now, self._max_gap)
            self._resets["time_gap"] += 1
            self._clear_state()
            last_t = self._last_t
        last_t[kind] = t
        if not self._initialised or t_now is None:
            return self._initialise_from(kind, t, z, var)
        two = settings.size == 2
        resets, kin_code, self._n_inputs, d2, accepted, code = kernels.fuse(
            self._S, self._C, self._sched, self._n_inputs, t_now, t, settings.offset, settings.i,
            settings.j, settings.size, z[0], z[1] if two else 0.0, var[0], var[1] if two else 0.0,
            settings.gate, settings.wrap)
        if resets:
            self._dynamic_reset(resets)
        self._t = t
        if kin_code:
            self._kinematic_reset(kin_code)
        if not accepted:
            return self._gated(kind, settings, t, z, var, d2)
        self.last_innovation = (kind, d2, Outcome.ACCEPTED)
        if self._streaks.of(kind):
            self._streaks = self._streaks.after(kind, False, t, z)
        self._last_update_t = t
        if code:
            self._health_reset(settings, code)
        return Outcome.ACCEPTED

    def _initialise_from(self, kind: MeasurementKind, t: float, z: Vector, var: Vector) -> Outcome:
        if kind not in KINEMATIC_KINDS:
            return Outcome.NOT_INITIALISED
        self._pending = {k: p for k, p in self._pending.items() if t - p[0] <= self.config.max_gap}
        self._pending[kind] = (t, z, var)
        if len(self._pending) < len(KINEMATIC_KINDS):
            return Outcome.BUFFERED
        (t_p, pos, var_p) = self._pending[MeasurementKind.POSITION]
        (t_h, head, var_h) = self._pending[MeasurementKind.HEADING]
        t0 = max(t_p, t_h)
        vel_var = np.asarray(self.config.initial_velocity_variance)
        # The older fix has aged by (t0 - its time) at an unknown speed: widen its variance.
        aged_p = np.asarray(var_p) + vel_var[:2] * (t0 - t_p) ** 2
        aged_h = np.asarray(var_h) + vel_var[2:] * (t0 - t_h) ** 2
        self.initialize(np.concatenate([pos, head]), np.zeros(3), t0,
                        pose_variance=np.concatenate([aged_p, aged_h]), velocity_variance=vel_var)
        log.info("estimator: initialised at t=%.3f from a position and a heading fix", t0)
        return Outcome.INITIALISED

    def _gated(self, kind: MeasurementKind, settings: _KindSettings, t: float, z: Vector,
               var: Vector, d2: float) -> Outcome:
        """A measurement outside its gate (``kernels.fuse`` left the filter as predicted):
        re-initialise after a consistent streak, else count it in the streak."""
        if (self._streaks.of(kind) >= self.config.max_consecutive_rejections
                and self._streaks.span(kind, t) >= self.config.min_reinit_time
                and self._consistent_with_streak(kind, t, z, var)):
            log.warning("estimator: %s gated %d times in a row over %.2f s (d2=%.1f): re-initialised "
                        "from it", kind.value, self._streaks.of(kind) + 1, self._streaks.span(kind, t), d2)
            two = settings.size == 2
            kernels.reinitialise(self._S, settings.offset, settings.i, settings.j, settings.size, z[0],
                                 z[1] if two else 0.0, var[0], 0.0, 0.0, var[1] if two else 0.0,
                                 settings.wrap)
            self.last_innovation = (kind, d2, Outcome.REINITIALISED)
            if self._streaks.of(kind):
                self._streaks = self._streaks.after(kind, False, t, z)
            self._last_update_t = t
            code = kernels.health(self._S, self._C, settings.offset)
            if code:
                self._health_reset(settings, code)
            return Outcome.REINITIALISED
        log.debug("estimator: %s at t=%.3f gated (d2=%.1f)", kind.value, t, d2)
        self.last_innovation = (kind, d2, Outcome.GATED)
        if self._streaks.of(kind) and not self._consistent_with_streak(kind, t, z, var):
            self._streaks = self._streaks.restart(kind, t, z)  # a fix that tells of another state
        else:
            self._streaks = self._streaks.after(kind, True, t, z)
        return Outcome.GATED

    def _health_reset(self, settings: _KindSettings, code: int) -> None:
        """The updated filter's health code (``kernels.health``, not 0): log and count."""
        if settings.kinematic:
            self._kinematic_reset(code)
        else:
            self._dynamic_reset(code)

    def _consistent_with_streak(self, kind: MeasurementKind, t: float, z: Vector, var: Vector) -> bool:
        """``z`` tells of the same state as the streak's last gated fix (gating.consistent)."""
        last = self._streaks.last.get(kind)
        if last is None:
            return True
        t0, z0 = last
        return consistent(kind, z, z0, t - t0, var)

    def _input_floats_at(self, t: float) -> Vector:
        """The input in force at ``t``: the last one scheduled at or before it (else the first)."""
        return tuple(kernels.input_at(self._sched, self._n_inputs, t))

    def _dynamic_reset(self, count: int) -> None:
        """The kernels reset the EKF ``count`` times (``kernels.dyn_health``): log and count."""
        for _ in range(count):
            log.warning("estimator: velocity covariance/state broken at t=%s: EKF reset", self._t)
        self._resets["dynamic"] += count

    def _kinematic_reset(self, code: int) -> None:
        """The KF's health code (``kernels.kin_health``) 1 (covariance reset) or 2 (pose not
        finite: wait for new fixes): log and count."""
        self._resets["kinematic"] += 1
        if code == 1:
            log.warning("estimator: pose covariance broken at t=%s: KF reset", self._t)
        else:
            log.warning("estimator: pose not finite at t=%s: waiting for new fixes", self._t)
            self._initialised = False
            self._pending = {}


_F64 = np.dtype(np.float64)


def _make_settings(kind: MeasurementKind, c: EstimatorConfig) -> _KindSettings:
    components = (KINEMATIC_COMPONENTS if kind in KINEMATIC_KINDS else DYNAMIC_COMPONENTS)[kind]
    kinematic = kind in KINEMATIC_KINDS
    return _KindSettings(size=kind.size, variance=tuple(c.measurement_variance(kind).tolist()),
                         gate=float(c.gate(kind)), kinematic=kinematic,
                         offset=kernels.KIN if kinematic else kernels.DYN, i=components[0],
                         j=components[1] if len(components) == 2 else -1, wrap=kinematic)


__all__ = [
    "ConfigError",
    "EstimatorConfig",
    "EstimatorNotInitialisedError",
    "EstimatorStatus",
    "Outcome",
    "StateEstimator",
    "estimator_config_from_mapping",
    "load_estimator_config",
]
