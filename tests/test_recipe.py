"""Tests of domadapt.recipe: parsing with defaults, dotted overrides, error paths, round trips and file loading.

The built-in plugins (methods, losses, datasets) are found through domadapt's installed entry points.
"""

from __future__ import annotations

import pytest
import yaml

from domadapt import registry
from domadapt.errors import RecipeError
from domadapt.losses.base import ConstraintLoss
from domadapt.recipe import apply_overrides, dump_recipe, load_recipe, parse_recipe
from domadapt.testing import tiny_recipe_data


pytestmark = pytest.mark.usefixtures("real_plugins")


def parse_error(data, source=None) -> RecipeError:
    with pytest.raises(RecipeError) as info:
        parse_recipe(data, source)
    return info.value


def override_error(overrides) -> RecipeError:
    """The error of parsing the tiny recipe with ``overrides`` applied."""
    return parse_error(apply_overrides(tiny_recipe_data(), overrides))


def loss(recipe, name):
    (spec,) = [s for s in recipe.losses if s.name == name]
    return spec


# --------------------------------------------------------------------------------------------- parsing


def test_tiny_recipe_parses_with_defaults_filled_in():
    r = parse_recipe(tiny_recipe_data())
    assert r.name == "tiny" and r.seed == 0 and r.origin == ""
    assert r.method.name == "mdi"
    assert (r.method.config.ngf, r.method.config.nef, r.method.config.ndf) == (4, 4, 4)
    assert r.method.config.invariant_channels == 1 and r.method.config.norm == "instance"
    assert r.method.config.init_gain == 0.02
    assert [s.name for s in r.losses] == ["adversarial", "cycle", "domain", "ssim_disc", "triplet_divs"]
    assert [s.weight for s in r.losses] == [1.0, 10.0, 1.0, 0.1, 0.1]
    assert all(isinstance(s.weight, float) for s in r.losses)
    adv = loss(r, "adversarial").config
    assert (adv.mode, adv.pool_size, adv.identity_fakes) == ("lsgan", 50, 0.0)
    trip = loss(r, "triplet_divs").config
    assert (trip.margin, trip.p, trip.distance) == (1.0, 2.0, "sample")
    assert (loss(r, "ssim_disc").config.window, loss(r, "ssim_disc").config.data_range) == (3, 1.0)
    assert loss(r, "cycle").config is None
    t = r.train
    assert (t.epochs, t.decay_epochs, t.batch_size, t.device) == (2, 1, 2, "cpu")
    assert t.lr == 2e-4 and t.beta1 == 0.5 and t.beta2 == 0.999
    assert t.precision == "fp32" and t.steps_per_epoch is None and t.threads is None
    d = r.data
    assert (d.image_size, d.load_size, d.flip, d.channels) == (16, 18, True, 1)
    assert r.source.name == "synthetic_shapes" and r.source.config.domain == "A"
    assert r.target.config.domain == "B" and r.target.config.count == 12
    assert r.target.config.seed == 0  # a default of the dataset's own Config
    assert r.task is None


def test_minimal_recipe_takes_every_default():
    data = {"data": {"source": {"name": "synthetic_shapes"}, "target": {"name": "synthetic_shapes", "domain": "B"}}}
    r = parse_recipe(data)
    assert r.name == "recipe" and r.seed == 0
    assert r.method.name == "mdi" and r.method.config.ngf == 64 and r.method.config.n_blocks == 9
    assert r.losses == []
    assert (r.train.epochs, r.train.decay_epochs, r.train.lr, r.train.beta1) == (200, 100, 2e-4, 0.5)
    assert (r.data.image_size, r.data.load_size, r.data.channels) == (128, None, 3)


def test_loss_section_may_be_empty():
    r = parse_recipe(tiny_recipe_data(losses={"cycle": None, "adversarial": {"mode": "vanilla"}}))
    assert [(s.name, s.weight) for s in r.losses] == [("cycle", 1.0), ("adversarial", 1.0)]
    assert loss(r, "adversarial").config.mode == "vanilla"


# --------------------------------------------------------------------------------------------- overrides


def test_override_int_and_copy():
    base = tiny_recipe_data()
    data = apply_overrides(base, ["train.epochs=5"])
    assert data["train"]["epochs"] == 5 and type(data["train"]["epochs"]) is int
    assert base["train"]["epochs"] == 2  # the input is not changed
    assert parse_recipe(data).train.epochs == 5


