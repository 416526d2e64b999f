"""The DC link behind the inverter ([plant.dc_link]): a stiff diode rectifier, the DC capacitor and a braking chopper.

The capacitor voltage u_dc is a state, loaded by the averaged inverter's DC current (Mohan, Undeland, Robbins,
*Power Electronics*, 3rd ed., §8.3 and §11.4 (the rectifier front end of a drive, the dynamic brake)):

    C u_dc' = i_src − i_dc − i_brake
    i_src   = max(0, (u_src − u_dc) / R_src)         the rectifier (diodes: it cannot take energy back)
    i_dc    = P / u_dc,  P = 1.5 (u_α i_α + u_β i_β)  the inverter's power balance, u_αβ the held (limited) command:
                                                      the terminal power plus the inverter's loss −1.5 Δu_dq·i_dq
                                                      of plant_emulator.nonideal
    i_brake = s u_dc / R_brake,   s: 1 from u_dc ≥ u_on until u_dc ≤ u_off (hysteresis), else 0

Operator splitting per plant sample: the machine is integrated over the sample with the DC-link voltage of its
start (the inverter's limit u_dc/√3 and the dead time's ΔU follow it from sample to sample), then u_dc over the
same sample with P linear between its values at the sample's ends (the trapezoid of the machine's terminal
power), by RK4 on sub-steps short against R_src C and R_brake C, the chopper state held over each sub-step
(a switched chopper, sampled at the DC sub-steps: not averaged). The energies of the source, its resistance,
the chopper and the inverter are integrated in the same RK4, so their balance with the capacitor's ½ C u_dc²
holds to the integrator's error.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from controllers.compiled import kernel

#: DC sub-step h ≤ this × the shortest time constant C · min(R_src, R_brake): RK4 is stable to 2.78 on the real axis,
#: 0.1 keeps its error below 1e-7 of the step per sub-step
STIFFNESS_FRACTION = 0.1
#: `DcLink.trip` reasons (the plant's trip latch; plant_emulator.node maps them to Fault bits)
OVER_VOLTAGE, UNDER_VOLTAGE = "over_voltage", "under_voltage"


@dataclass(frozen=True)
class DcLinkCfg:
    """[plant.dc_link]: source voltage [V] behind R_src [Ω], capacitance [F], initial voltage [V] (None: u_src),
    braking chopper R_brake [Ω] (0: none) switched on at u_on and off at u_off [V], trips outside
    [undervoltage_v, overvoltage_v] [V]."""

    source_v: float
    source_resistance_ohm: float = 0.5
    capacitance_f: float = 1e-3
    initial_v: float | None = None
    chopper_resistance_ohm: float = 0.0
    chopper_on_v: float = 0.0
    chopper_off_v: float = 0.0
    overvoltage_v: float = math.inf
    undervoltage_v: float = 0.0

    def __post_init__(self) -> None:
        for name in ("source_v", "source_resistance_ohm", "capacitance_f"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
        if not (self.undervoltage_v >= 0.0 and self.overvoltage_v > self.undervoltage_v):
            raise ValueError(f"undervoltage_v = {self.undervoltage_v!r} must be ≥ 0 and below overvoltage_v = "
                             f"{self.overvoltage_v!r}")
        if not self.undervoltage_v < self.initial_voltage_v < self.overvoltage_v:
            raise ValueError(f"initial_v = {self.initial_voltage_v!r} V must lie between undervoltage_v and "
                             "overvoltage_v")
        if self.chopper_resistance_ohm:
            if not (math.isfinite(self.chopper_resistance_ohm) and self.chopper_resistance_ohm > 0.0):
                raise ValueError(f"chopper_resistance_ohm must be a finite number > 0 (0: no chopper), got "
                                 f"{self.chopper_resistance_ohm!r}")
            if not (0.0 < self.chopper_off_v < self.chopper_on_v):
                raise ValueError(f"chopper_off_v = {self.chopper_off_v!r} must be > 0 and below chopper_on_v = "
                                 f"{self.chopper_on_v!r}")

    @property
    def initial_voltage_v(self) -> float:
        """u_dc at t = 0 [V]: initial_v, the source voltage when not given (a charged link)."""
        return self.source_v if self.initial_v is None else self.initial_v

    @property
    def time_constant_s(self) -> float:
        """R_src C [s]: the link's charge time constant through the source resistance."""
        return self.source_resistance_ohm * self.capacitance_f

    def substeps(self, dt: float) -> int:
        """DC sub-steps for a sample of dt [s]: h ≤ STIFFNESS_FRACTION · C · min(R_src, R_brake)."""
        r = min(self.source_resistance_ohm, self.chopper_resistance_ohm or math.inf)
        return max(1, math.ceil(dt / (STIFFNESS_FRACTION * r * self.capacitance_f) - 1e-9))


