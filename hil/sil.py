"""Offline software-in-the-loop: controller and plant in one process, no bus, as fast as the CPU allows.

Timing per tick k (t_k = k·Ts), the same as on the bench:
    measure y_k = sensors(x(t_k))          (SENSORS k)
    u_k = ControlTask.step(t_k, y_k)       (VOLTAGE k)
    integrate x over [t_k, t_k+1] with u_{k−1} held (ZOH): one sample of computational delay.
A lost frame (scenario [faults] frame_loss, either direction) leaves the plant holding its previous voltage.
"""

from __future__ import annotations

import math
import random
import time
from dataclasses import dataclass

import numpy as np

from hil.control_task import ControlTask
from hil.metrics import Traces, compute_metrics
from hil.scenario import Scenario
from plant_emulator.model import PmsmModel
from plant_emulator.sensors import SensorModel

#: controller signals traced per tick (attribute names of `controller.signals`)
SIGNALS = (
    "omega_m_ref", "omega_m", "eta_1", "eta_2", "i_d", "i_q", "i_d_ref", "i_q_ref", "alpha_hat_1",
    "e_1", "w_1", "theta_hat_1", "theta_hat_2", "epsilon", "u_d", "u_q", "u_abs", "u_max",
    "sat_voltage", "sat_current",
)
#: plant truth traced per tick
PLANT_SIGNALS = ("omega_m_true", "i_d_true", "i_q_true", "tau_load", "tau_e")


@dataclass
class SilResult:
    controller: str
    metrics: dict
    traces: dict[str, np.ndarray]
    cpu_s: float


def traces_of(columns: dict[str, np.ndarray]) -> Traces:
    e1 = np.abs(columns["e_1"]) / columns["w_1"]
    return Traces(
        t_s=columns["t"],
        omega_m_ref=columns["omega_m_ref"],
        omega_m=columns["omega_m"],
        e1_over_w1=e1,
        u_abs=columns["u_abs"],
        saturated=np.maximum(columns["sat_voltage"], columns["sat_current"]),
    )


def scenario_metrics(scenario: Scenario, columns: dict[str, np.ndarray]) -> dict:
    """compute_metrics windowed by the scenario's set-point and load events."""
    load_times = tuple(scenario.plant.load.event_times()) if hasattr(scenario.plant.load, "event_times") else ()
    return compute_metrics(traces_of(columns), scenario.setpoint.events(), load_times)


def run_sil(scenario: Scenario, controller_name: str | None = None, recorder=None) -> SilResult:
    """Close the loop offline for the scenario's duration; returns metrics and per-tick traces."""
    task = ControlTask(scenario, controller_name)
    cfg = scenario.plant
    model = PmsmModel(cfg.true_pars, substeps=cfg.substeps)
    sensors = SensorModel(cfg.sensors, seed=scenario.run.seed)
    load = cfg.load
    loss = scenario.faults.frame_loss
    rng = random.Random(scenario.run.seed + 7919)
    ts = scenario.run.ts_s
    n = scenario.run.n_ticks
    sig = task.signals
    names = SIGNALS + PLANT_SIGNALS
    cols = {name: np.empty(n) for name in names}
    cols["t"] = np.arange(n) * ts
    ctrl_cols = [cols[name] for name in SIGNALS]
    truth = [cols[name] for name in PLANT_SIGNALS]
    u_alpha_applied = 0.0
    u_beta_applied = 0.0
    lost = 0
    cpu0 = time.process_time()
    for k in range(n):
        t = k * ts
        i_a, i_b, theta_e, omega_m = sensors.measure(model)
        u_alpha, u_beta = task.step(t, i_a, i_b, theta_e, omega_m)
        tau_load = load.torque(t, model.omega_m)
        for col, name in zip(ctrl_cols, SIGNALS):
            col[k] = getattr(sig, name)
        truth[0][k] = model.omega_m
        truth[1][k] = model.i_d
        truth[2][k] = model.i_q
        truth[3][k] = tau_load
        truth[4][k] = model.tau_e
        if recorder is not None:
            recorder.record_controller(t, sig)
        model.step(u_alpha_applied, u_beta_applied, tau_load, ts)
        if loss and (rng.random() < loss or rng.random() < loss):
            lost += 1
        else:
            u_alpha_applied, u_beta_applied = u_alpha, u_beta
    cpu_s = time.process_time() - cpu0
    metrics = scenario_metrics(scenario, cols)
    metrics["frames_lost"] = lost
    if not math.isfinite(metrics["rmse_speed"]):
        metrics["rmse_speed"] = None
    return SilResult(task.controller_name, metrics, cols, cpu_s)
