"""Shared pytest set-up: the ``vcan`` marker and the SocketCAN channel fixtures.

- ``vcan_channel`` yields ``"vcan0"``, ``vcan_channel_2`` yields ``"vcan1"``: up, CAN FD capable (MTU 72)
  where the process may configure them, created when missing and permitted; otherwise the test is
  skipped with the exact reason and the commands to run.
- A test using either fixture gets the ``vcan`` marker automatically, so ``pytest -m "not vcan"`` (the
  host suite) never touches SocketCAN and ``pytest -m vcan`` (natively or inside
  ``tests/vm/run-in-vcan-vm``) runs them all.
- ``--require-vcan`` (used by ``tests/run-all``) turns every skip of a vcan test into a failure.
- Hypothesis runs under the ``bench`` profile: no deadline (speed targets live in ``bench/``).
- SIGINT ignored on entry (a suite started in the background by a non-interactive shell, or under nohup-like
  wrappers) is given back its default disposition, so the commands the tests start and interrupt with SIGINT
  see a Ctrl-C as a user's shell delivers it (an ignored SIGINT is inherited across exec, and a command that
  inherits it rightly keeps ignoring it: such a run once "ignored" the tests' SIGINT and exited 0).
"""

from __future__ import annotations

import signal

import pytest
from hypothesis import HealthCheck, settings

from drivers.vcan import VcanUnavailable, ensure_vcan, explain, probe

VCAN_FIXTURES = {"vcan_channel": "vcan0", "vcan_channel_2": "vcan1"}

#: CI runs at load 5–10 on 2 cores (and the vcan tests inside a TCG guest, 7–36× slower): hypothesis judges
#: properties, not speed — no per-example deadline, no health check on slow data generation
settings.register_profile("bench", deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.load_profile("bench")

if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--require-vcan", action="store_true",
                     help="fail (instead of skip) any vcan-marked test that cannot run")


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Mark tests that use a vcan fixture, before ``-m`` deselects by marker."""
    for item in items:
        if VCAN_FIXTURES.keys() & set(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.vcan)


def pytest_runtest_setup(item: pytest.Item) -> None:
    """Skip vcan tests at once, with the reason, where the kernel has no SocketCAN at all."""
    if item.get_closest_marker("vcan") is not None:
        status = probe("vcan0")
        if not status.socketcan and not status.creatable:
            pytest.skip(explain(status))


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo):
    report = yield
    if report.skipped and item.config.getoption("--require-vcan") and item.get_closest_marker("vcan") is not None:
        reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else str(report.longrepr)
        report.outcome = "failed"
        report.longrepr = f"vcan test skipped under --require-vcan: {reason}"
    return report


def _channel(name: str) -> str:
    try:
        ensure_vcan(name)
    except VcanUnavailable as exc:
        pytest.skip(str(exc))
    return name


@pytest.fixture
def vcan_channel() -> str:
    """SocketCAN channel ``"vcan0"`` (up; FD capable where it could be configured)."""
    return _channel(VCAN_FIXTURES["vcan_channel"])


@pytest.fixture
def vcan_channel_2() -> str:
    """A second, independent SocketCAN channel ``"vcan1"``."""
    return _channel(VCAN_FIXTURES["vcan_channel_2"])
