"""Fuzzing of recipe and study validation with seeded random mutations of every shipped recipe and study.

Each shipped recipe (``recipes/*.yaml``) is read into plain data, both as written and with every default filled in
(so that every option of every plugin it names is mutated too), and mutated at random: keys deleted at any depth,
values replaced by values of other types, huge, negative, zero and non-finite numbers, unknown plugin names, unknown
keys (also keys that are no strings or hold a newline), strings where lists belong, deep nesting, shared values (YAML
aliases), values that hold themselves and alias bombs. Every case must validate, or fail with a
:class:`~domadapt.errors.DomadaptError` of one line; a :class:`~domadapt.errors.RecipeError` names the file and
the key path of the problem. Mutated YAML texts go through :func:`domadapt.recipe.read_recipe_file`, mutated studies
(``recipes/studies/*.yaml``) through :func:`domadapt.study.load_study`, and a few mutated tiny recipes that
validate are trained for two steps. The number of cases tried is printed.
"""

from __future__ import annotations

import copy
import dataclasses
import time
import traceback
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pytest
import yaml

from domadapt.config import MAX_DEPTH, build
from domadapt.errors import DomadaptError, RecipeError
from domadapt.recipe import apply_overrides, parse_recipe, read_recipe_file
from domadapt.recipe.schema import TrainConfig
from domadapt.study import load_study
from domadapt.testing import tiny_recipe_data

ROOT = Path(__file__).resolve().parents[1]
RECIPES = sorted((ROOT / "recipes").glob("*.yaml"))
STUDIES = sorted((ROOT / "recipes" / "studies").glob("*.yaml"))
SEED = 0
CASES_PER_RECIPE = 50  # per form (as written, resolved): 2 x 50 x 13 recipes
CASES_PER_STUDY = 14
TEXT_CASES_PER_RECIPE = 24
SLOW_CASE_S = 5.0  # a single validation that takes longer is a failure too (a hang in the making)


pytestmark = pytest.mark.usefixtures("real_plugins")


def _report(capsys, record_property, what: str, outcomes: Counter) -> None:
    n = sum(outcomes.values())
    record_property("fuzz_cases", n)
    parts = ", ".join(f"{k} {v}" for k, v in sorted(outcomes.items()))
    with capsys.disabled():  # shown in a plain `pytest -q` run (a CI log), not only with -s
        print(f"\nrecipe fuzzing: {n} cases ({what}): {parts}")


# ------------------------------------------------------------------------------------------------ mutations


def _deep_list(n: int) -> list:
    v: list = []
    for _ in range(n):
        v = [v]
    return v


def _deep_dict(n: int) -> dict:
    v: dict = {}
    for _ in range(n):
        v = {"name": v}
    return v


def _alias_bomb() -> list:
    """10**9 strings through shared lists: nine levels of ten aliases each (YAML's "billion laughs")."""
    v = ["lol"] * 10
    for _ in range(8):
        v = [v] * 10
    return v


def _self_list() -> list:
    v: list = [1]
    v.append(v)
    return v


def _self_dict() -> dict:
    v: dict = {"name": "mdi"}
    v["x"] = v
    return v


NUMBERS = [0, -1, 1, 2, 3, 7, 8, 9, 16, 17, 255, 4096, 10**6, -(10**6), 2**31, 2**40, 10**30, -(10**30), 2**63, -(2**63) - 1, 2**64,
           10**400, 0.0, -0.0, 0.5, -0.5, 1e-320, 0.999, 1.0, 1.5, 1e308, -1e308, float("nan"), float("inf"),
           float("-inf"), True, False]
STRINGS = ["", " ", "x", "nan", "inf", "1e999", "-5", "2e-4", "true", "null", "a\nb", "tab\there", "caf\u00e9",
           "\U0001F600", "x" * 5000, "[/x]", "[bold]", "a\x00b", "../../etc/passwd", "~", "{split}", "A", "B", "auto",
           "cpu", "cuda", "fp16", "native"]
CONTAINERS = [[], [1], [8, 8], [8], [8, 8, 8], [0, 10**30], [-8, 8], [64, 64.0], [True, 8], ["a", "b"], [None],
              [[]], [float("nan")], [1e308, 1], {}, {"x": 1}, {1: 2}, {None: 1}, {"name": None}, {"name": 5},
              {"name": "nope"}, {"name": "mdi"}, {"name": "synthetic_shapes"}, {"weight": -1}, {"": 1},
              {"a\nb": 1}]
