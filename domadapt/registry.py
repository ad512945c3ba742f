"""The plugin registry of domadapt: methods, losses, datasets and tasks found through entry points.

Every extension point is an entry-point group (see :data:`GROUPS`). domadapt's own built-ins are declared in its
``pyproject.toml`` exactly like a third-party package declares its plugins, so nothing is special-cased.

Scanning a group only reads entry-point metadata; a plugin module is imported when its name is first loaded or
created. Scans are cached per group until :func:`refresh`. Setting ``DOMADAPT_NO_PLUGIN_AUTOLOAD=1`` hides every
entry point, leaving only names registered in-process with :func:`register` or the ``register_*`` decorators.

A name claimed by two distributions in one group is a conflict: listing the group or asking for that name raises
:class:`~domadapt.errors.PluginError`, while :func:`scan`, :func:`describe` and :func:`check_all` report it without
raising (for the ``domadapt plugins`` command).
"""

from __future__ import annotations

import fnmatch
import functools
import importlib.metadata
import inspect
import os
from dataclasses import dataclass, replace
from typing import Any, Callable, Iterator, TypeVar

import entrypoints

from domadapt.errors import PluginError

GROUPS: dict[str, str] = {
    "methods": "domadapt.methods",
    "losses": "domadapt.losses",
    "datasets": "domadapt.datasets",
    "tasks": "domadapt.tasks",
    "descriptors": "domadapt.descriptors",
    "heads": "domadapt.heads",
    "transforms": "domadapt.transforms",
}
AUTOLOAD_ENV = "DOMADAPT_NO_PLUGIN_AUTOLOAD"
LOCAL = "<local>"
UNKNOWN_DISTRIBUTION = "<unknown distribution>"
_SINGULAR = {"methods": "method", "losses": "loss", "datasets": "dataset", "tasks": "task",
             "descriptors": "descriptor", "heads": "head", "transforms": "transform"}
T = TypeVar("T")


@dataclass
class PluginRecord:
    """One plugin as seen by the registry.

    Attributes:
        group: the entry-point group (``"domadapt.losses"``).
        name: the plugin name within the group.
        distribution: the distribution that declares it, ``"<local>"`` for in-process registrations.
        value: the target (``"pkg.module:Object"``).
        error: ``"ExceptionType: message"`` when loading failed (or the conflict message), else ``None``.
    """

    group: str
    name: str
    distribution: str
    value: str
    error: str | None = None


@dataclass
class ScanReport:
    """What one group holds, conflicts included, without raising for them.

    Attributes:
        group: the entry-point group scanned.
        records: every claim, sorted by name then distribution (failed loads carry their error).
        conflicts: name -> the records of the distributions that claim it, for names claimed more than once.
        autoload: whether entry points were scanned (``False`` when ``DOMADAPT_NO_PLUGIN_AUTOLOAD`` is set).
    """

    group: str
    records: list[PluginRecord]
    conflicts: dict[str, list[PluginRecord]]
    autoload: bool

    def messages(self) -> list[str]:
        """Returns one readable line per conflicting name, sorted by name."""
        return [_conflict_message(self.group, n, rs) for n, rs in sorted(self.conflicts.items())]


@dataclass
class _Entry:
    record: PluginRecord
    loader: Callable[[], Any]


_scanned: dict[str, list[_Entry]] = {}
_local: dict[str, dict[str, _Entry]] = {group: {} for group in GROUPS.values()}
_loaded: dict[tuple[str, str], Any] = {}
_broken: dict[tuple[str, str], PluginRecord] = {}


def _iter_entry_points(group: str) -> Iterator[Any]:
    """Yields the entry points of ``group`` declared by the distributions on ``sys.path``.

    This is the only function that touches discovery; tests replace it. Items are ``entrypoints.EntryPoint``
    objects; replacements may also yield ``(name, distribution_name, loader)`` tuples.
    """
    yield from entrypoints.get_group_all(group)


def autoload_enabled() -> bool:
    """Returns whether entry points are scanned, i.e. ``DOMADAPT_NO_PLUGIN_AUTOLOAD`` is not set to 1/true/yes/on."""
    return os.environ.get(AUTOLOAD_ENV, "").strip().lower() not in {"1", "true", "yes", "on"}


def refresh(registrations: bool = False) -> None:
    """Forgets cached scans, loaded plugins and failures, so the next lookup scans again.

    Args:
        registrations: also drop every in-process registration (for tests).
    """
    _scanned.clear()
    _loaded.clear()
    _broken.clear()
    if registrations:
        for names in _local.values():
            names.clear()


