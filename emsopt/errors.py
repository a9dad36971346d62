"""The one exception family of emsopt (architecture.md section 8).

Every message names the field, the offending index or value, and what would be valid.
"""

from __future__ import annotations


class EmsoptError(Exception):
    """Base class of every error emsopt raises on purpose.

    Catch it to handle all of them; every message names the field, the offending index or
    value, and what would be valid.
    """


class InvalidRouteError(EmsoptError):
    """A route or drive cycle that cannot be read or is not physical."""


class InvalidParameterError(EmsoptError):
    """A parameter set, option, scenario value or method keyword that is not valid."""


class UnknownNameError(InvalidParameterError):
    """An unknown scenario, vehicle, cycle or method name."""


class InfeasibleProblemError(EmsoptError):
    """The problem cannot be solved: a demand beyond what the powertrain can deliver."""


class VehicleLimitError(InfeasibleProblemError):
    """The vehicle cannot follow the route (wheel power beyond the motor's peak).

    Raised by :func:`build_stages` unless ``cap_demand``, which caps the demand and reports
    the cut instead; a speed beyond the motor's in every gear is refused either way.
    """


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