NAMES = ["no_such_plugin", "", " ", "MDI", "mdi ", "mdi", "fdn", "cyclegan", "passthrough", "synthetic_shapes", "mnist",
         "usps", "synthetic_route", "linear_gaussian", "classification", "place_recognition", "segmentation",
         "flip", "perspective", "densevlad", "adversarial", "cycle", "perceptual", "a\nb", "x" * 500, "[/x]",
         "a.b:c", "os:system", "../x"]
ODD_KEYS = ["unknown_key", "Name", "name", "weight", "use", "domain", "seed", "root", "", "a\nb", "x" * 300, "[/x]",
            1, 0, -1, 1.5, None, True, False]


class Mutator:
    """Seeded random mutations of plain YAML data, in place; each returns a short description (or None)."""

    def __init__(self, rng: np.random.Generator, deep: int = 10_000):
        self.rng = rng
        self.deep = deep  # nesting of "deep" values: dumpable to YAML only when small

    def pick(self, seq):
        return seq[int(self.rng.integers(len(seq)))]

    def odd_value(self) -> Any:
        r = self.rng.random()
        if r < 0.03:
            return _deep_list(self.deep) if self.rng.random() < 0.5 else _deep_dict(self.deep)
        if r < 0.05:
            return _alias_bomb()
        if r < 0.07:
            return _self_list() if self.rng.random() < 0.5 else _self_dict()
        if r < 0.40:
            return self.pick(NUMBERS)
        if r < 0.70:
            return self.pick(STRINGS)
        if r < 0.75:
            return None
        return copy.deepcopy(self.pick(CONTAINERS))

    @staticmethod
    def nodes(data: Any) -> list[tuple[tuple, Any]]:
        """(path, value) of every value of the original structure: each shared container once, 12 levels at most."""
        out, seen, stack = [], set(), [((), data)]
        while stack:
            path, value = stack.pop()
            out.append((path, value))
            if not isinstance(value, (dict, list)) or id(value) in seen or len(path) >= 12:
                continue
            seen.add(id(value))
            items = value.items() if isinstance(value, dict) else enumerate(value)
            stack.extend((path + (k,), v) for k, v in items)
        return out

    def mutate(self, data: dict) -> str | None:
        nodes = self.nodes(data)
        path, node = self.pick(nodes)
        parent = data
        for key in path[:-1]:
            parent = parent[key]
        last = path[-1] if path else None
        kind = int(self.rng.integers(10))
        if not path and kind in (0, 1, 4, 5, 6, 8, 9):
            kind = 2  # the root stays a mapping: mutate inside it
        if kind == 0:
            del parent[last]
            return f"del {path}"
        if kind == 1:
            parent[last] = self.odd_value()
            return f"set {path}={_short(parent[last])}"
        if kind == 2 and isinstance(node, dict):
            key = self.pick(ODD_KEYS)
            node[key] = self.odd_value()
            return f"add {path}+{key!r}"
        if kind == 3 and isinstance(node, dict) and ("name" in node or "use" in node):
            key = "name" if "name" in node else "use"
            node[key] = self.pick(NAMES)
            return f"name {path}.{key}={node[key]!r:.40}"
        if kind == 4 and isinstance(node, (int, float)):
            parent[last] = self.pick(NUMBERS) if self.rng.random() < 0.8 else _number_near(node, self.rng)
            return f"number {path}={_short(parent[last])}"
        if kind == 5 and isinstance(node, list):
            parent[last] = ", ".join(map(_short, node)) if self.rng.random() < 0.7 else (node[0] if node else "")
            return f"string for list {path}"
        if kind == 6 and isinstance(node, (dict, list)):
            parent[last] = [node] if self.rng.random() < 0.5 else {"name": node}
            return f"wrap {path}"
        if kind == 7:
            other_path, other = self.pick(nodes)
            if path and other is not data:
                parent[last] = other  # one value in two places, as a YAML alias gives it
                return f"alias {path}=*{other_path}"
            if isinstance(node, dict):
                node[self.pick(ODD_KEYS)] = node  # a mapping that holds itself (`&a {x: *a}`)
                return f"self {path}"
            return None
        if kind == 8 and isinstance(node, dict) and node:
            key = self.pick(list(node))
            node[f"{key}_"] = node.pop(key)  # a typo
            return f"typo {path}.{key}"
        if kind == 9:
            parent[last] = _deep_list(self.deep) if self.rng.random() < 0.5 else _deep_dict(self.deep)
            return f"deep {path}"
        return None


