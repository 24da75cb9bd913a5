"""What every ``warphop`` command line shares: parsing a settings dataclass with tyro, the few flag
aliases that differ from the field names, checks whose errors name the flag, and the argparse
types of the commands still written with argparse.

The top-level :mod:`warphop.cli` and the feature ``cli`` modules import this module; it imports
nothing heavy (tyro only inside :func:`parse`, :mod:`warphop.progress` only inside
:func:`progress_printer`), so ``--help`` stays fast. Errors of a command are its output: they are
printed (``warphop LABEL: error: ...``), not logged.
Field docstrings are the help text, dataclass defaults are the defaults (docs/cli.md).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import re
import sys
from typing import Any, Callable, Iterable, Sequence

__all__ = [
    "Flag",
    "parse",
    "option_names",
    "flag",
    "check_finite",
    "check_at_least",
    "preparse",
    "report_errors",
    "run_argparse",
    "finite_float",
    "positive_int",
    "progress_printer",
]


# ------------------------------------------------------------------------------------------------
# dataclass -> command line (tyro)


@dataclasses.dataclass(frozen=True)
class Flag:
    """How one dataclass field appears on the command line, where that differs from ``--field-name``."""

    name: str | None = None
    """The flag's name (no leading dashes) instead of the field's."""
    aliases: tuple[str, ...] = ()
    """Further spellings of the flag (with their dashes); a boolean's alias gets its ``--no-`` twin."""
    hidden: bool = False
    """Not on the command line (the command sets the field itself, e.g. from a file)."""


FlagTable = dict  # {dataclass type: {field name: Flag}}


def flag(field: str, flags: dict[str, Flag] | None = None) -> str:
    """The command-line spelling of a field (``num_envs`` -> ``--num-envs``)."""
    f = (flags or {}).get(field)
    return "--" + ((f.name if f and f.name else field).replace("_", "-"))


def _tidy(text: str | None) -> str | None:
    """One paragraph of plain text from a field docstring (no reST literals, no hard line breaks)."""
    if text is None:
        return None
    text = re.sub(r":[a-z]+:`~?([^`]*)`", r"\1", text)  # :func:`name` -> name
    return " ".join(text.replace("``", "").split())


def _tidied(helptext):
    """tyro's help text of a field (a string or a callable that parses the docstring), tidied lazily."""
    return lambda: _tidy(helptext() if callable(helptext) else helptext)


def _registry(flags: FlagTable):
    import tyro
    from typing import Annotated

    registry = tyro.constructors.ConstructorRegistry()
    busy: set = set()

    @registry.struct_rule
    def warphop_dataclass(info):
        cls = info.type
        if not (isinstance(cls, type) and dataclasses.is_dataclass(cls) and cls.__module__.startswith("warphop")) or cls in busy:
            return None
        busy.add(cls)
        try:  # tyro's own dataclass rule (defaults, docstrings), then the flags of this table
            spec = tyro.constructors.ConstructorRegistry.get_struct_spec(info)
        finally:
            busy.discard(cls)
        if not isinstance(spec, tyro.constructors.StructConstructorSpec):
            return spec
        table = flags.get(cls, {})
        fields = []
        for f in spec.fields:
            typ = f.type
            spec_f = table.get(f.name)
            if spec_f is not None and spec_f.hidden:
                typ = Annotated[typ, tyro.conf.Suppress]
            elif spec_f is not None:
                typ = Annotated[typ, tyro.conf.arg(name=spec_f.name, aliases=spec_f.aliases or None)]
            fields.append(dataclasses.replace(f, type=typ, helptext=_tidied(f.helptext)))
        return dataclasses.replace(spec, fields=tuple(fields))

    return registry


def parse(
    cls: type,
    argv: Sequence[str],
    *,
    prog: str,
    description: str | None = None,
    default: Any = None,
    flags: FlagTable | None = None,
    renames: dict[str, str] | None = None,
):
    """``tyro.cli`` over the dataclass ``cls`` (fields that are dataclasses become option groups,
    without prefixes): help from the field docstrings, defaults from ``default`` or the dataclass.

    ``flags``: per dataclass, the fields whose flags differ from their names (:class:`Flag`).
    ``renames``: argv tokens rewritten before parsing, for old spellings tyro cannot alias (a
    boolean whose sense is inverted: ``--fixed-batch`` -> ``--no-resample``)."""
    import tyro

    args = [_rename(a, renames or {}) for a in argv]
    kw = {} if default is None else {"default": default}
    return tyro.cli(
        cls,
        prog=prog,
        description=description,
        args=args,
        registry=_registry(flags or {}),
        config=(tyro.conf.OmitArgPrefixes,),
        **kw,
    )


def _rename(arg: str, renames: dict[str, str]) -> str:
    name, eq, value = arg.partition("=")
    return renames[name] + eq + value if name in renames else arg


