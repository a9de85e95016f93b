"""One root exception for everything the planner, the GCS and the mock vehicle raise on purpose.

The CLI maps `PlannerError` subclasses to one line on stderr and an exit status
(`exit_status`): 2 for bad input and infeasible scenarios, 1 for a check that failed.
"""

from __future__ import annotations


class PlannerError(Exception):
    """Root of every error this project raises deliberately."""

    exit_status: int = 2


class ScenarioError(PlannerError):
    """A scenario file or field is wrong; the message names the field and the fix."""


class InfeasibleError(PlannerError):
    """The scenario is valid but a constraint cannot be met; the message names it and the numbers."""


class MemoryBoundError(PlannerError):
    """Planning would take, or took, more memory than optimiser.max_memory_mb; the message says
    how much, for what, and the fix."""


class SolverError(PlannerError):
    """A convex or linear solver returned a status other than optimal."""


class PlanFileError(PlannerError):
    """A plan.json or mission file is malformed; the message names the file, line or field."""


class ExportError(PlannerError):
    """A plan cannot be exported as asked (unknown format or wake-up command, unwritable folder)."""


class ProtocolError(PlannerError):
    """Base of MAVLink mission protocol errors."""


class LocalProtocolError(ProtocolError):
    """We were asked to do something the protocol does not allow in the current state."""


class RemoteProtocolError(ProtocolError):
    """The peer sent something the protocol does not allow, or answered with an error code."""


class TransferTimeout(ProtocolError):
    """A protocol step got no answer within its timeout after all retries."""


class LinkError(PlannerError):
    """A MAVLink link could not be opened or no heartbeat arrived."""


class ValidationFailed(PlannerError):
    """A replay or verification check failed (exit status 1)."""

    exit_status = 1
