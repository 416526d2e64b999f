"""The errors of the CAN layer, at the bottom of the house (python-can's ``exceptions.py`` is the model).

    DriverError                 a bus, DBC or interface problem a user can fix; the message says how
     ├── BusSpecError           a bad ``INTERFACE:CHANNEL[@BITRATE]`` spec or a refused interface
     ├── BusOpenError           python-can could not open the bus (missing driver, interface down, …)
     ├── DbcError               the protocol DBC cannot be read or does not match the protocol
 ├── CanLogError            a CAN log file that cannot be written (format, missing package, directory)
     ├── NodeIdError            a node ID outside 0..NODE_ID_MAX (also a ValueError)
     └── VcanUnavailable        a vcan interface is missing and cannot be created here

The command line (``hil.commands.main``) prints any DriverError without a traceback and exits with
the bad-input status; nothing in ``drivers/`` knows about the command line.
"""


class DriverError(Exception):
    """A CAN-layer problem caused by the environment or by input; the message names it and what to do."""


class BusSpecError(DriverError):
    """A bus spec string that cannot be parsed, or an interface that is unknown or not allowed."""


class BusOpenError(DriverError):
    """python-can failed to open the bus; the message names the interface and the fix."""


class DbcError(DriverError):
    """The protocol DBC is unreadable or lacks a message the protocol needs."""


class CanLogError(DriverError):
    """A CAN log file (``--can-log``) that cannot be written: unknown format, a missing package, no such directory."""


class NodeIdError(DriverError, ValueError):
    """A bench node ID outside the protocol's range; `key` names the setting (e.g. ``node_id``)."""

    def __init__(self, key: str, problem: str) -> None:
        self.key = key
        self.problem = problem
        super().__init__(f"{key}: {problem}")


class VcanUnavailable(DriverError):
    """A vcan interface is missing and cannot be created here; the message lists the commands to run."""