def test_override_nested_loss_option_and_method():
    data = apply_overrides(tiny_recipe_data(), ["losses.triplet_divs.margin=2.0", "method.ngf=8",
                                                "losses.adversarial.mode=vanilla"])
    r = parse_recipe(data)
    assert loss(r, "triplet_divs").config.margin == 2.0
    assert r.method.config.ngf == 8 and r.method.config.nef == 4
    assert loss(r, "adversarial").config.mode == "vanilla"


def test_override_values_are_parsed_as_yaml():
    data = apply_overrides(tiny_recipe_data(), ["data.flip=false", "train.channels_last=true",
                                                "train.steps_per_epoch=null", "name=a=b", "extra.list=[1,2]"])
    assert data["data"]["flip"] is False
    assert data["train"]["channels_last"] is True
    assert data["train"]["steps_per_epoch"] is None
    assert data["name"] == "a=b"  # only the first '=' splits
    assert data["extra"] == {"list": [1, 2]}
    assert apply_overrides({}, ["a.b.c=[1, 2]", "a.d={x: 1}", "s=  text"]) == {
        "a": {"b": {"c": [1, 2]}, "d": {"x": 1}}, "s": "text"}
    del data["extra"]
    r = parse_recipe(data)
    assert r.data.flip is False and r.train.channels_last is True


def test_override_creates_a_new_loss_section():
    data = apply_overrides(tiny_recipe_data(), ["losses.identity.weight=5"])
    assert data["losses"]["identity"] == {"weight": 5}
    r = parse_recipe(data)
    assert loss(r, "identity").weight == 5.0
    assert r.losses[-1].name == "identity"


def test_override_bad_syntax():
    with pytest.raises(RecipeError) as info:
        apply_overrides(tiny_recipe_data(), ["trainepochs"])
    assert "trainepochs" in str(info.value) and "key.path=value" in str(info.value)
    assert info.value.origin == "--set"
    with pytest.raises(RecipeError) as info:
        apply_overrides(tiny_recipe_data(), ["train..epochs=1"])
    assert "empty key" in str(info.value)
    with pytest.raises(RecipeError) as info:
        apply_overrides(tiny_recipe_data(), ["train.epochs.x=1"])
    assert info.value.key_path == "train.epochs.x"
    assert "train.epochs is 2" in str(info.value)


# --------------------------------------------------------------------------------------------- errors


def test_unknown_top_level_key():
    e = parse_error(tiny_recipe_data(trian={"epochs": 1}))
    assert e.key_path == "trian"
    assert str(e).startswith("trian: ")
    assert "unknown key 'trian'" in str(e) and "train" in str(e)


def test_unknown_nested_key():
    e = override_error(["train.epohcs=3"])
    assert e.key_path == "train.epohcs"
    assert str(e).startswith("train.epohcs: ")
    assert "epochs" in str(e)  # the accepted keys are listed


def test_unknown_key_in_a_plugin_config():
    e = override_error(["losses.triplet_divs.margni=1"])
    assert e.key_path == "losses.triplet_divs.margni" and "margin" in str(e)
    e = override_error(["method.ngff=1"])
    assert e.key_path == "method.ngff" and "ngf" in str(e)
    e = override_error(["data.source.sizee=8"])
    assert e.key_path == "data.source.sizee"


@pytest.mark.parametrize("override, path, words", [
    ('train.epochs="ten"', "train.epochs", ["integer", "ten"]),
    ("train.epochs=2.5", "train.epochs", ["integer"]),
    ("train.epochs=true", "train.epochs", ["integer"]),
    ("data.flip=3", "data.flip", ["true or false"]),
    ("train.lr=fast", "train.lr", ["number", "fast"]),
    ("train.lr=-1", "train.lr", ["out of range", "greater than 0"]),
    ("train.lr=0", "train.lr", ["out of range"]),
    ("train.beta1=1.5", "train.beta1", ["at most 1"]),
    ("train.batch_size=0", "train.batch_size", ["at least 1"]),
    ("train.device=tpu", "train.device", ["'auto'", "'cpu'", "'cuda'"]),
    ("losses.adversarial.mode=wgan", "losses.adversarial.mode", ["'wgan'", "'lsgan'", "'vanilla'"]),
    ("losses.adversarial.pool_size=-1", "losses.adversarial.pool_size", ["at least 0"]),
    ("losses.triplet_divs.distance=cosine", "losses.triplet_divs.distance", ["'sample'", "'last_axis'"]),
    ("method.ngf=0", "method.ngf", ["at least 1"]),
    ("data.image_size=4", "data.image_size", ["at least 8"]),
    ("data.source.size=4", "data.source.size", ["at least 8"]),
    ("seed=abc", "seed", ["integer"]),
])
def test_bad_values_name_their_path(override, path, words):
    e = override_error([override])
    assert e.key_path == path
    assert str(e).startswith(f"{path}: ")
    for word in words:
        assert word in str(e)


