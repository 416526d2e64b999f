"""Where telemetry goes: the `--rerun` sink spec, and opening a Rerun recording stream on it.

    --rerun spawn            start a local native viewer (needs a display), gRPC on 127.0.0.1
    --rerun connect[=URL]    stream to a viewer/server already running (rerun+http://HOST:PORT/proxy)
    --rerun serve            start a web viewer on 127.0.0.1 only and print its URL
    --rerun save[=PATH.rrd]  write a recording file (bare `save`: the caller's default path)
    --rerun off              no telemetry

Every viewer this module starts is the `rerun` binary of the installed rerun-sdk, run with
`--bind 127.0.0.1` (the SDK's own `serve_grpc`/`serve_web_viewer`/`spawn` bind 0.0.0.0, so they
are not used) and with `CI=1` in its environment, which Rerun's analytics pipeline treats as
"analytics off".  The SDK inside this process creates no analytics pipeline for file and gRPC
client sinks.

Never lose the data: a live sink also writes to `save_path` when the caller gives one, and if the
viewer cannot start or cannot be reached the stream falls back to a file (the caller's
`save_path`, else `./pmsm-bench-<UTC time>.rrd`), saying so on stderr.
"""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, TextIO
from urllib.parse import quote, urlsplit

from hil.errors import ConfigError

if TYPE_CHECKING:
    import rerun as rr

KINDS = ("spawn", "connect", "serve", "save", "off")
DEFAULT_CONNECT_URL = "rerun+http://127.0.0.1:9876/proxy"
LOOPBACK = "127.0.0.1"
_URL_SCHEMES = ("rerun", "rerun+http", "rerun+https")
_HINT = "use one of: spawn, connect=rerun+http://HOST:PORT/proxy, serve, save=PATH.rrd, off"
_START_TIMEOUT_S = 15.0
_FLUSH_TIMEOUT_S = 10.0
_ANSI = re.compile(r"\x1b\[[0-9;]*m")


@dataclass(frozen=True)
class SinkSpec:
    """A parsed `--rerun` value: `kind` in KINDS; `url` for connect; `path` for save (None = default)."""

    kind: str
    url: str | None = None
    path: Path | None = None


def parse_sink_spec(text: str) -> SinkSpec:
    """Parse `spawn | connect[=URL] | serve | save[=PATH.rrd] | off`; ConfigError('--rerun', …) otherwise."""
    kind, sep, value = text.strip().partition("=")
    if kind not in KINDS:
        raise ConfigError("--rerun", f"unknown sink {text!r}", _HINT)
    if kind == "connect":
        url = value if sep else DEFAULT_CONNECT_URL
        parts = urlsplit(url)
        if parts.scheme not in _URL_SCHEMES or parts.path != "/proxy" or not parts.hostname:
            raise ConfigError("--rerun", f"bad viewer URL {url!r}", "the form is rerun+http://HOST:PORT/proxy")
        return SinkSpec("connect", url=url)
    if kind == "save":
        if not sep:
            return SinkSpec("save")
        if not value.endswith(".rrd"):
            raise ConfigError("--rerun", f"recording file {value!r} does not end in .rrd", "e.g. save=run.rrd")
        if not Path(value).parent.is_dir():
            raise ConfigError("--rerun", f"{value}: directory {Path(value).parent} does not exist",
                              "create it first, or save into an existing directory (bare `save`: the run's folder)")
        return SinkSpec("save", path=Path(value))
    if sep:
        raise ConfigError("--rerun", f"{kind!r} takes no value (got {text!r})", _HINT)
    return SinkSpec(kind)


def viewer_executable() -> Path | None:
    """The `rerun` binary shipped in the installed rerun-sdk wheel (rerun_cli), or None."""
    try:
        import rerun_cli
    except ImportError:
        return None
    exe = Path(rerun_cli.__file__).with_name("rerun")
    return exe if exe.is_file() and os.access(exe, os.X_OK) else None


