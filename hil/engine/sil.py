"""Offline software-in-the-loop: controller and plant in one process, no bus, as fast as the CPU allows.

Timing per tick k (t_k = k·Ts), the same as on the bench:
    measure y_k = sensors(x(t_k))          (SENSORS k)
    u_k = ControlTask.step(t_k, y_k)       (VOLTAGE k)
    integrate x over [t_k, t_k+1] with u_{k−1} held (ZOH): one sample of computational delay.
A lost frame (scenario [faults] frame_loss, either direction) leaves the plant holding its previous voltage.
The inverter limits what is applied; a plant trip (over-current, over-speed, non-finite state) latches
zero voltage for the rest of the run and is reported in `faults`.
"""

from __future__ import annotations

import math
import random
import time
from dataclasses import dataclass

import numpy as np

from hil.engine.control_task import ControlTask
from hil.config.scenario import Scenario
from hil.results.trace import TraceBuffer, scenario_metrics
from plant_emulator.inverter import Inverter
from plant_emulator.model import PmsmModel
from plant_emulator.node import FRAME_LOSS_SEED_OFFSET
from plant_emulator.sensors import SensorModel

#: plant truth traced per tick (hil.telemetry.signals.PLANT order, as the telemetry takes it)
PLANT_SIGNALS = ("omega_m_true", "i_d_true", "i_q_true", "tau_load", "tau_e")


@dataclass
class SilResult:
    controller: str
    metrics: dict
    traces: dict[str, np.ndarray]
    cpu_s: float


def run_sil(scenario: Scenario, controller_name: str | None = None, recorder=None) -> SilResult:
    """Close the loop offline for the scenario's duration; returns metrics and per-tick traces.

    `recorder` (hil.telemetry.recorder.TelemetryRecorder) gets the controller's signals and the plant's truth each tick.
    """
    task = ControlTask(scenario, controller_name)
    cfg = scenario.plant
    model = PmsmModel(cfg.true_pars, substeps=cfg.substeps)
    model.reset(omega_m=cfg.omega_m_initial, theta_e=cfg.theta_e_initial)
    inverter = Inverter(cfg.true_pars.u_dc, cfg.inverter_limit)
    sensors = SensorModel(cfg.sensors, seed=scenario.run.seed)
    load = cfg.load
    loss = scenario.faults.frame_loss
    rng = random.Random(scenario.run.seed + FRAME_LOSS_SEED_OFFSET)
    ts = scenario.run.ts_s
    n = scenario.run.n_ticks
    sig = task.signals
    trace = TraceBuffer(n, PLANT_SIGNALS)
    truth: list[tuple] = [()] * n
    drift = cfg.drift_applier()
    measure, control, torque, record = sensors.measure, task.step, load.torque, trace.record
    snapshot = sig.snapshot
    u_alpha_applied = 0.0
    u_beta_applied = 0.0
    lost = 0
    trip = ""
    cpu0 = time.process_time()
    for k in range(n):
        t = k * ts
        i_a, i_b, theta_e, omega_m = measure(model)
        u_alpha, u_beta = control(t, i_a, i_b, theta_e, omega_m)
        tau_load = torque(t, model.omega_m)
        values = snapshot()
        record(k, t, values)
        truth[k] = row = (model.omega_m, model.i_d, model.i_q, tau_load, model.tau_e)
        if recorder is not None:
            recorder.record_controller(t, values)
            recorder.record_plant(t, row)
        if drift is not None:
            drift.apply(model, t)
        model.step(*inverter.apply(u_alpha_applied, u_beta_applied), tau_load, ts)
        if loss and (rng.random() < loss or rng.random() < loss):
            lost += 1
        else:
            u_alpha_applied, u_beta_applied = u_alpha, u_beta
        if not trip:
            trip = model.trip()
        if trip:
            u_alpha_applied = u_beta_applied = 0.0
    cpu_s = time.process_time() - cpu0
    for name, column in zip(PLANT_SIGNALS, np.array(truth, dtype=float).reshape(n, len(PLANT_SIGNALS)).T):
        trace.columns[name][:] = column
    cols = trace.view()
    metrics = scenario_metrics(scenario, cols)
    metrics["frames_lost"] = lost
    metrics["faults"] = [f"plant trip: {trip}"] if trip else []
    if not math.isfinite(metrics["rmse_speed"]):
        metrics["rmse_speed"] = None
    return SilResult(task.controller_name, metrics, cols, cpu_s)
