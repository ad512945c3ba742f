"""domadapt's pytest plugin (entry point ``pytest11``), loaded by pytest wherever domadapt is installed.

Fixtures for a plugin package's own tests:

* ``domadapt_kit``: the conformance checks with pytest's temporary folder as their work folder —
  ``domadapt_kit.check_loss("tv_smooth")``, ``domadapt_kit.check_dataset("my_source", {"root": ...})``; each
  returns a :class:`~domadapt.testing.ConformanceResult` and fails the test with a
  :class:`~domadapt.testing.ConformanceError` naming the broken contract;
* ``tiny_recipe``: the plain data of a tiny recipe (:func:`domadapt.testing.tiny_recipe_data`), a fresh copy per
  test, to change and pass to ``domadapt.recipe.parse_recipe`` and ``domadapt.api.fit``;
* ``fresh_registry``: the installed plugins discovered afresh, before and after the test (for tests that register
  classes with ``domadapt.plugin.temporary`` or switch autoload off).

Nothing is imported from torch until a fixture is used, so the plugin costs a pytest run that does not use it
nothing. ``pytest -p no:domadapt`` switches it off.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any

import pytest


class Kit:
    """The conformance checks bound to a work folder: ``check_method``, ``check_loss``, ``check_dataset``,
    ``check_task``, ``check_transform`` take the arguments of the functions of :mod:`domadapt.testing` but
    ``workdir``; each check gets a folder of its own under ``workdir``."""

    def __init__(self, workdir: Path):
        self.workdir = Path(workdir)
        self._count = 0

    def __getattr__(self, item: str) -> Any:
        from . import conformance

        if not item.startswith("check_") or item not in conformance.__all__:
            raise AttributeError(item)
        self._count += 1
        return functools.partial(getattr(conformance, item), workdir=self.workdir / f"{item}-{self._count}")


@pytest.fixture
def domadapt_kit(tmp_path: Path) -> Kit:
    """The conformance checks, working under pytest's ``tmp_path``."""
    return Kit(tmp_path / "domadapt-kit")


@pytest.fixture
def tiny_recipe() -> dict[str, Any]:
    """Plain data of a tiny MDI recipe on generated shapes (a fresh copy)."""
    from . import tiny_recipe_data

    return tiny_recipe_data()


@pytest.fixture
def fresh_registry(monkeypatch: pytest.MonkeyPatch):
    """The installed plugins, discovered afresh around the test, with autoload on."""
    from .. import registry

    monkeypatch.delenv(registry.AUTOLOAD_ENV, raising=False)
    registry.refresh()
    yield registry
    registry.refresh()
