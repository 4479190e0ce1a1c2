"""The horizontal-plane (3-DOF) vehicle model: surge, sway, yaw.

State ``x = [x, y, psi, u, v, r]``: pose in NED (m, m, rad) and body FRD velocity (m/s, m/s,
rad/s). Input ``tau = [X, Y, N]``: body force (N) and yaw moment (N m).

Coupled Fossen form (Fossen 2011, *Handbook of Marine Craft Hydrodynamics*, eq. 6.2, 3-DOF
horizontal plane, centre of gravity at the body origin, diagonal mass matrix):

    M nu_r_dot + C(nu_r) nu_r + D(nu_r) nu_r = tau,     eta_dot = J(psi) nu

with ``M = diag(m11, m22, m33)`` (rigid body plus added mass), the combined rigid-body and
added-mass Coriolis matrix ``C = [[0, 0, -m22 v], [0, 0, m11 u], [m22 v, -m11 u, 0]]`` and
``D = diag(d_u + d_uu |u|, d_v + d_vv |v|, d_r + d_rr |r|)``. The paper's decoupled model (its
eq. 3-5, label eq1; the general form is its eq. 1) is the special case ``C = 0`` (``coupled: false``).

``nu_r = nu - nu_c`` is the velocity relative to a current that is constant in NED (Fossen
2011, §8.3); with no current ``nu_r = nu``.

Every function broadcasts over leading axes (``(..., 3)`` and ``(..., 6)`` arrays), so a batch of
N vehicles steps in one call; nothing is mutated in place.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from autopilot.config import ConfigError, Section, config_file, config_names, load_yaml

Array = NDArray[np.float64]
Vec3 = tuple[float, float, float]


_TWO_PI = 2.0 * math.pi


def wrap_angle(a: ArrayLike) -> Array:
    """Angles (rad) wrapped to [-pi, pi): the project's one convention (numpy, any shape).

    ``(a + pi) mod 2 pi - pi``; the mod can round up to 2 pi for an ``a`` just below an odd
    multiple of pi, so a result of +pi is mapped to -pi. Non-finite angles give nan.
    ``wrap_angle_float`` is the same operations on one Python float (bit-for-bit equal).
    """
    a = np.asarray(a, dtype=float)
    w = np.mod(a + np.pi, _TWO_PI) - np.pi
    return np.where(w == np.pi, -np.pi, w)


def wrap_angle_float(a: float) -> float:
    """``wrap_angle`` of one float (rad), to [-pi, pi), without numpy: for the scalar hot paths
    (estimator, control law, link decoding). Non-finite angles give nan."""
    w = (a + math.pi) % _TWO_PI - math.pi
    return -math.pi if w == math.pi else w


def body_to_ned(psi: ArrayLike, nu: ArrayLike) -> Array:
    """eta_dot = J(psi) nu: body FRD velocity [u, v, r] -> NED rates [x_dot, y_dot, psi_dot]."""
    psi = np.asarray(psi, dtype=float)
    nu = np.asarray(nu, dtype=float)
    c, s = np.cos(psi), np.sin(psi)
    u, v, r = nu[..., 0], nu[..., 1], nu[..., 2]
    return np.stack([c * u - s * v, s * u + c * v, r], axis=-1)


def ned_to_body(psi: ArrayLike, eta_dot: ArrayLike) -> Array:
    """nu = J(psi)^T eta_dot: NED rates [x_dot, y_dot, psi_dot] -> body FRD [u, v, r]."""
    psi = np.asarray(psi, dtype=float)
    eta_dot = np.asarray(eta_dot, dtype=float)
    c, s = np.cos(psi), np.sin(psi)
    xd, yd, pd = eta_dot[..., 0], eta_dot[..., 1], eta_dot[..., 2]
    return np.stack([c * xd + s * yd, -s * xd + c * yd, pd], axis=-1)


def rotation(psi: ArrayLike) -> Array:
    """J(psi), shape (..., 3, 3): the body-to-NED velocity transformation (paper eq. 2, label eq2)."""
    psi = np.asarray(psi, dtype=float)
    c, s = np.cos(psi), np.sin(psi)
    z, o = np.zeros_like(psi), np.ones_like(psi)
    return np.stack(
        [np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2
    )


@dataclass(frozen=True)
class VehicleModel:
    """One vehicle's horizontal-plane hydrodynamics (SI units, positive magnitudes).

    ``mass`` (kg) and ``inertia_z`` (kg m^2) are rigid-body values; ``added_mass`` is
    ``[-X_udot, -Y_vdot, -N_rdot]`` (kg, kg, kg m^2), ``linear_damping`` is ``[-X_u, -Y_v, -N_r]``
    (N s/m, N s/m, N m s/rad) and ``quadratic_damping`` ``[-X_u|u|, -Y_v|v|, -N_r|r|]``
    (N s^2/m^2, N s^2/m^2, N m s^2/rad^2): all positive for a passive hull.
    """

    name: str
    mass: float
    inertia_z: float
    added_mass: tuple[float, float, float]
    linear_damping: tuple[float, float, float]
    quadratic_damping: tuple[float, float, float]
    coupled: bool = True
    source: str = ""

    def __post_init__(self) -> None:
        for label, values in (("added_mass", self.added_mass),
                              ("linear_damping", self.linear_damping),
                              ("quadratic_damping", self.quadratic_damping)):
            if len(values) != 3 or not all(np.isfinite(values)) or min(values) < 0:
                raise ValueError(f"{self.name}: {label} must be 3 finite numbers >= 0, got {values}")
        if not (self.mass > 0 and self.inertia_z > 0):
            raise ValueError(f"{self.name}: mass and inertia_z must be > 0")

    @property
    def inertia(self) -> Array:
        """Diagonal of M: [m11, m22, m33] (kg, kg, kg m^2)."""
        m: Array = np.array([self.mass, self.mass, self.inertia_z]) + np.array(self.added_mass)
        return m

    @property
    def mass_matrix(self) -> Array:
        """M (3 x 3), diag(m11, m22, m33) (kg, kg, kg m^2)."""
        return np.diag(self.inertia)

    def coriolis_vector(self, nu: ArrayLike) -> Array:
        """C(nu) nu (N, N, N m), shape (..., 3). Zero for the decoupled model."""
        nu = np.asarray(nu, dtype=float)
        if not self.coupled:
            return np.zeros_like(nu)
        m11, m22, _ = self.inertia
        u, v, r = nu[..., 0], nu[..., 1], nu[..., 2]
        return np.stack([-m22 * v * r, m11 * u * r, (m22 - m11) * u * v], axis=-1)

    def damping_vector(self, nu: ArrayLike) -> Array:
        """D(nu) nu (N, N, N m), shape (..., 3)."""
        nu = np.asarray(nu, dtype=float)
        dl: Array = np.asarray(self.linear_damping)
        dq: Array = np.asarray(self.quadratic_damping)
        out: Array = (dl + dq * np.abs(nu)) * nu
        return out

    def coriolis_matrix(self, nu: ArrayLike) -> Array:
        """C(nu), shape (..., 3, 3), for the body FRD velocity nu (m/s, m/s, rad/s)."""
        nu = np.asarray(nu, dtype=float)
        out = np.zeros((*nu.shape[:-1], 3, 3))
        if self.coupled:
            m11, m22, _ = self.inertia
            u, v = nu[..., 0], nu[..., 1]
            out[..., 0, 2] = -m22 * v
            out[..., 1, 2] = m11 * u
            out[..., 2, 0] = m22 * v
            out[..., 2, 1] = -m11 * u
        return out

    def damping_matrix(self, nu: ArrayLike) -> Array:
        """D(nu), shape (..., 3, 3), for the body FRD velocity nu (m/s, m/s, rad/s)."""
        nu = np.asarray(nu, dtype=float)
        d: Array = np.asarray(self.linear_damping) + np.asarray(self.quadratic_damping) * np.abs(nu)
        return d[..., :, None] * np.eye(3)

    def hydrodynamic_force(self, nu: ArrayLike) -> Array:
        """C(nu) nu + D(nu) nu: what tau must supply to hold velocity nu (N, N, N m)."""
        return self.coriolis_vector(nu) + self.damping_vector(nu)

    def acceleration(self, nu: ArrayLike, tau: ArrayLike) -> Array:
        """nu_dot = M^-1 (tau - C(nu) nu - D(nu) nu), body FRD (m/s^2, m/s^2, rad/s^2), for the body
        FRD velocity nu and wrench tau (N, N, N m): Fossen eq. 6.2; with C = 0 the paper's eq. 3-5."""
        tau = np.asarray(tau, dtype=float)
        return (tau - self.hydrodynamic_force(nu)) / self.inertia

    def acceleration_jacobian(self, nu: ArrayLike) -> Array:
        """d nu_dot / d nu, shape (..., 3, 3): the EKF's process Jacobian (dynamics part)."""
        nu = np.asarray(nu, dtype=float)
        dl = np.asarray(self.linear_damping)
        dq = np.asarray(self.quadratic_damping)
        jac = np.zeros((*nu.shape[:-1], 3, 3))
        diag = -(dl + 2.0 * dq * np.abs(nu))
        jac[..., 0, 0], jac[..., 1, 1], jac[..., 2, 2] = diag[..., 0], diag[..., 1], diag[..., 2]
        if self.coupled:
            m11, m22, _ = self.inertia
            u, v, r = nu[..., 0], nu[..., 1], nu[..., 2]
            jac[..., 0, 1] += m22 * r
            jac[..., 0, 2] += m22 * v
            jac[..., 1, 0] += -m11 * r
            jac[..., 1, 2] += -m11 * u
            jac[..., 2, 0] += -(m22 - m11) * v
            jac[..., 2, 1] += -(m22 - m11) * u
        return jac / self.inertia[:, None]

    def state_derivative(self, state: ArrayLike, tau: ArrayLike,
                         current_ned: ArrayLike | None = None) -> Array:
        """d/dt [x, y, psi, u, v, r] under body wrench tau, shape (..., 6).

        ``current_ned`` is an optional water current [V_north, V_east] (m/s), constant in NED.
        """
        state = np.asarray(state, dtype=float)
        psi, nu = state[..., 2], state[..., 3:6]
        eta_dot = body_to_ned(psi, nu)
        if current_ned is None:
            nu_dot = self.acceleration(nu, tau)
        else:
            cur = np.asarray(current_ned, dtype=float)
            cur3 = np.concatenate([cur[..., :2], np.zeros((*cur.shape[:-1], 1))], axis=-1)
            nu_c = ned_to_body(psi, np.broadcast_to(cur3, nu.shape))
            r = nu[..., 2]
            # A current constant in NED rotates in the body frame: nu_c_dot = [r v_c, -r u_c, 0].
            nu_c_dot = np.stack([r * nu_c[..., 1], -r * nu_c[..., 0], np.zeros_like(r)], -1)
            nu_dot = self.acceleration(nu - nu_c, tau) + nu_c_dot
        return np.concatenate([eta_dot, nu_dot], axis=-1)

    def rk4_step(self, state: ArrayLike, tau: ArrayLike, dt: float,
                 current_ned: ArrayLike | None = None) -> Array:
        """One classical Runge-Kutta 4 step of length dt (s) with tau held; returns a new state."""
        state = np.asarray(state, dtype=float)
        f = self.state_derivative
        k1 = f(state, tau, current_ned)
        k2 = f(state + 0.5 * dt * k1, tau, current_ned)
        k3 = f(state + 0.5 * dt * k2, tau, current_ned)
        k4 = f(state + dt * k3, tau, current_ned)
        return state + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def vehicle_path(name: str) -> Path:
    """The YAML file of a bundled vehicle (``config/vehicles/<name>.yaml``) or a path as given."""
    p = Path(name)
    if p.suffix in (".yaml", ".yml"):
        return p
    return config_file("vehicles", f"{name}.yaml")


