"""Every renamed name still works under its old one, with one deprecation message (docs/renames.md): plugins in
recipes, saved run directories, checkpoints, hooks, attributes, imports and the CLI command."""

from __future__ import annotations

import importlib
import sys

import pytest
import torch
import yaml
from typer.testing import CliRunner

from domadapt import registry
from domadapt.cli import app
from domadapt.errors import DomadaptDeprecationWarning, RecipeError
from domadapt.methods.base import Method
from domadapt.methods.mdi import MDIMethod
from domadapt.recipe import parse_recipe
from domadapt.rundir import RunDir, prepare_run_dir
from domadapt.testing import tiny_recipe_data

runner = CliRunner()
TINY_MDI = {"name": "mdi", "ngf": 4, "nef": 4, "ndf": 4, "n_blocks": 1, "invariant_blocks": 2, "n_layers_d": 2}


def test_an_old_method_name_resolves_to_the_new_one_and_the_recipe_says_the_new_one():
    with pytest.warns(DomadaptDeprecationWarning, match="method 'identity' is now called 'passthrough'"):
        recipe = parse_recipe(tiny_recipe_data(method={"name": "identity"}, losses={}))
    assert recipe.method.name == "passthrough" and recipe.to_dict()["method"] == {"name": "passthrough"}
    with pytest.warns(DomadaptDeprecationWarning):
        assert registry.load("methods", "identity") is registry.load("methods", "passthrough")


def test_the_mfnet_dataset_is_found_under_its_old_name_and_the_net_keeps_it():
    if "mfnet_rgbt" not in registry.list_names("datasets"):
        pytest.skip("domadapt-segmentation is not installed")
    with pytest.warns(DomadaptDeprecationWarning, match="dataset 'mfnet' is now called 'mfnet_rgbt'"):
        assert registry.current_name("datasets", "mfnet") == "mfnet_rgbt"
    with _no_deprecation():
        assert registry.current_name("heads", "mfnet") == "mfnet"


def test_the_loss_keeps_its_name_and_an_unknown_name_is_still_unknown():
    with _no_deprecation():
        assert registry.current_name("losses", "identity") == "identity"
        assert registry.current_name("methods", "passthrough") == "passthrough"
    assert registry.current_name("methods", "no_such_method") == "no_such_method"
    with pytest.raises(RecipeError, match="unknown method 'no_such_method'"):
        parse_recipe(tiny_recipe_data(method={"name": "no_such_method"}))


def test_a_saved_run_that_names_the_old_method_resumes_with_the_new(tmp_path):
    recipe = parse_recipe(tiny_recipe_data(method={"name": "passthrough"}, losses={}))
    run = RunDir(prepare_run_dir(tmp_path / "run", recipe))
    run.recipe_file.write_text(run.recipe_file.read_text().replace("passthrough", "identity"))
    (run.path / "checkpoints").mkdir()
    (run.path / "checkpoints" / "last.pt").write_bytes(b"")
    assert "identity" in run.read_recipe_text()
    with pytest.warns(DomadaptDeprecationWarning, match="'identity' is now called 'passthrough'"):
        assert prepare_run_dir(run.path, recipe, resume=True) == run.path


def test_recipe_error_attributes_and_parse_recipe_keyword_keep_their_old_names():
    with pytest.raises(RecipeError) as info:
        parse_recipe(tiny_recipe_data(train={"epochs": -1}), origin="my.yaml")
    error = info.value
    assert (error.key_path, error.origin) == ("train.epochs", "my.yaml")
    with pytest.warns(DomadaptDeprecationWarning, match="RecipeError.path is now RecipeError.key_path"):
        assert error.path == "train.epochs"
    with pytest.warns(DomadaptDeprecationWarning, match="RecipeError.source is now RecipeError.origin"):
        assert error.source == "my.yaml"
    with pytest.warns(DomadaptDeprecationWarning, match=r"parse_recipe\(source=...\)"):
        with pytest.raises(RecipeError, match="^old.yaml: train.epochs: "):
            parse_recipe(tiny_recipe_data(train={"epochs": -1}), source="old.yaml")


def test_a_method_that_defines_the_old_hook_has_it_called_under_the_new_name():
    with pytest.warns(DomadaptDeprecationWarning, match="the hook check_data is now check_image_size"):
        class OldStyle(Method):
            @classmethod
            def check_data(cls, data, config):
                raise ValueError("odd sizes only")

    with pytest.raises(ValueError, match="odd sizes only"):
        OldStyle.check_image_size(None, None)

    class NewStyle(Method):  # defining the new name: no message, the base's own hook untouched
        @classmethod
        def check_image_size(cls, data, config):
            return None

    assert "check_data" not in vars(Method) and NewStyle.check_image_size(None, None) is None


def _tiny_mdi() -> MDIMethod:
    options = dict(TINY_MDI)
    options.pop("name")
    return MDIMethod(MDIMethod.Config(**options), channels=1)


