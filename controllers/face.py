"""`KernelFace`: the Python face of a built-in law's tick kernel — one kernel call per `step`.

A built-in law is a tick kernel, tick(c, s, *fixed, i_a, i_b, θ_e, ω_m, ω_ref, ω_ref', T, row) → (u_α, u_β,
finite), over its constants c (a tuple: floats and flags), its state s (floats, updated in place) and the signals
row (ALL_SIGNAL_NAMES order, written in place); the compiled offline loop (hil.engine.sil_loop) calls it too.
The face holds c, s and the row, and publishes the row as its `signals` (controllers.signals.RowSignals):

- compiled, all three live in one float array, the buffer [row | c (flags as 1.0/0.0) | s], and `step` is one
  call of the law's face kernel, face(buffer, i_a, …, T), which views the buffer as (row, c, s) and calls
  the tick kernel: a kernel call costs ≈ 0.8 µs of argument unboxing per call plus ≈ 0.13 µs per array and far
  more per tuple entry (the 57 constants of the backstepping law as a tuple: ≈ 1.5 µs), so one array it is;
- interpreted (NUMBA_DISABLE_JIT=1), c is the tuple, s and the row are lists of Python floats, and `step` calls
  the tick kernel itself (numpy scalars would make every operation of the law slower).

Either way the tick kernel computes the same floats. The state's layout is the tick kernel's (`tick_state`).
"""

from __future__ import annotations

import math

import numpy as np

from controllers.compiled import JIT_DISABLED
from controllers.foc_common import voltage_constants
from controllers.signals import ALL_SIGNAL_NAMES, RowSignals

#: the signals row's length, where the buffer's constants start
N_SIGNALS = len(ALL_SIGNAL_NAMES)


class KernelFace:
    """The shared part of BacksteppingFoc and CascadePiFoc: the subclass calls `_build_face` from __init__ and
    defines `tick_constants(dt)` (the tick kernel's constants for the period dt) and `_fault(u_α, u_β)` (raise
    the ControllerFault of a tick whose `finite` was False)."""

    def _build_face(self, face_kernel, tick_kernel, n_constants: int, n_state: int, fixed: tuple = (),
                    with_voltage=None) -> None:
        """face_kernel(buffer, i_a, …, T) compiled, tick_kernel(c, s, *fixed, i_a, …, T, row) interpreted;
        n_constants: the length of `tick_constants(dt)`, n_state: of the state; with_voltage(c, u_max, u_fw,
        ω_m,lim): the constants c with the voltage-dependent ones replaced (`set_u_dc`)."""
        self._with_voltage = with_voltage
        self._n_constants = n_constants
        self._period_s = math.nan  # no period yet: the first step sets the constants
        if JIT_DISABLED:
            self._row = [math.nan] * N_SIGNALS
            self._state = [0.0] * n_state
            self._c = ()
            self._kernel = tick_kernel
            self._fixed = fixed
        else:
            self._buffer = np.zeros(N_SIGNALS + n_constants + n_state)
            self._row = self._buffer[:N_SIGNALS]
            self._state = self._buffer[N_SIGNALS + n_constants:]
            self._kernel = face_kernel
        self.signals = RowSignals(self._row)

    if JIT_DISABLED:
        def step(self, i_a: float, i_b: float, theta_e: float, omega_m: float,
                 omega_m_ref: float, omega_m_ref_dot: float, dt: float) -> tuple[float, float]:
            """One period (controllers/api.py): the tick kernel with this face's constants, state and row."""
            if dt != self._period_s:
                self._set_period(dt)
            u_alpha, u_beta, finite = self._kernel(self._c, self._state, *self._fixed, i_a, i_b, theta_e, omega_m,
                                                   omega_m_ref, omega_m_ref_dot, dt, self._row)
            if not finite:
                self._fault(u_alpha, u_beta)
            return u_alpha, u_beta
    else:
        def step(self, i_a: float, i_b: float, theta_e: float, omega_m: float,
                 omega_m_ref: float, omega_m_ref_dot: float, dt: float) -> tuple[float, float]:
            """One period (controllers/api.py): one call of the face kernel over the buffer."""
            if dt != self._period_s:
                self._set_period(dt)
            u_alpha, u_beta, finite = self._kernel(self._buffer, i_a, i_b, theta_e, omega_m, omega_m_ref,
                                                   omega_m_ref_dot, dt)
            if not finite:
                self._fault(u_alpha, u_beta)
            return u_alpha, u_beta

    def _set_period(self, dt: float) -> None:
        """The constants for the sample period dt (the estimator's and observers' gains depend on it)."""
        constants = self.tick_constants(dt)
        if len(constants) != self._n_constants:
            raise ValueError(f"{type(self).__name__}.tick_constants gave {len(constants)} constants, "
                             f"its face kernel reads {self._n_constants}")
        if JIT_DISABLED:
            self._c = constants
        else:
            self._buffer[N_SIGNALS:N_SIGNALS + self._n_constants] = constants
        self._period_s = dt

    #: where `tick_constants` holds the voltage-dependent constants: (u_max, the field-weakening voltage u_fw,
    #: the voltage-limit speed ω_m,lim), the entries the subclass's `with_voltage` kernel replaces
    _VOLTAGE_CONSTANTS: tuple[int, int, int]

    @property
    def u_max(self) -> float:
        """The voltage limit u_dc/√3 the law uses now [V] (the nominal u_dc's until `set_u_dc`)."""
        return self._constants[self._VOLTAGE_CONSTANTS[0]]

    @property
    def voltage_args(self) -> tuple[float, float, float]:
        """(n_p, ψ_f, field_weakening_voltage_ratio): `voltage_constants`'s arguments after u_dc for this law."""
        return (float(self.machine.n_p), float(self.machine.psi_f), float(self.gains.field_weakening_voltage_ratio))

    def set_u_dc(self, u_dc: float) -> None:
        """The measured DC-link voltage [V] from the next step on: the law's voltage limit u_max = u_dc/√3, its
        field-weakening voltage field_weakening_voltage_ratio · u_max and its voltage-limit speed u_max/(n_p ψ_f)
        follow it (controllers.foc_common.voltage_constants: the nominal u_dc gives the constructor's floats).
        ValueError unless u_dc is finite and > 0."""
        if not (math.isfinite(u_dc) and u_dc > 0.0):
            raise ValueError(f"measured u_dc = {u_dc!r} V: the DC-link voltage must be finite and > 0 V")
        u_max, u_fw, omega_m_voltage_limit = voltage_constants(u_dc, *self.voltage_args)
        self._constants = tuple(self._with_voltage(self._constants, u_max, u_fw, omega_m_voltage_limit))
        if self._period_s == self._period_s:  # a period is set: the face's constants follow
            self._set_period(self._period_s)
        self.signals.u_max = u_max

    def _clear_state(self) -> None:
        """Every state entry 0.0 (the laws' state at t = 0: integrators, estimates, flags, histories)."""
        for i in range(len(self._state)):
            self._state[i] = 0.0

    def tick_state(self) -> np.ndarray:
        """The law's state as its tick kernel keeps it (layout in the tick kernel's docstring), a copy."""
        return np.array(self._state, dtype=float)

    def load_tick_state(self, state: np.ndarray) -> None:
        """Continue from the state the tick kernel left (the inverse of `tick_state`)."""
        if len(state) != len(self._state):
            raise ValueError(f"{type(self).__name__}: a tick state of {len(self._state)} entries, got {len(state)}")
        self._state[:] = [float(v) for v in state]

    def _state_value(self, at: int) -> float:
        return float(self._state[at])
