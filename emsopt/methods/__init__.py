"""The method registry (architecture.md section 6).

A method is a function ``build(problem, **options) -> Plan | Policy`` registered under a short
name with what it knows ("causal", "lookahead" or "route"), a one-line description and its
options (name -> (default, doc)). Unknown methods and unknown options are errors.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from ..errors import InvalidParameterError, UnknownNameError

KNOWS = ("causal", "lookahead", "route")


@dataclass(frozen=True)
class MethodSpec:
    name: str
    build: Callable
    knows: str
    description: str
    options: dict = field(default_factory=dict)  # name -> (default, doc)
    formulation: str = ""  # page in formulations/

    def resolve_options(self, options: dict) -> dict:
        """Defaults updated by ``options``; an unknown key raises."""
        unknown = [k for k in options if k not in self.options]
        if unknown:
            valid = ", ".join(self.options) or "none"
            raise InvalidParameterError(
                f"method '{self.name}': unknown option '{unknown[0]}'; valid options: {valid}"
            )
        out = {k: d for k, (d, _) in self.options.items()}
        out.update(options)
        return out


_REGISTRY: dict[str, MethodSpec] = {}


def register(name, build, *, knows, description, options=None, formulation=""):
    """Register a method (also usable from outside the package)."""
    if knows not in KNOWS:
        raise InvalidParameterError(f"method '{name}': knows={knows!r}, valid: {', '.join(KNOWS)}")
    spec = MethodSpec(name, build, knows, description, dict(options or {}), formulation)
    _REGISTRY[name] = spec
    return spec


def get_method(name: str) -> MethodSpec:
    """The spec of a registered method."""
    _load_builtin()
    if not isinstance(name, str):
        raise InvalidParameterError(f"method: expected a method name (a str), got {name!r}")
    try:
        return _REGISTRY[name]
    except KeyError:
        raise UnknownNameError(
            f"unknown method '{name}'; registered methods are: {', '.join(method_names())}"
        ) from None


def method_names() -> list[str]:
    """Names of the registered methods, in registration order."""
    _load_builtin()
    return list(_REGISTRY)


def _load_builtin():
    from . import (  # noqa: F401  (register on import)
        aecms,
        baselines,
        convex,
        dp,
        dp_receding,
        ecms,
        moving_average,
        mpc,
        nlp,
        power_filter,
    )