def available_vehicles() -> list[str]:
    """Names of the bundled vehicles (``config/vehicles/<name>.yaml``)."""
    return config_names("vehicles")


def load_vehicle_yaml(name: str) -> tuple[dict[str, Any], str]:
    """Raw mapping and source label of a vehicle file (used by the model and the allocation)."""
    path = vehicle_path(name)
    if not path.exists():
        raise ConfigError(str(path), "<file>",
                          f"no such vehicle; bundled vehicles: {', '.join(available_vehicles())}")
    return load_yaml(path), str(path)


def vehicle_from_mapping(data: dict[str, Any], source: str) -> VehicleModel:
    """Build the model from the ``hydrodynamics`` section of a vehicle file (keys validated)."""
    root = Section(data, source)
    hydro = root.take_section("hydrodynamics")
    model = VehicleModel(
        name=str(root.take_raw("name", Path(source).stem)),
        mass=hydro.take_float("mass", positive=True),
        inertia_z=hydro.take_float("inertia_z", positive=True),
        # take_vector checked length=3; the casts only narrow tuple[float, ...] for the checker
        added_mass=cast(Vec3, hydro.take_vector("added_mass", (0.0, 0.0, 0.0), length=3,
                                                nonnegative=True)),
        linear_damping=cast(Vec3, hydro.take_vector("linear_damping", length=3, nonnegative=True)),
        quadratic_damping=cast(Vec3, hydro.take_vector("quadratic_damping", length=3,
                                                       nonnegative=True)),
        coupled=hydro.take_bool("coupled", True),
        source=str(hydro.take_raw("source", "")),
    )
    hydro.done()
    return model


def load_vehicle(name: str) -> VehicleModel:
    """The hydrodynamic model of a bundled vehicle by name (``paper_uuv``, ``bluerov2``, ...)."""
    data, source = load_vehicle_yaml(name)
    return vehicle_from_mapping(data, source)
