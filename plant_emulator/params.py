"""PMSM machine data: a frozen parameter set, the default 2.2-kW IPMSM, and deviated copies.

The same dataclass describes the controller's *nominal* machine and the emulator's
*true* machine; the true one is ``nominal.deviated(**factors)``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

#: rated speed of the default machine, 1500 rpm in mechanical rad/s
OMEGA_M_RATED = 2.0 * math.pi * 1500.0 / 60.0
#: rated power of the default machine [W]
P_RATED = 2.2e3
#: no-load mechanical loss assumed at rated speed, as a fraction of rated power
NO_LOAD_LOSS_FRACTION = 0.01
#: default trip thresholds relative to the operating limits: i_trip / i_max, omega_m_trip / omega_m_max
I_TRIP_RATIO = 1.5
OMEGA_TRIP_RATIO = 1.25


class ParameterError(ValueError):
    """A non-physical machine parameter; ``field`` names the PmsmPars field."""

    def __init__(self, field: str, problem: str) -> None:
        self.field = field
        self.problem = problem
        super().__init__(f"{field}: {problem}")


#: the longest spin-up time J·ω_max/τ_full a scenario's machine may have [s] (hil.config.plant checks it): one that
#: needs longer at full torque to reach its highest speed is a unit error (g·cm² typed as kg·m²), not a drive the bench
#: can judge in a run. PmsmPars itself allows it: a test rig may hold the speed with a flywheel of any size
MAX_MECHANICAL_TIME_S = 3600.0


@dataclass(frozen=True)
class PmsmPars:
    """Interior PMSM in the rotor (dq) frame, amplitude-invariant Clarke scaling.

    n_p: pole pairs; R_s [Ω]; L_d, L_q [H]; psi_f magnet flux linkage [V·s];
    J rotor + load inertia [kg·m²]; B viscous friction [N·m·s/rad];
    u_dc DC-link voltage [V]; i_max current limit [A peak]; omega_m_max highest
    operating speed [mechanical rad/s]; tau_rated [N·m]; i_trip over-current trip
    [A peak, |i_dq|]; omega_m_trip over-speed trip [mechanical rad/s, |omega_m|].
    """

    n_p: int
    R_s: float
    L_d: float
    L_q: float
    psi_f: float
    J: float
    B: float
    u_dc: float
    i_max: float
    omega_m_max: float
    tau_rated: float
    i_trip: float
    omega_m_trip: float

    def __post_init__(self) -> None:
        if isinstance(self.n_p, bool) or not isinstance(self.n_p, int) or self.n_p < 1:
            raise ParameterError("n_p", f"must be a positive integer, got {self.n_p!r}")
        for field in dataclasses.fields(self)[1:]:
            value = getattr(self, field.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ParameterError(field.name, f"must be a finite number, got {value!r}")
            if field.name == "B":
                if value < 0.0:
                    raise ParameterError("B", f"viscous friction must be >= 0, got {value!r}")
            elif value <= 0.0:
                raise ParameterError(field.name, f"must be > 0, got {value!r}")
        if self.i_trip < self.i_max:
            raise ParameterError("i_trip", f"must be >= i_max = {self.i_max} A, got {self.i_trip}")
        if self.omega_m_trip < self.omega_m_max:
            raise ParameterError(
                "omega_m_trip", f"must be >= omega_m_max = {self.omega_m_max} rad/s, got {self.omega_m_trip}"
            )

    @property
    def tau_full(self) -> float:
        """Torque at the current limit with i_d = 0, 1.5·n_p·ψ_f·i_max [N·m] (the reluctance torque left out)."""
        return 1.5 * self.n_p * self.psi_f * self.i_max

    @property
    def spin_up_time_s(self) -> float:
        """Time full torque takes to bring the rotor from rest to omega_m_max, J·ω_max/τ_full [s] (friction left out)."""
        return self.J * self.omega_m_max / self.tau_full

    @property
    def u_max(self) -> float:
        """Largest voltage vector of the linear modulation range, u_dc/√3 [V]."""
        return self.u_dc / math.sqrt(3.0)

    def deviated(self, **factors: float) -> PmsmPars:
        """Copy with each named field multiplied by its factor, e.g. ``deviated(J=1.1, psi_f=0.9)``.

        n_p is an integer and cannot be deviated; a factor must be a finite number > 0.
        """
        names = {f.name for f in dataclasses.fields(self)}
        changes = {}
        for name, factor in factors.items():
            if name not in names:
                raise ParameterError(name, f"is not a PmsmPars field (fields: {', '.join(sorted(names))})")
            if name == "n_p":
                raise ParameterError("n_p", "pole pairs are an integer and cannot be deviated")
            if isinstance(factor, bool) or not isinstance(factor, (int, float)) or not (
                math.isfinite(factor) and factor > 0.0
            ):
                raise ParameterError(name, f"deviation factor must be a finite number > 0, got {factor!r}")
            changes[name] = getattr(self, name) * float(factor)
        return dataclasses.replace(self, **changes)


def default_pmsm() -> PmsmPars:
    """The 2.2-kW IPMSM of motulator's examples (platform-notes.md).

    B: viscous friction chosen so the no-load mechanical loss (bearings, windage) at
    rated speed is 1 % of rated power: B = 0.01 · 2200 W / (157.08 rad/s)² = 8.9e-4
    N·m·s/rad, i.e. 0.14 N·m (1 % of rated torque) at 1500 rpm.
    omega_m_max: 1800 rpm, close to the no-load voltage limit without field weakening,
    u_dc/(√3 n_p ψ_f) = 190.7 rad/s. Trips at I_TRIP_RATIO × i_max and OMEGA_TRIP_RATIO × omega_m_max.
    """
    i_max = 9.12
    omega_m_max = 2.0 * math.pi * 1800.0 / 60.0
    return PmsmPars(
        n_p=3,
        R_s=3.6,
        L_d=0.036,
        L_q=0.051,
        psi_f=0.545,
        J=0.015,
        B=NO_LOAD_LOSS_FRACTION * P_RATED / OMEGA_M_RATED**2,
        u_dc=540.0,
        i_max=i_max,
        omega_m_max=omega_m_max,
        tau_rated=14.0,
        i_trip=I_TRIP_RATIO * i_max,
        omega_m_trip=OMEGA_TRIP_RATIO * omega_m_max,
    )
