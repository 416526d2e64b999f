"""THE exit statuses of every `pmsm-bench` command (pip's status_codes.py is the model); docs/bench.md lists them.

| status | name        | meaning |
|--------|-------------|---------|
| 0      | PASSED      | the command did what it was asked; a run passed its [criteria] |
| 1      | FAILED      | a run ran to the end but failed a criterion; a check (doctor, paper) found a problem |
| 2      | BAD_INPUT   | bad input or environment (scenario key, argument, missing interface): nothing was started |
| 3      | FAULT       | a safety fault latched during the run, the plant tripped, a process died, the bus failed, or a host command was refused by a controller in FAULT |
| 4      | NO_ANSWER   | a host command got no confirmation from the running bench within --timeout (and the controller was not heard in FAULT) |
| 128+n  | interrupted | ended by signal n (SIGINT 130, SIGTERM 143): zero voltage sent, report kept |
| 141    | PIPE        | the reader of standard output went away (`… | head`) |
"""

PASSED = 0
FAILED = 1
BAD_INPUT = 2
FAULT = 3
NO_ANSWER = 4
INTERRUPTED_BASE = 128
PIPE = 141


def interrupted(signum: int) -> int:
    """The exit status of a run ended by signal `signum`: 128 + signum, the shell's convention."""
    return INTERRUPTED_BASE + signum


def of_run(report: dict, signals: list[int]) -> int:
    """The exit status of a bench run (`up`, `judge`): 128 + the first signal that ended it, FAULT when a fault
    latched (report["faults"]), else PASSED or FAILED as its verdict passed or not."""
    if signals:
        return interrupted(signals[0])
    if report["faults"]:
        return FAULT
    return PASSED if report["passed"] else FAILED
