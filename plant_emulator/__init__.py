"""The emulated machine: PMSM model, integrator, inverter limits, sensors, loads, and its bus node."""
