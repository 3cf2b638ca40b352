"""Bodies of other packages in the env registry: ``torch_ising.envs`` entry points (loaded lazily,
once, with a clear error naming a broken one) and ``"package.module:NAME"`` references.

The entry points here are ``importlib.metadata.EntryPoint`` objects handed to the registry in
place of the installed ones (``registry._entry_points``); tests/commands/test_env_bodies.py
installs a real package and runs the command line with it."""

from __future__ import annotations

from importlib.metadata import EntryPoint

import pytest

from torch_ising.envs import registration, registry
from torch_ising.envs.registry import ENTRY_POINT_GROUP, EnvEntryPointError

MOD = "tests._support.user_body_mod"


@pytest.fixture()
def fresh(monkeypatch):
    """A registry copy whose entry points are not loaded yet; ``fresh(*eps)`` sets the
    installed entry points (``name = value``) and returns the list of calls made to find
    them."""
    monkeypatch.setattr(registry, "_SPECS", dict(registry._SPECS))
    monkeypatch.setattr(registry, "_ALIASES", dict(registry._ALIASES))
    monkeypatch.setattr(registry, "_REFERENCES", {})
    monkeypatch.setattr(registry, "_EP_STATE", {"loaded": False, "loading": False,
                                                "error": None})
    calls: list[int] = []

    def install(*pairs: tuple[str, str]) -> list[int]:
        eps = tuple(EntryPoint(name, value, ENTRY_POINT_GROUP) for name, value in pairs)

        def found():
            calls.append(1)
            return eps
        monkeypatch.setattr(registry, "_entry_points", found)
        return calls
    return install


def test_an_entry_point_body_is_loaded_once_at_the_first_lookup(fresh):
    calls = fresh(("slider", f"{MOD}:BODY"))
    assert calls == []  # nothing loaded before a lookup
    assert registry.registered_envs() == ("mountain-car", "acrobot", "cartpole", "slider")
    from tests._support import user_body_mod
    assert registry.get_env("Slider") is user_body_mod.BODY
    assert registry.split_preset_name("slider_strong") == (user_body_mod.BODY, "strong")
    assert registry.env_for_params(user_body_mod.SliderParams()) is user_body_mod.BODY
    assert registry.reference_of("slider") is None  # other processes find it the same way
    assert calls == [1]


def test_an_entry_point_may_name_a_callable(fresh):
    fresh(("slider", f"{MOD}:make_body"))
    from tests._support import user_body_mod
    assert registry.get_env("slider") is user_body_mod.BODY


def test_a_body_module_that_registers_itself_is_accepted(fresh):
    # the built-in CartPole registers its SPEC when imported, as a user's module may
    fresh(("cartpole", "torch_ising.envs.cartpole:SPEC"),
          ("cart-pole", "torch_ising.envs.cartpole"))  # or the module itself, by an alias
    from torch_ising.envs import cartpole
    assert registry.get_env("cartpole") is cartpole.SPEC


def test_importing_envs_registers_gym_ids_without_loading_entry_points(fresh):
    calls = fresh(("slider", f"{MOD}:BODY"))
    registration.register_envs(entry_points=False)
    assert calls == [] and "slider" not in registry._SPECS


@pytest.mark.parametrize("pairs, message", [
    ((("slider", "tests._support.no_such_module:BODY"),),
     "the torch_ising.envs entry point 'slider = tests._support.no_such_module:BODY' failed "
     "to load: ModuleNotFoundError: No module named 'tests._support.no_such_module'; fix or "
     "uninstall that package"),
    ((("slider", f"{MOD}:NOT_A_SPEC"),),
     f"entry point 'slider = {MOD}:NOT_A_SPEC' gives a int, not an EnvSpec"),
    ((("slider", MOD),),  # a module that registers nothing
     f"entry point 'slider = {MOD}' gives a module, not an EnvSpec"),
    ((("glider", f"{MOD}:BODY"),),
     "gives the body 'slider': the entry point's name must be the body's name or one of its "
     "aliases []"),
    ((("slider", f"{MOD}:BODY"), ("slider", f"{MOD}:make_body")), None),  # the same twice: fine
])
def test_broken_entry_points_are_named(fresh, pairs, message):
    fresh(*pairs)
    if message is None:
        assert "slider" in registry.registered_envs()
        return
    with pytest.raises(EnvEntryPointError) as first:
        registry.get_env("acrobot")
    assert message in str(first.value)
    # kept: every later lookup says the same, rather than quietly missing a body
    with pytest.raises(EnvEntryPointError) as again:
        registry.registered_specs()
    assert again.value is first.value


def test_an_entry_point_cannot_take_a_built_in_name(fresh, monkeypatch):
    import dataclasses

    from tests._support import user_body_mod

    monkeypatch.setattr(user_body_mod, "IMPOSTOR",
                        dataclasses.replace(user_body_mod.BODY, name="acrobot"), raising=False)
    fresh(("acrobot", f"{MOD}:IMPOSTOR"))
    with pytest.raises(EnvEntryPointError, match="entry point 'acrobot = tests._support."
                                                 "user_body_mod:IMPOSTOR': env 'acrobot' is "
                                                 "already registered"):
        registry.get_env("mountain-car")


def test_a_reference_registers_its_body_in_this_process(fresh):
    fresh()
    from tests._support import user_body_mod
    assert registry.get_env(f"{MOD}:BODY") is user_body_mod.BODY
    assert registry.get_env("slider") is user_body_mod.BODY
    assert registry.reference_of("slider") == f"{MOD}:BODY"
    assert registry.split_preset_name(f"{MOD}:BODY") == (user_body_mod.BODY, "paper")
    with pytest.raises(EnvEntryPointError, match="has no attribute 'Nope'"):
        registry.get_env(f"{MOD}:Nope")
    with pytest.raises(ValueError, match="unknown environment 'pendulum'.*'slider'"):
        registry.get_env("pendulum")
