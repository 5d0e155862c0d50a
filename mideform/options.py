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
from dataclasses import field

__all__ = ["ConfigError", "option", "allowed_text", "value_ok", "Registry"]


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