def test_unknown_plugin_names_list_the_available_ones():
    e = override_error(["method.name=mdj"])
    assert e.key_path == "method.name"
    assert "mdj" in str(e) and "cyclegan" in str(e) and "passthrough" in str(e) and "mdi" in str(e)
    e = parse_error(tiny_recipe_data(losses={"cycel": {"weight": 1}}))
    assert e.key_path == "losses.cycel"
    assert "cycel" in str(e)
    for name in ("adversarial", "cycle", "domain", "identity", "ssim_disc", "triplet_divs"):
        assert name in str(e)
    e = override_error(["data.target.name=mnist_typo"])
    assert e.key_path == "data.target.name"
    assert "mnist_typo" in str(e) and "synthetic_shapes" in str(e)


def test_method_without_name():
    e = parse_error(tiny_recipe_data(method={"ngf": 4}))
    assert e.key_path == "method.name"
    e = parse_error(tiny_recipe_data(method="mdi"))
    assert e.key_path == "method"


@pytest.mark.parametrize("weight", [-1, -0.5, "heavy", True, None])
def test_loss_weight_must_be_a_non_negative_number(weight):
    e = parse_error(tiny_recipe_data(losses={"cycle": {"weight": weight}}))
    assert e.key_path == "losses.cycle.weight"
    assert "non-negative" in str(e) or "expected a number" in str(e)


def test_loss_weight_zero_is_accepted():
    r = parse_recipe(tiny_recipe_data(losses={"cycle": {"weight": 0}}))
    assert loss(r, "cycle").weight == 0.0


def test_loss_options_must_be_a_mapping():
    e = parse_error(tiny_recipe_data(losses={"cycle": 10}))
    assert e.key_path == "losses.cycle"


def test_missing_data_source_and_target():
    data = tiny_recipe_data()
    del data["data"]["source"]
    e = parse_error(data)
    assert e.key_path == "data.source" and "missing required key" in str(e)
    data = tiny_recipe_data()
    del data["data"]["target"]
    assert parse_error(data).key_path == "data.target"
    assert parse_error(tiny_recipe_data(data={})).key_path == "data.source"


def test_decay_epochs_larger_than_epochs():
    e = override_error(["train.decay_epochs=3"])
    assert e.key_path == "train"
    assert "decay_epochs 3" in str(e) and "epochs 2" in str(e)
    assert parse_recipe(apply_overrides(tiny_recipe_data(), ["train.decay_epochs=2"])).train.decay_epochs == 2


def test_load_size_smaller_than_image_size():
    e = override_error(["data.load_size=12"])
    assert e.key_path == "data"
    assert "load_size 12" in str(e) and "image_size 16" in str(e)
    assert parse_recipe(apply_overrides(tiny_recipe_data(), ["data.load_size=16"])).data.load_size == 16
    assert parse_recipe(apply_overrides(tiny_recipe_data(), ["data.load_size=null"])).data.load_size is None


def test_source_is_named_in_messages():
    e = parse_error(apply_overrides(tiny_recipe_data(), ["train.epochs=x"]), source="my.yaml")
    assert e.origin == "my.yaml" and e.key_path == "train.epochs"
    assert str(e).startswith("my.yaml: train.epochs: ")


# --------------------------------------------------------------------------------------------- pairing


def test_loss_the_method_cannot_feed_is_rejected_naming_both():
    cyclegan = {"name": "cyclegan", "ngf": 4, "ndf": 4, "n_blocks": 1, "n_layers_d": 2}
    e = parse_error(tiny_recipe_data(method=cyclegan, losses={"adversarial": {}, "domain": {"weight": 1}}))
    assert e.key_path == "losses.domain"
    assert "'domain'" in str(e) and "'cyclegan'" in str(e)
    assert "y_a" in str(e) and "y_ab" in str(e)
    for name in ("ssim_disc", "triplet_divs"):
        e = parse_error(tiny_recipe_data(method=cyclegan, losses={name: {}}))
        assert e.key_path == f"losses.{name}" and name in str(e) and "cyclegan" in str(e)


def test_cyclegan_takes_the_image_level_losses():
    cyclegan = {"name": "cyclegan", "ngf": 4, "n_layers_d": 2, "translate": "source"}
    r = parse_recipe(tiny_recipe_data(method=cyclegan, losses={"adversarial": {}, "cycle": {"weight": 10},
                                                                "identity": {"weight": 5}}))
    assert r.method.name == "cyclegan" and r.method.config.translate == "source"
    assert [s.name for s in r.losses] == ["adversarial", "cycle", "identity"]