def viewer_env() -> dict[str, str]:
    """Environment for every viewer process: analytics off (CI=1), app-only, a private runtime dir."""
    env = dict(os.environ, CI="1", RERUN_APP_ONLY="true")
    if not env.get("XDG_RUNTIME_DIR") or not Path(env["XDG_RUNTIME_DIR"]).is_dir():
        env["XDG_RUNTIME_DIR"] = tempfile.mkdtemp(prefix="pmsm-rerun-")
    return env


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((LOOPBACK, 0))
        return s.getsockname()[1]


def _port_open(host: str, port: int, timeout_s: float = 0.2) -> bool:
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            return True
    except OSError:
        return False


class ViewerProcess:
    """A `rerun` process this bench started (own session, so it can be stopped as one group).

    Started means: listening on every port in `ports` and still alive `settle_s` later (a native
    viewer without a usable display listens first and exits a few ms afterwards).
    """

    def __init__(self, args: list[str], ports: tuple[int, ...], settle_s: float = 0.5) -> None:
        exe = viewer_executable()
        if exe is None:
            raise RuntimeError("the rerun viewer binary is not installed (pip install rerun-sdk==0.41.*)")
        self._log = tempfile.TemporaryFile()
        self.process = subprocess.Popen(
            [str(exe), *args], env=viewer_env(), stdin=subprocess.DEVNULL,
            stdout=self._log, stderr=subprocess.STDOUT, start_new_session=True,
        )
        self.pid = self.process.pid
        deadline = time.monotonic() + _START_TIMEOUT_S
        while not all(_port_open(LOOPBACK, p) for p in ports):
            self._check_alive()
            if time.monotonic() > deadline:
                self.stop()
                raise RuntimeError(f"the rerun viewer did not listen on 127.0.0.1:{ports} within {_START_TIMEOUT_S:.0f} s")
            time.sleep(0.05)
        settled = time.monotonic() + settle_s
        while time.monotonic() < settled:
            self._check_alive()
            time.sleep(0.05)

    def _check_alive(self) -> None:
        if self.process.poll() is None:
            return
        self._log.seek(0)
        lines = [ln for ln in self._log.read().decode(errors="replace").splitlines() if ln.strip()]
        reason = next((ln for ln in reversed(lines) if "rror" in ln), lines[-1] if lines else "no output")
        raise RuntimeError(f"the rerun viewer exited with status {self.process.returncode} at start-up: "
                           f"{_ANSI.sub('', reason).strip()}")

    def stop(self, timeout_s: float = 5.0) -> None:
        """SIGTERM the viewer's process group, SIGKILL after `timeout_s`; reap it."""
        if self.process.poll() is not None:
            return
        try:
            os.killpg(self.pid, signal.SIGTERM)
            self.process.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            os.killpg(self.pid, signal.SIGKILL)
            self.process.wait(timeout=timeout_s)
        except ProcessLookupError:
            self.process.wait(timeout=timeout_s)


def loopback_grpc_url(port: int) -> str:
    """The gRPC address of a viewer this bench started on 127.0.0.1:`port`."""
    return f"rerun+http://{LOOPBACK}:{port}/proxy"


def web_viewer_url(web_port: int, grpc_port: int) -> str:
    """The address to open in a browser for a `serve` sink."""
    return f"http://{LOOPBACK}:{web_port}/?url={quote(loopback_grpc_url(grpc_port), safe='')}"


