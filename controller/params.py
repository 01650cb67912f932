"""Physical parameters of the quadrotor (paper eq. 1, coefficients a_j, b_k).

The paper defers its parameters to its ref. [19]; DESIGN.md section 2 fixes a widely used set that
is hover-feasible within ``0 <= U1 <= 11.23 N``.  The controller's *nominal* model and the plant's
*true* parameters are separate instances of this class, so model uncertainty (``Delta f`` in
eq. 1) is a scenario setting.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

__all__ = ["QuadrotorParams"]


@dataclass(frozen=True)
class QuadrotorParams:
    """Rigid-body parameters of one quadrotor.

    Parameters
    ----------
    mass_kg : float
        Mass ``m``.
    arm_length_m : float
        Arm length ``l`` (roll/pitch inputs are forces acting on it).
    ixx, iyy, izz : float
        Principal moments of inertia [kg m^2].
    jr : float
        Rotor inertia ``J_r`` [kg m^2] of the gyroscopic terms.
    g : float
        Gravity [m/s^2].
    max_thrust_n : float
        Upper bound of the collective thrust ``U1`` [N].
    """

    mass_kg: float = 0.65
    arm_length_m: float = 0.23
    ixx: float = 7.5e-3
    iyy: float = 7.5e-3
    izz: float = 1.3e-2
    jr: float = 6e-5
    g: float = 9.81
    max_thrust_n: float = 11.23

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not math.isfinite(value):
                raise ValueError(f"quadrotor parameter {f.name} must be finite, got {value}")
        for name in ("mass_kg", "arm_length_m", "ixx", "iyy", "izz", "max_thrust_n"):
            if getattr(self, name) <= 0.0:
                value = getattr(self, name)
                raise ValueError(f"quadrotor parameter {name} must be > 0, got {value}")
        if self.jr < 0.0 or self.g < 0.0:
            raise ValueError("quadrotor parameters jr and g must be >= 0")
        if self.max_thrust_n <= self.hover_thrust_n:
            raise ValueError(
                f"max_thrust_n = {self.max_thrust_n} N cannot hover a {self.mass_kg} kg vehicle "
                f"(needs > {self.hover_thrust_n:.3f} N)"
            )

    # Coefficients of eq. (1), from the inertias (DESIGN.md section 2).
    @property
    def a1(self) -> float:
        """``a1 = l / Ix``."""
        return self.arm_length_m / self.ixx

    @property
    def a2(self) -> float:
        """``a2 = l / Iy``."""
        return self.arm_length_m / self.iyy

    @property
    def a3(self) -> float:
        """``a3 = 1 / Iz``."""
        return 1.0 / self.izz

    @property
    def b1(self) -> float:
        """``b1 = (Iy - Iz) / Ix``."""
        return (self.iyy - self.izz) / self.ixx

    @property
    def b2(self) -> float:
        """``b2 = Jr / Ix``."""
        return self.jr / self.ixx

    @property
    def b3(self) -> float:
        """``b3 = (Iz - Ix) / Iy``."""
        return (self.izz - self.ixx) / self.iyy

    @property
    def b4(self) -> float:
        """``b4 = Jr / Iy``."""
        return self.jr / self.iyy

    @property
    def b5(self) -> float:
        """``b5 = (Ix - Iy) / Iz``."""
        return (self.ixx - self.iyy) / self.izz

    @property
    def hover_thrust_n(self) -> float:
        """Collective thrust that balances gravity, ``m g``."""
        return self.mass_kg * self.g

    def fmu_parameters(self) -> dict[str, float]:
        """The same parameters under the plant FMU's variable names."""
        return {
            "mass": self.mass_kg,
            "arm_length": self.arm_length_m,
            "Ixx": self.ixx,
            "Iyy": self.iyy,
            "Izz": self.izz,
            "Jr": self.jr,
            "g": self.g,
        }
