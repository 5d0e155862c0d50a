"""Loss weights over a run from Geometry in Style's schedule strings ("0.0>0.2:1000; 0.2>0.3:750")."""
from __future__ import annotations

__all__ = ["stage_weight_schedule"]


def stage_weight_schedule(spec) -> "callable":
    """A weight over the iterations from Geometry in Style's schedule strings: iteration t (0-based) -> float.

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

    return weight
