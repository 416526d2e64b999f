"""`pmsm-bench up SCENARIO`: the whole bench — plant emulator and controller node on one bus.

Bus: `--bus SPEC`, else socketcan:vcan0 when vcan0 exists or can be created, else the embedded
fallback (python-can `virtual` bus, plant emulator in this process).  With a real bus the plant is
a separate process (`python -m plant_emulator`); the controller node runs in this process.
Embedded, lockstep runs the plant in its own thread; embedded real time runs the plant's ticks
in the controller's scheduler thread just before each control tick (two spinning loops in one
process would fight over the GIL), so a period still carries SENSORS k → VOLTAGE k over the bus
and the plant applies VOLTAGE k from period k+1 on.  There a stall of the process stalls both
sides alike, so the plant advances by executed control periods only: a skipped deadline pauses
simulated time instead of holding a voltage for the length of the stall; the skips are counted
and reported as deadline misses.  The run ends when the scenario's duration is recorded, on SIGINT/SIGTERM, or
when either side fails.

Exit status: 0 the run passed its [criteria]; 1 it ran but failed them; 2 bad input (nothing was
started); 3 a safety fault latched during the run (listed in `faults`; the bench answered with
zero voltage until cleared) or a process died (the message names which);
128 + signal number when interrupted by SIGINT/SIGTERM (zero voltage sent, report printed).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from hil.errors import ConfigError
from hil.telemetry.sink import add_rerun_argument
from hil.config.scenario import CONTROLLERS, MODES, Scenario, load_scenario
from hil.config.plant import node_cfg_from_scenario

#: how long the controller waits for the plant's first SENSORS frame [s] (the micro-VM is slow)
STARTUP_TIMEOUT_S = 30.0
#: after the run, frames are still read this long so the plant's last status pages arrive [s]
LINGER_S = 0.15
#: lockstep wall-clock wait for the peer's next frame before either side trips [s].  Waiting is
#: safe in lockstep (the plant's time stands still, nothing is applied meanwhile), so this only has
#: to be longer than any stall of a loaded host or the micro-VM; a dead process is seen at once.
LOCKSTEP_TIMEOUT_S = 10.0
#: the plant process's own recording (same recording id: `rerun recording.rrd plant.rrd` shows both)
PLANT_RECORDING = "plant.rrd"


def add_up_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", help="scenario TOML file, e.g. scenarios/speed-step.toml")
    p.add_argument("--bus", help="bus spec: socketcan:vcan0, socketcan:can0@1000000, virtual:NAME, pcan:PCAN_USBBUS1@500000 "
                                 "(default: vcan0 if present or creatable, else the embedded virtual-bus fallback)")
    p.add_argument("--mode", choices=MODES, help="override [run] mode")
    p.add_argument("--controller", choices=CONTROLLERS, help="override [run] controller")
    p.add_argument("--duration", type=float, help="override [run] duration [s]")
    p.add_argument("--node-id", type=int, default=1, help="bench node id on the bus (frame ID = node_id << 5 | cmd)")
    p.add_argument("--out", help="directory for report.json (default runs/<scenario>-<time>)")
    p.add_argument("--json", action="store_true", help="print the report as one JSON object")
    p.add_argument("--no-progress", action="store_true", help="no progress line on stderr")
    p.add_argument("--figures", action="store_true", help="also write the static PNG figure set under <out>/figures/")
    add_rerun_argument(p, default="save")


def _override(scenario: Scenario, args: argparse.Namespace) -> Scenario:
    run = scenario.run
    if args.duration is not None:
        if not args.duration > 10 * run.ts_s:
            raise ConfigError("--duration", f"must be > 10 periods ({10 * run.ts_s} s), got {args.duration}")
        run = dataclasses.replace(run, duration_s=args.duration)
    if args.mode:
        run = dataclasses.replace(run, mode=args.mode)
    scenario = dataclasses.replace(scenario, run=run)
    return scenario.with_controller(args.controller) if args.controller else scenario


def choose_bus(spec: str | None) -> tuple[str, bool, str]:
    """(bus spec, embedded?, a line saying which bus and why)."""
    if spec:
        embedded = spec.split(":", 1)[0] == "virtual"
        note = f"bus {spec}" + (" (virtual: plant emulator runs in this process)" if embedded else "")
        return spec, embedded, note
    from drivers import vcan

    status = vcan.probe("vcan0")
    if not status.ready and status.creatable:
        try:
            vcan.ensure_vcan("vcan0")
        except vcan.VcanUnavailable:
            pass
        status = vcan.probe("vcan0")
    if status.ready:
        return "socketcan:vcan0", False, "bus socketcan:vcan0 (SocketCAN vcan; plant emulator as a separate process)"
    return (f"virtual:pmsm-bench-{os.getpid()}", True,
            "no usable vcan0 -> embedded fallback: python-can virtual bus, plant emulator in this process. "
            f"{vcan.explain(status)}")


class PlantHandle:
    """The plant emulator, as a child process or a thread of this one; says whether it is alive and why not."""

    def __init__(self, scenario: Scenario, spec: str, embedded: bool, node_id: int, recorder=None,
                 plant_rerun: tuple[str, ...] = ()) -> None:
        """`recorder`: the embedded plant's truth goes there; `plant_rerun`: --rerun arguments for a plant process."""
        self.embedded = embedded
        self.name = "plant emulator (in-process thread)" if embedded else "plant emulator process"
        self.proc: subprocess.Popen | None = None
        self.thread: threading.Thread | None = None
        self.error: BaseException | None = None
        self.before_tick = None
        self._stop = threading.Event()
        if embedded:
            self._start_thread(scenario, spec, node_id, recorder)
        else:
            cmd = [sys.executable, "-m", "hil", "plant", "--scenario", scenario.path, "--bus", spec,
                   "--mode", scenario.run.mode, "--node-id", str(node_id),
                   "--duration", repr(scenario.run.duration_s), "--lockstep-timeout", str(LOCKSTEP_TIMEOUT_S),
                   "--parent-pid", str(os.getpid()), *plant_rerun]
            self.proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL)
            self.name = f"plant emulator process (PID {self.proc.pid})"

    def _start_thread(self, scenario: Scenario, spec: str, node_id: int, recorder) -> None:
        from drivers.bus import open_bus
        from hil.engine.plant_loops import run_node
        from plant_emulator.node import CONSUMES, NodeCfg, PlantNode
        from plant_emulator.trace import truth_hook
        from drivers.protocol import Codec

        codec = Codec(node_id)
        bus = open_bus(spec, receive_ids=[codec.ids[m] for m in CONSUMES])
        cfg = node_cfg_from_scenario(scenario, node_id=node_id, lockstep_timeout_s=LOCKSTEP_TIMEOUT_S)
        node = PlantNode(bus, scenario.plant, cfg, hooks=(truth_hook(recorder),) if recorder is not None else ())
        self._plant_node = node
        self._plant_bus = bus
        if scenario.run.mode == "realtime":
            self._start_cooperative(node, cfg.plant_period_divider)
            return

        def body() -> None:
            try:
                run_node(node, "lockstep", self._stop)
            except BaseException as exc:  # reported by alive()/why(); the controller trips on silence
                self.error = exc
            finally:
                bus.shutdown()

        self.thread = threading.Thread(target=body, name="plant-emulator", daemon=True)
        self.thread.start()

    def _start_cooperative(self, node, divider: int) -> None:
        from hil.engine.plant_loops import RealtimeTick

        plant_tick = RealtimeTick(node, self._stop.is_set)
        executed = [0]
        clock = time.perf_counter

        def before_tick(_k: int) -> None:
            j = executed[0]
            for i in range(divider):
                plant_tick(j * divider + i, clock())
            executed[0] = j + 1

        self.before_tick = before_tick

    def alive(self) -> bool:
        if self.proc is not None:
            return self.proc.poll() is None
        if self.before_tick is not None:
            return not self._stop.is_set()
        return self.thread is not None and self.thread.is_alive()

    def why(self) -> str:
        if self.proc is not None:
            rc = self.proc.poll()
            if rc is None:
                return "running"
            if rc < 0:
                return f"killed by signal {-rc} ({signal.Signals(-rc).name})"
            return f"exited with status {rc}"
        return f"stopped: {self.error!r}" if self.error else "stopped"

    def stop(self, timeout_s: float = 5.0) -> int | None:
        """SIGTERM (or the thread's stop flag), wait, SIGKILL if needed; the exit status (None for a thread)."""
        if self.proc is not None:
            if self.proc.poll() is None:
                self.proc.send_signal(signal.SIGTERM)
                try:
                    self.proc.wait(timeout_s)
                except subprocess.TimeoutExpired:
                    self.proc.kill()
                    self.proc.wait()
            return self.proc.returncode
        self._stop.set()
        if self.thread is not None:
            self.thread.join(timeout_s)
        elif self.before_tick is not None:
            self._plant_node.stop()
            self._plant_bus.shutdown()
        return None


