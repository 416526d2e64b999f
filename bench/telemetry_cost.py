"""What telemetry costs the control loop: µs per tick with the recorder on vs off, in the same run.

A 1-kHz loop paced on the wall clock runs a representative tick body (a controller-sized block of
float math writing every signal of a slots object) and, in alternating 37-tick segments (not a divisor of the 50-ms batch period, so shipping falls in both kinds), also
`TelemetryRecorder.record_controller(...)` with loop-timing and bus tuples, while the shipper
thread sends to a temporary .rrd file.  Short segments give both sides the same machine noise;
within a segment the record call runs every tick, as in the real loop (alternating every tick
instead measures it colder than the loop ever runs it: ≈ +2 µs here).  The body is timed with
perf_counter_ns.

Prints one JSON object:
    tick_us_off, tick_us_on        median µs per tick of the body without / with the record call
    tick_us_off_mean, tick_us_on_mean, tick_us_off_p99, tick_us_on_p99
    record_us                      tick_us_on − tick_us_off (the goal is ≤ 2 µs)
    record_us_tight                µs per record_controller call in a tight loop (no pacing)
    record_us_warm                 best 50-call burst, rows shipped between bursts (caches warm)
    rows_recorded, rows_shipped, rows_dropped (goal 0)
    ship_cpu_fraction              shipper-thread CPU seconds per wall second while recording
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hil import signals as sig  # noqa: E402
from hil.rerun_sink import SinkSpec, open_sink  # noqa: E402
from hil.telemetry import TelemetryRecorder  # noqa: E402

TS = 1e-3
SEGMENT_TICKS = 37


class Signals:
    """Like controllers.signals.FocSignals: float slots written in place every step."""

    __slots__ = tuple(s.name for s in sig.CONTROLLER)

    def __init__(self) -> None:
        for name in self.__slots__:
            setattr(self, name, 0.0)


def body(s: Signals, k: int) -> None:
    """Controller-sized float work writing every signal, as a FOC step does (a few µs after a wake-up)."""
    t = k * TS
    s.omega_m_ref = 100.0 * (1.0 - math.exp(-t / 0.05))
    s.omega_m = s.omega_m_ref + 0.1 * math.sin(40.0 * t)
    s.eta_1 = s.omega_m - s.omega_m_ref
    s.i_d = 0.01 * math.cos(50.0 * t)
    s.i_q = 5.0 * math.exp(-t)
    s.i_d_ref = 0.0
    s.alpha_hat_1 = s.i_q + 0.01 * s.eta_1
    s.i_q_ref = s.alpha_hat_1 - 0.001
    s.eta_2 = s.i_q - s.alpha_hat_1
    s.e_1 = s.alpha_hat_1 - s.i_q_ref
    s.w_1 = 1.0
    s.epsilon = max(1.0 / (t * t + 1.0), 0.05)
    s.theta_hat_1 += s.eta_1 * s.eta_1 / math.sqrt(s.eta_1 * s.eta_1 + s.epsilon * s.epsilon) * TS
    s.theta_hat_2 += s.eta_2 * s.eta_2 / math.sqrt(s.eta_2 * s.eta_2 + s.epsilon * s.epsilon) * TS
    s.u_d = -3.6 * s.i_d
    s.u_q = 300.0 * math.sin(3.0 * t)
    s.u_abs = math.hypot(s.u_d, s.u_q)
    s.u_max = 540.0 / math.sqrt(3.0)
    s.sat_voltage = 1.0 if s.u_abs >= s.u_max else 0.0
    s.sat_current = 0.0


def percentile(values: list[int], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


def run(seconds: float) -> dict:
    with tempfile.TemporaryDirectory(prefix="telemetry-cost-") as tmp:
        sink = open_sink(SinkSpec("save", path=Path(tmp) / "cost.rrd"))
        rec = TelemetryRecorder(sink.stream, prefix="bench")
        s = Signals()
        off_ns: list[int] = []
        on_ns: list[int] = []
        n = int(seconds / TS)
        loop = (0.0, 0.0, 0.0)
        bus = (0.0, 0.0, 0.0, 0.0, 0.0)
        clock = time.perf_counter_ns
        t0 = time.perf_counter()
        cpu0 = rec.ship_cpu_s
        for k in range(n):
            delay = t0 + k * TS - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            on = (k // SEGMENT_TICKS) % 2 == 1
            a = clock()
            body(s, k)
            if on:
                rec.record_controller(k * TS, s, loop, bus)
            b = clock()
            (on_ns if on else off_ns).append(b - a)
        wall_s = time.perf_counter() - t0
        ship_cpu_s = rec.ship_cpu_s - cpu0
        tight_n = 20000
        a = clock()
        for k in range(tight_n):
            rec.record_controller(k * TS, s, loop, bus)
        tight_us = (clock() - a) / tight_n / 1e3
        rec.ship_pending()
        bursts = []
        for _ in range(300):
            a = clock()
            for k in range(50):
                rec.record_controller(k * TS, s, loop, bus)
            bursts.append(clock() - a)
            rec.ship_pending()
        warm_us = min(bursts) / 50 / 1e3
        rec.close()
        stats = rec.stats()
        sink.close()
    off_us = percentile(off_ns, 0.5) / 1e3
    on_us = percentile(on_ns, 0.5) / 1e3
    return {
        "tick_us_off": round(off_us, 3),
        "tick_us_on": round(on_us, 3),
        "tick_us_off_mean": round(sum(off_ns) / len(off_ns) / 1e3, 3),
        "tick_us_on_mean": round(sum(on_ns) / len(on_ns) / 1e3, 3),
        "tick_us_off_p99": round(percentile(off_ns, 0.99) / 1e3, 3),
        "tick_us_on_p99": round(percentile(on_ns, 0.99) / 1e3, 3),
        "record_us": round(on_us - off_us, 3),
        "record_us_tight": round(tight_us, 3),
        "record_us_warm": round(warm_us, 3),
        "rows_recorded": stats["rows_recorded"],
        "rows_shipped": stats["rows_shipped"],
        "rows_dropped": stats["rows_dropped"],
        "ship_cpu_fraction": round(ship_cpu_s / wall_s, 4),
        "seconds": round(wall_s, 3),
        "rate_hz": 1.0 / TS,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=4.0, help="paced run length (default 4 s)")
    args = parser.parse_args(argv)
    print(json.dumps(run(args.seconds)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
