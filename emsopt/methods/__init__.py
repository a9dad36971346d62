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
    """A registered method (made by :func:`register`, returned by :func:`get_method`).

    Parameters
    ----------
    name : str
        The short name users give (``solve(problem, name)``, ``--method name``).
    build : callable
        ``build(problem, **options) -> Plan | Policy``, called with every option resolved
        (defaults filled in).
    knows : {"causal", "lookahead", "route"}
        What the method knows of the route: "causal" (the present only), "lookahead" (a
        preview of some stages) or "route" (all of it).
    description : str
        One line for ``emsopt methods`` and the comparison's tables.
    options : dict, optional
        Option name -> (default, doc); unknown options are refused.
    formulation : str, optional
        The method's page in ``formulations/`` ("" for a plug-in without one).
    """

    name: str
    build: Callable[..., object]
    knows: str
    description: str
    options: dict[str, tuple[object, str]] = field(default_factory=dict)
    formulation: str = ""

    def resolve_options(self, options: dict) -> dict:
        """Defaults updated by ``options``; an unknown key raises.

        Parameters
        ----------
        options : dict
            Option name -> value, as given.

        Returns
        -------
        dict
            Every option of the method -> its value (the default where not given).

        Raises
        ------
        InvalidParameterError
            For an option the method does not have (the message lists the valid ones).
        """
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


def register(name: str, build: Callable[..., object], *, knows: str, description: str,
             options: dict | None = None, formulation: str = "",
             replace: bool = False) -> MethodSpec:  # fmt: skip
    """Register a method.

    Also usable from outside the package; a plug-in package declares the module that calls it
    under the entry-point group ``emsopt.methods``, so that it is found wherever emsopt runs,
    Dask workers included. A name already taken is refused unless ``replace`` (a notebook
    cell run again).

    Parameters
    ----------
    name : str
        The method's short name, an identifier (letters, digits, underscores).
    build : callable
        ``build(problem, **options) -> Plan | Policy``, called with every option resolved
        (defaults filled in).
    knows : {"causal", "lookahead", "route"}
        What the method knows of the route: "causal" (the present only), "lookahead" (a
        preview of some stages) or "route" (all of it).
    description : str
        One line for ``emsopt methods`` and the comparison's tables.
    options : dict, optional
        Option name -> (default, doc); unknown options are refused by :func:`solve`.
    formulation : str, optional
        The method's page in ``formulations/`` ("" for a plug-in without one).
    replace : bool, default False
        Replace a method already registered under ``name``.

    Returns
    -------
    MethodSpec
        The registered method.

    Raises
    ------
    InvalidParameterError
        For a name that is not an identifier or is already taken (without ``replace``), a
        ``knows`` outside "causal", "lookahead", "route", or an option that is not
        (default, doc).

    Examples
    --------
    >>> import emsopt
    >>> def build(problem, *, share=0.5):
    ...     return emsopt.Plan(share * problem.stages.P_D)
    >>> spec = emsopt.register("fixed_share", build, knows="causal",
    ...                        description="a fixed share of the demand from the SC",
    ...                        options={"share": (0.5, "share of the demand [-]")})
    >>> "fixed_share" in emsopt.method_names()
    True
    """
    if not isinstance(name, str) or not name.isidentifier():
        raise InvalidParameterError(f"method name {name!r}: valid is an identifier (letters, "
                                    "digits, underscores)")  # fmt: skip
    if knows not in KNOWS:
        raise InvalidParameterError(f"method '{name}': knows={knows!r}, valid: {', '.join(KNOWS)}")
    if name in _REGISTRY and not replace:
        old = _REGISTRY[name].build
        raise InvalidParameterError(
            f"method '{name}' is already registered (by {getattr(old, '__module__', '?')}); "
            "choose another name, or register(..., replace=True) to replace it"
        )
    for opt, entry in dict(options or {}).items():
        if not (isinstance(entry, tuple) and len(entry) == 2 and isinstance(entry[1], str)):
            raise InvalidParameterError(
                f"method '{name}': option '{opt}' must be (default, doc), got {entry!r}"
            )
    spec = MethodSpec(name, build, knows, description, dict(options or {}), formulation)
    _REGISTRY[name] = spec
    return spec


def get_method(name: str) -> MethodSpec:
    """The spec of a registered method.

    The built-in methods and the plug-ins of the entry-point group ``emsopt.methods`` are
    loaded on first use.

    Parameters
    ----------
    name : str
        The method's name (:func:`method_names` lists them).

    Returns
    -------
    MethodSpec
        The method's name, builder, what it knows, description, options and formulation.

    Raises
    ------
    UnknownNameError
        For a name that is not registered (the message lists the registered ones).
    InvalidParameterError
        For a name that is not a str.

    Examples
    --------
    >>> import emsopt
    >>> emsopt.get_method("dp").knows
    'route'
    """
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
    """Names of the registered methods, in registration order.

    The built-in methods and the plug-ins of the entry-point group ``emsopt.methods`` are
    loaded on first use.

    Returns
    -------
    list of str
        The names :func:`get_method` and :func:`solve` take.
    """
    _load_builtin()
    return list(_REGISTRY)


# The built-in methods' modules, in registration order. They are declared under the entry-point
# group ``emsopt.methods`` in pyproject.toml like any plug-in (a test checks that the two lists
# agree); this tuple is the fallback where emsopt runs from a source tree without installed
# metadata.
BUILTIN_MODULES = ("aecms", "baselines", "convex", "dp", "dp_receding", "ecms",
                   "moving_average", "mpc", "nlp", "power_filter")  # fmt: skip
ENTRY_POINT_GROUP = "emsopt.methods"

_BUILTIN_LOADED = False
_PLUGINS_LOADED = False


def _entry_points():
    from importlib.metadata import entry_points

    return list(entry_points(group=ENTRY_POINT_GROUP))


def _is_builtin(ep) -> bool:
    return ep.value.split(":")[0].startswith(__name__ + ".")


def _load_plugins() -> None:
    """Import the plug-ins declared under the entry-point group ``emsopt.methods`` (each
    registers its methods on import), once per process. A plug-in that fails to import is
    reported with a warning and left out; the built-in methods never depend on it."""
    global _PLUGINS_LOADED
    if _PLUGINS_LOADED:
        return
    _PLUGINS_LOADED = True
    import warnings

    for ep in _entry_points():
        if _is_builtin(ep):
            continue
        try:
            ep.load()
        except Exception as exc:  # a broken plug-in must not break emsopt
            warnings.warn(f"emsopt: the method plug-in '{ep.name}' ({ep.value}) failed to "
                          f"load: {type(exc).__name__}: {exc}", RuntimeWarning, stacklevel=2)  # fmt: skip


def _load_builtin() -> None:
    """Register the built-in methods (through their entry points, in BUILTIN_MODULES order;
    a module without one is imported directly), then the plug-ins; once per process."""
    global _BUILTIN_LOADED
    if not _BUILTIN_LOADED:
        from importlib import import_module

        declared = {ep.value.split(":")[0]: ep for ep in _entry_points() if _is_builtin(ep)}
        for mod in BUILTIN_MODULES:
            path = f"{__name__}.{mod}"
            if path in declared:
                declared[path].load()
            else:  # a source tree without installed metadata
                import_module(path)
        _BUILTIN_LOADED = True
    _load_plugins()
