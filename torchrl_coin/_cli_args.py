"""Command-line options generated from a settings dataclass.

Each field of the dataclass becomes one option: its name (``total_steps`` ->
``--total-steps``, plus any aliases), its type, its default and its help (the field's
docstring, the string literal right under it), its choices (``metadata={"choices": ...}``,
a sequence or a function returning one). Values the user did not give are left out of
the parsed namespace, so the dataclass's own defaults apply, declared once; the
dataclass's ``validate()`` checks the values.

Examples:
    >>> import argparse
    >>> from dataclasses import dataclass, field
    >>> @dataclass
    ... class Settings:
    ...     steps: int = 10
    ...     '''Steps to run.'''
    ...     mode: str = field(default="a", metadata={"choices": ("a", "b")})
    ...     '''How to run.'''
    >>> parser = argparse.ArgumentParser()
    >>> add_dataclass_arguments(parser, Settings, aliases={"steps": ["-n"]})
    >>> dataclass_kwargs(parser.parse_args(["-n", "3"]), Settings)
    {'steps': 3}
    >>> Settings(**dataclass_kwargs(parser.parse_args(["--mode", "b"]), Settings))
    Settings(steps=10, mode='b')
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import itertools
import json
import re
import textwrap
import typing
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

__all__ = ["add_dataclass_arguments", "dataclass_kwargs", "field_docs", "plain_text"]


def field_docs(cls: type) -> dict[str, str]:
    """The docstrings of ``cls``'s fields: the string literal right under each annotated
    field in the class body (empty where the source cannot be read)."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if not dataclasses.is_dataclass(klass):
            continue
        try:
            source = textwrap.dedent(inspect.getsource(klass))
        except (OSError, TypeError):
            continue
        tree = ast.parse(source).body[0]
        if not isinstance(tree, ast.ClassDef):
            continue
        body = tree.body
        for node, after in itertools.pairwise(body):
            if (
                isinstance(node, ast.AnnAssign)
                and isinstance(node.target, ast.Name)
                and isinstance(after, ast.Expr)
                and isinstance(after.value, ast.Constant)
                and isinstance(after.value.value, str)
            ):
                docs[node.target.id] = plain_text(after.value.value)
    return docs


def plain_text(doc: str) -> str:
    """A docstring as one line of plain text: reST roles and literals unwrapped.

    Examples:
        >>> plain_text("One of ``STRATEGIES`` (:class:`~torchrl_coin.DualCOIN`).")
        'One of STRATEGIES (DualCOIN).'
    """
    text = " ".join(inspect.cleandoc(doc).split())
    text = re.sub(r":[a-z]+:`~([^`]+)`", lambda m: m.group(1).rsplit(".", 1)[-1], text)
    text = re.sub(r":[a-z]+:`([^`]+)`", r"\1", text)
    return text.replace("``", "")


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def _number_or_word(text: str) -> float | str:
    try:
        return float(text)
    except ValueError:
        return text


def _or_none(parse: Any) -> Any:
    """A parser for an option whose value may be ``None``: ``none`` (any case) gives ``None``,
    anything else goes to ``parse``."""

    def parse_or_none(text: str) -> Any:
        return None if text.lower() == "none" else parse(text)

    parse_or_none.__name__ = getattr(parse, "__name__", "value")  # argparse's error names it
    return parse_or_none


def _json_dict(text: str) -> dict:
    try:
        value = json.loads(text)
    except json.JSONDecodeError as err:
        raise argparse.ArgumentTypeError(f"not valid JSON ({err.msg}): {text!r}") from None
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError(
            f"expected a JSON object such as '{{\"a\": 1}}', got {text!r}"
        )
    return value


def _choices(f: dataclasses.Field) -> tuple | None:
    choices = f.metadata.get("choices")
    if callable(choices):
        choices = choices()
    return tuple(choices) if choices is not None else None


def _shown_default(value: Any) -> str:
    if isinstance(value, tuple):
        return " ".join(str(v) for v in value)
    if isinstance(value, dict):
        return json.dumps(value)
    return str(value)


def add_dataclass_arguments(
    parser: argparse.ArgumentParser | argparse._ArgumentGroup,
    cls: type,
    *,
    aliases: Mapping[str, Sequence[str]] | None = None,
    skip: Iterable[str] = (),
) -> None:
    """Adds one option per field of the dataclass ``cls`` to ``parser``.

    Args:
        parser: the parser (or argument group) to add to.
        cls: a dataclass.

    Keyword Args:
        aliases: extra option strings per field name (e.g. ``{"env_id": ["--env"]}``).
        skip: fields to leave out.

    Types: ``bool`` -> ``--x/--no-x``; ``int``, ``float``, ``str`` and their ``| None``
    (``none`` on the command line gives ``None``);
    ``tuple[int, ...]`` -> several values; ``dict`` -> a JSON object; ``str | float`` -> a
    number if it parses as one, else the word; any other union with ``str`` -> a string.
    """
    aliases = dict(aliases or {})
    skip = set(skip)
    hints = typing.get_type_hints(cls)
    docs = field_docs(cls)
    for f in dataclasses.fields(cls):
        if f.name in skip or not f.init:
            continue
        flags = [_flag(f.name), *aliases.get(f.name, ())]
        if f.default is not dataclasses.MISSING:
            default = f.default
        elif f.default_factory is not dataclasses.MISSING:
            default = f.default_factory()
        else:
            raise TypeError(
                f"add_dataclass_arguments: field {f.name!r} of {cls.__name__} has no default; "
                "every option needs one."
            )
        kwargs: dict[str, Any] = {"dest": f.name, "default": argparse.SUPPRESS}
        help_text = docs.get(f.name, "")
        hint = hints[f.name]
        args = typing.get_args(hint)
        if hint is bool or (args and set(args) == {bool, type(None)}):
            kwargs["action"] = argparse.BooleanOptionalAction
        elif typing.get_origin(hint) is tuple:
            kwargs.update(type=args[0], nargs="+", metavar=args[0].__name__.upper())
        elif hint is dict or typing.get_origin(hint) is dict:
            kwargs.update(type=_json_dict, metavar="JSON")
        elif hint in (int, float, str):
            kwargs["type"] = hint
        elif args and set(args) >= {str, float}:
            kwargs["type"] = _number_or_word
        elif args and type(None) in args:
            base = next(a for a in args if a is not type(None))
            kwargs["type"] = _or_none(base if base in (int, float, str) else str)
        else:
            kwargs["type"] = str
        choices = _choices(f)
        if choices is not None:
            kwargs["choices"] = choices
        kwargs["help"] = (help_text + f" (default: {_shown_default(default)})").replace("%", "%%")
        parser.add_argument(*flags, **kwargs)


def dataclass_kwargs(args: argparse.Namespace, cls: type) -> dict[str, Any]:
    """The fields of ``cls`` the user gave on the command line (tuples for lists)."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        if hasattr(args, f.name):
            value = getattr(args, f.name)
            out[f.name] = tuple(value) if isinstance(value, list) else value
    return out
