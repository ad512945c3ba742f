"""``domadapt fit --check``: the conformance kit over the plugins a recipe names, with the recipe's options, before
training; a contract that a run does not enforce by itself (here: a loss whose terms change under one seed) stops
the command in one line naming the loss, and no run directory is made."""

from __future__ import annotations

import random

import yaml
from typer.testing import CliRunner

from domadapt import registry
from domadapt.cli import app
from domadapt.examples import tiny_recipe_data
from domadapt.losses.cycle import CycleLoss
from domadapt.recipe import parse_recipe
from domadapt.testing.recipe_check import RecipeCheckError, check_recipe_plugins

runner = CliRunner()


class Jittery(CycleLoss):
    """A cycle loss scaled by Python's global generator: trains, but not reproducibly."""

    def forward(self, ctx):
        return {k: v * (1 + random.random()) for k, v in super().forward(ctx).items()}


def _jittery_recipe() -> dict:
    data = tiny_recipe_data()
    data["losses"] = {**data["losses"], "wobbly": {"use": "kit_jittery", "weight": 1.0}}
    return data


def test_every_plugin_of_the_recipe_is_checked_with_its_options(tmp_path):
    lines: list[str] = []
    reports = check_recipe_plugins(parse_recipe(tiny_recipe_data()), tmp_path, log=lines.append)
    kinds = [(r.kind, r.name) for r in reports]
    assert kinds == [("method", "mdi"), ("loss", "adversarial"), ("loss", "cycle"), ("loss", "domain"),
                     ("loss", "ssim_disc"), ("loss", "triplet_divs"), ("dataset", "synthetic_shapes"),
                     ("dataset", "synthetic_shapes")]
    assert all(r.checked for r in reports)
    assert lines[0].startswith("checked method: method 'mdi', ") and lines[0].endswith(" contracts hold")
    # Both domains come from one source with different options (the domain drawn), so each is checked; with the
    # same options, once.
    data = tiny_recipe_data()
    data["data"]["target"] = dict(data["data"]["source"])
    assert [r.kind for r in check_recipe_plugins(parse_recipe(data), tmp_path / "same")].count("dataset") == 1


def test_a_broken_contract_stops_fit_check_in_one_line_before_the_run(tmp_path):
    recipe_file = tmp_path / "jittery.yaml"
    recipe_file.write_text(yaml.safe_dump(_jittery_recipe()))
    out = tmp_path / "run"
    with registry.temporary("losses", "kit_jittery", Jittery):
        plain = runner.invoke(app, ["fit", str(recipe_file), "--out", str(tmp_path / "plain"), "--quiet"])
        assert plain.exit_code == 0, plain.stdout + plain.stderr  # the run itself trains on it
        res = runner.invoke(app, ["fit", str(recipe_file), "--out", str(out), "--quiet", "--check"])
    assert res.exit_code == 1, res.stdout + res.stderr
    assert "Traceback" not in res.stdout + res.stderr
    err = " ".join(res.stderr.split())
    assert "--check: losses.wobbly: loss 'kit_jittery': " in err and "the same seed gave different terms" in err
    assert "checked method: method 'mdi'" in res.stdout  # what passed before it is said
    assert not out.exists()


def test_the_error_is_a_domadapt_error(tmp_path):
    with registry.temporary("losses", "kit_jittery", Jittery):
        recipe = parse_recipe(_jittery_recipe())
        try:
            check_recipe_plugins(recipe, tmp_path)
        except RecipeCheckError as exc:
            assert str(exc).startswith("--check: losses.wobbly: loss 'kit_jittery': ")
        else:
            raise AssertionError("the jittery loss passed the check")


def test_a_good_recipe_trains_after_its_check(tmp_path):
    recipe_file = tmp_path / "tiny.yaml"
    recipe_file.write_text(yaml.safe_dump(tiny_recipe_data()))
    res = runner.invoke(app, ["fit", str(recipe_file), "--out", str(tmp_path / "run"), "--quiet", "--check"])
    assert res.exit_code == 0, res.stdout + res.stderr
    assert res.stdout.count("checked ") == 8 and "trained mdi" in res.stdout