class RerunSink:
    """An open recording stream plus whatever it streams to; `close()` flushes and stops what it started."""

    def __init__(self, stream: rr.RecordingStream, kind: str, save_path: Path | None,
                 grpc_url: str | None = None, web_url: str | None = None,
                 server: ViewerProcess | None = None) -> None:
        self.stream = stream
        self.kind = kind
        self.save_path = save_path
        self.grpc_url = grpc_url
        self.web_url = web_url
        self.server = server
        self.closed = False

    def close(self) -> None:
        """Flush everything to the sinks, disconnect, stop a `serve` web viewer. Idempotent."""
        if self.closed:
            return
        self.closed = True
        try:
            self.stream.flush(timeout_sec=_FLUSH_TIMEOUT_S)
        finally:
            self.stream.disconnect()
            if self.server is not None:
                self.server.stop()

    def __enter__(self) -> RerunSink:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _fallback_path(save_path: Path | None) -> Path:
    return save_path or Path.cwd() / time.strftime("pmsm-bench-%Y%m%dT%H%M%SZ.rrd", time.gmtime())


def _file_sink(stream: rr.RecordingStream, path: Path, blueprint) -> RerunSink:
    """Point `stream` at the recording file `path` alone (creating its directory): a `save` sink."""
    import rerun as rr

    path.parent.mkdir(parents=True, exist_ok=True)
    stream.set_sinks(rr.FileSink(str(path)), default_blueprint=blueprint)
    return RerunSink(stream, "save", path)


def _start_live(spec: SinkSpec, has_display: bool) -> tuple[str, str | None, ViewerProcess | None]:
    """(gRPC URL, web URL, owned server) of a live sink; RuntimeError says why it cannot start."""
    if spec.kind == "connect":
        parts = urlsplit(spec.url)
        port = parts.port or (443 if parts.scheme == "rerun+https" else 9876)
        if not _port_open(parts.hostname, port, timeout_s=1.0):
            raise RuntimeError(f"no Rerun viewer is listening at {spec.url}")
        return spec.url, None, None
    grpc_port = free_port()
    grpc_url = loopback_grpc_url(grpc_port)
    if spec.kind == "spawn":
        if not has_display:
            raise RuntimeError("no display to open a viewer window on (DISPLAY and WAYLAND_DISPLAY are unset)")
        ViewerProcess(["--bind", LOOPBACK, "--port", str(grpc_port), "--expect-data-soon"], (grpc_port,))
        return grpc_url, None, None
    web_port = free_port()
    server = ViewerProcess(
        ["--serve-web", "--bind", LOOPBACK, "--port", str(grpc_port), "--web-viewer-port", str(web_port)],
        (grpc_port, web_port),
    )
    return grpc_url, web_viewer_url(web_port, grpc_port), server


def open_sink(spec: SinkSpec, *, save_path: Path | None = None, application_id: str = "pmsm-bench",
              recording_id: str | None = None, blueprint=None, out: TextIO = sys.stderr) -> RerunSink | None:
    """Open the stream for `spec` (None for `off`).

    `save_path` is where `save` without a path writes, and where live sinks also write (tee);
    `recording_id` lets several processes (controller, plant) log into one recording;
    `blueprint` is sent as the default dashboard (hil.telemetry.dashboard).
    """
    if spec.kind == "off":
        return None
    import rerun as rr  # here, not at module level: `--rerun off` runs never pay for importing Rerun

    stream = rr.RecordingStream(application_id, recording_id=recording_id)
    if spec.kind == "save":
        return _file_sink(stream, spec.path or _fallback_path(save_path), blueprint)
    has_display = bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    try:
        grpc_url, web_url, server = _start_live(spec, has_display)
    except RuntimeError as exc:
        path = _fallback_path(save_path)
        print(f"pmsm-bench: --rerun {spec.kind}: {exc}; recording to {path} instead "
              f"(open it later with `rerun {path}`)", file=out)
        return _file_sink(stream, path, blueprint)
    sinks = [rr.GrpcSink(grpc_url)]
    if save_path is not None:
        save_path.parent.mkdir(parents=True, exist_ok=True)
        sinks.append(rr.FileSink(str(save_path)))
    stream.set_sinks(*sinks, default_blueprint=blueprint)
    if web_url:
        print(f"pmsm-bench: Rerun web viewer (127.0.0.1 only): {web_url}", file=out)
    return RerunSink(stream, spec.kind, save_path, grpc_url, web_url, server)