def _group(kind: str) -> str:
    if kind in GROUPS:
        return GROUPS[kind]
    if kind in GROUPS.values():
        return kind
    raise PluginError(f"unknown plugin kind {kind!r}; expected one of: {', '.join(sorted(GROUPS))}")


def _singular(group: str) -> str:
    return next(_SINGULAR[k] for k, g in GROUPS.items() if g == group)


def _describe_obj(obj: Any) -> str:
    module = getattr(obj, "__module__", None)
    qualname = getattr(obj, "__qualname__", None) or type(obj).__qualname__
    return f"{module}:{qualname}" if module else repr(obj)


@functools.lru_cache(maxsize=None)
def _project_name(distribution: str) -> str:
    """The name a distribution was published under (``domadapt-digits``), where ``entrypoints`` reports the
    normalised name of its metadata folder (``domadapt_digits``); unchanged when no metadata is found."""
    try:
        return importlib.metadata.distribution(distribution).metadata["Name"] or distribution
    except (importlib.metadata.PackageNotFoundError, ValueError, KeyError):
        return distribution


def _to_entry(group: str, item: Any) -> _Entry:
    if isinstance(item, tuple):
        name, distribution, loader = item
        load = loader.load if hasattr(loader, "load") else loader
        value = getattr(loader, "value", None) or _describe_obj(loader)
    else:
        name, load = item.name, item.load
        distro = getattr(item, "distro", None) or getattr(item, "dist", None)
        distribution = getattr(distro, "name", None)
        distribution = _project_name(distribution) if distribution else None
        module, obj_name = getattr(item, "module_name", None), getattr(item, "object_name", None)
        value = f"{module}:{obj_name}" if module and obj_name else module or str(getattr(item, "value", item))
    return _Entry(PluginRecord(group, str(name), distribution or UNKNOWN_DISTRIBUTION, value), load)


def _entries(group: str) -> list[_Entry]:
    found: list[_Entry] = []
    if autoload_enabled():
        if group not in _scanned:
            try:
                _scanned[group] = [_to_entry(group, item) for item in _iter_entry_points(group)]
            except Exception as exc:
                raise PluginError(
                    f"scanning entry-point group {group} failed: {type(exc).__name__}: {exc}", group=group
                ) from exc
        found.extend(_scanned[group])
    found.extend(_local[group].values())
    return found


def _index(group: str) -> tuple[dict[str, _Entry], dict[str, list[PluginRecord]]]:
    """Returns (name -> entry for names claimed once, name -> records for conflicting names)."""
    claims: dict[str, list[_Entry]] = {}
    for entry in _entries(group):
        same = claims.setdefault(entry.record.name, [])
        r = entry.record
        if not any(e.record.distribution == r.distribution and e.record.value == r.value for e in same):
            same.append(entry)
    unique = {name: es[0] for name, es in claims.items() if len(es) == 1}
    conflicts = {name: [e.record for e in es] for name, es in claims.items() if len(es) > 1}
    return unique, conflicts


def _conflict_message(group: str, name: str, records: list[PluginRecord]) -> str:
    claims = ", ".join(f"{r.distribution!r} ({r.value})" for r in records)
    return (
        f"plugin name {name!r} in group {group} is claimed by more than one distribution: {claims}; "
        "uninstall or rename one of them"
    )


def _resolve(group: str, name: str) -> _Entry:
    unique, conflicts = _index(group)
    if name in conflicts:
        raise PluginError(_conflict_message(group, name, conflicts[name]), group=group, name=name)
    if name not in unique:
        available = ", ".join(sorted(set(unique) | set(conflicts))) or "(none)"
        hint = "" if autoload_enabled() else f" (entry points are not scanned because {AUTOLOAD_ENV} is set)"
        raise PluginError(
            f"unknown {_singular(group)} {name!r}; available: {available}{hint}", group=group, name=name
        )
    return unique[name]


def _failure(record: PluginRecord) -> PluginError:
    return PluginError(
        f"plugin {record.name!r} in group {record.group} from distribution {record.distribution!r} "
        f"failed to import: {record.error}",
        group=record.group,
        name=record.name,
    )


