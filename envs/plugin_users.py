"""Users from the user's own code: a class in a Python file with ``command(decision)``.

``load_plugin_user(path, class_name, args)`` imports ``path`` as a module of its own, builds
``class_name(**args)`` and wraps it in a :class:`PluginUser`, which asks it at every decision
(an :class:`envs.users.Decision`) and passes its answer (an :mod:`envs.user_commands` command or
``None``) on like any simulated user's. Every way a plugin can go wrong is a
:class:`PluginError` whose message names the plugin's file and line: a missing file, an
error while importing it, a missing class, a class without ``command``, a constructor or a
``command`` call that raises, a ``command`` that returns something that is not a command.
The error is raised where it happens and nothing catches it on the way, so the records a
run has already written (the command log's lines are fsync'ed one by one) stay as they are.
"""

from __future__ import annotations

import hashlib
import importlib.util
import inspect
import sys
import traceback
from collections.abc import Mapping
from pathlib import Path
from types import ModuleType, TracebackType
from typing import Any, get_args

from envs.user_commands import Command
from envs.users import Decision


class PluginError(ValueError):
    """A plugin user that cannot be loaded or that failed; the message names file and line."""


_COMMAND_TYPES = get_args(Command)


def _line_in(path: Path, tb: TracebackType | None, fallback: int | None = None) -> str:
    """``path:line`` of the innermost frame of ``tb`` in ``path`` (the plugin's own line)."""
    line = fallback
    for frame in traceback.extract_tb(tb):
        if Path(frame.filename).resolve() == path:
            line = frame.lineno
    return f"{path}:{line}" if line else str(path)


def _describe(err: BaseException) -> str:
    return f"{type(err).__name__}: {err}"


def _import(path: Path) -> ModuleType:
    """``path`` as a fresh module (named after its resolved path, so two plugins with the same
    file name never share a module)."""
    digest = hashlib.sha256(str(path).encode()).hexdigest()[:12]
    name = f"ugrl_plugin_{path.stem}_{digest}"
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        raise PluginError(f"{path}: not a Python file that can be imported")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses and pickling look the module up by name
    try:
        spec.loader.exec_module(module)
    except SyntaxError as err:
        sys.modules.pop(name, None)
        raise PluginError(f"{path}:{err.lineno}: cannot import the plugin: {err.msg}") from None
    except Exception as err:
        sys.modules.pop(name, None)
        where = _line_in(path, err.__traceback__)
        raise PluginError(f"{where}: importing the plugin raised {_describe(err)}") from None
    return module


class PluginUser:
    """A plugin's user object behind the :class:`envs.users.User` protocol: its exceptions and
    wrong answers become :class:`PluginError` naming the plugin's file and line."""

    def __init__(self, user: Any, path: Path, class_name: str, line: int | None) -> None:
        self.user = user
        self.path = path
        self.class_name = class_name
        self.line = line

    def command(self, decision: Decision) -> Command | None:
        try:
            answer = self.user.command(decision)
        except Exception as err:
            where = _line_in(self.path, err.__traceback__, self.line)
            raise PluginError(
                f"{where}: {self.class_name}.command raised {_describe(err)} at episode "
                f"{decision.episode}, decision {decision.step} ({decision.state}, proposed "
                f"{decision.proposed})"
            ) from None
        if answer is not None and not isinstance(answer, _COMMAND_TYPES):
            raise PluginError(
                f"{self.path}:{self.line}: {self.class_name}.command returned {answer!r}; "
                "expected an envs.user_commands command (Subgoal, ActionCommand, Discourage, "
                "Joystick) or None"
            )
        return answer


def load_plugin_user(
    path: str | Path, class_name: str, args: Mapping[str, Any] | None = None
) -> PluginUser:
    """Import ``path``, build ``class_name(**args)`` and check that it has ``command``.

    ``path`` is read relative to the working directory, as a map ``path`` in a config is.
    Raises :class:`PluginError` naming the file (and line) of what is wrong.
    """
    file = Path(path)
    if not file.is_file():
        raise PluginError(f"{file}: no such plugin file (user.path, read from {Path.cwd()})")
    file = file.resolve()
    module = _import(file)
    cls = getattr(module, class_name, None)
    if not inspect.isclass(cls):
        own = module.__name__
        classes = sorted(
            n for n, v in vars(module).items() if inspect.isclass(v) and v.__module__ == own
        )
        raise PluginError(
            f"{file}: defines no class {class_name!r} (user.class; classes there: "
            f"{', '.join(classes) or 'none'})"
        )
    try:
        line: int | None = inspect.getsourcelines(cls)[1]
    except (OSError, TypeError):
        line = None
    if not callable(getattr(cls, "command", None)):
        raise PluginError(
            f"{file}:{line}: class {class_name} has no method command(decision); a user answers "
            "each decision with a command or None"
        )
    try:
        user = cls(**dict(args or {}))
    except Exception as err:
        where = _line_in(file, err.__traceback__, line)
        raise PluginError(
            f"{where}: {class_name}(**user.args) raised {_describe(err)} "
            f"(args: {dict(args or {})!r})"
        ) from None
    return PluginUser(user, file, class_name, line)
