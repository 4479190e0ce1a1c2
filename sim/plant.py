"""The SITL plant's physics: the 3-DOF vehicle model driven by thrusters, with current and noise.

Pure: ``Plant.step(state, pwm, dt)`` returns a new ``PlantState``; time, inputs and randomness are
explicit (a seed and a sample index), nothing is mutated, nothing does I/O.

Frames and units: pose ``eta = [x, y, psi]`` in NED (m, m, rad); velocity ``nu = [u, v, r]`` in
body FRD (m/s, m/s, rad/s); wrench ``tau = [X, Y, N]`` body FRD (N, N, N m); PWM in microseconds.

Model, with the state extended by the n thruster forces ``T`` (N):

    M nu_r_dot + C(nu_r) nu_r + D(nu_r) nu_r = tau = B T      (Fossen 2011 eq. 6.2; paper eq. 1, 3-5)
    eta_dot = J(psi) nu                                        (paper eq. 2)
    T_dot = (T_cmd(pwm) - T) / tau_T                           (first-order thruster lag)

``B`` (3 x n) is the allocation matrix of the vehicle's thruster geometry (``autopilot.allocation``),
``T_cmd`` the thrust curve of each thruster at its PWM (limits and dead band included). The whole
extended state is integrated by classical RK4 with the PWM held over the step and the current
evaluated at each stage time. Depth is held constant (horizontal-plane model).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from autopilot.allocation.geometry import PLANAR_AXES, ThrusterLayout, load_layout
from autopilot.ardusub.rc import PWM_MAX, PWM_MIN, PWM_NEUTRAL
from autopilot.jit import jit
from autopilot.vehicle.kernels import N_PARAMS, rk4_pose
from autopilot.vehicle.model import VehicleModel, body_to_ned, load_vehicle, wrap_angle
from sim.noise import PAPER_NOISE

Array = NDArray[np.float64]

DEFAULT_PHYSICS_RATE = 200.0       # Hz
DEFAULT_THRUSTER_TIME_CONSTANT = 0.1  # s: order of a T200's spin-up to a step command


@dataclass(frozen=True)
class Thrusters:
    """The thrusters as the plant sees them.

    ``allocation`` is B (3 x n): body wrench [X (N), Y (N), N (N m)] per newton of each thruster;
    vertical thrusters have zero columns in this horizontal model. ``thrust_of_pwm`` maps an
    array of PWM (us, shape (n,)) to thrust (N, shape (n,)), including dead band and limits.
    ``time_constant`` (s) is the first-order lag of thrust behind its command.
    """

    allocation: Array
    thrust_of_pwm: Callable[[Array], Array]
    time_constant: float = DEFAULT_THRUSTER_TIME_CONSTANT
    names: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        b = np.asarray(self.allocation, dtype=float)
        if b.ndim != 2 or b.shape[0] != 3 or not np.all(np.isfinite(b)):
            raise ValueError(f"allocation must be a finite 3 x n matrix, got shape {b.shape}")
        if not self.time_constant > 0:
            raise ValueError(f"thruster time_constant must be > 0 s, got {self.time_constant}")
        object.__setattr__(self, "allocation", b)

    @property
    def count(self) -> int:
        return int(self.allocation.shape[1])

    def command(self, pwm: ArrayLike) -> Array:
        """Commanded thrust (N) at ``pwm`` (us); non-finite PWM counts as neutral, range clamped."""
        p = np.asarray(pwm, dtype=float)
        if p.shape != (self.count,):
            raise ValueError(f"expected {self.count} PWM values, got shape {p.shape}")
        p = np.where(np.isfinite(p), np.clip(p, PWM_MIN, PWM_MAX), PWM_NEUTRAL)
        return np.asarray(self.thrust_of_pwm(p), dtype=float)

    def wrench(self, thrust: ArrayLike) -> Array:
        """tau = B T: body wrench [X, Y, N] (N, N, N m) of thrusts ``T`` (N)."""
        return self.allocation @ np.asarray(thrust, dtype=float)


@dataclass(frozen=True)
class WaterCurrent:
    """A water current in NED: a constant plus a slow, seeded, smooth variation.

    ``V_c(t) = constant_ned + sum_k a_k [cos(w_k t + phi_nk), cos(w_k t + phi_ek)]`` with
    ``n_modes`` modes per axis, periods drawn uniformly in ``period_range`` (s) and phases
    uniformly in [0, 2 pi) from ``seed``, and ``a_k = variation * sqrt(2 / n_modes)`` so that the
    RMS of the variation per axis is ``variation`` (m/s). A pure function of time: the same
    current at the same simulated time whatever the step size or speed.
    """

    constant_ned: tuple[float, float] = (0.0, 0.0)
    variation: float = 0.0
    period_range: tuple[float, float] = (60.0, 600.0)
    n_modes: int = 4
    seed: int = 0
    _omega: Array = field(init=False, repr=False, compare=False)
    _phase: Array = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if len(self.constant_ned) != 2 or not all(math.isfinite(c) for c in self.constant_ned):
            raise ValueError(f"constant_ned must be 2 finite numbers (m/s), got {self.constant_ned}")
        if not (math.isfinite(self.variation) and self.variation >= 0):
            raise ValueError(f"variation must be finite and >= 0 m/s, got {self.variation}")
        lo, hi = self.period_range
        if not 0 < lo <= hi or self.n_modes < 1:
            raise ValueError(f"period_range must be 0 < lo <= hi s and n_modes >= 1, got {self}")
        rng = np.random.default_rng([self.seed, 0x57A7E5])
        object.__setattr__(self, "_omega", 2 * np.pi / rng.uniform(lo, hi, self.n_modes))
        object.__setattr__(self, "_phase", rng.uniform(0, 2 * np.pi, (2, self.n_modes)))

    @property
    def is_zero(self) -> bool:
        return self.variation == 0 and self.constant_ned == (0.0, 0.0)

    def at(self, t: float) -> Array:
        """[V_north, V_east] (m/s) at simulated time ``t`` (s)."""
        base = np.asarray(self.constant_ned, dtype=float)
        if self.variation == 0:
            return base
        amp = self.variation * math.sqrt(2.0 / self.n_modes)
        return base + amp * np.cos(self._omega * t + self._phase).sum(axis=-1)


@dataclass(frozen=True)
class SensorNoise:
    """Additive Gaussian measurement noise on what the vehicle reports (paper §4.3).

    ``variance`` is on ``[x (m^2), y (m^2), psi (rad^2), u, v (m^2/s^2), r (rad^2/s^2)]``; the
    paper's are ten times its system noise: ``[1e-4, 1e-4, 1e-5, 1e-2, 1e-2, 1e-3]`` (``PAPER``).
    A sample is a pure function of ``(seed, sample)``: the same index gives the same noise.
    """

    variance: tuple[float, float, float, float, float, float] = (0.0,) * 6
    seed: int = 0

    def __post_init__(self) -> None:
        if len(self.variance) != 6 or not all(math.isfinite(v) and v >= 0 for v in self.variance):
            raise ValueError(f"variance must be 6 finite numbers >= 0, got {self.variance}")

    @property
    def is_zero(self) -> bool:
        return not any(self.variance)

    def sample(self, sample: int) -> Array:
        """The noise to add to ``[x, y, psi, u, v, r]`` for measurement number ``sample``."""
        if self.is_zero:
            return np.zeros(6)
        rng = np.random.default_rng([self.seed, int(sample)])
        return rng.standard_normal(6) * np.sqrt(np.asarray(self.variance))

    def depth_sample(self, sample: int) -> float:
        """The noise (m) on the depth sensor's reading number ``sample``: Gaussian with the
        position variance ``variance[0]`` (the paper's 1e-4 m^2: 1 cm), its own seeded stream."""
        if self.variance[0] == 0:
            return 0.0
        rng = np.random.default_rng([self.seed, int(sample), 0xDE9])
        return float(rng.standard_normal() * math.sqrt(self.variance[0]))

    def measure(self, eta: ArrayLike, nu: ArrayLike, sample: int) -> tuple[Array, Array]:
        """Noisy (eta, nu): NED pose (heading wrapped) and body FRD velocity, for ``sample``."""
        w = self.sample(sample)
        eta_m = np.asarray(eta, dtype=float) + w[:3]
        eta_m = np.array([eta_m[0], eta_m[1], float(wrap_angle(eta_m[2]))])
        return eta_m, np.asarray(nu, dtype=float) + w[3:]


PAPER_SENSOR_NOISE_VARIANCE: tuple[float, float, float, float, float, float] = tuple(
    float(v) for v in PAPER_NOISE.measurement_var)  # type: ignore[assignment]
"""[1e-4, 1e-4, 1e-5, 1e-2, 1e-2, 1e-3]: ten times the paper's system noise (sim.noise)."""


@dataclass(frozen=True)
class PlantState:
    """The true state at simulated time ``t`` (s).

    ``eta`` NED pose [x, y, psi] (m, m, rad, psi wrapped to [-pi, pi)); ``nu`` body FRD velocity
    [u, v, r]; ``thrust`` the actual force of each thruster (N, after the lag); ``nu_dot`` the body
    acceleration at the start of the last step (m/s^2, m/s^2, rad/s^2); ``depth`` (m, down).
    """

    t: float
    eta: Array
    nu: Array
    thrust: Array
    nu_dot: Array
    depth: float

    @property
    def ned_velocity(self) -> Array:
        """[x_dot, y_dot, psi_dot] in NED (m/s, m/s, rad/s) = J(psi) nu (paper eq. 2)."""
        return body_to_ned(self.eta[2], self.nu)


@dataclass(frozen=True)
class Plant:
    """A vehicle model with its thrusters, a water current and a held depth (see module doc)."""

    model: VehicleModel
    thrusters: Thrusters
    current: WaterCurrent = field(default_factory=WaterCurrent)
    depth: float = 5.0

    def initial_state(self, eta: ArrayLike = (0.0, 0.0, 0.0), nu: ArrayLike = (0.0, 0.0, 0.0),
                      t: float = 0.0) -> PlantState:
        """At rest (or at ``nu``) at pose ``eta`` (NED), thrusters idle."""
        eta_a = np.asarray(eta, dtype=float)
        nu_a = np.asarray(nu, dtype=float)
        if eta_a.shape != (3,) or nu_a.shape != (3,) or not np.all(np.isfinite([*eta_a, *nu_a])):
            raise ValueError(f"initial eta and nu must be 3 finite numbers each, got {eta_a}, {nu_a}")
        return PlantState(float(t), eta_a, nu_a, np.zeros(self.thrusters.count), np.zeros(3),
                          float(self.depth))

    def _derivative(self, z: Array, t: float, thrust_cmd: Array) -> Array:
        n = self.thrusters.count
        thrust = z[6:]
        tau = self.thrusters.wrench(thrust)
        current = None if self.current.is_zero else self.current.at(t)
        body = self.model.state_derivative(z[:6], tau, current)
        lag = (thrust_cmd - thrust) / self.thrusters.time_constant
        out = np.empty(6 + n)
        out[:6] = body
        out[6:] = lag
        return out

    def step(self, state: PlantState, pwm: ArrayLike, dt: float) -> PlantState:
        """Advance by ``dt`` (s) with per-thruster ``pwm`` (us) held: one RK4 step (module doc)."""
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a finite number > 0 s, got {dt}")
        cmd = self.thrusters.command(pwm)
        z = np.concatenate([state.eta, state.nu, state.thrust])
        t = state.t
        k1 = self._derivative(z, t, cmd)
        k2 = self._derivative(z + 0.5 * dt * k1, t + 0.5 * dt, cmd)
        k3 = self._derivative(z + 0.5 * dt * k2, t + 0.5 * dt, cmd)
        k4 = self._derivative(z + dt * k3, t + dt, cmd)
        z1 = z + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        if not np.all(np.isfinite(z1)):
            raise FloatingPointError(f"plant state became non-finite at t={t + dt:.3f} s")
        eta = np.array([z1[0], z1[1], float(wrap_angle(z1[2]))])
        return replace(state, t=t + dt, eta=eta, nu=z1[3:6], thrust=z1[6:], nu_dot=k1[3:6])

    def steady_wrench(self, pwm: ArrayLike) -> Array:
        """The body wrench [X, Y, N] (N, N, N m) once the thrusters have settled at ``pwm``."""
        return self.thrusters.wrench(self.thrusters.command(pwm))


@jit
def rk4_batch(params: Array, x: Array, tau: Array, dt: float, w: Array, noisy: NDArray[np.bool_],
              out: Array) -> int:
    """One RK4 step of length ``dt`` (s) for each of M vehicles, the wrench held: the offline
    runner's plant (``sim.runner``), ``x_{k+1} = rk4(x_k, tau_k, dt) + w_k``.

    ``params`` the model (``autopilot.vehicle.kernels.model_params``); ``x`` (M, 6) the states
    ``[x, y, psi, u, v, r]`` (NED pose m, m, rad; body FRD velocity m/s, m/s, rad/s); ``tau`` (M, 3)
    the body FRD wrenches (N, N, N m); ``w`` (M, 6) the process noise, added to row i when
    ``noisy[i]`` (sim/noise.py); ``out`` (M, 6) the next states (may be ``x`` itself: a row is
    read whole before it is written). Each row is ``autopilot.vehicle.kernels.rk4_pose``:
    ``eta_dot = J(psi) nu`` (paper eq. 2) and ``nu_dot = M^-1 (tau - C(nu) nu - D(nu) nu)``
    (Fossen 2011 eq. 6.2; paper eq. 1, 3-5), every operation the one ``VehicleModel.rk4_step``
    makes, in its order, so the states are equal to its, bit for bit. Returns the index of the
    first row whose next state is not finite, or -1."""
    bad = -1
    for i in range(x.shape[0]):
        nx, ny, npsi, nu_, nv, nr = rk4_pose(params, x[i, 0], x[i, 1], x[i, 2], x[i, 3], x[i, 4],
                                             x[i, 5], tau[i, 0], tau[i, 1], tau[i, 2], dt)
        if noisy[i]:
            nx, ny, npsi = nx + w[i, 0], ny + w[i, 1], npsi + w[i, 2]
            nu_, nv, nr = nu_ + w[i, 3], nv + w[i, 4], nr + w[i, 5]
        out[i, 0], out[i, 1], out[i, 2], out[i, 3], out[i, 4], out[i, 5] = nx, ny, npsi, nu_, nv, nr
        if bad < 0 and not (math.isfinite(nx) and math.isfinite(ny) and math.isfinite(npsi)
                            and math.isfinite(nu_) and math.isfinite(nv) and math.isfinite(nr)):
            bad = i
    return bad


def _warm_rk4() -> None:
    """Compile (or load from the cache) ``rk4_batch`` at import, never inside a run's step."""
    x = np.zeros((1, 6))
    rk4_batch(np.ones(N_PARAMS), x, np.zeros((1, 3)), 0.01, np.zeros((1, 6)), np.zeros(1, np.bool_), x)


_warm_rk4()


def thrusters_from_layout(layout: ThrusterLayout,
                          time_constant: float = DEFAULT_THRUSTER_TIME_CONSTANT) -> Thrusters:
    """The plant's thrusters from a vehicle's layout, ordered by ArduSub motor number.

    Thruster k of the plant is the one wired to servo output k (the layout's ``motor``; thrusters
    without one follow in file order). Thrust at a PWM comes from each thruster's curve, through
    its wiring (``motor_direction``: a reversed ESC/propeller pushes the other way), held within
    the thruster's limits ``[-max_reverse, max_forward]`` (N).
    """
    order = sorted(range(len(layout.thrusters)),
                   key=lambda i: (layout.thrusters[i].motor is None, layout.thrusters[i].motor or 0, i))
    ordered = ThrusterLayout(layout.vehicle, tuple(layout.thrusters[i] for i in order), layout.frame,
                             layout.source)
    lower, upper = ordered.lower, ordered.upper

    def thrust_of_pwm(pwm: Array) -> Array:
        return np.clip(ordered.thrusts_from_pwm(pwm), lower, upper)

    return Thrusters(ordered.allocation_matrix(PLANAR_AXES), thrust_of_pwm, time_constant, ordered.names)


def plant_for_vehicle(name: str, current: WaterCurrent | None = None, depth: float = 5.0,
                      time_constant: float = DEFAULT_THRUSTER_TIME_CONSTANT) -> tuple[Plant, ThrusterLayout]:
    """The plant of a bundled vehicle (``config/vehicles/<name>.yaml``: hydrodynamics + thrusters)."""
    layout = load_layout(name)
    plant = Plant(load_vehicle(name), thrusters_from_layout(layout, time_constant),
                  current or WaterCurrent(), depth)
    return plant, layout