def _number_near(value: Any, rng: np.random.Generator) -> Any:
    if isinstance(value, bool):
        return not value
    if isinstance(value, int):
        return int(rng.choice([value - 1, value + 1, -value, value * 1000, value // 2]))
    return float(rng.choice([value * 1e6, -value, value / 3, value + 1.0]))


def _short(value: Any) -> str:
    if isinstance(value, (list, dict)):
        return type(value).__name__
    text = repr(value) if not (isinstance(value, int) and abs(value) > 10**40) else "<huge int>"
    return text[:40]


# --------------------------------------------------------------------------------------------- the checking


# Errors about a whole file or a whole override, which have no key path to name.
_NO_KEY_PATH = ("not valid YAML", "not a UTF-8 text", "must be a mapping", "larger than", "is not of the form",
                "has an empty key")


def _outcome(fn, sources: str | tuple[str, ...], what: str, failures: list[str],
             times: list[tuple[float, str]]) -> str:
    """Run ``fn()``: ``ok``, or the DomadaptError's class name when its message is one line and, for a
    RecipeError, starts with one of ``sources`` (the file) and holds the key path; anything else is added to
    ``failures``."""
    sources = (sources,) if isinstance(sources, str) else sources
    t0 = time.perf_counter()
    try:
        fn()
    except DomadaptError as exc:
        msg = str(exc)
        problems = []
        if "\n" in msg or "\r" in msg:
            problems.append("more than one line")
        if isinstance(exc, RecipeError):
            if not msg.startswith(sources):
                problems.append(f"does not start with {' or '.join(sources)}")
            if not exc.key_path and not any(s in msg for s in _NO_KEY_PATH):
                problems.append("names no key path")
            if exc.key_path and exc.key_path not in msg:
                problems.append("the key path is not in the message")
        if problems:
            failures.append(f"{what}: {', '.join(problems)}: {type(exc).__name__}: {msg[:300]!r}")
        result = type(exc).__name__
    except Exception as exc:  # noqa: BLE001 - the point of the test
        tb = traceback.extract_tb(exc.__traceback__)[-1]
        failures.append(f"{what}: {type(exc).__name__} at {Path(tb.filename).name}:{tb.lineno}: {str(exc)[:200]}")
        result = "other"
    else:
        result = "ok"
    times.append((time.perf_counter() - t0, what))
    return result


def _assert_clean(failures: list[str], times: list[tuple[float, str]]) -> None:
    assert not failures, f"{len(failures)} bad outcome(s):\n" + "\n".join(failures[:25])
    slowest = max(times)
    assert slowest[0] < SLOW_CASE_S, f"a case took {slowest[0]:.1f} s: {slowest[1]}"


# ------------------------------------------------------------------------------------------------ the tests


def test_every_shipped_recipe_and_study_validates():
    assert len(RECIPES) >= 10 and len(STUDIES) >= 5
    for path in RECIPES:
        parse_recipe(read_recipe_file(path), origin=str(path))
    for path in STUDIES:
        load_study(path)


def test_mutated_recipes_validate_or_fail_in_one_line(capsys, record_property):
    rng = np.random.default_rng(SEED)
    mutator = Mutator(rng)
    outcomes, failures, times = Counter(), [], []
    for path in RECIPES:
        source = str(path)
        written = read_recipe_file(path)
        forms = [written, parse_recipe(written, origin=source).to_dict()]
        for i in range(2 * CASES_PER_RECIPE):
            data = copy.deepcopy(forms[i % 2])
            done = [d for d in (mutator.mutate(data) for _ in range(int(rng.integers(1, 4)))) if d]
            what = f"{path.name} ({'resolved' if i % 2 else 'as written'}) {'; '.join(done)}"
            outcomes[_outcome(lambda: parse_recipe(data, origin=source), source, what, failures, times)] += 1
    _report(capsys, record_property, "mutated recipe data through parse_recipe", outcomes)
    _assert_clean(failures, times)
    assert outcomes["ok"] > 0 and outcomes["RecipeError"] > sum(outcomes.values()) // 2


def test_mutated_overrides_validate_or_fail_in_one_line(capsys, record_property):
    """``--set key.path=value`` strings: the paths of the recipe's own keys and of odd ones, odd YAML values."""
    rng = np.random.default_rng(SEED + 1)
    values = ["[", "{", "&a [*a]", "!!int x", "2001-13-45", "1e999", ".nan", "-.inf", "0x" + "f" * 40, "9" * 5000,
              "[[[[[[]]]]]]", "{name: nope}", "null", "~", "''", "a: b: c", "- x", "\t", "yes", "*a", "!!binary x"]
    outcomes, failures, times = Counter(), [], []
    for path in RECIPES:
        source = str(path)
        data = read_recipe_file(path)
        keys = [".".join(str(k) for k in p) for p, _ in Mutator.nodes(data) if p and all(isinstance(k, str) for k in p)]
        for _ in range(12):
            items = [f"{keys[int(rng.integers(len(keys)))]}={values[int(rng.integers(len(values)))]}"
                     for _ in range(int(rng.integers(1, 3)))]
            if rng.random() < 0.2:
                items.append(rng.choice(["novalue", "=x", "a..b=1", ".a=1", "seed.x=1", "name.x.y=2"]))

            def run(items=items):
                parse_recipe(apply_overrides(data, items), origin=source)

            outcomes[_outcome(run, (source, "--set"), f"{path.name} --set {items}", failures, times)] += 1
    _report(capsys, record_property, "--set overrides", outcomes)
    _assert_clean(failures, times)


# YAML texts that are no recipe, or are one spelled oddly; each goes through read_recipe_file from a file.
def _nested(n: int, open_: str, close: str, inner: str = "") -> str:
    return open_ * n + inner + close * n


FIXED_TEXTS = {
    "billion laughs": "\n".join(['a0: &a0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
                                + [f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * 10)}]" for i in range(1, 10)]),
    "merge bomb": "\n".join(["m0: &m0 {k0: 0, k1: 1}"]
                            + [f"m{i}: &m{i} {{<<: [*m{i - 1}, *m{i - 1}], x{i}: {i}}}" for i in range(1, 40)]),
    "10,000 nested lists": "data: " + _nested(10_000, "[", "]"),
    "10,000 nested flow mappings": "data: " + _nested(10_000, "{a: ", "}", "1"),
    "3,000 nested block lists": "\n".join(" " * i + "-" for i in range(3_000)),
    f"{MAX_DEPTH} nested lists": "data: " + _nested(MAX_DEPTH, "[", "]"),
    "a list holding itself": "data: &a [1, *a]",
    "a mapping holding itself": "data: &a {x: *a}",
    "a merge of itself": "data: &a {<<: *a, x: 1}",
    "merge of a scalar": "a: &a 1\ndata: {<<: *a}",
    "merge of a list of scalars": "a: &a [1]\ndata: {<<: *a}",
    "aliases of recipe values": "w: &w {weight: 1.0}\nlosses: {cycle: *w, domain: *w}",
    "duplicate top-level keys": "name: a\nname: b",
    "duplicate keys in a flow mapping": "train: {epochs: 1, epochs: 2}",
    "a merge and an own key": "b: &b {epochs: 1}\ntrain: {<<: *b, epochs: 2}",
    "tabs": "train:\n\tepochs: 1",
    "a tab in a value": "name: a\tb",
    "a key with a tab": "\"a\\tb\": 1",
    "an unhashable key": "? [a]\n: 1",
    "a set": "data: !!set {a, b}",
    "an ordered map": "data: !!omap [a: 1]",
    "binary": "name: !!binary aGVsbG8=",
    "a timestamp": "name: 2001-12-14t21:59:43.10-05:00",
    "a bad timestamp": "name: 2001-02-30",
    "a python object": "name: !!python/object/apply:os.system [ls]",
    "an unknown tag": "name: !custom x",
    "a directive": "%YAML 1.1\n---\nname: a",
    "a bad directive": "%YAML 9.9\n---\nname: a",
    "two documents": "name: a\n---\nname: b",
    "an empty document": "---\n...",
    "only a comment": "# nothing",
    "a BOM in the middle": "name: a\n\ufeffseed: 0",
    "a huge int": "seed: " + "9" * 5000,
    "a huge hex int": "seed: 0x" + "f" * 5000,
    "a huge float": "train: {lr: 1e999}",
    "a sexagesimal int": "seed: 190:20:30",
    "an anchor on a key": "&k name: a",
    "an alias as a key": "a: &k name\n*k : b",
    "a long line": "name: " + "x" * 100_000,
    "many keys": "\n".join(f"k{i}: {i}" for i in range(20_000)),
    "deep block mappings": "\n".join(" " * i + "a:" for i in range(2_000)) + " 1",
}
SNIPPETS = ["&a ", "*a", "*b", "<<: *a", "<<: [*a, *a]", "\t", "[", "]", "{", "}", ": ", "- ", "? ", "!!int ",
            "!!float ", "!!python/object:os.system ", "!!binary ", "%YAML 1.1\n", "---\n", "...\n", "&a [*a]",
            '"\\x"', "'", "\x07", "\ufeff", "\U0001F600", "#", "|", ">", "@", "`", "\r", "\x85", "\u2028"]


def _text_mutations(text: str, rng: np.random.Generator) -> tuple[bytes, str]:
    lines = text.splitlines(keepends=True)
    kind = int(rng.integers(7))
    if kind == 0:  # a snippet somewhere in a line
        i = int(rng.integers(len(lines)))
        pos = int(rng.integers(len(lines[i]) + 1))
        snippet = SNIPPETS[int(rng.integers(len(SNIPPETS)))]
        lines[i] = lines[i][:pos] + snippet + lines[i][pos:]
        return "".join(lines).encode(), f"insert {snippet!r} in line {i + 1}"
    if kind == 1:  # a line twice: a duplicate key
        i = int(rng.integers(len(lines)))
        lines.insert(i, lines[i])
        return "".join(lines).encode(), f"line {i + 1} twice"
    if kind == 2:  # random bytes overwritten (often not UTF-8 any more)
        raw = bytearray(text.encode())
        for _ in range(int(rng.integers(1, 6))):
            raw[int(rng.integers(len(raw)))] = int(rng.integers(256))
        return bytes(raw), "bytes overwritten"
    if kind == 3:  # cut short
        cut = int(rng.integers(len(text)))
        return text[:cut].encode(), f"cut at {cut}"
    if kind == 4:  # an anchor on one value, aliases to it elsewhere
        i, j = int(rng.integers(len(lines))), int(rng.integers(len(lines)))
        if ": " in lines[i] and ": " in lines[j]:
            key_i, _, value_i = lines[i].partition(": ")
            lines[i] = f"{key_i}: &a {value_i}"
            key_j, _, _ = lines[j].partition(": ")
            lines[j] = f"{key_j}: *a\n"
        return "".join(lines).encode(), f"alias line {j + 1} to line {i + 1}"
    if kind == 5:  # indentation changed
        i = int(rng.integers(len(lines)))
        lines[i] = (" " * int(rng.integers(1, 4)) if rng.random() < 0.7 else "\t") + lines[i]
        return "".join(lines).encode(), f"indent line {i + 1}"
    return text.encode("utf-16" if rng.random() < 0.5 else "utf-32"), "another encoding"


def test_mutated_yaml_texts_read_or_fail_in_one_line(tmp_path, capsys, record_property):
    rng = np.random.default_rng(SEED + 2)
    outcomes, failures, times = Counter(), [], []
    path = tmp_path / "recipe.yaml"
    source = str(path)

    def read_and_parse():
        parse_recipe(read_recipe_file(path), origin=source)

    def read_only():
        read_recipe_file(path)

    for name, text in FIXED_TEXTS.items():
        path.write_text(text, encoding="utf-8")
        outcomes[_outcome(read_only, source, f"text {name!r}", failures, times)] += 1
    for recipe in RECIPES:
        text = recipe.read_text(encoding="utf-8")
        for _ in range(TEXT_CASES_PER_RECIPE):
            raw, what = _text_mutations(text, rng)
            path.write_bytes(raw)
            outcomes[_outcome(read_and_parse, source, f"{recipe.name} text: {what}", failures, times)] += 1
    _report(capsys, record_property, "YAML texts through read_recipe_file", outcomes)
    _assert_clean(failures, times)


def test_mutated_studies_load_or_fail_in_one_line(tmp_path, capsys, record_property):
    rng = np.random.default_rng(SEED + 3)
    mutator = Mutator(rng, deep=200)  # written as YAML: the loader's depth limit, not the dumper's recursion
    outcomes, failures, times = Counter(), [], []
    path = tmp_path / "study.yaml"
    source = str(path)
    for study in STUDIES:
        base = read_recipe_file(study)
        recipe = str((study.parent / base["recipe"]).resolve())
        base["recipe"] = recipe  # the study is written elsewhere
        # An error in the study names it; one in a variant's resolved recipe names the recipe and the study.
        sources = (source, f"{recipe} (variant ")
        for _ in range(CASES_PER_STUDY):
            data = copy.deepcopy(base)
            done = [d for d in (mutator.mutate(data) for _ in range(int(rng.integers(1, 3)))) if d]
            try:
                text = yaml.safe_dump(data, sort_keys=False, allow_unicode=bool(rng.random() < 0.5))
            except (RecursionError, yaml.YAMLError):
                continue  # not writable as YAML: nothing a study file can hold
            path.write_text(text, encoding="utf-8")
            what = f"{study.name}: {'; '.join(done)}"

            def load():
                load_study(path)

            outcomes[_outcome(load, sources, what, failures, times)] += 1
    _report(capsys, record_property, "mutated studies through load_study", outcomes)
    _assert_clean(failures, times)
    assert outcomes["RecipeError"] > 0


def test_a_few_mutated_tiny_recipes_that_validate_also_train(tmp_path, capsys, record_property):
    """Mutations that keep a tiny recipe valid (deleted keys fall back to their defaults, shared values) give a
    run; the training is two steps."""
    from domadapt.api import fit

    rng = np.random.default_rng(SEED + 4)
    mutator = Mutator(rng)
    train = {"epochs": 1, "decay_epochs": 0, "steps_per_epoch": 2, "batch_size": 2, "device": "cpu",
             "checkpoint_every": 2, "sample_every": 0, "log_every": 1, "threads": 1}
    outcomes, failures, times, ran = Counter(), [], [], 0
    for i in range(200):
        data = tiny_recipe_data()
        done = []
        for _ in range(int(rng.integers(1, 3))):
            path, _ = mutator.pick([n for n in Mutator.nodes(data) if n[0] and n[0][0] != "train"])
            parent = data
            for key in path[:-1]:
                parent = parent[key]
            if rng.random() < 0.8:
                del parent[path[-1]]
                done.append(f"del {path}")
            else:
                other_path, other = mutator.pick(Mutator.nodes(data)[1:])
                parent[path[-1]] = other
                done.append(f"alias {path}=*{other_path}")
        data["train"] = dict(train)
        try:
            recipe = parse_recipe(data, origin="tiny")
        except RecipeError:
            continue
        run_dir = tmp_path / f"run{i}"
        what = f"fit tiny: {'; '.join(done)}"
        outcomes[_outcome(lambda: fit(recipe, run_dir, show_progress=False, log=lambda _: None), "tiny", what,
                          failures, times)] += 1
        ran += 1
        if ran == 3:
            break
    _report(capsys, record_property, "mutated tiny recipes trained", outcomes)
    assert not failures, "\n".join(failures)
    assert ran == 3 and outcomes["ok"] >= 1


# ------------------------------------------------------------------------- what the fuzzing found, one by one


def _error(data, source="r.yaml") -> str:
    with pytest.raises(RecipeError) as info:
        parse_recipe(data, origin=source)
    msg = str(info.value)
    assert "\n" not in msg and msg.startswith(f"{source}: {info.value.key_path}: ")
    return msg


def _tiny(section: str, **values):
    data = tiny_recipe_data()
    data[section].update(values)
    return data


@pytest.mark.parametrize("value", [10**400, -(10**400)], ids=["10**400", "-10**400"])
def test_an_int_too_large_for_a_float_is_a_recipe_error(value):
    assert "too large a number" in _error(_tiny("train", lr=value))  # was OverflowError from float()


@pytest.mark.parametrize("value", [10**400, 2**63, -(2**63) - 1], ids=["10**400", "2**63", "-2**63-1"])
def test_an_int_outside_int64_is_a_recipe_error(value):
    msg = _error(_tiny("train", checkpoint_every=value))  # was OverflowError from math.isfinite (or a late crash)
    assert "train.checkpoint_every" in msg and "out of range" in msg and len(msg) < 300


def test_a_seed_outside_what_the_generators_take_is_a_recipe_error():
    assert "seed: " in _error({**tiny_recipe_data(), "seed": 2**32})
    assert "seed: " in _error({**tiny_recipe_data(), "seed": -1})
    parse_recipe({**tiny_recipe_data(), "seed": 2**32 - 1})


@pytest.mark.parametrize("value", [float("nan"), float("inf"), "nan", "-inf", "1e999"])
def test_non_finite_numbers_are_refused_in_lists_too(value):
    data = tiny_recipe_data()
    data["data"]["source"] = {"name": "linear_gaussian", "place_mean": [0.1, value]}
    data["data"]["target"] = {"name": "linear_gaussian", "domain": 1}
    assert "data.source.place_mean[1]" in _error(data)  # a NaN passed every bound before


def test_booleans_are_not_the_numbers_of_a_literal():
    @dataclass
    class Config:
        n: Literal[1, 2] = 1

    with pytest.raises(RecipeError, match="n: True is not accepted"):
        build(Config, {"n": True}, "", "r.yaml")
    with pytest.raises(RecipeError, match="n: 1.0 is not accepted"):
        build(Config, {"n": 1.0}, "", "r.yaml")
    assert build(Config, {"n": 2}).n == 2


@pytest.mark.parametrize("value", [_deep_list(10_000), _alias_bomb(), _self_list(), _self_dict()],
                         ids=["10,000 nested lists", "alias bomb", "a list holding itself", "a mapping holding itself"])
def test_deep_shared_and_self_holding_values_are_one_line(value):
    data = tiny_recipe_data()
    data["method"]["ngf"] = value  # a repr of these was a RecursionError, a crash or minutes and gigabytes
    t0 = time.perf_counter()
    msg = _error(data)
    assert time.perf_counter() - t0 < 2 and "method.ngf" in msg and len(msg) < 400


@pytest.mark.parametrize("key", ["a\nb", "x" * 300, "", 1, None])
def test_an_odd_key_is_one_line_in_the_key_path(key):
    data = tiny_recipe_data()
    data["train"][key] = 1
    msg = _error(data)
    # the message lists train's keys; what it says of the odd key itself stays short
    listed = len(", ".join(f.name for f in dataclasses.fields(TrainConfig)))
    assert "unknown key" in msg and "\n" not in msg and len(msg) < listed + 250


def test_options_of_a_plugin_that_takes_none_are_listed_whatever_their_keys():
    data = tiny_recipe_data()
    data["losses"]["cycle"] = {1: 2, "x": 3}  # sorting int and str keys was a TypeError
    assert "takes no options, got 'x', 1" in _error(data)


def test_an_unknown_plugin_name_that_is_no_name_is_one_line():
    for name in ["a\nb", "x" * 5000, " "]:
        msg = _error(_tiny("method", name=name))
        assert "method.name" in msg and "unknown method" in msg and len(msg) < 300


def test_a_place_descriptor_error_names_the_recipe_file():
    data = read_recipe_file(ROOT / "recipes" / "place_embedded.yaml")
    data["task"]["descriptor"] = "densevlad"
    msg = _error(data, source="place.yaml")  # resolve_descriptor's RecipeError had no file
    assert msg.startswith("place.yaml: task.descriptor: ")


def test_huge_n_layers_d_is_refused_in_one_clear_line():
    for n in (10**5, 2**31, 2**62):  # 3 * 2**n is never formed: the check compares n with the sides' bit length
        msg = _error(_tiny("method", n_layers_d=n))
        assert "n_layers_d" in msg and "digits" not in msg
