"""What a part of mideform declares about itself: its settings (``option``) and the registry it is
entered in (``Registry``).

Every setting of a run is declared once, with ``option(...)``: its default, help, range and
choices. The run's own settings are ``config.py``'s; a guidance or a parameterisation declares
its own beside its code and is entered in its registry (``guidance.GUIDANCES``,
``parameterization.PARAMETERIZATIONS``), and ``DeformConfig`` collects them. Nothing here
imports a stage: every stage may import it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

__all__ = ["ConfigError", "option", "allowed_text", "value_ok", "Registry", "LossTerm", "schedule"]


class ConfigError(ValueError):
    """A setting out of range or unknown; one line naming it and what is allowed."""


def option(default, help: str, *, low=None, high=None, low_open: bool = False, choices=None, flag: str | None = None,
           not_values: tuple = ()):
    """A ``DeformConfig`` field with its documentation and allowed values.

    low / high : inclusive bounds (``low_open``: low itself is not allowed); choices : the allowed
    values (a tuple, or a ``Registry``, whose names are read when a value is checked); flag : the
    command-line flag when not ``--`` + the name with dashes; not_values : values refused with a
    reason, as ((value, reason), …).
    """
    meta = dict(help=help, low=low, high=high, low_open=low_open, choices=choices, flag=flag, not_values=not_values)
    return field(default=default, metadata=meta)


def allowed_text(m: dict, kind: type, quote=repr) -> str:
    """What a one-value setting declared with ``option(...)`` accepts, in words. m : the field's
    metadata; kind : bool, int, float or str; quote : how a choice is written. Shared with the
    bundled model's training settings (``training/settings.py``)."""
    if m["choices"]:
        return "one of " + ", ".join(quote(c) for c in m["choices"])
    if kind is bool:
        return "true or false"
    noun = "an integer" if kind is int else "a finite number" if kind is float else "text"
    lo, hi = m["low"], m["high"]
    if lo is not None and hi is not None:
        return f"{noun} in {'(' if m['low_open'] else '['}{lo:g}, {hi:g}]" if kind is float else f"{noun} in {lo}..{hi}"
    if lo is not None:
        return f"{noun} {'>' if m['low_open'] else '>='} {lo:g}"
    return noun


def value_ok(m: dict, kind: type, v) -> bool:
    """Whether v is of ``kind`` (bool, int, float — finite —, str), one of the declared choices and
    within the declared bounds (m : the field's metadata)."""
    if not (isinstance(v, bool) if kind is bool else
            isinstance(v, int) and not isinstance(v, bool) if kind is int else
            isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) if kind is float else
            isinstance(v, str)):
        return False
    if m["choices"] and v not in m["choices"]:
        return False
    if m["low"] is not None and (v <= m["low"] if m["low_open"] else v < m["low"]):
        return False
    return m["high"] is None or v <= m["high"]


class Registry:
    """Named entries of one kind (guidances, parameterisations), in the order they were entered.

    ``registry[name]`` is an entry; ``name in registry`` and iteration give the names, so a
    registry is an option's ``choices``. An entry is any object with a ``name``.
    """

    def __init__(self, what: str):
        self.what = what
        self._entries: dict[str, object] = {}
        self.settings_read = False  # set once ``DeformConfig`` has collected the entries' settings

    def register(self, entry):
        """Enter ``entry`` under ``entry.name`` (ValueError if the name is taken, or if the entry
        declares settings after ``DeformConfig`` was collected: they could not be set); returns it."""
        if entry.name in self._entries:
            raise ValueError(f"a {self.what} named {entry.name!r} is already registered")
        if self.settings_read and getattr(entry, "settings", None) is not None:
            raise ValueError(f"the {self.what} {entry.name!r} declares settings, but DeformConfig was collected "
                             "already: enter it in a package module that mideform imports (docs/extending.md)")
        self._entries[entry.name] = entry
        return entry

    def unregister(self, name: str) -> None:
        """Remove an entry (a test's or a session's own plug-in)."""
        self._entries.pop(name, None)

    def __getitem__(self, name: str):
        try:
            return self._entries[name]
        except KeyError:
            raise ConfigError(f"unknown {self.what} {name!r}; choose one of: {', '.join(self._entries)}") from None

    def __contains__(self, name) -> bool:
        return name in self._entries

    def __iter__(self):
        return iter(tuple(self._entries))

    def __len__(self) -> int:
        return len(self._entries)

    def entries(self) -> tuple:
        return tuple(self._entries.values())

    def __repr__(self) -> str:
        return f"Registry({self.what!r}: {', '.join(self._entries)})"


@dataclass(frozen=True)
class LossTerm:
    """One term of the total loss: its name (in logs, summaries, tables and plots), the
    ``DeformConfig`` setting that weights it (or a number, for a part with no settings of its
    own), and a short description. A guidance declares its terms (``GuidanceKind.terms``), and so
    does a parameterisation with a regulariser of its own (``ParameterizationKind.terms``)."""

    name: str
    weight: str | float
    description: str

    def weight_in(self, config) -> float:
        """Its weight in a ``DeformConfig``: the setting it names, or its number."""
        return float(getattr(config, self.weight) if isinstance(self.weight, str) else self.weight)


def schedule(spec) -> "Callable[[int], float]":
    """A value over a count from the schedule strings of Geometry in Style and RADmesh (the same parser,
    their ``thad.py`` and ``misc_helpers.py``): step t (0-based) -> float, e.g. a loss weight per
    iteration or RADmesh's remesh length per remesh (``schedule_values`` lists a schedule's numbers).

    "0.3" is constant; "a>b:n" ramps linearly from a at the phase's first iteration to b at its
    n-th; "a:n" holds a for n iterations; phases are separated by ";" and the last value holds
    after the last phase. "0.0>0.2:1000; 0.2>0.3:750" is 0 → 0.2 over iterations 1–1000 (their
    count, from 1), 0.2 → 0.3 over 1001–1750, then 0.3, as their ``thad.py`` reads it. A number is
    a constant. Raises ValueError for text of another form.
    """
    if isinstance(spec, (int, float)):
        value = float(spec)
        return lambda t: value
    phases, start = [], 0
    for part in (p.strip() for p in str(spec).split(";") if p.strip()):
        values, _, count = part.partition(":")
        a, _, b = values.partition(">")
        try:
            a, b = float(a), float(b) if b else float(a)
            n = int(count) if count else None
        except ValueError:
            raise ValueError(f"{spec!r}: a schedule is 'A', 'A>B:N' or 'A:N' phases separated by ';'") from None
        if n is None and b != a:
            raise ValueError(f"{spec!r}: a ramp 'A>B' needs its length, 'A>B:N'")
        if n is not None and n < 1:
            raise ValueError(f"{spec!r}: a phase lasts at least 1 iteration")
        phases.append((start, n, a, b))
        if n is None:
            break
        start += n
    if not phases:
        raise ValueError(f"{spec!r}: an empty schedule")

    def weight(t: int) -> float:
        for first, n, a, b in phases:
            if n is None or t < first + n:
                return b if n is None or n == 1 else a + (b - a) * (t - first) / (n - 1)  # n = 1: its end, as thad's
        return phases[-1][3]

    weight.values = tuple(v for _, _, a, b in phases for v in (a, b))
    return weight
