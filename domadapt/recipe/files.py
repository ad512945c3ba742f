"""Reading recipe files: a hardened YAML reader, dotted overrides (``--set``), loading and dumping."""

from __future__ import annotations

import copy
import os
from pathlib import Path
from typing import Any

import yaml

from ..config import MAX_DEPTH, MAX_VALUES, check_plain_data, show
from ..errors import RecipeError
from .resolve import parse_recipe
from .schema import Recipe


class _Loader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that turns every problem of the text into a ``yaml.YAMLError`` with a line and column:
    nesting deeper than plain recipe data ever is, merges (``<<``) that include themselves or grow past
    ``MAX_VALUES`` keys, a key given twice in one mapping, and a value that cannot be built (a date that does not
    exist, an integer of thousands of digits)."""

    def __init__(self, stream: str):
        super().__init__(stream)
        self._depth = 0
        self._flattening: set[int] = set()
        self._flat: set[int] = set()

    def compose_node(self, parent, index):
        self._depth += 1
        try:
            if self._depth > MAX_DEPTH + 1:
                raise yaml.composer.ComposerError(None, None, f"nested more than {MAX_DEPTH} levels deep",
                                                  self.peek_event().start_mark)
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def flatten_mapping(self, node):
        if id(node) in self._flattening:
            raise yaml.constructor.ConstructorError(None, None, "a merge (<<) that includes its own mapping",
                                                    node.start_mark)
        if id(node) in self._flat:  # merged into another mapping before: checked, and holds merged keys now
            return
        self._flat.add(id(node))
        seen: dict[tuple[str, str], Any] = {}
        for key_node, _ in node.value:
            if isinstance(key_node, yaml.ScalarNode) and key_node.tag != "tag:yaml.org,2002:merge":
                first = seen.setdefault((key_node.tag, key_node.value), key_node)
                if first is not key_node:
                    raise yaml.constructor.ConstructorError(
                        None, None, f"key {show(key_node.value)} appears twice in one mapping (first at line "
                                    f"{first.start_mark.line + 1})", key_node.start_mark)
        self._flattening.add(id(node))
        try:
            super().flatten_mapping(node)
        finally:
            self._flattening.discard(id(node))
        if len(node.value) > MAX_VALUES:
            raise yaml.constructor.ConstructorError(None, None, f"merges (<<) to more than {MAX_VALUES} keys",
                                                    node.start_mark)

    def construct_object(self, node, deep=False):
        try:
            return super().construct_object(node, deep)
        except yaml.YAMLError:
            raise
        except Exception as exc:  # noqa: BLE001 - any failure to build a value of the text is the text's
            kind = str(node.tag).rsplit(":", 1)[-1]
            value = node.value if isinstance(node, yaml.ScalarNode) else "..."
            reason = " ".join(str(exc).split())[:200]
            raise yaml.constructor.ConstructorError(None, None, f"cannot read {show(value)} as {kind}: {reason}",
                                                    node.start_mark) from None


def _load_yaml(text: str) -> Any:
    loader = _Loader(text)
    try:
        return loader.get_single_data()
    finally:
        loader.dispose()


def _yaml_problem(exc: Exception, text: str) -> tuple[str, str]:
    """Where in the text (`` at line L, column C`` or nothing) and what is wrong, each on one line."""
    if isinstance(exc, yaml.reader.ReaderError):
        pos = exc.position
        line, column = text.count("\n", 0, pos) + 1, pos - (text.rfind("\n", 0, pos) + 1) + 1
        char = exc.character if isinstance(exc.character, int) else ord(exc.character or "\0")
        return f" at line {line}, column {column}", f"character U+{char:04X} is not allowed ({exc.reason})"
    if isinstance(exc, yaml.MarkedYAMLError):
        mark = exc.problem_mark or exc.context_mark
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        what = " ".join(part for part in (exc.context, exc.problem) if part) or str(exc)
        return where, " ".join(what.split())
    if isinstance(exc, yaml.YAMLError):
        return "", " ".join(str(exc).split())
    return "", " ".join(f"{type(exc).__name__}: {exc}".split())[:300]


def _parse_value(text: str) -> Any:
    try:
        return _load_yaml(text)
    except Exception:  # noqa: BLE001 - a value that is not YAML is the text itself
        return text


def apply_overrides(data: dict[str, Any], overrides: list[str], origin: str = "--set") -> dict[str, Any]:
    """Apply ``key.path=value`` overrides (values parsed as YAML) to a copy of plain recipe data.

    Raises:
        RecipeError: when an override is not of the form ``key=value`` or walks through a non-mapping.
    """
    data = copy.deepcopy(data)
    for item in overrides:
        if "=" not in item:
            raise RecipeError(f"override {show(item)} is not of the form key.path=value", "", origin)
        key, text = item.split("=", 1)
        parts = key.strip().split(".")
        if not all(parts):
            raise RecipeError(f"override {show(item)} has an empty key", "", origin)
        node = data
        for i, part in enumerate(parts[:-1]):
            child = node.get(part)
            if child is None:
                child = node[part] = {}
            if not isinstance(child, dict):
                raise RecipeError(f"cannot set {show(key)}: {'.'.join(parts[:i + 1])} is {show(child)}, not a mapping",
                                  key, origin)
            node = child
        node[parts[-1]] = _parse_value(text)
    return data


# A recipe or study file is a small text file; a larger one is read no further (a device, a wrong file).
MAX_FILE_BYTES = 16 << 20

_MAGIC = ((b"\xff\xfe\x00\x00", "UTF-32 text"), (b"\x00\x00\xfe\xff", "UTF-32 text"), (b"\xff\xfe", "UTF-16 text"),
          (b"\xfe\xff", "UTF-16 text"), (b"\x89PNG", "a PNG image"), (b"\xff\xd8\xff", "a JPEG image"),
          (b"\x1f\x8b", "gzip data"), (b"PK\x03\x04", "a zip archive"))


def _decode(raw: bytes, src: str) -> str:
    """``raw`` as text, or a RecipeError saying that the file is not UTF-8 text and where the first bad byte is."""
    looks = next((f" (it looks like {what}{'; save it as UTF-8' if 'text' in what else ''})"
                  for magic, what in _MAGIC if raw.startswith(magic)), "")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise RecipeError(f"not a UTF-8 text (YAML) file{looks}: byte 0x{raw[exc.start]:02x} at byte offset "
                          f"{exc.start} is not UTF-8", "", src) from None
    nul = raw.find(b"\0")
    if nul >= 0:
        raise RecipeError(f"not a UTF-8 text (YAML) file{looks}: a NUL byte at byte offset {nul}", "", src)
    return text


def read_recipe_file(path: str | Path, what: str = "recipe") -> dict[str, Any]:
    """Read a recipe file (or another YAML file of domadapt's, a study: ``what``) into plain data.

    Raises:
        RecipeError: naming the file, in one line, when it is missing or unreadable, not UTF-8 text, not YAML
            (with the line and column), nested too deeply, or not a mapping.
    """
    path = Path(path)
    src = str(path)
    try:
        with path.open("rb") as f:
            size = os.fstat(f.fileno()).st_size  # a device or a pipe says 0: read it up to the limit
            raw = b"" if size > MAX_FILE_BYTES else f.read(size + 1 if size else MAX_FILE_BYTES + 1)
    except (OSError, ValueError) as exc:  # ValueError: a path with a NUL character
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise RecipeError(f"cannot read {what}: {reason}", "", src) from None
    if size > MAX_FILE_BYTES or len(raw) > MAX_FILE_BYTES:
        raise RecipeError(f"larger than {MAX_FILE_BYTES >> 20} MiB; a {what} file is a small YAML text file", "", src)
    text = _decode(raw, src)
    try:
        data = _load_yaml(text)
    except Exception as exc:  # noqa: BLE001 - whatever the text is, it is one error naming the file
        where, problem = _yaml_problem(exc, text)
        raise RecipeError(f"not valid YAML{where}: {problem}", "", src) from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise RecipeError(f"a {what} must be a mapping, got {type(data).__name__}", "", src)
    check_plain_data(data, "", src)
    return data


def load_recipe(path: str | Path, overrides: list[str] | None = None) -> Recipe:
    """Read, override and validate a recipe file."""
    data = apply_overrides(read_recipe_file(path), overrides or [])
    return parse_recipe(data, origin=str(path))


def dump_recipe(recipe: Recipe) -> str:
    """The resolved recipe as YAML: every default filled in, loadable again with :func:`load_recipe`."""
    return yaml.safe_dump(recipe.to_dict(), sort_keys=False)
