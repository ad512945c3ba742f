"""Recipe and study files that are not UTF-8 YAML text, or are YAML that no recipe is: one RecipeError line naming
the file (and, for YAML, the line and column), through the library and through the CLI, never a traceback."""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from domadapt.cli import app
from domadapt.config import MAX_DEPTH, MAX_VALUES
from domadapt.errors import RecipeError
from domadapt.recipe import load_recipe, read_recipe_file
from domadapt.study import load_study
from domadapt.testing import tiny_recipe_data

runner = CliRunner()
TINY_TEXT = yaml.safe_dump(tiny_recipe_data(), sort_keys=False)


pytestmark = pytest.mark.usefixtures("real_plugins")


def _random_bytes() -> tuple[bytes, int]:
    """4 KiB of seeded random bytes and the offset of their first byte that is not UTF-8."""
    data = np.random.default_rng(0).integers(0, 256, 4096, dtype=np.uint8).tobytes()
    with pytest.raises(UnicodeDecodeError) as info:
        data.decode("utf-8")
    return data, info.value.start


# name -> (file bytes, the byte offset the message names)
NOT_TEXT = {
    "random bytes": _random_bytes(),
    "png": (b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\x00\x00\x00\x10", 0),
    "utf-16": (TINY_TEXT.encode("utf-16"), 0),  # with its byte order mark
    "utf-16 without a byte order mark": (TINY_TEXT.encode("utf-16-le"), 1),  # "name" -> n\0a\0m\0...: a NUL
    "nul byte": (b"name: tiny\nseed: 0\x00\n", 18),
    "latin-1": ("name: caf\xe9\n".encode("latin-1"), 9),
    "truncated utf-8": ("name: caf\u00e9".encode()[:-1], 9),
}


def _one_line(exc: Exception) -> str:
    msg = str(exc)
    assert "\n" not in msg and "\r" not in msg, msg
    return msg


@pytest.mark.parametrize("kind", NOT_TEXT)
def test_a_file_that_is_not_utf8_text_is_one_recipe_error_naming_the_file(tmp_path, kind):
    raw, offset = NOT_TEXT[kind]
    path = tmp_path / "recipe.yaml"
    path.write_bytes(raw)
    with pytest.raises(RecipeError) as info:
        read_recipe_file(path)
    msg = _one_line(info.value)
    assert msg.startswith(f"{path}: not a UTF-8 text (YAML) file"), msg
    assert f"byte offset {offset}" in msg, msg
    assert info.value.origin == str(path)
    if kind == "png":
        assert "PNG image" in msg
    if kind == "utf-16":
        assert "UTF-16" in msg and "save it as UTF-8" in msg
    with pytest.raises(RecipeError):
        load_recipe(path)


def test_utf8_with_a_byte_order_mark_is_text(tmp_path):
    path = tmp_path / "recipe.yaml"
    path.write_bytes(b"\xef\xbb\xbf" + TINY_TEXT.encode())
    assert load_recipe(path).name == "tiny"


# name -> (YAML text, words the message holds)
BAD_YAML = {
    "a control character": ("name: a\x07b\n", ["line 1, column 8", "U+0007"]),
    "tab indentation": ("train:\n\tepochs: 2\n", ["line 2", "'\\t'"]),
    "unclosed flow list": ("data: [1, 2\nseed: 0\n", ["line"]),
    "an int of 5,000 digits": ("seed: " + "9" * 5000 + "\n", ["line 1, column 7", "as int"]),
    "a date that does not exist": ("name: 2001-13-45\n", ["line 1, column 7", "as timestamp", "month"]),
    "an explicit int tag on text": ("seed: !!int abc\n", ["line 1, column 7", "as int"]),
    "an explicit timestamp tag on text": ("seed: !!timestamp abc\n", ["line 1, column 7", "as timestamp"]),
    "an explicit float tag on text": ("seed: !!float abc\n", ["line 1, column 7", "as float"]),
    "a python tag": ("seed: !!python/name:os.system\n", ["line 1, column 7", "constructor"]),
    "bad base64": ("seed: !!binary ab$\n", ["line 1, column 7"]),
    "a duplicate key": ("name: a\nseed: 0\nname: b\n", ["line 3, column 1", "'name' appears twice", "line 1"]),
    "a duplicate nested key": ("train:\n  epochs: 1\n  epochs: 2\n", ["line 3, column 3", "'epochs' appears twice"]),
    "an unhashable key": ("? [a, b]\n: 1\n", ["line", "unhashable"]),
    "two documents": ("name: a\n---\nname: b\n", ["line 2, column 1", "single document"]),
    "an undefined alias": ("name: *nope\n", ["line 1, column 7", "nope"]),
    "10,000 nested lists": ("data: " + "[" * 10_000 + "]" * 10_000 + "\n", [f"nested more than {MAX_DEPTH}"]),
    "10,000 nested mappings": ("data: " + "{a: " * 10_000 + "1" + "}" * 10_000 + "\n", [f"more than {MAX_DEPTH}"]),
    "a merge of itself": ("data: &a {<<: *a, x: 1}\n", ["line 1", "merge"]),
    "a merge of a list holding itself": ("data: &a {<<: [*a], x: 1}\n", ["line 1", "merge"]),
}


def _merge_bomb(levels: int = 40) -> str:
    lines = ["l0: &l0 {k0: 0, k1: 1}"]
    lines += [f"l{i}: &l{i} {{<<: [*l{i - 1}, *l{i - 1}], x{i}: {i}}}" for i in range(1, levels)]
    return "\n".join(lines) + "\n"


def _alias_bomb(levels: int = 9) -> str:
    lines = ['a0: &a0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    lines += [f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * 10)}]" for i in range(1, levels)]
    return "\n".join(lines) + "\n"


BAD_YAML.update({
    "a billion laughs": (_alias_bomb(), [f"more than {MAX_VALUES} values"]),
    "a list holding itself": ("data: &a [1, *a]\n", ["data", f"more than {MAX_DEPTH}"]),
    "a mapping holding itself": ("data: &a {x: *a}\n", ["data.x.x", f"more than {MAX_DEPTH}"]),
    "a list": ("- name: a\n", ["must be a mapping, got list"]),
    "a string": ("just text\n", ["must be a mapping, got str"]),
})


@pytest.mark.parametrize("kind", BAD_YAML)
def test_yaml_that_is_no_recipe_is_one_recipe_error_with_its_line(tmp_path, kind):
    text, words = BAD_YAML[kind]
    path = tmp_path / "recipe.yaml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(RecipeError) as info:
        read_recipe_file(path)
    msg = _one_line(info.value)
    assert msg.startswith(f"{path}: "), msg
    for word in words:
        assert word in msg, msg
    assert len(msg) < 1000, msg


def test_yaml_aliases_and_merges_that_are_recipe_data_still_load(tmp_path):
    text = (
        "name: tiny\n"
        "data:\n"
        "  source: &src {name: synthetic_shapes, domain: A, size: 16, count: 12}\n"
        "  target: {<<: *src, domain: B}\n"
        "  image_size: 16\n  load_size: 18\n  channels: 1\n"
        "method: {name: mdi, ngf: 4, nef: 4, ndf: 4, n_blocks: 1, invariant_blocks: 2, n_layers_d: 2}\n"
        "losses:\n  adversarial: &one {weight: 1.0}\n  domain: *one\n  cycle: {weight: 10.0}\n"
        "train: {epochs: 2, decay_epochs: 1, batch_size: 2, device: cpu}\n")
    path = tmp_path / "recipe.yaml"
    path.write_text(text)
    r = load_recipe(path)
    assert (r.target.config.domain, r.target.config.count) == ("B", 12)
    assert [s.weight for s in r.losses] == [1.0, 1.0, 10.0]


def test_a_merge_bomb_does_not_grow(tmp_path):
    path = tmp_path / "recipe.yaml"
    path.write_text(_merge_bomb())  # 2**40 keys if every merge copied its mappings' keys
    try:
        data = read_recipe_file(path)
    except RecipeError as exc:  # a PyYAML that copies: the loader stops it at MAX_VALUES keys
        assert f"more than {MAX_VALUES}" in _one_line(exc)
    else:
        assert len(data["l39"]) == 41


def test_a_huge_hex_int_loads_and_is_refused_by_the_recipe(tmp_path):
    path = tmp_path / "recipe.yaml"
    assert "\nseed: 0\n" in TINY_TEXT
    path.write_text(TINY_TEXT.replace("\nseed: 0\n", "\nseed: 0x" + "f" * 5000 + "\n"))  # base 16: no digit limit
    with pytest.raises(RecipeError) as info:
        load_recipe(path)
    msg = _one_line(info.value)
    assert msg.startswith(f"{path}: seed: ") and "digits" in msg and len(msg) < 300


def test_a_file_too_large_for_a_recipe_is_not_read(tmp_path):
    path = tmp_path / "huge.yaml"
    with path.open("wb") as f:
        f.truncate(64 << 20)  # sparse: nothing is written
    with pytest.raises(RecipeError) as info:
        read_recipe_file(path)
    assert "larger than 16 MiB" in _one_line(info.value)


@pytest.mark.parametrize("name", ["missing.yaml", "folder", "with\x00nul.yaml"])
def test_a_path_that_cannot_be_read_is_one_recipe_error(tmp_path, name):
    (tmp_path / "folder").mkdir()
    with pytest.raises(RecipeError) as info:
        read_recipe_file(str(tmp_path / name))
    assert "cannot read recipe" in _one_line(info.value)


# ------------------------------------------------------------------------------------------------- studies


def _study(tmp_path, recipe_name: str = "base.yaml") -> object:
    path = tmp_path / "study.yaml"
    path.write_text(yaml.safe_dump({"name": "s", "recipe": recipe_name, "variants": {"baseline": {}}}))
    return path


@pytest.mark.parametrize("kind", ["random bytes", "png", "utf-16", "nul byte"])
def test_a_study_file_that_is_not_text_is_one_error_naming_it(tmp_path, kind):
    path = tmp_path / "study.yaml"
    path.write_bytes(NOT_TEXT[kind][0])
    with pytest.raises(RecipeError) as info:
        load_study(path)
    assert _one_line(info.value).startswith(f"{path}: not a UTF-8 text (YAML) file")


def test_a_study_whose_base_recipe_is_not_text_names_the_recipe(tmp_path):
    (tmp_path / "base.yaml").write_bytes(NOT_TEXT["png"][0])
    with pytest.raises(RecipeError) as info:
        load_study(_study(tmp_path))
    assert _one_line(info.value).startswith(f"{tmp_path / 'base.yaml'}: not a UTF-8 text (YAML) file")


def test_a_study_of_bad_yaml_names_the_study_and_the_line(tmp_path):
    path = tmp_path / "study.yaml"
    path.write_text("name: s\nrecipe: base.yaml\nname: t\n")
    with pytest.raises(RecipeError) as info:
        load_study(path)
    msg = _one_line(info.value)
    assert msg.startswith(f"{path}: not valid YAML at line 3, column 1") and "'name' appears twice" in msg


def test_a_study_that_is_no_mapping_says_study(tmp_path):
    path = tmp_path / "study.yaml"
    path.write_text("- a\n")
    with pytest.raises(RecipeError, match="a study must be a mapping"):
        load_study(path)


@pytest.mark.parametrize("recipe", ["x" * 5000 + ".yaml", "a\x00b.yaml", "", "a\nb.yaml"])
def test_a_study_whose_recipe_path_cannot_exist_says_so(tmp_path, recipe):
    with pytest.raises(RecipeError) as info:
        load_study(_study(tmp_path, recipe))
    msg = _one_line(info.value)
    assert "recipe: base recipe" in msg and "does not exist" in msg


# ------------------------------------------------------------------------------------------------- the CLI


def _fails_in_one_line(result, *needles):
    out = result.stdout + result.stderr
    assert result.exit_code == 1, out
    assert "Traceback" not in out and "internal error" not in out, out
    assert "error:" in result.stderr, out
    assert len(result.stderr.strip().splitlines()) == 1, result.stderr
    for needle in needles:
        assert needle in result.stderr, result.stderr


@pytest.mark.parametrize("kind", ["random bytes", "png", "utf-16", "nul byte", "latin-1"])
def test_cli_recipes_check_and_fit_on_a_file_that_is_not_text(tmp_path, kind):
    path = tmp_path / "recipe.yaml"
    path.write_bytes(NOT_TEXT[kind][0])
    _fails_in_one_line(runner.invoke(app, ["recipes", "check", str(path)]), "not a UTF-8 text (YAML) file")
    out = tmp_path / "run"
    _fails_in_one_line(runner.invoke(app, ["fit", str(path), "--out", str(out), "--quiet"]),
                       "not a UTF-8 text (YAML) file")
    assert not out.exists()
    _fails_in_one_line(runner.invoke(app, ["study", str(path), "--dry-run"]), "not a UTF-8 text (YAML) file")


@pytest.mark.parametrize("kind", ["a duplicate key", "10,000 nested lists", "a billion laughs",
                                  "an int of 5,000 digits", "a date that does not exist", "a control character"])
def test_cli_recipes_check_and_fit_on_yaml_that_is_no_recipe(tmp_path, kind):
    path = tmp_path / "recipe.yaml"
    path.write_text(BAD_YAML[kind][0])
    _fails_in_one_line(runner.invoke(app, ["recipes", "check", str(path)]), str(path))
    out = tmp_path / "run"
    _fails_in_one_line(runner.invoke(app, ["fit", str(path), "--out", str(out), "--quiet"]), str(path))
    assert not out.exists()


@pytest.mark.parametrize("value", ["!!int abc", "2001-13-45", "[[[[", "&a [*a]"])
def test_an_override_value_that_is_not_yaml_is_its_text(tmp_path, value):
    path = tmp_path / "recipe.yaml"
    path.write_text(TINY_TEXT)
    with pytest.raises(RecipeError) as info:
        load_recipe(path, [f"train.epochs={value}"])
    msg = _one_line(info.value)
    assert "train.epochs" in msg


@pytest.mark.parametrize("value", ["!!int abc", "2001-13-45", "9" * 5000, "[[[["])
def test_cli_an_override_value_that_is_not_yaml_is_one_error_line(tmp_path, value):
    path = tmp_path / "recipe.yaml"
    path.write_text(TINY_TEXT)
    _fails_in_one_line(runner.invoke(app, ["recipes", "check", str(path), "--set", f"train.epochs={value}"]),
                       "train.epochs", "expected an integer")


def test_an_error_message_with_rich_markup_is_printed_as_written(tmp_path):
    from domadapt.testing import tiny_recipe_data

    data = tiny_recipe_data()
    data["method"]["[/x]"] = 1  # an unknown key that reads as a closing markup tag
    data["losses"]["[bold]"] = {"weight": 1.0}
    path = tmp_path / "markup.yaml"
    path.write_text(yaml.safe_dump(data))
    res = CliRunner().invoke(app, ["recipes", "check", str(path)])
    assert res.exit_code == 1 and "internal error" not in res.output and "Traceback" not in res.output
    assert "[/x]" in res.output or "[bold]" in res.output
