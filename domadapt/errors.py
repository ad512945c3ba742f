"""The error hierarchy of domadapt.

Every error a user can cause is a :class:`DomadaptError`. The CLI turns one into a single readable line and a
non-zero exit code; library users can catch the narrower classes.
"""

from __future__ import annotations

import warnings


class DomadaptDeprecationWarning(FutureWarning):
    """A renamed option, plugin, hook or attribute was used under its old name: it still works, and the message
    says the new name. The CLI prints it as one line (``deprecated: ...``)."""


def deprecated(message: str, stacklevel: int = 3) -> None:
    """Warns with :class:`DomadaptDeprecationWarning` (shown once per place in the code that triggers it)."""
    warnings.warn(message, DomadaptDeprecationWarning, stacklevel=stacklevel)


def renamed_attribute(module: str, namespace: dict, renamed: dict[str, str], name: str):
    """For a module's ``__getattr__``: the object now called ``renamed[name]``, with a deprecation message; any
    other missing name is an ``AttributeError`` as usual."""
    if name in renamed:
        deprecated(f"{module}.{name} is now {module}.{renamed[name]}")
        return namespace[renamed[name]]
    raise AttributeError(f"module {module!r} has no attribute {name!r}")


def adopt_renamed_hooks(cls: type, renamed: dict[str, str]) -> None:
    """For a plugin class that still defines a hook under its old name (``renamed``: old -> new), warns and makes
    it the hook under the new name; a class that defines the new name is left alone. For ``__init_subclass__``."""
    for old, new in renamed.items():
        if old in vars(cls) and new not in vars(cls):
            deprecated(f"{cls.__module__}.{cls.__qualname__}: the hook {old} is now {new}", stacklevel=4)
            setattr(cls, new, vars(cls)[old])


class DomadaptError(Exception):
    """Base class of every error domadapt raises on purpose."""


class RecipeError(DomadaptError):
    """A recipe is malformed: unknown key, wrong type, bad value, or an impossible pairing.

    Attributes:
        key_path: the dotted key path of the offending value (``"train.epochs"``), or ``""`` for the whole recipe.
        origin: where the recipe came from (a file path or ``"--set"``), when known.
    """

    def __init__(self, message: str, key_path: str = "", origin: str | None = None):
        self.key_path = key_path
        self.origin = origin
        self.message = message
        where = ""
        if origin and key_path:
            where = f"{origin}: {key_path}: "
        elif origin:
            where = f"{origin}: "
        elif key_path:
            where = f"{key_path}: "
        super().__init__(f"{where}{message}")

    @property
    def path(self) -> str:
        """Deprecated name of :attr:`key_path`."""
        deprecated("RecipeError.path is now RecipeError.key_path")
        return self.key_path

    @property
    def source(self) -> str | None:
        """Deprecated name of :attr:`origin`."""
        deprecated("RecipeError.source is now RecipeError.origin")
        return self.origin


class DataError(DomadaptError):
    """A dataset is missing, incomplete, or not in the layout it should be."""


class PluginError(DomadaptError):
    """A plugin is unknown, broken, or two distributions claim the same name.

    Attributes:
        group: the entry-point group (``"domadapt.losses"``).
        name: the plugin name involved, when there is one.
    """

    def __init__(self, message: str, group: str = "", name: str = ""):
        self.group = group
        self.name = name
        super().__init__(message)


class CheckpointError(DomadaptError):
    """A checkpoint is missing, unreadable, or does not match the run it is loaded into."""


class TrainingError(DomadaptError):
    """Training cannot go on (for example a loss became NaN or infinite)."""


class RunDirError(DomadaptError):
    """A run directory exists already, or does not hold what a command needs."""


class ResourceError(DomadaptError):
    """A run needs more of a resource (memory, disk) than the machine has."""


class SettingError(DomadaptError, ValueError):
    """An environment variable that domadapt reads holds a value it cannot use."""


class Interrupted(DomadaptError):
    """A run was stopped by a signal (SIGINT, SIGTERM) after writing its checkpoint.

    Attributes:
        signum: the signal's number; the CLI exits with ``128 + signum``, as a shell reports a killed process.
    """

    def __init__(self, message: str, signum: int):
        self.signum = signum
        super().__init__(message)