def test_passthrough_method_takes_no_losses_and_no_options():
    e = parse_error(tiny_recipe_data(method={"name": "passthrough"}))
    assert e.key_path.startswith("losses")
    assert "passthrough" in str(e)
    r = parse_recipe(tiny_recipe_data(method={"name": "passthrough"}, losses={}))
    assert r.method.name == "passthrough" and r.method.config is None and r.losses == []
    e = parse_error(tiny_recipe_data(method={"name": "passthrough", "ngf": 4}, losses={}))
    assert e.key_path == "method" and "takes no options" in str(e)


class PixelMeanLoss(ConstraintLoss):
    """A loss whose needs every method produces (only the inputs)."""

    needs = ("x_a", "x_b")


class NotALoss:
    """Has a loss's attributes but not its base class (whose hooks the engine calls)."""

    needs = ("x_a",)


def test_a_plugin_that_is_not_its_groups_subclass_is_refused_at_its_key():
    registry.register("losses", "not_a_loss", NotALoss)
    try:
        e = parse_error(tiny_recipe_data(losses={"not_a_loss": {}}))
        assert e.key_path == "losses.not_a_loss"
        assert "NotALoss" in str(e) and "domadapt.plugin.ConstraintLoss" in str(e)
    finally:
        registry.refresh(registrations=True)


@pytest.fixture()
def pixel_mean_loss():
    registry.register("losses", "pixel_mean", PixelMeanLoss)
    yield
    registry.refresh(registrations=True)


def test_untrainable_method_rejects_a_loss_it_could_feed(pixel_mean_loss):
    # With a loss whose needs the passthrough method does produce, the "nothing to train" check is what fires.
    assert parse_recipe(tiny_recipe_data(losses={"pixel_mean": {}})).losses[0].name == "pixel_mean"
    e = parse_error(tiny_recipe_data(method={"name": "passthrough"}, losses={"pixel_mean": {"weight": 2}}))
    assert e.key_path == "losses"
    assert "'passthrough'" in str(e) and "nothing to train" in str(e) and "pixel_mean" in str(e)


# --------------------------------------------------------------------------------------------- round trip


@pytest.mark.parametrize("data", [
    tiny_recipe_data(),
    apply_overrides(tiny_recipe_data(), ["losses.triplet_divs.distance=last_axis", "train.lr=1e-3",
                                         "losses.adversarial.identity_fakes=0.5", "data.load_size=null"]),
    tiny_recipe_data(method={"name": "passthrough"}, losses={}),
    tiny_recipe_data(method={"name": "cyclegan", "ngf": 4, "n_layers_d": 2}, losses={"cycle": {"weight": 10}}),
], ids=["tiny", "overridden", "passthrough", "cyclegan"])
def test_dump_recipe_round_trip(data):
    r = parse_recipe(data)
    text = dump_recipe(r)
    again = parse_recipe(yaml.safe_load(text))
    assert again.to_dict() == r.to_dict()
    assert dump_recipe(again) == text
    d = r.to_dict()
    assert d["train"]["beta1"] == 0.5 and d["data"]["source"]["name"] == "synthetic_shapes"


def test_dumped_recipe_has_every_default():
    d = yaml.safe_load(dump_recipe(parse_recipe(tiny_recipe_data())))
    assert d["losses"]["adversarial"] == {"weight": 1.0, "mode": "lsgan", "pool_size": 50, "identity_fakes": 0.0}
    assert d["losses"]["cycle"] == {"weight": 10.0}
    assert d["method"]["invariant_channels"] == 1
    assert d["train"]["lr"] == 2e-4 and d["train"]["precision"] == "fp32"
    assert d["data"]["source"] == {"name": "synthetic_shapes", "domain": "A", "size": 16, "count": 12,
                                   "channels": 1, "seed": 0}
    assert d["task"] is None


# --------------------------------------------------------------------------------------------- files


def test_load_recipe_from_file_with_overrides(tmp_path):
    path = tmp_path / "tiny.yaml"
    path.write_text(yaml.safe_dump(tiny_recipe_data()))
    r = load_recipe(path, ["train.epochs=3"])
    assert r.train.epochs == 3 and r.origin == str(path)
    assert load_recipe(str(path)).to_dict() == parse_recipe(tiny_recipe_data()).to_dict()


def test_load_recipe_errors_name_the_file(tmp_path):
    path = tmp_path / "bad_value.yaml"
    path.write_text(yaml.safe_dump(apply_overrides(tiny_recipe_data(), ["train.epohcs=1"])))
    with pytest.raises(RecipeError) as info:
        load_recipe(path)
    assert info.value.origin == str(path) and info.value.key_path == "train.epohcs"
    assert str(info.value).startswith(f"{path}: train.epohcs: ")