def option_names(cls: type, flags: FlagTable | None = None) -> set[str]:
    """Every option string :func:`parse` accepts for ``cls`` (nested dataclasses included)."""
    flags = flags or {}
    out: set[str] = set()
    hints = _type_hints(cls)
    for f in dataclasses.fields(cls):
        typ = hints.get(f.name, f.type)
        if isinstance(typ, type) and dataclasses.is_dataclass(typ):
            out |= option_names(typ, flags)
            continue
        spec = flags.get(cls, {}).get(f.name, Flag())
        if spec.hidden:
            continue
        names = [flag(f.name, flags.get(cls)), *spec.aliases]
        out.update(names)
        if typ is bool:
            out.update("--no-" + n[2:] for n in names)
    return out


def _type_hints(cls: type) -> dict:
    import typing

    try:
        return typing.get_type_hints(cls)
    except Exception:  # an annotation that does not resolve here: the field is then no dataclass
        return {}


def preparse(
    argv: Sequence[str], option: str, choices: Iterable[str] | None = None, default: str | None = None, prog: str = "warphop"
) -> str | None:
    """The value of one option read ahead of the full parse (``--preset``, ``--algo``: they
    choose the dataclass or its defaults); the error of a bad value names the option."""
    p = argparse.ArgumentParser(prog=prog, add_help=False)
    p.add_argument(option, choices=sorted(choices) if choices is not None else None, default=default)
    ns, _ = p.parse_known_args(list(argv))
    return getattr(ns, option.lstrip("-").replace("-", "_"))


# ------------------------------------------------------------------------------------------------
# checks after parsing: the message names the flag


def check_finite(cfg, *fields: str, positive: bool = False, flags: dict[str, Flag] | None = None) -> None:
    """Every value of the named fields (a number, a sequence of numbers, or None) is finite
    (``positive``: and > 0); ValueError naming the flag otherwise."""
    for name in fields:
        v = getattr(cfg, name)
        for x in v if isinstance(v, (tuple, list)) else () if v is None else (v,):
            if not math.isfinite(x):
                raise ValueError(f"{flag(name, flags)}: {x!r} must be finite")
            if positive and x <= 0:
                raise ValueError(f"{flag(name, flags)}: must be > 0, got {x}")


def check_at_least(cfg, minimum: int, *fields: str, flags: dict[str, Flag] | None = None) -> None:
    """Every value of the named integer fields (or None) is >= ``minimum``; ValueError naming the flag."""
    for name in fields:
        v = getattr(cfg, name)
        for x in v if isinstance(v, (tuple, list)) else () if v is None else (v,):
            if x < minimum:
                raise ValueError(f"{flag(name, flags)}: must be >= {minimum}, got {x}")


# ------------------------------------------------------------------------------------------------
# running a command


def report_errors(label: str, fn: Callable[..., int], *args, **kwargs) -> int:
    """``fn(*args, **kwargs)``; a ValueError (a bad asset, gains file, checkpoint or option value:
    warphop's input errors all derive from it) becomes ``warphop LABEL: error: ...`` and exit status 2."""
    try:
        return fn(*args, **kwargs)
    except ValueError as exc:
        print(f"warphop {label}: error: {exc}", file=sys.stderr)
        return 2


def run_argparse(name: str, add_subcommands: Callable, argv: Sequence[str], description: str | None = None) -> int:
    """Run the argparse command ``name`` registered by ``add_subcommands(subparsers)``; each leaf
    sets ``func(args) -> int``, and ``args.argv`` is the command line from ``name`` on."""
    p = argparse.ArgumentParser(prog="warphop", description=description)
    add_subcommands(p.add_subparsers(dest="command", required=True))
    argv = [name, *argv]
    args = p.parse_args(argv)
    args.argv = argv  # the command line as given (run records write it down)
    sub = getattr(args, "power_command", None)
    return report_errors(f"{name} {sub}" if sub else name, args.func, args)


def finite_float(name: str, positive: bool = False):
    """argparse type: a finite float (``positive``: > 0); the error names the flag."""

    def conv(s):
        try:
            x = float(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name}: {s!r} is not a number") from None
        if not math.isfinite(x):
            raise argparse.ArgumentTypeError(f"{name}: {s!r} must be finite")
        if positive and x <= 0:
            raise argparse.ArgumentTypeError(f"{name}: must be > 0, got {x}")
        return x

    return conv


def positive_int(name: str):
    """argparse type: an integer >= 1; the error names the flag."""

    def conv(s):
        try:
            x = int(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name}: {s!r} is not an integer") from None
        if x < 1:
            raise argparse.ArgumentTypeError(f"{name}: must be >= 1, got {x}")
        return x

    return conv


def progress_printer(enabled: bool, label: str):
    """``cb(k, n)`` drawing ``label``'s progress line on stderr (:func:`warphop.progress.progress_line`), or None."""
    from warphop.progress import progress_line

    return progress_line(enabled, label, unit="steps")
