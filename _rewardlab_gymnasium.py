"""Registers rewardlab's Gymnasium ids when ``gymnasium`` is imported, as its plugin loader did.

Gymnasium 0.26-0.29 called the ``gymnasium.envs`` entry points of every installed package when
it was imported; Gymnasium 1.0 removed that loader and 1.x reads no entry point, so without
help ``gymnasium.make("rewardlab/Arm-quadratic-v0")`` in a fresh interpreter finds no such id.
``rewardlab-gymnasium.pth`` (installed into site-packages beside the packages, see ``setup.py``)
imports this module when the interpreter starts. It imports nothing but the standard library
and puts one finder on ``sys.meta_path``; when ``gymnasium`` is first imported, the finder lets
Gymnasium's own import run to its end and then imports :mod:`bench.gymenv`, whose import
registers the ids. So an interpreter that never imports gymnasium pays for this module only, and
one that does pays for :mod:`bench.gymenv`'s import (numpy is gymnasium's already).

It is a top-level module, not part of :mod:`bench`, on purpose: importing ``bench`` at
interpreter start would fix which copy of it every later import gets (the installed one, even
when the interpreter runs in a checkout whose ``bench`` comes first on ``sys.path``).

A failure of the registration is a ``RuntimeWarning`` naming the error, never a failed
``import gymnasium``. ``REWARDLAB_GYMNASIUM_HOOK=0`` in the environment switches the hook off.
"""

from __future__ import annotations

import importlib.abc
import importlib.util
import os
import sys
import warnings
from typing import Any

OFF_VARIABLE = "REWARDLAB_GYMNASIUM_HOOK"


class _ThenImport(importlib.abc.Loader):
    """The target's own loader, followed by the import of ``then``."""

    def __init__(self, loader: Any, then: str) -> None:
        self._loader = loader
        self._then = then

    def create_module(self, spec: Any) -> Any:
        return self._loader.create_module(spec)

    def exec_module(self, module: Any) -> None:
        # The module keeps its own loader (importlib.resources and reloads ask it, not us).
        module.__loader__ = self._loader
        if getattr(module, "__spec__", None) is not None:
            module.__spec__.loader = self._loader
        self._loader.exec_module(module)
        try:
            importlib.import_module(self._then)
        except Exception as exc:  # noqa: BLE001 - the target imported; only the registration failed
            warnings.warn(f"rewardlab: {self._then} could not be imported after {module.__name__} "
                          f"({type(exc).__name__}: {exc}), so its Gymnasium ids are not "
                          f"registered; run 'python -c \"import {self._then}\"' to see why, or set "
                          f"{OFF_VARIABLE}=0 to switch this hook off", RuntimeWarning, stacklevel=2)


class AfterImport(importlib.abc.MetaPathFinder):
    """A one-shot finder: the first import of ``target`` is followed by the import of ``then``."""

    def __init__(self, target: str, then: str) -> None:
        self.target = target
        self.then = then

    def find_spec(self, name: str, path: Any = None, target: Any = None) -> Any:
        if name != self.target:
            return None
        self.remove()
        spec = importlib.util.find_spec(name)   # every other finder, as if we were not here
        if spec is None or spec.loader is None:
            return spec
        spec.loader = _ThenImport(spec.loader, self.then)
        return spec

    def remove(self) -> None:
        if self in sys.meta_path:
            sys.meta_path.remove(self)


def install(target: str = "gymnasium", then: str = "bench.gymenv") -> AfterImport | None:
    """Put the finder on ``sys.meta_path`` unless ``target`` is imported already or the hook is off."""
    if os.environ.get(OFF_VARIABLE, "1").strip() == "0":
        return None
    if target in sys.modules:
        return None
    finder = AfterImport(target, then)
    sys.meta_path.insert(0, finder)
    return finder


if __name__ != "__main__":
    try:
        install()
    except Exception:  # noqa: BLE001, S110 - an interpreter must start whatever happens here
        pass
