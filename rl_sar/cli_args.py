"""Command lines generated from the frozen config dataclasses.

Every field of a config dataclass carries a one-line docstring (the string
literal right below it, as PEP 257 "attribute docstrings"). ``add_dataclass_args``
reads those strings with :mod:`ast`, so ``--help`` documents every knob and the
command line can never drift from the configs.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import functools
import inspect
import textwrap
import typing
from typing import Any


@functools.lru_cache(maxsize=None)
def field_docs(cls: type) -> dict[str, str]:
    """Map each field of dataclass ``cls`` to the docstring written below it."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if not dataclasses.is_dataclass(klass):
            continue
        try:
            source = textwrap.dedent(inspect.getsource(klass))
        except (OSError, TypeError):
            continue
        body = ast.parse(source).body[0].body  # type: ignore[attr-defined]
        for node, nxt in zip(body, body[1:]):
            if (
                isinstance(node, ast.AnnAssign)
                and isinstance(node.target, ast.Name)
                and isinstance(nxt, ast.Expr)
                and isinstance(nxt.value, ast.Constant)
                and isinstance(nxt.value.value, str)
            ):
                docs[node.target.id] = " ".join(nxt.value.value.split())
    return docs


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def _parse_bool(text: str) -> bool:
    lowered = text.strip().lower()
    if lowered in {"1", "true", "yes", "on"}:
        return True
    if lowered in {"0", "false", "no", "off"}:
        return False
    raise argparse.ArgumentTypeError(f"expected true/false, got {text!r}")


def _tuple_parser(item_type: type):
    def parse(text: str) -> tuple:
        parts = [p for p in text.replace(",", " ").split() if p]
        try:
            return tuple(item_type(p) for p in parts)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(f"bad list {text!r}: {exc}") from exc

    return parse


def add_dataclass_args(
    parser: argparse.ArgumentParser, cls: type, skip: typing.Iterable[str] = ()
) -> None:
    """Add one ``--field-name`` option per field of ``cls`` (a group per class)."""
    hints = typing.get_type_hints(cls)
    docs = field_docs(cls)
    group = parser.add_argument_group(cls.__name__, (cls.__doc__ or "").strip().splitlines()[0])
    skip = set(skip)
    for field in dataclasses.fields(cls):
        if field.name in skip:
            continue
        hint = hints[field.name]
        default = field.default
        if default is dataclasses.MISSING and field.default_factory is not dataclasses.MISSING:
            default = field.default_factory()
        kwargs: dict[str, Any] = {
            "dest": f"{cls.__name__}.{field.name}",
            "default": argparse.SUPPRESS,
            "help": f"{docs.get(field.name, '')} (default: {default})",
        }
        kwargs["metavar"] = field.name.upper()
        origin = typing.get_origin(hint)
        args = typing.get_args(hint)
        if hint is bool:
            kwargs["type"] = _parse_bool
            kwargs["metavar"] = "BOOL"
        elif origin is tuple:
            kwargs["type"] = _tuple_parser(args[0] if args else float)
            kwargs["metavar"] = "A,B"
        elif origin is typing.Literal:
            kwargs["choices"] = list(args)
        elif origin is typing.Union:  # Optional[X]
            inner = [a for a in args if a is not type(None)][0]
            kwargs["type"] = inner
        else:
            kwargs["type"] = hint
        group.add_argument(_flag(field.name), **kwargs)


def dataclass_from_args(cls: type, namespace: argparse.Namespace, base: Any = None):
    """Build ``cls`` from the parsed options, starting from ``base`` (or defaults)."""
    prefix = f"{cls.__name__}."
    overrides = {
        key[len(prefix):]: value
        for key, value in vars(namespace).items()
        if key.startswith(prefix)
    }
    if base is None:
        return cls(**overrides)
    return dataclasses.replace(base, **overrides)