def register(kind: str, name: str, obj: T, distribution: str = LOCAL) -> T:
    """Registers ``obj`` under ``name`` in-process; it is seen even when autoloading is off.

    Registering a name again from the same distribution replaces it. A name that an entry point of another
    distribution also declares is a conflict, reported like any other.

    Args:
        kind: one of ``"methods"``, ``"losses"``, ``"datasets"``, ``"tasks"``.
        name: the plugin name.
        obj: the class, factory or object that :func:`load` returns.
        distribution: who registers it, ``"<local>"`` by default.

    Returns:
        ``obj`` unchanged.

    Raises:
        PluginError: for an unknown kind, an empty name, or a name registered in-process by another distribution.
    """
    group = _group(kind)
    if not isinstance(name, str) or not name.strip():
        raise PluginError(f"plugin name must be a non-empty string, got {name!r}", group=group)
    record = PluginRecord(group, name, distribution, _describe_obj(obj))
    previous = _local[group].get(name)
    if previous is not None and previous.record.distribution != distribution:
        raise PluginError(_conflict_message(group, name, [previous.record, record]), group=group, name=name)
    _local[group][name] = _Entry(record, lambda: obj)
    _loaded.pop((group, name), None)
    _broken.pop((group, name), None)
    return obj


def register_method(name: str) -> Callable[[T], T]:
    """Returns a decorator that registers its target as method ``name`` (see :func:`register`)."""
    return lambda obj: register("methods", name, obj)


def register_loss(name: str) -> Callable[[T], T]:
    """Returns a decorator that registers its target as loss ``name`` (see :func:`register`)."""
    return lambda obj: register("losses", name, obj)


def register_dataset(name: str) -> Callable[[T], T]:
    """Returns a decorator that registers its target as dataset ``name`` (see :func:`register`)."""
    return lambda obj: register("datasets", name, obj)


def register_task(name: str) -> Callable[[T], T]:
    """Returns a decorator that registers its target as task ``name`` (see :func:`register`)."""
    return lambda obj: register("tasks", name, obj)


def list_names(kind: str, pattern: str | None = None) -> list[str]:
    """Returns the sorted plugin names of ``kind``, without importing any plugin.

    Args:
        kind: one of ``"methods"``, ``"losses"``, ``"datasets"``, ``"tasks"``.
        pattern: an optional fnmatch pattern (``"ssim*"``) the names must match.

    Raises:
        PluginError: for an unknown kind, or when two distributions claim one name in the group.
    """
    group = _group(kind)
    unique, conflicts = _index(group)
    if conflicts:
        first = min(conflicts)
        message = "; ".join(_conflict_message(group, n, rs) for n, rs in sorted(conflicts.items()))
        raise PluginError(message, group=group, name=first)
    return [n for n in sorted(unique) if pattern is None or fnmatch.fnmatchcase(n, pattern)]


def load(kind: str, name: str) -> Any:
    """Imports (once) and returns the object that plugin ``name`` of ``kind`` points to.

    Raises:
        PluginError: for an unknown kind or name, a conflicting name, or a plugin that fails to import; the
            failure names the distribution and the error and is remembered in :func:`broken`.
    """
    group = _group(kind)
    entry = _resolve(group, name)
    key = (group, name)
    if key in _loaded:
        return _loaded[key]
    if key in _broken:
        raise _failure(_broken[key])
    try:
        obj = entry.loader()
    except Exception as exc:
        _broken[key] = replace(entry.record, error=f"{type(exc).__name__}: {exc}")
        raise _failure(_broken[key]) from exc
    _loaded[key] = obj
    return obj


def create(kind: str, name: str, **cfg: Any) -> Any:
    """Loads plugin ``name`` of ``kind`` and calls it with ``cfg`` as keyword arguments.

    Raises:
        PluginError: as :func:`load` does, when the plugin is not callable, or when it does not accept ``cfg``
            (the message lists the options it accepts).
    """
    group = _group(kind)
    obj = load(kind, name)
    what = f"{_singular(group)} {name!r}"
    if not callable(obj):
        raise PluginError(f"{what} is a {type(obj).__name__} instance, not callable; use load() to get it", group, name)
    try:
        signature = inspect.signature(obj)
    except (TypeError, ValueError):
        signature = None
    if signature is not None:
        try:
            signature.bind(**cfg)
        except TypeError as exc:
            kinds = (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)
            accepted = ", ".join(p.name for p in signature.parameters.values() if p.kind in kinds) or "(none)"
            raise PluginError(
                f"cannot create {what} with options {sorted(cfg)}: {exc}; accepted options: {accepted}", group, name
            ) from exc
    return obj(**cfg)


