"""The method registry (emsopt.methods): names, options and their docs, formulation pages, built-ins and plug-ins through the entry-point group."""

import re
from pathlib import Path

import pytest

from emsopt.errors import InvalidParameterError, UnknownNameError
from emsopt.methods import get_method, method_names

ROOT = Path(__file__).resolve().parents[1]


def test_unknown_method_and_option():
    with pytest.raises(UnknownNameError, match="battery_only"):
        get_method("nope")
    with pytest.raises(InvalidParameterError, match="unknown option 'x'"):
        get_method("battery_only").resolve_options({"x": 1})


def test_every_method_has_a_formulation_page_that_names_its_module():
    for name in method_names():
        spec = get_method(name)
        page = ROOT / "formulations" / spec.formulation
        assert spec.formulation and page.exists(), f"{name}: no formulations page"
        module = spec.build.__module__.split(".")[-1]
        assert module in page.read_text(), f"{page.name} does not name module {module}"
        assert name in page.read_text()


def test_every_formulation_page_names_modules_that_exist():
    pages = sorted((ROOT / "formulations").glob("*.md"))
    assert pages
    for page in pages:
        paths = set(re.findall(r"emsopt/[\w/]+\.py", page.read_text()))
        assert paths, f"{page.name} names no module"
        for rel in paths:
            assert (ROOT / rel).exists(), f"{page.name} names {rel}, which does not exist"


def test_every_option_of_every_method_is_documented():
    for name in method_names():
        spec = get_method(name)
        assert spec.description, name
        for option, (_, doc) in spec.options.items():
            assert isinstance(doc, str) and len(doc) > 10, f"{name}.{option}: no documentation"


def test_register_refuses_a_taken_name_and_malformed_options():
    """Issue 14: register() silently replaced a method of the same name."""
    from emsopt.methods import _REGISTRY, register

    spec = get_method("battery_only")
    with pytest.raises(InvalidParameterError, match="already registered"):
        register("battery_only", spec.build, knows="causal", description="x")
    for bad, match in ((dict(name="has space"), "identifier"),
                       (dict(options={"k": 1}), "must be \\(default, doc\\)")):  # fmt: skip
        kwargs = {"name": "fresh_name_for_test", "options": None, **bad}
        with pytest.raises(InvalidParameterError, match=match):
            register(kwargs.pop("name"), spec.build, knows="causal", description="x", **kwargs)
    try:
        register("fresh_name_for_test", spec.build, knows="causal", description="once")
        again = register("fresh_name_for_test", spec.build, knows="causal", description="twice",
                         replace=True)  # fmt: skip
        assert get_method("fresh_name_for_test") is again
    finally:
        _REGISTRY.pop("fresh_name_for_test", None)


def test_plug_ins_are_found_through_their_entry_point_group(monkeypatch):
    """A plug-in package declares a module under the entry-point group emsopt.methods; its
    import registers its methods. A broken plug-in is reported and left out."""
    import emsopt.methods as registry

    loaded = []

    class EP:
        def __init__(self, name, fn):
            self.name, self.value, self._fn = name, f"plugin_{name}:x", fn

        def load(self):
            return self._fn()

    def good():
        loaded.append("good")

    def broken():
        raise ImportError("no module named plugin_broken")

    def fake_entry_points(group):
        assert group == "emsopt.methods"
        return [EP("good", good), EP("broken", broken)]

    monkeypatch.setattr("importlib.metadata.entry_points", fake_entry_points)
    monkeypatch.setattr(registry, "_PLUGINS_LOADED", False)
    with pytest.warns(RuntimeWarning, match="plug-in 'broken'.*no module named plugin_broken"):
        registry._load_plugins()
    assert loaded == ["good"]
    registry._load_plugins()  # once per process
    assert loaded == ["good"]


def test_the_built_in_methods_are_declared_under_the_entry_point_group():
    """pyproject.toml declares every built-in module under emsopt.methods, in the registry's
    fallback order, and the installed metadata carries the same declarations."""
    import tomllib
    from importlib.metadata import entry_points

    import emsopt.methods as registry

    declared = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["entry-points"]
    group = declared[registry.ENTRY_POINT_GROUP]
    assert list(group) == list(registry.BUILTIN_MODULES)
    assert all(group[m] == f"emsopt.methods.{m}" for m in registry.BUILTIN_MODULES)
    installed = {ep.name: ep.value for ep in entry_points(group=registry.ENTRY_POINT_GROUP)}
    assert {m: installed.get(m) for m in group} == group


def test_the_built_in_methods_are_loaded_through_their_entry_points(monkeypatch):
    """The registry loads each built-in through its entry point (where one is declared), in
    BUILTIN_MODULES order, then the plug-ins; without metadata it imports them directly."""
    from importlib import import_module

    import emsopt.methods as registry

    loaded = []

    class EP:
        def __init__(self, name, value):
            self.name, self.value = name, value

        def load(self):
            loaded.append(self.value)
            return import_module(self.value)

    eps = [EP("plugin", "tests_plugin_module_that_does_not_exist")]
    eps += [EP(m, f"emsopt.methods.{m}") for m in reversed(registry.BUILTIN_MODULES)]
    monkeypatch.setattr("importlib.metadata.entry_points", lambda group: eps)
    monkeypatch.setattr(registry, "_BUILTIN_LOADED", False)
    monkeypatch.setattr(registry, "_PLUGINS_LOADED", False)
    with pytest.warns(RuntimeWarning, match="plug-in 'plugin'"):
        names = method_names()
    assert loaded[:-1] == [f"emsopt.methods.{m}" for m in registry.BUILTIN_MODULES]
    assert loaded[-1] == "tests_plugin_module_that_does_not_exist"
    assert {"dp", "ecms", "convex", "battery_only"} <= set(names)
    # no metadata at all (a source tree): the built-ins are still there
    monkeypatch.setattr("importlib.metadata.entry_points", lambda group: [])
    monkeypatch.setattr(registry, "_BUILTIN_LOADED", False)
    monkeypatch.setattr(registry, "_PLUGINS_LOADED", False)
    assert set(method_names()) == set(names)
