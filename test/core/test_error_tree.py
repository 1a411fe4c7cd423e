"""One error tree: every exception class defined in seca_ros derives from SecaError, and
the package catches no built-in exception where it means one of its own classes."""

from __future__ import annotations

import ast
import importlib
import inspect
import pkgutil
from pathlib import Path

import seca_ros
from seca_ros.errors import SecaError

PACKAGE = Path(seca_ros.__file__).parent


def _modules() -> list[str]:
    return [m.name for m in pkgutil.walk_packages([str(PACKAGE)], "seca_ros.")]


def test_every_exception_class_of_the_package_is_a_seca_error():
    found = {}
    for name in _modules():
        module = importlib.import_module(name)
        for cls_name, cls in inspect.getmembers(module, inspect.isclass):
            if cls.__module__ == name and issubclass(cls, BaseException):
                found[f"{name}.{cls_name}"] = cls
    # the classes the tree drawing in seca_ros/errors.py names, at least
    assert len(found) >= 18, sorted(found)
    # a signal's control flow (StartInterrupted) is a BaseException like KeyboardInterrupt,
    # not an error; every Exception of the package is one of ours
    outside = sorted(k for k, cls in found.items()
                     if issubclass(cls, Exception) and not issubclass(cls, SecaError))
    assert outside == []
    signals = sorted(k for k, cls in found.items() if not issubclass(cls, Exception))
    assert signals == ["seca_ros.nodes.runtime.StartInterrupted"]


def test_the_tree_drawing_names_every_class():
    doc = importlib.import_module("seca_ros.errors").__doc__
    for name in _modules():
        module = importlib.import_module(name)
        for cls_name, cls in inspect.getmembers(module, inspect.isclass):
            if cls.__module__ == name and issubclass(cls, SecaError):
                assert cls_name in doc, f"{name}.{cls_name} missing in errors.py's tree"


def test_no_handler_catches_a_builtin_standing_for_a_domain_error():
    """A handler of ValueError/LookupError/Exception whose comment names one of our
    classes (``except ValueError:  # CanConfigError``) catches the wrong thing."""
    ours = {c for c in dir(importlib.import_module("seca_ros.errors")) if c.endswith("Error")}
    bad = []
    for path in PACKAGE.rglob("*.py"):
        lines = path.read_text(encoding="utf-8").splitlines()
        for node in ast.walk(ast.parse("\n".join(lines))):
            if isinstance(node, ast.ExceptHandler) and isinstance(node.type, ast.Name) and \
                    node.type.id in {"ValueError", "LookupError", "Exception", "KeyError"}:
                line = lines[node.lineno - 1]
                comment = line.split("#", 1)[1] if "#" in line else ""
                if any(c in comment for c in ours):
                    bad.append(f"{path.relative_to(PACKAGE)}:{node.lineno}: {line.strip()}")
    assert bad == []
