"""Config-field helpers every section uses (no dher imports, so any module may use them):
a documented field, its flag, range and choice checks, and :func:`pick`, a section of a
composed config."""

from __future__ import annotations

import argparse
import contextvars
import dataclasses
from dataclasses import field
from typing import Any


def doc(text: str, default: Any, unset: str = "auto") -> Any:
    """A config field with its help text; ``unset``: how the help names a default of None."""
    return field(default=default, metadata={"help": text, "unset": unset})


def flag(name: str) -> str:
    """The command-line flag of a config field: ``lr_actor`` -> ``--lr-actor``."""
    return "--" + name.replace("_", "-")


# True while the command line calls the API (dher.cli.main): its errors keep naming flags there
CLI_CALLER: contextvars.ContextVar[bool] = contextvars.ContextVar("dher_cli_caller", default=False)


def python_names(message: str, cls: type) -> str:
    """``message`` with each flag of a field of the config dataclass ``cls`` written as the field's
    keyword (``--lr-actor`` -> ``lr_actor``): a config's checks name flags, which a caller of the
    Python API did not write."""
    import re

    names = {f.name for f in dataclasses.fields(cls)}

    def keyword(m: re.Match) -> str:
        name = m.group(1).replace("-", "_")
        return name if name in names else m.group(0)

    return re.sub(r"(?<![\w-])--([a-z][a-z0-9]*(?:-[a-z0-9]+)*)", keyword, message)


def require(cfg: Any, name: str, ok: bool, allowed: str) -> None:
    """Raise ``ValueError('--name must be <allowed>, got <value>')`` unless ``ok``."""
    if not ok:
        raise ValueError(f"{flag(name)} must be {allowed}, got {getattr(cfg, name)!r}")


def choice(cfg: Any, name: str, options: tuple[str, ...]) -> None:
    value = getattr(cfg, name)
    if value not in options:
        raise ValueError(f"{flag(name)} must be one of {', '.join(options)}, got {value!r}")


def check_finite_fields(cfg: Any, cls: type | None = None) -> None:
    """Every float field of a config dataclass (those of section ``cls``, if given) must be a
    finite number (NaN and inf are refused: they would run to NaN losses and, on some envs, to a
    perfect-looking success rate)."""
    import math

    for f in dataclasses.fields(cls or cfg):
        v = getattr(cfg, f.name)
        if isinstance(v, float) and not math.isfinite(v):
            raise ValueError(f"{flag(f.name)} must be a finite number, got {v}")


def pick(cfg: Any, cls: type, **extra: Any) -> Any:
    """The section ``cls`` of a composed config: an instance of ``cls`` holding ``cfg``'s values of
    ``cls``'s fields (plus ``extra``), so no field is ever copied by hand."""
    return cls(**{f.name: getattr(cfg, f.name) for f in dataclasses.fields(cls) if f.init and hasattr(cfg, f.name)},
               **extra)


def sections_of(cls: type) -> list[type]:
    """The section dataclasses a composed config class inherits from, in field order."""
    return [b for b in reversed(cls.__bases__) if dataclasses.is_dataclass(b)]


AUTO = "auto"


def _parse_bool(s: str) -> bool:
    if s.lower() in ("1", "true", "yes", "on"):
        return True
    if s.lower() in ("0", "false", "no", "off"):
        return False
    raise argparse.ArgumentTypeError(f"expected true or false, got {s!r}")


def field_type(f: dataclasses.Field) -> tuple[str, bool]:
    """(``bool`` / ``int`` / ``float`` / ``str``, whether ``None`` is allowed) of a config field."""
    import typing

    t = f.type
    if isinstance(t, str):
        optional = t.startswith("Optional[") or t.replace(" ", "").endswith("|None")
        name = t[9:-1] if t.startswith("Optional[") else t.replace(" ", "").removesuffix("|None")
    else:
        args = [a for a in typing.get_args(t) if a is not type(None)]
        optional = len(args) == 1 and type(None) in typing.get_args(t)
        name = (args[0] if optional else t).__name__
    return name, optional


def check_types(data: dict, cls: type, where: str) -> None:
    """Refuse a stored config (``config.json``, a checkpoint's) whose value has the wrong type for
    its field: ``seed: 1.5``, ``batch_size: "x"``, ``env_id: null``."""
    ok = {"bool": lambda v: isinstance(v, bool), "int": lambda v: isinstance(v, int) and not isinstance(v, bool),
          "float": lambda v: isinstance(v, (int, float)) and not isinstance(v, bool), "str": lambda v: isinstance(v, str)}
    for f in dataclasses.fields(cls):
        if f.name not in data:
            continue
        name, optional = field_type(f)
        v = data[f.name]
        if (v is None and not optional) or (v is not None and not ok[name](v)):
            shown = "null" if v is None else repr(v)
            raise ValueError(f"{where + ': ' if where else ''}{f.name} is {shown}, not {'an' if name == 'int' else 'a'} "
                             f"{name}" + (" or null (auto)" if optional else ""))


def _parse_int(s: str) -> int:
    """An integer flag, also in the notation ``--help`` writes budgets in (``5e5``, ``1_000``): a
    value that is no whole number (``1.5``, ``1e-3``) is refused as before."""
    try:
        return int(s)
    except ValueError:
        pass
    try:
        x = float(s)
    except ValueError:
        raise ValueError(f"invalid int value: {s!r}") from None
    if not x.is_integer() or "e" not in s.lower():  # 3.0 is still refused: an int flag takes no decimals
        raise ValueError(f"invalid int value: {s!r}")
    return int(x)


_parse_int.__name__ = "int"  # argparse names the type in its errors


def field_parser(f: dataclasses.Field):
    """The string-to-value parser of a config field (bool, int, float or str); an ``Optional``
    field also takes ``auto``, its ``None``.  Annotations may be strings (``from __future__
    import annotations``) or typing objects (``Optional[int]``, ``int | None``)."""
    name, optional = field_type(f)
    base = {"bool": _parse_bool, "int": _parse_int, "float": float, "str": str}[name]
    if not optional:
        return base

    def parse(s: str):
        return None if s == AUTO else base(s)

    parse.__name__ = base.__name__  # argparse names the type in its errors
    return parse