def test_an_mdi_checkpoint_with_the_old_net_names_loads_into_the_new():
    torch.manual_seed(0)
    saved, fresh = _tiny_mdi(), _tiny_mdi()
    old = saved.state_dict()
    old = type(old)((k.replace("G_IA.", "G_A.", 1).replace("G_IB.", "G_B.", 1), v) for k, v in old.items())
    assert any(k.startswith("G_A.") for k in old) and not any(k.startswith("G_IA.") for k in old)
    with pytest.warns(DomadaptDeprecationWarning, match="names nets G_A, G_B, now G_IA, G_IB"):
        fresh.load_state_dict(old)
    for (key, value), (new_key, new_value) in zip(saved.state_dict().items(), fresh.state_dict().items()):
        assert key == new_key and torch.equal(value, new_value)
    with _no_deprecation():
        fresh.load_state_dict(saved.state_dict())  # today's names: no message


def test_a_run_whose_checkpoint_has_the_old_net_names_resumes(tmp_path):
    out = tmp_path / "run"
    data = tiny_recipe_data(method=TINY_MDI, train={**tiny_recipe_data()["train"], "epochs": 1, "decay_epochs": 0})
    recipe_file = tmp_path / "tiny.yaml"
    recipe_file.write_text(yaml.safe_dump(data))
    first = runner.invoke(app, ["fit", str(recipe_file), "--out", str(out), "--quiet"])
    assert first.exit_code == 0, first.stdout + first.stderr
    last = out / "checkpoints" / "last.pt"
    state = torch.load(last, weights_only=False)
    state["method"] = {k.replace("G_IA.", "G_A.", 1).replace("G_IB.", "G_B.", 1): v for k, v in state["method"].items()}
    torch.save(state, last)
    again = runner.invoke(app, ["fit", str(recipe_file), "--out", str(out), "--resume", "--quiet"])
    assert again.exit_code == 0, again.stdout + again.stderr
    assert "Traceback" not in again.stdout + again.stderr
    assert "deprecated: MDIMethod: the state dict names nets G_A, G_B, now G_IA, G_IB" in again.stderr


def test_the_cli_prints_one_line_for_an_old_name(tmp_path):
    path = tmp_path / "old.yaml"
    path.write_text(yaml.safe_dump(tiny_recipe_data(method={"name": "identity"}, losses={})))
    res = runner.invoke(app, ["recipes", "check", str(path)])
    assert res.exit_code == 0, res.stdout + res.stderr
    lines = [line for line in res.stderr.splitlines() if line.strip()]
    assert lines == ["deprecated: method 'identity' is now called 'passthrough'; the old name still works but will be "
                     "removed"], res.stderr


def test_the_old_catalog_command_and_module_still_work(tmp_path):
    new, old = tmp_path / "new.md", tmp_path / "old.md"
    assert runner.invoke(app, ["recipes", "catalog", "--out", str(new)]).exit_code == 0
    res = runner.invoke(app, ["recipes", "reference", "--out", str(old)])
    assert res.exit_code == 0, res.stdout + res.stderr
    assert "deprecated: `domadapt recipes reference` is now `domadapt recipes catalog`" in res.stderr
    assert old.read_text() == new.read_text()
    sys.modules.pop("domadapt.reference", None)
    with pytest.warns(DomadaptDeprecationWarning, match="domadapt.reference is now domadapt.catalog"):
        module = importlib.import_module("domadapt.reference")
    from domadapt.catalog import render_catalog
    assert module.render_reference is render_catalog


@pytest.mark.parametrize("module, old, new", [
    ("domadapt.plugin", "DataSource", "DomainDataset"),
    ("domadapt.testing", "DataSource", "DomainDataset"),
    ("domadapt.data.base", "DataSource", "DomainDataset"),
    ("domadapt.testing", "ConformanceReport", "ConformanceResult"),
    ("domadapt.registry", "ScanReport", "ScanResult"),
])
def test_renamed_classes_still_import_under_their_old_names(module, old, new):
    mod = importlib.import_module(module)
    with pytest.warns(DomadaptDeprecationWarning, match=f"{module}.{old} is now {module}.{new}"):
        assert getattr(mod, old) is getattr(mod, new)
    with pytest.raises(AttributeError, match="no_such_name"):
        getattr(mod, "no_such_name")


def test_the_old_place_domain_fakes_value_means_released():
    with pytest.warns(DomadaptDeprecationWarning, match="fakes 'reference' is now called 'released'"):
        loss = registry.create("losses", "place_domain", {"fakes": "reference"})
    assert loss.config.fakes == "released"


class _no_deprecation:
    """Fails when a deprecation message is given inside the block."""

    def __enter__(self):
        import warnings
        self._catcher = warnings.catch_warnings()
        self._catcher.__enter__()
        warnings.simplefilter("error", DomadaptDeprecationWarning)

    def __exit__(self, *exc):
        self._catcher.__exit__(*exc)
        return False