class DcLink:
    """The link's state: `u_dc` [V], `chopping` (the chopper's switch), the energies [J] since t = 0
    (`energy_source_j` delivered by u_src, `energy_resistance_j` lost in R_src, `energy_brake_j` in the chopper,
    `energy_inverter_j` taken by the inverter); `advance(p_start, p_end, dt)` integrates one sample."""

    def __init__(self, cfg: DcLinkCfg) -> None:
        self.cfg = cfg
        self._g_src = 1.0 / cfg.source_resistance_ohm
        self._inv_c = 1.0 / cfg.capacitance_f
        self._g_brake = 1.0 / cfg.chopper_resistance_ohm if cfg.chopper_resistance_ohm else 0.0
        self._dt = -1.0
        self._n = 1
        self.u_dc = cfg.initial_voltage_v
        self.chopping = False
        self.energy_source_j = self.energy_resistance_j = self.energy_brake_j = self.energy_inverter_j = 0.0

    @property
    def energy_capacitor_j(self) -> float:
        """½ C u_dc² [J]."""
        return 0.5 * self.cfg.capacitance_f * self.u_dc * self.u_dc

    def advance(self, p_start: float, p_end: float, dt: float) -> str:
        """u_dc over dt [s] with the inverter's DC power [W] linear from p_start to p_end; the trip reason
        (OVER_VOLTAGE above overvoltage_v, UNDER_VOLTAGE below undervoltage_v, checked at the end) or ""."""
        if dt != self._dt:
            self._n = self.cfg.substeps(dt)
            self._dt = dt
        cfg = self.cfg
        u, chopping, e_src, e_r, e_b, e_inv = dc_link_sample(
            self.u_dc, self.chopping, p_start, p_end, dt, self._n, cfg.source_v, self._g_src, self._inv_c,
            self._g_brake, cfg.chopper_on_v, cfg.chopper_off_v)
        self.u_dc, self.chopping = u, chopping
        self.energy_source_j += e_src
        self.energy_resistance_j += e_r
        self.energy_brake_j += e_b
        self.energy_inverter_j += e_inv
        if not u < cfg.overvoltage_v:  # NaN included
            return OVER_VOLTAGE
        if u <= cfg.undervoltage_v:
            return UNDER_VOLTAGE
        return ""


@kernel
def inverter_power(u_alpha: float, u_beta: float, i_d: float, i_q: float, theta_e: float) -> float:
    """The averaged inverter's DC-side power P = 1.5 (u_α i_α + u_β i_β) [W] for the held αβ voltage [V] and the
    machine's dq current [A] at θ_e [rad] (i_αβ = i_dq e^{jθ_e})."""
    c, s = math.cos(theta_e), math.sin(theta_e)
    return 1.5 * (u_alpha * (i_d * c - i_q * s) + u_beta * (i_d * s + i_q * c))


@kernel
def _link_rates(u: float, p: float, chopping: bool, u_src: float, g_src: float, inv_c: float,
                g_brake: float) -> tuple[float, float, float, float, float]:
    """(u_dc', source power u_src i_src, its resistance's loss, the chopper's power, the inverter's p) at u_dc = u."""
    i_src = max(0.0, (u_src - u) * g_src)
    i_brake = g_brake * u if chopping else 0.0
    return ((i_src - p / u - i_brake) * inv_c, u_src * i_src, (u_src - u) * i_src, u * i_brake, p)


@kernel
def dc_link_sample(u: float, chopping: bool, p0: float, p1: float, dt: float, n: int, u_src: float, g_src: float,
                   inv_c: float, g_brake: float, u_on: float,
                   u_off: float) -> tuple[float, bool, float, float, float, float]:
    """One sample of the module docstring's equations: n RK4 sub-steps of u_dc with P linear from p0 to p1 [W], the
    chopper (g_brake = 1/R_brake, 0: none) switched at each sub-step's start (on at u ≥ u_on, off at u ≤ u_off).
    Returns (u_dc, chopping, source energy, R_src loss, chopper energy, inverter energy) [V, -, J, J, J, J]."""
    h = dt / n
    e_src = e_r = e_b = e_inv = 0.0
    for k in range(n):
        if g_brake != 0.0:
            if u >= u_on:
                chopping = True
            elif u <= u_off:
                chopping = False
        pa = p0 + (p1 - p0) * (k / n)
        pm = p0 + (p1 - p0) * ((k + 0.5) / n)
        pb = p0 + (p1 - p0) * ((k + 1.0) / n)
        r1 = _link_rates(u, pa, chopping, u_src, g_src, inv_c, g_brake)
        r2 = _link_rates(u + 0.5 * h * r1[0], pm, chopping, u_src, g_src, inv_c, g_brake)
        r3 = _link_rates(u + 0.5 * h * r2[0], pm, chopping, u_src, g_src, inv_c, g_brake)
        r4 = _link_rates(u + h * r3[0], pb, chopping, u_src, g_src, inv_c, g_brake)
        h6 = h / 6.0
        u += h6 * (r1[0] + 2.0 * (r2[0] + r3[0]) + r4[0])
        e_src += h6 * (r1[1] + 2.0 * (r2[1] + r3[1]) + r4[1])
        e_r += h6 * (r1[2] + 2.0 * (r2[2] + r3[2]) + r4[2])
        e_b += h6 * (r1[3] + 2.0 * (r2[3] + r3[3]) + r4[3])
        e_inv += h6 * (r1[4] + 2.0 * (r2[4] + r3[4]) + r4[4])
    return u, chopping, e_src, e_r, e_b, e_inv
