"""The settings on the command line: one flag per ``DeformConfig`` field, from its declaration.

``add_config_flags`` gives a command the flags (help text with the default and each preset's
value), ``config_overrides`` reads back the ones given, and ``option_rows`` is the same
declaration as the docs' option table lists it.
"""
from __future__ import annotations

import argparse
from dataclasses import fields

from .config import DeformConfig, _allowed, _element, _kind, _optional, _parse_list
from .presets import PRESETS

__all__ = ["add_config_flags", "config_overrides", "flag_name", "shown", "defaults_text", "option_rows"]


def flag_name(f) -> str:
    return f.metadata["flag"] or "--" + f.name.replace("_", "-")


def shown(v) -> str:
    """A setting's value as the tables write it: true/false, none, comma-separated tuples."""
    if isinstance(v, tuple):
        return ",".join(f"{x:g}" if isinstance(x, float) else str(x) for x in v) or "none"
    return "none" if v is None else str(v).lower() if isinstance(v, bool) else str(v)


def defaults_text(f) -> str:
    """'default: 400; paper: 2500, demo: 200, tiny: 4' — the real default and every preset's."""
    parts = [f"default: {shown(f.default)}"]
    by_preset = [f"{p}: {shown(vals[f.name])}" for p, vals in PRESETS.items() if f.name in vals]
    return "; ".join(parts + ([", ".join(by_preset)] if by_preset else []))


def add_config_flags(parser: argparse.ArgumentParser, *, skip=(), only=None, required=(), defaults=None,
                     notes=None) -> None:
    """One flag per ``DeformConfig`` field (bools as --name / --no-name), help from the declaration.

    Flags default to None, so that a value not given leaves the preset's and the config file's.
    skip : fields without a flag; only : the fields to give flags (None: all); required : fields
    whose flag must be given; defaults : {field: value} that this command uses instead of the
    declared default (shown in the help; a repeatable flag still defaults to None, so that the
    command applies it when none is given); notes : {field: text} added to the help.
    """
    defaults, notes = defaults or {}, notes or {}
    for f in fields(DeformConfig):
        if f.name in skip or (only is not None and f.name not in only):
            continue
        m, kind = f.metadata, _kind(f)
        shown = f"default here: {defaults[f.name]}" if f.name in defaults else defaults_text(f)
        help_text = f"{m['help']} ({shown}){'; ' + notes[f.name] if f.name in notes else ''}".replace("%", "%%")
        repeatable = kind is tuple and _element(f) is str
        kw = dict(dest=f.name, default=None if repeatable else defaults.get(f.name), help=help_text)
        if f.name in required:
            kw.update(required=True, help=f"{m['help']} (required)")
        if kind is bool:
            parser.add_argument(flag_name(f), action=argparse.BooleanOptionalAction, **kw)
        elif repeatable:  # --prompt a --prompt b
            parser.add_argument(flag_name(f), action="append", metavar=f.name.upper(), **kw)
        elif kind is tuple:  # comma-separated numbers: --prompt-weights 1,2
            parser.add_argument(flag_name(f), type=lambda t, f=f: _parse_list(f, t), metavar="W1,W2,…", **kw)
        else:
            metavar = None if m["choices"] else f.name.upper()
            parser.add_argument(flag_name(f), type=kind, choices=m["choices"], metavar=metavar, **kw)


def config_overrides(args: argparse.Namespace) -> dict:
    """The settings given on the command line: {field: value} for every flag that was given
    (``preset`` is not among them: it is ``resolve_config``'s own argument)."""
    return {f.name: tuple(v) if isinstance(v, list) else v for f in fields(DeformConfig)
            if f.name != "preset" and (v := getattr(args, f.name, None)) is not None}


def option_rows() -> list[dict]:
    """Every setting as the docs' option table lists it: {"flag" (with --no-… for a switch),
    "help", "defaults" (the default and each preset's), "allowed"}."""
    rows = []
    for f in fields(DeformConfig):
        flag = flag_name(f) + (f" / --no-{f.name.replace('_', '-')}" if _kind(f) is bool else "")
        allowed = "optional text" if _optional(f) and _kind(f) is str and not f.metadata["choices"] else _allowed(f)
        rows.append({"flag": flag, "help": f.metadata["help"], "defaults": defaults_text(f), "allowed": allowed})
    return rows
