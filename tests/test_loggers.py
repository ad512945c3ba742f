"""``train.loggers``: the recipe key, and TensorBoard event files written and read back."""

from __future__ import annotations

import importlib.util
import io

import numpy as np
import pytest
import yaml
from PIL import Image
from typer.testing import CliRunner

from domadapt import cli
from domadapt.errors import RecipeError
from domadapt.recipe import dump_recipe, load_recipe, parse_recipe
from domadapt.testing import tiny_recipe_data
from domadapt.train.loggers import RunLoggers, scalar_tag


def _tensorboard_reader():
    """TensorBoard's event reader, or a skip saying why it is not at hand."""
    try:
        import torch.utils.tensorboard  # noqa: F401 - what RunLoggers writes with
        from tensorboard.backend.event_processing import event_accumulator
    except ImportError as exc:
        pytest.skip(f"tensorboard cannot be imported ({exc}); pip install tensorboard (the 'test' extra has it)")
    return event_accumulator


def _read(log_dir):
    ea = _tensorboard_reader()
    acc = ea.EventAccumulator(str(log_dir), size_guidance={ea.SCALARS: 0, ea.IMAGES: 0, ea.TENSORS: 0})
    acc.Reload()
    return acc


def _recipe(train=None, **extra_train):
    data = tiny_recipe_data()
    data["train"] = {**data["train"], **(train or {}), **extra_train}
    return data


def _tensorboard_spec(monkeypatch, spec):
    """``importlib.util.find_spec`` answering ``spec`` for tensorboard, as if it were (not) installed."""
    real = importlib.util.find_spec

    def find_spec(name, *args, **kwargs):
        if name == "tensorboard" or name.startswith("tensorboard."):
            return spec
        return real(name, *args, **kwargs)

    monkeypatch.setattr(importlib.util, "find_spec", find_spec)


# ------------------------------------------------------------------------------------------ the recipe key
def test_the_default_is_jsonl_and_it_is_saved_with_the_recipe():
    r = parse_recipe(_recipe())
    assert r.train.loggers == ["jsonl"]
    assert yaml.safe_load(dump_recipe(r))["train"]["loggers"] == ["jsonl"]


def test_a_recipe_asking_for_tensorboard_validates():
    _tensorboard_reader()
    r = parse_recipe(_recipe(loggers=["jsonl", "tensorboard"]))
    assert r.train.loggers == ["jsonl", "tensorboard"]
    assert parse_recipe(yaml.safe_load(dump_recipe(r))).train.loggers == ["jsonl", "tensorboard"]


def test_tensorboard_not_installed_fails_at_load_naming_the_key(tmp_path, monkeypatch):
    _tensorboard_spec(monkeypatch, None)
    path = tmp_path / "tb.yaml"
    path.write_text(yaml.safe_dump(_recipe(loggers=["jsonl", "tensorboard"])))
    with pytest.raises(RecipeError) as info:
        load_recipe(path)
    assert info.value.key_path == "train.loggers" and info.value.origin == str(path)
    message = str(info.value)
    assert message.startswith(f"{path}: train.loggers: ") and "pip install tensorboard" in message
    assert "\n" not in message
    # Through the CLI: one line, exit code 1, and no run directory made.
    run = tmp_path / "run"
    result = CliRunner().invoke(cli.app, ["fit", str(path), "--out", str(run), "--quiet"])
    assert result.exit_code == 1, result.stdout + result.stderr
    assert "train.loggers" in result.stderr and "pip install tensorboard" in result.stderr
    assert "Traceback" not in result.stdout + result.stderr
    assert not run.exists()
    # The default needs no tensorboard.
    assert parse_recipe(_recipe()).train.loggers == ["jsonl"]


@pytest.mark.parametrize("loggers, needle", [
    ([], "leaves out 'jsonl'"),
    (["tensorboard"], "leaves out 'jsonl'"),
    (["jsonl", "jsonl"], "jsonl listed more than once"),
])
def test_loggers_without_jsonl_or_twice_are_refused(loggers, needle, monkeypatch):
    _tensorboard_spec(monkeypatch, object())  # installed or not, these are refused for what they list
    with pytest.raises(RecipeError) as info:
        parse_recipe(_recipe(loggers=loggers))
    assert info.value.key_path == "train.loggers" and needle in info.value.message


def test_an_unknown_logger_names_its_place_in_the_list():
    with pytest.raises(RecipeError) as info:
        parse_recipe(_recipe(loggers=["jsonl", "wandb"]))
    assert info.value.key_path == "train.loggers[1]" and "'tensorboard'" in info.value.message


