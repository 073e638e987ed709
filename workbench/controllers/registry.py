"""Controllers by name: the built-in ones and plug-ins from a user's file.

The declarations only: importing this module imports no sympy (each law's expressions are
loaded when first needed). Built-in: ``passive``, ``adaptive``, ``adaptive-nocomp`` (the
paper's three cases, :mod:`workbench.controllers.adaptive`), ``skyhook``
(:mod:`workbench.controllers.skyhook`), ``lqr`` and ``lqr-predictor``
(:mod:`workbench.controllers.lqr`). A plug-in is named ``PATH.py:NAME``: the Python file
``PATH.py`` is run as a module (it is the user's own code, trusted as such) and its
attribute ``NAME`` must be a :class:`~workbench.controllers.controller.Controller`.

Examples
--------
>>> get_controller("adaptive").label
'Adaptive, with delay compensation'
>>> get_controller("pid")  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
ValueError: controller must be one of 'passive', ... or PATH.py:NAME (got 'pid')
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

from workbench.controllers.adaptive import ADAPTIVE, ADAPTIVE_NOCOMP, PASSIVE
from workbench.controllers.controller import Controller
from workbench.controllers.lqr import LQR, LQR_PREDICTOR
from workbench.controllers.skyhook import SKYHOOK

__all__ = ["CONTROLLERS", "Controller", "get_controller", "load_plugin"]

#: The built-in controllers, by command-line name.
CONTROLLERS: dict[str, Controller] = {
    c.name: c for c in (PASSIVE, ADAPTIVE, ADAPTIVE_NOCOMP, SKYHOOK, LQR, LQR_PREDICTOR)}

_plugins: dict[tuple[str, str, int], Controller] = {}


def load_plugin(spec: str) -> Controller:
    """The Controller ``NAME`` of the file ``PATH.py`` named by ``spec = "PATH.py:NAME"``.

    The file is loaded once per path and modification time (a second call returns the
    same object, so compiled forms are reused). Every failure is a ``ValueError`` naming
    the file and what is missing.
    """
    path_text, _, name = spec.rpartition(":")
    if not path_text.endswith(".py") or not name.isidentifier():
        raise ValueError(f"controller plug-in must be PATH.py:NAME with NAME a Python "
                         f"identifier (got {spec!r})")
    path = Path(path_text).expanduser()
    if not path.is_file():
        raise ValueError(f"controller plug-in {path_text}: no such file")
    resolved = path.resolve()
    key = (str(resolved), name, resolved.stat().st_mtime_ns)
    if key in _plugins:
        return _plugins[key]
    module_name = f"workbench_plugin_{abs(hash(str(resolved))):x}"
    loader_spec = importlib.util.spec_from_file_location(module_name, resolved)
    if loader_spec is None or loader_spec.loader is None:
        raise ValueError(f"controller plug-in {path_text}: cannot be loaded as Python")
    module = importlib.util.module_from_spec(loader_spec)
    sys.modules[module_name] = module  # dataclasses of the file look their module up
    try:
        loader_spec.loader.exec_module(module)
    except (Exception, SystemExit) as exc:  # the user's file failed: say where, in one line
        del sys.modules[module_name]
        first = (str(exc).splitlines() or [""])[0]
        raise ValueError(f"controller plug-in {path_text}: running it raised "
                         f"{type(exc).__name__}: {first}") from exc
    if not hasattr(module, name):
        found = sorted(k for k, v in vars(module).items() if isinstance(v, Controller))
        hint = f" (it defines {', '.join(found)})" if found else " (it defines no Controller)"
        raise ValueError(f"controller plug-in {path_text}: no attribute {name!r}{hint}")
    controller = getattr(module, name)
    if not isinstance(controller, Controller):
        raise ValueError(f"controller plug-in {path_text}: {name} is a "
                         f"{type(controller).__name__}, not a "
                         "workbench.controllers.controller.Controller")
    try:
        controller.default_parameters()
    except ValueError as exc:
        raise ValueError(f"controller plug-in {path_text}: {exc}") from exc
    _plugins[key] = controller
    return controller


def get_controller(name: str | Controller) -> Controller:
    """The controller called ``name``: built-in, or a plug-in ``PATH.py:NAME``
    (a :class:`Controller` is returned as is)."""
    if isinstance(name, Controller):
        return name
    if isinstance(name, str) and name in CONTROLLERS:
        return CONTROLLERS[name]
    if isinstance(name, str) and ".py:" in name:
        return load_plugin(name)
    allowed = ", ".join(repr(n) for n in CONTROLLERS)
    raise ValueError(f"controller must be one of {allowed} or PATH.py:NAME (got {name!r})")