class Progress:
    """A progress line on stderr, once a second, for runs longer than a few seconds."""

    def __init__(self, node, duration_s: float, enabled: bool) -> None:
        self.node = node
        self.duration_s = duration_s
        self._done = threading.Event()
        self._thread = None
        if enabled and duration_s > 3.0:
            self._thread = threading.Thread(target=self._loop, name="progress", daemon=True)
            self._thread.start()

    def _loop(self) -> None:
        end = "\r" if sys.stderr.isatty() else "\n"
        while not self._done.wait(1.0):
            t = self.node.rows * self.node.ts_s
            print(f"  t = {t:6.2f} / {self.duration_s:.2f} s  state {self.node.state.name}  "
                  f"deadline misses {self.node.deadline_misses}", end=end, file=sys.stderr, flush=True)

    def close(self) -> None:
        self._done.set()
        if self._thread is not None:
            self._thread.join()
            if sys.stderr.isatty():
                print(file=sys.stderr)




def run_up(args: argparse.Namespace) -> int:
    from drivers.bus import open_bus
    from drivers.protocol import Codec
    from hil.engine.controller_node import CONSUMES, ControllerNode
    from hil.results.report import table, to_json
    from hil.telemetry.run import RunTelemetry
    from hil.commands.simulate import out_dir_for
    from hil.results.verdict import EXIT_FAILED, EXIT_FAULT, evaluate

    scenario = _override(load_scenario(args.scenario), args)
    codec = Codec(args.node_id)
    spec, embedded, note = choose_bus(args.bus)
    print(f"pmsm-bench up: {note}", file=sys.stderr)
    nominal_load = _nominal_bus_load(spec, scenario.run.ts_s)
    out_dir = out_dir_for(args.out, scenario, scenario.run.controller)
    out_dir.mkdir(parents=True, exist_ok=True)
    bus = open_bus(spec, receive_ids=[codec.ids[m] for m in CONSUMES])
    interrupted: list[int] = []
    telemetry = RunTelemetry(args.rerun, out_dir)
    telemetry.log_machine(scenario.plant.nominal, scenario.plant.true_pars)
    recorder = telemetry.recorder()
    node = ControllerNode(bus, codec, scenario, recorder=recorder)

    def on_signal(signum, _frame) -> None:
        interrupted.append(signum)
        node.stop_event.set()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    plant_rrd = out_dir / PLANT_RECORDING
    plant_rerun = () if recorder is None else ("--rerun", f"save={plant_rrd}", "--recording-id", telemetry.recording_id)
    plant = PlantHandle(scenario, spec, embedded, args.node_id, recorder, plant_rerun)
    node.plant_alive = plant.alive
    progress = Progress(node, scenario.run.duration_s, not args.no_progress)
    died: str | None = None
    try:
        node.enable()
        if plant.before_tick is None and not node.await_first_sensors(STARTUP_TIMEOUT_S):
            died = f"{plant.name} sent no SENSORS within {STARTUP_TIMEOUT_S:.0f} s ({plant.why()})"
        elif scenario.run.mode == "lockstep":
            node.run_lockstep(timeout_s=LOCKSTEP_TIMEOUT_S)
        else:
            from hil.clock.scheduler import FixedPeriodScheduler

            node.run_realtime(FixedPeriodScheduler(scenario.run.ts_s), before_tick=plant.before_tick)
        if died is None and not plant.alive() and not interrupted:
            died = f"{plant.name} died: {plant.why()}"
        node.collect_status(LINGER_S)
    finally:
        node.shutdown()
        progress.close()
        plant_status = plant.stop()
        bus.shutdown()
        telemetry.close()
        for s, handler in previous.items():
            signal.signal(s, handler)

    report = node.report()
    report["bus"] = spec
    report["bus_load_nominal"] = nominal_load
    report["embedded"] = embedded
    report["mode"] = scenario.run.mode
    report["scenario"] = scenario.path
    report["plant_exit_status"] = plant_status
    report["recording"] = str(telemetry.path) if telemetry.path else None
    report["recording_plant"] = str(plant_rrd) if plant_rerun and not embedded else None
    report["telemetry"] = telemetry.stats()
    if died:
        report["faults"].append(died)
    failures = evaluate(scenario.criteria, report) if report["ticks"] >= 2 else ["no control ticks recorded"]
    report["failures"] = failures
    report["passed"] = not failures and not report["faults"] and not interrupted
    if args.figures and report["ticks"] >= 2:
        from hil.telemetry.figures import run_from_columns, write_figures

        run = {report["controller"]: run_from_columns(node.trace.view())}
        report["figures"] = [str(p) for p in write_figures(run, out_dir / "figures")]
    (out_dir / "report.json").write_text(to_json(report) + "\n")
    if args.json:
        print(to_json(report))
    else:
        print(f"{report['controller']} on {scenario.path} over {spec} ({scenario.run.mode}): "
              f"{'PASS' if report['passed'] else 'FAIL'}  (report: {out_dir / 'report.json'})")
        print(table(report))
    if died:
        print(f"pmsm-bench up: error: {died}", file=sys.stderr)
    if interrupted:
        return 128 + interrupted[0]
    if died or report["faults"]:
        return EXIT_FAULT
    return 0 if report["passed"] else EXIT_FAILED


def _nominal_bus_load(spec: str, ts_s: float) -> float:
    """The bench traffic's worst-case load on a classic bus at the spec's bit rate (default 1 Mbit/s);
    above 70 % it says so on stderr (frames would queue on a real bus)."""
    from drivers.bus import BusSpec
    from drivers.busload import DEFAULT_BITRATE, bench_traffic, bus_load

    load = bus_load(bench_traffic(ts_s), BusSpec.parse(spec).bitrate or DEFAULT_BITRATE)
    if load.warning:
        print(f"pmsm-bench up: warning: {load.warning}", file=sys.stderr)
    return load.load