def test_load_recipe_missing_file(tmp_path):
    path = tmp_path / "nope.yaml"
    with pytest.raises(RecipeError) as info:
        load_recipe(path)
    assert "nope.yaml" in str(info.value) and "cannot read" in str(info.value)
    assert info.value.origin == str(path)


def test_load_recipe_invalid_yaml_gives_the_line(tmp_path):
    path = tmp_path / "broken.yaml"
    path.write_text("name: tiny\nseed: 0\ntrain:\n  epochs: [1, 2\n")
    with pytest.raises(RecipeError) as info:
        load_recipe(path)
    msg = str(info.value)
    assert "broken.yaml" in msg and "not valid YAML" in msg
    assert "line 5" in msg  # the unclosed list runs to the end of the 4-line file
    path.write_text("name: tiny\n  seed: 0\n")
    with pytest.raises(RecipeError) as info:
        load_recipe(path)
    assert "line 2, column 7" in str(info.value)


def test_load_recipe_must_be_a_mapping(tmp_path):
    path = tmp_path / "list.yaml"
    path.write_text("- 1\n- 2\n")
    with pytest.raises(RecipeError) as info:
        load_recipe(path)
    assert "list.yaml" in str(info.value) and "mapping" in str(info.value)
    empty = tmp_path / "empty.yaml"
    empty.write_text("")
    with pytest.raises(RecipeError) as info:
        load_recipe(empty)
    assert info.value.key_path == "data.source"


def test_yaml_exponent_float_is_accepted(tmp_path):
    # YAML 1.1 (PyYAML) reads 2e-4 (no dot) as a string.
    assert yaml.safe_load("lr: 2e-4") == {"lr": "2e-4"}
    data = tiny_recipe_data()
    data["train"]["lr"] = "2e-4"
    r = parse_recipe(data)
    assert r.train.lr == 2e-4 and isinstance(r.train.lr, float)
    text = yaml.safe_dump(tiny_recipe_data()).replace("train:\n", "train:\n  lr: 3e-4\n", 1)
    path = tmp_path / "lr.yaml"
    path.write_text(text)
    r = load_recipe(path)
    assert r.train.lr == 3e-4 and isinstance(r.train.lr, float)
    assert load_recipe(path, ["train.lr=1e-3"]).train.lr == 1e-3
    r = parse_recipe(apply_overrides(tiny_recipe_data(), ["losses.triplet_divs.margin=5e-1"]))
    assert loss(r, "triplet_divs").config.margin == 0.5


def test_yaml_exponent_loss_weight_is_accepted():
    r = parse_recipe(apply_overrides(tiny_recipe_data(), ["losses.cycle.weight=1e-1"]))
    assert loss(r, "cycle").weight == 0.1


def test_nan_loss_weight_is_rejected():
    e = override_error(["losses.cycle.weight=.nan"])
    assert e.key_path == "losses.cycle.weight"


@pytest.mark.parametrize("override", ["train.beta1=.nan", "losses.triplet_divs.margin=.nan"])
def test_nan_is_rejected_by_bounds(override):
    assert "not a finite number" in str(override_error([override]))


@pytest.mark.parametrize("override, needle", [
    (["data.image_size=18", "data.load_size=18"], "multiple of 4"),
    (["method.n_layers_d=3"], "at least 24"),
])
def test_image_sizes_the_gan_nets_cannot_take_are_rejected_at_load(override, needle):
    e = override_error(override)
    assert e.key_path == "data.image_size" and needle in str(e)


@pytest.mark.parametrize("value, level", [("nets", "nets"), ("blocks", "blocks"), (True, "blocks"), (False, "none")])
def test_checkpoint_levels_and_the_older_boolean_form_load(value, level):
    from domadapt.nets import ResnetBlock
    from domadapt.train.trainer import build_method

    data = tiny_recipe_data()
    data["method"] = {**data["method"], "checkpoint": value}
    method = build_method(parse_recipe(data))
    blocks = [m for m in method.modules() if isinstance(m, ResnetBlock)]
    assert blocks and all(b.checkpoint == (level != "none") for b in blocks)
    assert method.M.checkpoint_net == (level == "nets") and method.G_IA.checkpoint_net == (level == "nets")


def test_unknown_checkpoint_level_names_the_key():
    data = tiny_recipe_data()
    data["method"] = {**data["method"], "checkpoint": "layers"}
    with pytest.raises(RecipeError, match=r"method\.checkpoint.*'layers'"):
        parse_recipe(data)
