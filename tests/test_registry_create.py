"""Tests of ``registry.create`` (options validated as a recipe's are), of ``registry.temporary`` and same-object
registration over an installed name, of autoloading off, and of a broken plugin's message.

Discovery is faked by monkeypatching ``registry._iter_entry_points`` with ``FakeEntryPoint`` objects, as in
``test_registry.py``; the tests that say so use the installed plugins.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import pytest
from typer.testing import CliRunner

from domadapt import registry
from domadapt.cli import app
from domadapt.config import bounded, build
from domadapt.errors import PluginError, RecipeError
from domadapt.losses.base import ConstraintLoss
from domadapt.recipe import parse_recipe
from domadapt.testing import tiny_recipe_data
# The fake discovery and the clean registry of test_registry.py.
from test_registry import FakeEntryPoint, clean, fake_discovery  # noqa: F401 - clean: the autouse fixture

LOSSES = "domadapt.losses"
METHODS = "domadapt.methods"
REAL_DISCOVERY = registry._iter_entry_points


class TVSmooth(ConstraintLoss):
    """A loss as a plugin author writes it: a nested ``Config`` with a bound, a ``Literal`` and a ``check()``."""

    @dataclass
    class Config:
        p: float = bounded(1.0, min=1.0)
        mode: Literal["l1", "l2"] = "l1"

        def check(self):
            if self.mode == "l2" and self.p > 2:
                raise ValueError("p above 2 needs mode l1")


class OtherTV(TVSmooth):
    """A stand-in for ``TVSmooth`` in a test."""


class SharedMethod:
    """A method: its constructor takes ``channels`` and ``image_size`` beside the config."""

    @dataclass
    class Config:
        width: int = bounded(32, min=1)

    def __init__(self, config=None, channels: int = 3, image_size=None):
        self.config, self.channels, self.image_size = config, channels, image_size


@pytest.fixture
def installed(monkeypatch):
    """The installed plugins, discovered afresh."""
    monkeypatch.setattr(registry, "_iter_entry_points", REAL_DISCOVERY)
    registry.refresh()


@pytest.fixture
def tv(monkeypatch):
    """``tv_smooth`` installed by ``mypkg``, and a method ``shared``."""
    entry = FakeEntryPoint("tv_smooth", "mypkg", TVSmooth, value="mypkg.losses:TVSmooth")
    fake_discovery(monkeypatch, {LOSSES: [entry], METHODS: [FakeEntryPoint("shared", "mypkg", SharedMethod)]})
    return entry


def raises_recipe_error(call) -> RecipeError:
    with pytest.raises(RecipeError) as info:
        call()
    return info.value


# ------------------------------------------------------------------------------------------------ create


def test_create_builds_the_config_from_keyword_options(tv):
    loss = registry.create("losses", "tv_smooth", p=2)
    assert isinstance(loss, TVSmooth) and loss.config == TVSmooth.Config(p=2.0, mode="l1")
    assert type(loss.config.p) is float  # converted by the builder, as a recipe's value is
    assert registry.create("losses", "tv_smooth").config == TVSmooth.Config()


def test_create_rejects_a_bad_option_as_the_recipe_builder_does(tv):
    error = raises_recipe_error(lambda: registry.create("losses", "tv_smooth", p=0.5))
    assert error.key_path == "losses.tv_smooth.p" and "out of range; must be at least 1.0" in error.message
    with pytest.raises(RecipeError) as same:
        build(TVSmooth.Config, {"p": 0.5}, "losses.tv_smooth")
    assert str(error) == str(same.value)

    error = raises_recipe_error(lambda: registry.create("losses", "tv_smooth", mode="l3"))
    assert error.key_path == "losses.tv_smooth.mode" and "expected one of 'l1', 'l2'" in error.message
    error = raises_recipe_error(lambda: registry.create("losses", "tv_smooth", p="two"))
    assert error.key_path == "losses.tv_smooth.p" and "expected a number" in error.message
    error = raises_recipe_error(lambda: registry.create("losses", "tv_smooth", p=3, mode="l2"))
    assert error.key_path == "losses.tv_smooth" and error.message == "p above 2 needs mode l1"  # Config.check()


def test_create_names_an_unknown_option_and_lists_the_accepted_ones(tv):
    error = raises_recipe_error(lambda: registry.create("losses", "tv_smooth", colour="red"))
    assert error.key_path == "losses.tv_smooth.colour"
    assert error.message == "unknown key 'colour'; accepted keys: mode, p"


def test_create_from_a_mapping_with_keyword_options_laid_over_it(tv):
    loss = registry.create("losses", "tv_smooth", {"p": 3, "mode": "l1"})
    assert loss.config == TVSmooth.Config(p=3.0, mode="l1")
    assert registry.create("losses", "tv_smooth", {"p": 3}, p=1.5).config.p == 1.5
    error = raises_recipe_error(lambda: registry.create("losses", "tv_smooth", {"p": 0}))
    assert error.key_path == "losses.tv_smooth.p"
    error = raises_recipe_error(lambda: registry.create("losses", "tv_smooth", {"weight": 1}))
    assert error.key_path == "losses.tv_smooth.weight" and "accepted keys: mode, p" in error.message


def test_create_validates_a_config_built_directly(tv):
    good = TVSmooth.Config(p=2, mode="l2")
    loss = registry.create("losses", "tv_smooth", config=good)
    assert loss.config == good and type(loss.config.p) is float
    assert registry.create("losses", "tv_smooth", good, mode="l1").config == TVSmooth.Config(p=2.0, mode="l1")

    # A dataclass's own constructor checks nothing: create checks it as a recipe would.
    error = raises_recipe_error(lambda: registry.create("losses", "tv_smooth", config=TVSmooth.Config(p=0.1)))
    assert error.key_path == "losses.tv_smooth.p" and "out of range" in error.message
    error = raises_recipe_error(lambda: registry.create("losses", "tv_smooth", config=TVSmooth.Config(mode="huber")))
    assert error.key_path == "losses.tv_smooth.mode"
    error = raises_recipe_error(lambda: registry.create("losses", "tv_smooth", config=TVSmooth.Config(p=3, mode="l2")))
    assert error.message == "p above 2 needs mode l1"
    error = raises_recipe_error(lambda: registry.create("losses", "tv_smooth", config=SharedMethod.Config()))
    assert error.key_path == "losses.tv_smooth"
    assert "expected a TVSmooth.Config or a mapping of its options" in error.message


def test_create_passes_constructor_arguments_and_names_them_for_an_unknown_option(tv):
    method = registry.create("methods", "shared", width=8, channels=1, image_size=(16, 16))
    assert (method.config, method.channels, method.image_size) == (SharedMethod.Config(width=8), 1, (16, 16))
    assert registry.create("methods", "shared", {"width": 4}, channels=1).config.width == 4
    error = raises_recipe_error(lambda: registry.create("methods", "shared", width=0))
    assert error.key_path == "methods.shared.width"
    error = raises_recipe_error(lambda: registry.create("methods", "shared", colour=1))
    assert error.key_path == "methods.shared.colour"
    assert error.message == ("unknown key 'colour'; accepted keys: width; the constructor of method 'shared' also "
                             "takes channels, image_size")
    error = raises_recipe_error(lambda: registry.create("methods", "shared", {"channels": 1}))  # not a Config key
    assert error.key_path == "methods.shared.channels"


def test_create_with_an_installed_plugin_fails_as_its_recipe_does(installed):
    loss = registry.create("losses", "triplet_divs", p=3, distance="last_axis")
    assert (loss.config.p, loss.config.distance) == (3.0, "last_axis")
    error = raises_recipe_error(lambda: registry.create("losses", "triplet_divs", p=0.5))
    with pytest.raises(RecipeError) as from_recipe:
        parse_recipe(tiny_recipe_data(losses={"triplet_divs": {"p": 0.5}}))
    assert (error.key_path, error.message) == (from_recipe.value.key_path, from_recipe.value.message)
    assert error.key_path == "losses.triplet_divs.p"
    assert registry.create("methods", "mdi", ngf=4, nef=4, ndf=4, n_blocks=0, invariant_blocks=1, channels=1).channels == 1


# ------------------------------------------------------------------------------- registration in tests


def test_temporary_stands_in_for_an_installed_name_and_restores_it(tv):
    assert registry.load("losses", "tv_smooth") is TVSmooth
    with registry.temporary("losses", "tv_smooth", OtherTV) as obj:
        assert obj is OtherTV
        assert registry.load("losses", "tv_smooth") is OtherTV
        assert registry.list_names("losses") == ["tv_smooth"]  # no conflict
        assert registry.distribution_of("losses", "tv_smooth") == "<local>"
        assert isinstance(registry.create("losses", "tv_smooth", p=2), OtherTV)
        with registry.temporary("losses", "tv_smooth", TVSmooth):  # blocks nest
            assert registry.load("losses", "tv_smooth") is TVSmooth
        assert registry.load("losses", "tv_smooth") is OtherTV
    assert registry.load("losses", "tv_smooth") is TVSmooth
    assert registry.distribution_of("losses", "tv_smooth") == "mypkg"

    with pytest.raises(KeyError):
        with registry.temporary("losses", "tv_smooth", OtherTV):
            raise KeyError("a failing test")
    assert registry.load("losses", "tv_smooth") is TVSmooth  # restored after an exception too


def test_temporary_over_a_builtin_is_seen_by_the_recipe_loader(installed):
    with registry.temporary("losses", "cycle", OtherTV):
        recipe = parse_recipe(tiny_recipe_data(losses={"cycle": {"p": 2}}))
    assert recipe.losses[0].cls is OtherTV and recipe.losses[0].config == TVSmooth.Config(p=2.0)
    assert registry.load("losses", "cycle").__name__ == "CycleLoss"


def test_registering_the_installed_object_again_is_no_conflict(tv, monkeypatch):
    registry.register("losses", "tv_smooth", TVSmooth)  # by identity: the entry point loads this very class
    assert registry.list_names("losses") == ["tv_smooth"]
    assert registry.load("losses", "tv_smooth") is TVSmooth
    assert registry.distribution_of("losses", "tv_smooth") == "mypkg"

    registry.refresh(registrations=True)
    entry = FakeEntryPoint("tv_smooth", "mypkg", TVSmooth, value=f"{__name__}:TVSmooth")
    fake_discovery(monkeypatch, {LOSSES: [entry]})
    registry.register("losses", "tv_smooth", TVSmooth)  # by target string, without importing the entry point
    assert registry.load("losses", "tv_smooth") is TVSmooth and entry.calls == 0

    registry.register("losses", "tv_smooth", OtherTV)  # another object: a conflict, with the way out
    with pytest.raises(PluginError, match=r"'mypkg'.*'<local>'.*registry\.temporary\('losses', 'tv_smooth', obj\)"):
        registry.load("losses", "tv_smooth")


def test_autoload_off_keeps_the_builtins(monkeypatch):
    third = FakeEntryPoint("tv_smooth", "mypkg", TVSmooth)
    fake_discovery(monkeypatch, {LOSSES: [FakeEntryPoint("cycle", "domadapt", OtherTV), third]})
    monkeypatch.setenv(registry.AUTOLOAD_ENV, "1")
    assert registry.list_names("losses") == ["cycle"]
    assert registry.load("losses", "cycle") is OtherTV
    with pytest.raises(PluginError, match="unknown loss 'tv_smooth'.*DOMADAPT_NO_PLUGIN_AUTOLOAD"):
        registry.load("losses", "tv_smooth")
    assert third.calls == 0


def test_autoload_off_keeps_the_installed_builtins(installed, monkeypatch):
    monkeypatch.setenv(registry.AUTOLOAD_ENV, "1")
    registry.refresh()
    assert {"adversarial", "cycle", "triplet_divs"} <= set(registry.list_names("losses"))
    assert {"mdi", "cyclegan", "fdn", "passthrough"} <= set(registry.list_names("methods"))
    assert {"image_folder", "synthetic_shapes"} <= set(registry.list_names("datasets"))
    assert all(dist == "domadapt" for records in registry.describe().values() for _, dist in records)
    assert parse_recipe(tiny_recipe_data()).method.name == "mdi"


# --------------------------------------------------------------------------------------- broken plugins


def test_broken_plugin_message_shows_the_target_the_distribution_and_the_reinstall(monkeypatch):
    missing_attr = AttributeError("module 'mypkg.losses' has no attribute 'TVSmooth'")
    fake_discovery(monkeypatch, {LOSSES: [
        FakeEntryPoint("tv_smooth", "mypkg", missing_attr, value="mypkg.losses:TVSmooth"),
        FakeEntryPoint("gone", "mypkg", ModuleNotFoundError("No module named 'mypkg.old'"), value="mypkg.old:Gone"),
    ]})
    for name, target, cause in (("tv_smooth", "mypkg.losses:TVSmooth", "AttributeError: module 'mypkg.losses' has "
                                 "no attribute 'TVSmooth'"),
                                ("gone", "mypkg.old:Gone", "ModuleNotFoundError: No module named 'mypkg.old'")):
        with pytest.raises(PluginError) as info:
            registry.load("losses", name)
        message = str(info.value)
        assert f"from distribution 'mypkg' failed to import: {cause}" in message
        assert f'entry point {name} = "{target}"' in message
        assert "pyproject.toml" in message and "pip install -e PATH" in message and "reinstall" in message
        assert registry.broken("losses")[-1 if name == "tv_smooth" else 0].error in message


def test_plugins_command_lists_a_broken_plugin_with_its_target(monkeypatch):
    fake_discovery(monkeypatch, {LOSSES: [
        FakeEntryPoint("tv_smooth", "mypkg", ImportError("cannot import name 'TV'"), value="mypkg.losses:TV"),
        FakeEntryPoint("cycle", "domadapt", OtherTV),
    ]})
    result = CliRunner().invoke(app, ["plugins"])
    assert result.exit_code == 0, result.stdout + result.stderr
    assert "cycle" in result.stdout
    line = " ".join(result.stderr.split())
    assert "domadapt.losses tv_smooth (mypkg): ImportError: cannot import name 'TV'" in line
    assert 'entry point tv_smooth = "mypkg.losses:TV"' in line and "pip install -e PATH" in line


def test_a_plugin_without_config_takes_no_options_as_in_a_recipe():
    # The recipe loader refuses options for a plugin without a Config; create() says the same, where it used to
    # hand the mapping to the constructor, which ignored it.
    from domadapt.methods.passthrough import PassthroughMethod

    with registry.temporary("methods", "kit_identity", PassthroughMethod):
        with pytest.raises(RecipeError, match="methods.kit_identity: method 'kit_identity' takes no options, got "
                                              "'ngf'"):
            registry.create("methods", "kit_identity", {"ngf": 4})
        assert registry.create("methods", "kit_identity", {}).config is None
        assert registry.create("methods", "kit_identity").config is None