def test_scalar_tags_are_grouped_by_kind():
    assert [scalar_tag(k) for k in ("cycle_A", "G_total", "D_A", "D_place", "lr", "epoch", "pairs_per_s")] == \
        ["loss/cycle_A", "loss/G_total", "D/D_A", "D/D_place", "train/lr", "train/epoch", "train/pairs_per_s"]


def test_jsonl_alone_or_a_disabled_logger_writes_nothing(tmp_path):
    for loggers in (RunLoggers(tmp_path, ["jsonl"]), RunLoggers(tmp_path, ["jsonl", "tensorboard"], enabled=False)):
        with loggers:
            assert not loggers.enabled
            loggers.scalars(1, {"step": 1, "G_total": 1.0})
            loggers.recipe_text("name: x\n")
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------------------------------- TensorBoard files
def test_scalars_image_and_recipe_read_back_from_the_event_files(tmp_path):
    _tensorboard_reader()
    recipe = parse_recipe(_recipe(loggers=["jsonl", "tensorboard"]))
    grid = np.zeros((20, 30, 3), dtype=np.uint8)
    grid[:, :10] = (255, 0, 0)
    png = tmp_path / "samples" / "step_0000002.png"
    png.parent.mkdir()
    Image.fromarray(grid).save(png)
    gray = tmp_path / "samples" / "step_0000003.png"
    Image.fromarray(np.full((8, 12), 128, dtype=np.uint8)).save(gray)  # a one-channel grid
    with RunLoggers.for_recipe(tmp_path, recipe) as loggers:
        assert loggers.enabled
        loggers.recipe_text(dump_recipe(recipe))
        for step in (1, 2, 3):
            loggers.scalars(step, {"step": step, "epoch": 1, "lr": 2e-4, "G_total": 10.0 - step, "D_A": 0.5,
                                   "cycle_A": 0.1 * step, "pairs_per_s": 40.0 + step, "flag": True,
                                   "note": "text", "bad": float("nan")})
        loggers.image(2, png)
        loggers.image(3, gray)
    assert (tmp_path / "tensorboard").is_dir()
    acc = _read(tmp_path / "tensorboard")
    tags = acc.Tags()
    assert set(tags["scalars"]) == {"train/epoch", "train/lr", "loss/G_total", "D/D_A", "loss/cycle_A",
                                    "train/pairs_per_s"}
    g = acc.Scalars("loss/G_total")
    assert [e.step for e in g] == [1, 2, 3] and [e.value for e in g] == [9.0, 8.0, 7.0]
    assert [round(e.value, 6) for e in acc.Scalars("loss/cycle_A")] == [0.1, 0.2, 0.3]
    assert acc.Scalars("train/lr")[0].value == pytest.approx(2e-4)
    images = acc.Images("samples")
    assert [(e.step, e.height, e.width) for e in images] == [(2, 20, 30), (3, 8, 12)]
    decoded = np.asarray(Image.open(io.BytesIO(images[0].encoded_image_string)).convert("RGB"))
    assert decoded.shape == (20, 30, 3) and (decoded == grid).all()
    (text_tag,) = [t for t in tags["tensors"] if t.startswith("recipe")]
    text = acc.Tensors(text_tag)[0].tensor_proto.string_val[0].decode()
    assert text.startswith("```yaml\nname: tiny\n") and text.endswith("\n```")
    assert yaml.safe_load(text.strip("`").removeprefix("yaml\n"))["train"]["loggers"] == ["jsonl", "tensorboard"]


def test_a_resumed_run_appends_and_replaces_the_steps_it_does_again(tmp_path):
    _tensorboard_reader()
    with RunLoggers(tmp_path, ["jsonl", "tensorboard"]) as first:
        for step in (1, 2, 3, 4, 5):
            first.scalars(step, {"step": step, "G_total": float(step)})
    # The run stopped after step 5 with its last checkpoint at step 2: steps 3 to 5 are done again.
    with RunLoggers(tmp_path, ["jsonl", "tensorboard"], start_step=2) as resumed:
        for step in (3, 4):
            resumed.scalars(step, {"step": step, "G_total": 100.0 + step})
    assert len(list((tmp_path / "tensorboard").iterdir())) == 2  # one event file per start, in one folder
    values = [(e.step, e.value) for e in _read(tmp_path / "tensorboard").Scalars("loss/G_total")]
    assert values == [(1, 1.0), (2, 2.0), (3, 103.0), (4, 104.0)]