def distribution_of(kind: str, name: str) -> str:
    """Returns the distribution that declares plugin ``name`` of ``kind`` (``"<local>"`` if registered in-process)."""
    return _resolve(_group(kind), name).record.distribution


def scan(kind: str) -> ScanReport:
    """Returns a :class:`ScanReport` of the group of ``kind``; conflicts are reported, not raised."""
    group = _group(kind)
    unique, conflicts = _index(group)
    records = [e.record for e in unique.values()] + [r for rs in conflicts.values() for r in rs]
    records = [_broken.get((r.group, r.name), r) if r.name in unique else r for r in records]
    return ScanReport(group, sorted(records, key=lambda r: (r.name, r.distribution)), conflicts, autoload_enabled())


def describe() -> dict[str, list[tuple[str, str]]]:
    """Returns, for every group, the sorted ``(name, distribution)`` pairs (a conflicting name appears per claim)."""
    return {group: [(r.name, r.distribution) for r in scan(kind).records] for kind, group in GROUPS.items()}


def broken(kind: str | None = None) -> list[PluginRecord]:
    """Returns the plugins (of ``kind``, or of every group) that failed to import so far, with their errors."""
    group = None if kind is None else _group(kind)
    return sorted((r for r in _broken.values() if group in (None, r.group)), key=lambda r: (r.group, r.name))


def check_all(kind: str | None = None) -> tuple[list[PluginRecord], list[PluginRecord]]:
    """Tries to load every plugin (of ``kind``, or of every group).

    Returns:
        ``(ok, bad)``: the records that loaded, and the records that failed to import or whose name is claimed by
        several distributions (``error`` holds the reason).
    """
    ok: list[PluginRecord] = []
    bad: list[PluginRecord] = []
    for k in [kind] if kind is not None else list(GROUPS):
        report = scan(k)
        for name, records in sorted(report.conflicts.items()):
            bad.extend(replace(r, error=_conflict_message(report.group, name, records)) for r in records)
        for name in sorted({r.name for r in report.records} - set(report.conflicts)):
            try:
                load(k, name)
            except PluginError as exc:
                record = _broken.get((report.group, name))
                bad.append(record or replace(_resolve(report.group, name).record, error=str(exc)))
            else:
                ok.append(_resolve(report.group, name).record)
    return ok, bad


def list_methods(pattern: str | None = None) -> list[str]:
    """Returns the sorted method names matching ``pattern`` (see :func:`list_names`)."""
    return list_names("methods", pattern)


def list_losses(pattern: str | None = None) -> list[str]:
    """Returns the sorted loss names matching ``pattern`` (see :func:`list_names`)."""
    return list_names("losses", pattern)


def list_datasets(pattern: str | None = None) -> list[str]:
    """Returns the sorted dataset names matching ``pattern`` (see :func:`list_names`)."""
    return list_names("datasets", pattern)


def list_tasks(pattern: str | None = None) -> list[str]:
    """Returns the sorted task names matching ``pattern`` (see :func:`list_names`)."""
    return list_names("tasks", pattern)


def get_method(name: str) -> Any:
    """Returns the loaded method ``name`` (see :func:`load`)."""
    return load("methods", name)


def get_loss(name: str) -> Any:
    """Returns the loaded loss ``name`` (see :func:`load`)."""
    return load("losses", name)


def get_dataset(name: str) -> Any:
    """Returns the loaded dataset ``name`` (see :func:`load`)."""
    return load("datasets", name)


def get_task(name: str) -> Any:
    """Returns the loaded task ``name`` (see :func:`load`)."""
    return load("tasks", name)


def create_method(name: str, **cfg: Any) -> Any:
    """Creates method ``name`` with ``cfg`` (see :func:`create`)."""
    return create("methods", name, **cfg)


def create_loss(name: str, **cfg: Any) -> Any:
    """Creates loss ``name`` with ``cfg`` (see :func:`create`)."""
    return create("losses", name, **cfg)


def create_dataset(name: str, **cfg: Any) -> Any:
    """Creates dataset ``name`` with ``cfg`` (see :func:`create`)."""
    return create("datasets", name, **cfg)


def create_task(name: str, **cfg: Any) -> Any:
    """Creates task ``name`` with ``cfg`` (see :func:`create`)."""
    return create("tasks", name, **cfg)
