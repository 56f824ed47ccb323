"""The driver: the run queue (claim, lease, heartbeat), the run loop, and resume."""

from __future__ import annotations

from evoplat.driver._driver import DEFAULT_EXECUTION, Driver
from evoplat.driver._owner import Owner, holder_is_dead
from evoplat.driver._submit import check_submittable, stored_spec, submit
from evoplat.driver._summary import Progress, WorkSummary

__all__ = [
    "DEFAULT_EXECUTION",
    "Driver",
    "Owner",
    "Progress",
    "WorkSummary",
    "check_submittable",
    "holder_is_dead",
    "stored_spec",
    "submit",
]
