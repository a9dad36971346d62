"""The one exception family of emsopt (architecture.md section 8).

Every message names the field, the offending index or value, and what would be valid.
"""

from __future__ import annotations


class EmsoptError(Exception):
    """Base class of every error emsopt raises on purpose."""


class InvalidRouteError(EmsoptError):
    """A route or drive cycle that cannot be read or is not physical."""


class InvalidParameterError(EmsoptError):
    """A parameter set, option, scenario value or method keyword that is not valid."""


class UnknownNameError(InvalidParameterError):
    """An unknown scenario, vehicle, cycle or method name."""


class InfeasibleProblemError(EmsoptError):
    """The problem cannot be solved: a demand beyond what the powertrain can deliver."""


class VehicleLimitError(InfeasibleProblemError):
    """The vehicle cannot follow the route (wheel power beyond the motor's peak)."""


class SolverError(EmsoptError):
    """A numerical solver failed (names the solver, its status and the stage where known)."""


__all__ = [
    "EmsoptError",
    "InvalidRouteError",
    "InvalidParameterError",
    "UnknownNameError",
    "InfeasibleProblemError",
    "VehicleLimitError",
    "SolverError",
]
