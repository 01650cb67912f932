"""A mean wind plus Dryden turbulence (MIL-F-8785C, MIL-HDBK-1797), sampled exactly.

Definition
----------
The wind at a vehicle is ``W = W_mean + R (u_g, v_g, w_g)`` [m/s, world ENU].  The gust
components are stationary Gaussian processes with the Dryden one-sided power spectral
densities of MIL-F-8785C (3.7.2) in temporal frequency ``omega`` [rad/s] (Taylor's frozen
turbulence: ``omega = Omega V``, ``Omega`` the spatial frequency [rad/m]; ``V`` [m/s] the
airspeed below)::

    Phi_u(omega) = sigma_u^2 (2 L_u / (pi V)) / (1 + (L_u omega / V)^2)
    Phi_v(omega) = sigma_v^2 (L_v / (pi V)) (1 + 3 (L_v omega / V)^2) / (1 + (L_v omega / V)^2)^2
    Phi_w(omega)  as Phi_v with L_w, sigma_w

so that ``integral_0^inf Phi_i d omega = sigma_i^2``.  They are the outputs of the forming
filters ``H_u(s) ~ 1 / (1 + T_u s)`` and ``H_v(s) ~ (1 + sqrt(3) T_v s) / (1 + T_v s)^2``,
``T = L / V``, driven by white noise and scaled to the variance ``sigma^2``.

Axes (MIL-F-8785C at low altitude: the turbulence axes are aligned with the mean wind): ``u``
along the horizontal mean wind, ``v`` horizontal across it (``z x u``), ``w`` up; in calm air
``u`` is east and ``v`` north.  ``R`` is that rotation.

Low-altitude scales and intensities (h < 1000 ft; ``h`` in feet in the standard, here converted
from metres; ``W20`` the wind speed at 20 ft = 6.1 m)::

    L_w = h,  L_u = L_v = h / (0.177 + 0.000823 h)^1.2
    sigma_w = 0.1 W20,  sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4

(:func:`low_altitude_scales`, :func:`low_altitude_intensities`), or intensities given directly.
The formulas are used as written at any ``0 < h <= 1000 ft``, also below the standard's
usual 10 ft floor, as RotorPy does at its default 2 m: a quadrotor flies there.

Airspeed ``V``: the spatial-to-temporal conversion needs the vehicle's speed through the air;
for a quadrotor holding position it is the mean wind speed, and 0 in calm air, where ``T = L/V``
would be infinite.  ``V = max(|W_mean|, AIRSPEED_FLOOR_M_S)`` with a floor of 1 m/s: RotorPy's
``DrydenGust`` always uses ``V = 1 m/s`` (its ``GustModelBase(1.0, L, sigma)``); we use the
same in calm or light air and the true mean airspeed of a hovering vehicle above it.

Discretisation (exact, unlike RotorPy's Tustin transform driven by uniform noise): each
filter's state ``x`` obeys ``dx = A x dt + B dW``, ``y = C x``; sampled at the period ``dt`` it
is exactly ``x[k+1] = Ad x[k] + Gd n[k]``, ``n[k] ~ N(0, I)``, with ``Ad = exp(A dt)`` and
``Gd Gd^T = Qd = integral_0^dt exp(A s) B B^T exp(A^T s) ds`` (Van Loan's method).  The samples
are the continuous process's at ``t = k dt`` in law: variance exactly ``sigma^2`` and the
continuous autocovariance at every lag; their spectrum is the Dryden PSD aliased about the
Nyquist frequency, equal to it well below ``pi / dt``.  The first state is drawn from the
stationary law (the turbulence is developed at ``t = 0``).  Each sample draws five normals
(1 for ``u``, 2 each for ``v`` and ``w``) from the UAV's stream.  The coefficients come from
``scipy.linalg.expm`` and ``solve_continuous_lyapunov``: a replay on another host is bit for
bit when its NumPy and SciPy are the same builds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import cholesky, expm, solve_continuous_lyapunov

__all__ = [
    "AIRSPEED_FLOOR_M_S",
    "LOW_ALTITUDE_MAX_M",
    "DrydenGust",
    "DrydenTurbulence",
    "low_altitude_intensities",
    "low_altitude_scales",
]

#: One foot [m].
FOOT_M = 0.3048
#: The top of MIL-F-8785C's low-altitude model, 1000 ft [m].
LOW_ALTITUDE_MAX_M = 1000.0 * FOOT_M
#: The least airspeed of the spatial-to-temporal conversion [m/s] (RotorPy's constant ``V``).
AIRSPEED_FLOOR_M_S = 1.0

Vector3 = tuple[float, float, float]


def _check_altitude(altitude_m: float) -> float:
    if not 0.0 < altitude_m <= LOW_ALTITUDE_MAX_M:
        raise ValueError(f"altitude_m must be > 0 and <= {LOW_ALTITUDE_MAX_M} (1000 ft, the "
                         f"low-altitude model), got {altitude_m}")
    return altitude_m / FOOT_M


def low_altitude_scales(altitude_m: float) -> Vector3:
    """MIL-F-8785C low-altitude scale lengths ``(L_u, L_v, L_w)`` [m] at altitude ``h`` [m]."""
    h_ft = _check_altitude(altitude_m)
    horizontal = h_ft / (0.177 + 0.000823 * h_ft) ** 1.2 * FOOT_M
    return (horizontal, horizontal, altitude_m)


def low_altitude_intensities(altitude_m: float, w20_m_s: float) -> Vector3:
    """MIL-F-8785C low-altitude intensities ``(sigma_u, sigma_v, sigma_w)`` [m/s] at altitude
    ``h`` [m] from the wind speed ``W20`` at 20 ft (6.1 m) [m/s]."""
    h_ft = _check_altitude(altitude_m)
    if not 0.0 <= w20_m_s < math.inf:
        raise ValueError(f"w20_m_s must be a finite number >= 0, got {w20_m_s}")
    sigma_w = 0.1 * w20_m_s
    sigma_h = sigma_w / (0.177 + 0.000823 * h_ft) ** 0.4
    return (sigma_h, sigma_h, sigma_w)


@dataclass(frozen=True)
class DrydenTurbulence:
    """The parameters of a mean wind plus Dryden turbulence.

    Attributes
    ----------
    mean_m_s : tuple of 3 floats
        The mean wind, world ENU [m/s].
    sigma_m_s : tuple of 3 floats
        Intensities ``(sigma_u, sigma_v, sigma_w)`` [m/s], each >= 0.
    scale_m : tuple of 3 floats
        Scale lengths ``(L_u, L_v, L_w)`` [m], each > 0.
    """

    mean_m_s: Vector3
    sigma_m_s: Vector3
    scale_m: Vector3

    def __post_init__(self) -> None:
        for name, low in (("mean_m_s", -math.inf), ("sigma_m_s", 0.0), ("scale_m", 0.0)):
            values = getattr(self, name)
            if len(values) != 3 or not all(math.isfinite(v) and v >= low for v in values):
                raise ValueError(f"{name} must be 3 finite numbers >= {low}, got {values}")
        if min(self.scale_m) == 0.0:
            raise ValueError(f"scale_m must be > 0, got {self.scale_m}")

    @classmethod
    def low_altitude(cls, mean_m_s: Vector3, altitude_m: float, w20_m_s: float | None = None,
                     sigma_m_s: Vector3 | None = None) -> DrydenTurbulence:
        """The low-altitude model at ``altitude_m``: scales from the altitude, intensities from
        ``w20_m_s`` or given as ``sigma_m_s`` (exactly one of the two)."""
        if (w20_m_s is None) == (sigma_m_s is None):
            raise ValueError("give exactly one of w20_m_s and sigma_m_s")
        sigma = (low_altitude_intensities(altitude_m, w20_m_s) if w20_m_s is not None
                 else sigma_m_s)
        return cls(tuple(mean_m_s), tuple(sigma), low_altitude_scales(altitude_m))

    @property
    def airspeed_m_s(self) -> float:
        """``V = max(|mean wind|, AIRSPEED_FLOOR_M_S)``."""
        return max(math.hypot(*self.mean_m_s), AIRSPEED_FLOOR_M_S)

    @property
    def axes(self) -> np.ndarray:
        """``R``: columns the world directions of ``u`` (along the horizontal mean wind, east in
        calm air), ``v`` (``z x u``) and ``w`` (up)."""
        east, north = self.mean_m_s[0], self.mean_m_s[1]
        horizontal = math.hypot(east, north)
        cu, su = (east / horizontal, north / horizontal) if horizontal > 0.0 else (1.0, 0.0)
        return np.array([[cu, -su, 0.0], [su, cu, 0.0], [0.0, 0.0, 1.0]])

    def psd(self, component: int, omega_rad_s: np.ndarray) -> np.ndarray:
        """The Dryden one-sided PSD ``Phi_i(omega)`` [(m/s)^2 / (rad/s)] of component ``i``
        (0: u, 1: v, 2: w) at ``omega`` [rad/s]."""
        sigma, length = self.sigma_m_s[component], self.scale_m[component]
        speed = self.airspeed_m_s
        x2 = (length * np.asarray(omega_rad_s) / speed) ** 2
        if component == 0:
            return sigma**2 * 2.0 * length / (math.pi * speed) / (1.0 + x2)
        return sigma**2 * length / (math.pi * speed) * (1.0 + 3.0 * x2) / (1.0 + x2) ** 2


#: Samples generated at a time (the draws do not depend on it).
_BLOCK = 1024


class _FormingFilter:
    """One gust component: the forming filter of unit output variance, exactly sampled.

    The filter is a cascade of first-order lags of time constant ``T``: ``x2`` is the lag of the
    white noise and ``x1`` the lag of ``x2`` (order 2 only), so that ``Ad = exp(A dt)`` is upper
    triangular, ``lambda (I + (dt / T) N)`` with ``lambda = exp(-dt / T)``, and each state's
    recursion is a first-order one (:func:`scipy.signal.lfilter`).  Order 1:
    ``y = x2 ~ 1 / (1 + T s)``; order 2: ``y = (1 - sqrt(3)) x1 + sqrt(3) x2 ~ (1 + sqrt(3) T s)
    / (1 + T s)^2``, both scaled to ``var y = 1`` (times ``sigma`` for the component).
    """

    def __init__(self, order: int, time_constant_s: float, dt_s: float, sigma: float) -> None:
        t = time_constant_s
        if order == 1:
            a, b, c = np.array([[-1.0 / t]]), np.array([[1.0]]), np.array([1.0])
        else:
            a = np.array([[-1.0 / t, 1.0 / t], [0.0, -1.0 / t]])
            b = np.array([[0.0], [1.0]])
            c = np.array([1.0 - math.sqrt(3.0), math.sqrt(3.0)])
        n = order
        stationary = solve_continuous_lyapunov(a, -b @ b.T)
        self.c = c * (sigma / math.sqrt(c @ stationary @ c))
        van_loan = expm(np.block([[-a, b @ b.T], [np.zeros((n, n)), a.T]]) * dt_s)
        qd = van_loan[n:, n:].T @ van_loan[:n, n:]
        self.gd = cholesky((qd + qd.T) / 2.0, lower=True)
        self.lag = math.exp(-dt_s / t)
        self.coupling = self.lag * dt_s / t
        self.root = cholesky(stationary, lower=True)
        self.x = np.zeros(n)

    def start(self, normals: np.ndarray) -> None:
        """Draw the first state from the stationary law."""
        self.x = self.root @ normals

    def block(self, normals: np.ndarray) -> np.ndarray:
        """The output at the next ``len(normals)`` samples; ``normals`` has one column per
        state."""
        drive = normals @ self.gd.T
        from scipy.signal import lfilter  # 0.5 s to import: only a flight in wind pays it

        last = lfilter([1.0], [1.0, -self.lag], drive[:, -1], zi=[self.lag * self.x[-1]])[0]
        states = [last]
        if len(self.x) == 2:
            before = np.concatenate(([self.x[1]], last[:-1]))
            first = lfilter([1.0], [1.0, -self.lag], drive[:, 0] + self.coupling * before,
                            zi=[self.lag * self.x[0]])[0]
            states.insert(0, first)
        x = np.column_stack(states)
        self.x = x[-1].copy()
        return x @ self.c


class DrydenGust:
    """The wind of one vehicle, one sample per :meth:`step`.

    Parameters
    ----------
    turbulence : DrydenTurbulence
    dt_s : float
        The sample period [s] (the attitude loop's 0.01 s).
    rng : numpy.random.Generator
        The vehicle's stream (``seeds.stream(seed, seeds.WIND, uav)``): five normals for the
        first state, then five per sample (drawn a block of samples at a time).
    """

    def __init__(self, turbulence: DrydenTurbulence, dt_s: float,
                 rng: np.random.Generator) -> None:
        if not 0.0 < dt_s < math.inf:
            raise ValueError(f"dt_s must be a finite number > 0, got {dt_s}")
        self.turbulence, self.dt_s, self._rng = turbulence, dt_s, rng
        speed = turbulence.airspeed_m_s
        self._filters = [
            _FormingFilter(order, length / speed, dt_s, sigma)
            for order, length, sigma in zip((1, 2, 2), turbulence.scale_m,
                                            turbulence.sigma_m_s, strict=True)
        ]
        self._columns = (slice(0, 1), slice(1, 3), slice(3, 5))
        first = rng.standard_normal(5)
        for f, cols in zip(self._filters, self._columns, strict=True):
            f.start(first[cols])
        self._mean = np.array(turbulence.mean_m_s, dtype=float)
        self._block = np.empty((0, 3))
        self._next = 0

    def _refill(self) -> None:
        normals = self._rng.standard_normal((_BLOCK, 5))
        gust = np.column_stack([f.block(normals[:, cols])
                                for f, cols in zip(self._filters, self._columns, strict=True)])
        self._block = self._mean + gust @ self.turbulence.axes.T
        self._next = 0

    def step(self) -> np.ndarray:
        """The wind of the next sample: ``W_mean + R (u_g, v_g, w_g)`` [m/s], world ENU (the
        mean wind exactly when every intensity is 0)."""
        if self._next == len(self._block):
            self._refill()
        self._next += 1
        return self._block[self._next - 1].copy()

    def sample(self, n: int) -> np.ndarray:
        """The next ``n`` samples, shape ``(n, 3)``: the same as ``n`` calls of :meth:`step`."""
        parts = []
        while n > 0:
            if self._next == len(self._block):
                self._refill()
            take = min(n, len(self._block) - self._next)
            parts.append(self._block[self._next:self._next + take])
            self._next += take
            n -= take
        return np.concatenate(parts) if parts else np.empty((0, 3))
