"""The d-current reference of an IPMSM (L_d < L_q): maximum torque per ampere and field weakening.

Both built-in controllers ran i_d* = 0 (the paper's choice): above ≈ 190 rad/s the back-EMF n_p ψ_f ω
takes the whole voltage u_max = u_dc/√3 of this machine and the speed stops there.  The block, stateless
and the same for both controllers (`d_current_reference`):

MTPA (`mtpa`): for a given i_q the torque 1.5 n_p (ψ_f + (L_d − L_q) i_d) i_q per ampere of |i_dq| is
largest where ψ_f i_d + ΔL (i_q² − i_d²) = 0, ΔL = L_q − L_d > 0:

    i_d,MTPA = (ψ_f − √(ψ_f² + 4 ΔL² i_q²)) / (2 ΔL)          (≤ 0; −2.2 A at 9.12 A on this machine)

Field weakening (`field_weakening`), feed-forward from the steady-state voltage of the nominal model with
R_s neglected (u_d = −ω_e L_q i_q, u_q = ω_e (L_d i_d + ψ_f)): |u_dq| ≤ u_fw = `field_weakening_voltage_ratio`
· u_max (the headroom the current loop keeps) is the ellipse (L_d i_d + ψ_f)² + (L_q i_q)² ≤ F², F = u_fw/|ω_e|.
For the demanded |i_q| (at most i_max) the ellipse asks for

    i_d,V = (√max(0, F² − (L_q i_q)²) − ψ_f) / L_d,

but on the current circle i_d² + i_q² = i_max² the most it needs is i_d,X, the circle's crossing of the
ellipse: the root in [−i_max, i_max] of (L_d² − L_q²) i_d² + 2 L_d ψ_f i_d + ψ_f² + L_q² i_max² − F² = 0
(the larger if two; −i_max if none: no torque is possible there).  i_d,FW = max(i_d,V, i_d,X).  Then

    i_d* = max(−i_max, min(0, i_d,MTPA, i_d,FW)),     i_q limited to √(i_max² − i_d*²)  (`q_current_limit`)

so |i_dq*| ≤ i_max and, at the crossing, i_q* ends on the voltage ellipse.  Both off: i_d* = 0 and the q
limit is i_max, the controllers as before.
"""

from __future__ import annotations

import math

from controllers.compiled import kernel


@kernel
def d_current_reference(i_q_ref: float, omega_e: float, psi_f: float, L_d: float, L_q: float, i_max: float,
                        mtpa: bool, field_weakening: bool, u_fw: float) -> float:
    """i_d* [A] for the demanded q current i_q_ref [A] (its magnitude, at most i_max, counts) at the electrical
    speed omega_e [rad/s], u_fw [V] the voltage field weakening keeps to (module docstring)."""
    i_q = min(abs(i_q_ref), i_max)
    i_d = 0.0
    if mtpa and L_q > L_d:
        delta_l = L_q - L_d
        i_d = (psi_f - math.sqrt(psi_f * psi_f + 4.0 * delta_l * delta_l * i_q * i_q)) / (2.0 * delta_l)
    if field_weakening and omega_e != 0.0:
        flux = u_fw / abs(omega_e)
        q_flux = L_q * i_q
        i_d_voltage = (math.sqrt(max(0.0, flux * flux - q_flux * q_flux)) - psi_f) / L_d
        i_d = min(i_d, max(i_d_voltage, _circle_crossing(psi_f, L_d, L_q, i_max, flux)))
    return max(-i_max, i_d)


@kernel
def _circle_crossing(psi_f: float, L_d: float, L_q: float, i_max: float, flux: float) -> float:
    """i_d where the voltage ellipse of flux F crosses the current circle (module docstring); −i_max if nowhere."""
    a = L_d * L_d - L_q * L_q
    b = 2.0 * L_d * psi_f
    c = psi_f * psi_f + L_q * L_q * i_max * i_max - flux * flux
    if a == 0.0:
        roots = (-c / b, -c / b)
    else:
        discriminant = b * b - 4.0 * a * c
        if discriminant < 0.0:
            return -i_max
        root = math.sqrt(discriminant)
        roots = ((-b + root) / (2.0 * a), (-b - root) / (2.0 * a))
    best = -math.inf
    for r in roots:
        if abs(r) <= i_max and r > best:
            best = r
    return best if best > -math.inf else -i_max


@kernel
def q_current_limit(i_max: float, i_d_ref: float) -> float:
    """The q-current limit √(i_max² − i_d*²) that keeps |i_dq*| ≤ i_max (i_max itself while i_d* = 0)."""
    if i_d_ref == 0.0:
        return i_max
    return math.sqrt(max(0.0, i_max * i_max - i_d_ref * i_d_ref))
