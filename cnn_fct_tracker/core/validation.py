# SPDX-License-Identifier: Apache-2.0
"""The one range check of the configuration dataclasses: a value out of bounds is a ``ValueError`` naming it.

>>> check_range("KalmanConfig", "position_std", 0.0, low=0.0, low_open=True)
Traceback (most recent call last):
    ...
ValueError: KalmanConfig.position_std must be > 0, got 0.0
"""

from __future__ import annotations

import math
from numbers import Integral, Real

#: Longest time parameter, in seconds (a day): the track table and the memory are bounded by them.
MAX_SECONDS = 86_400.0


def _number_text(value: float) -> str:
    """``4096`` for 4096.0, ``0.5`` for 0.5: bounds read as they were written."""
    if isinstance(value, Integral) or (isinstance(value, float) and value.is_integer() and abs(value) < 1e15):
        return str(int(value))
    return repr(value)


def _bounds_text(low: float | None, high: float | None, low_open: bool, high_open: bool, low_name: str,
                 high_name: str) -> str:
    low_text = low_name or (_number_text(low) if low is not None else "")
    high_text = high_name or (_number_text(high) if high is not None else "")
    if low is not None and high is not None:
        return f"in {'(' if low_open else '['}{low_text}, {high_text}{')' if high_open else ']'}"
    if low is not None:
        return f"{'>' if low_open else '>='} {low_text}"
    if high is not None:
        return f"{'<' if high_open else '<='} {high_text}"
    return ""


def check_range(owner: str, name: str, value: object, low: float | None = None, high: float | None = None, *,
                low_open: bool = False, high_open: bool = False, integer: bool = False, allow_inf: bool = False,
                kind: str = "", unit: str = "", low_name: str = "", high_name: str = "") -> None:
    """Raise ``ValueError("Owner.name must be ..., got value")`` unless ``value`` is a number within the bounds.

    Parameters
    ----------
    owner, name : str
        The dataclass and the field, named by the message (``TrackerConfig.min_hits``).
    value : object
        Booleans, non-numbers and NaN are refused; so are infinities unless ``allow_inf``.
    low, high : float, optional
        Bounds (None: unbounded on that side), closed unless ``low_open`` / ``high_open``.
    integer : bool
        The value must also be a whole number (``3`` or ``3.0``).
    kind : str
        What the value is, in the message (``"a fraction"``); ``"an integer"`` by default with ``integer``.
    unit : str
        Text after the bounds (``" seconds"``, or what a special value means).
    low_name, high_name : str
        Name the bound in the message instead of its value, for a bound that is another field
        (``"must be in [drop_warn, 1]"``).
    """
    kind = kind or ("an integer" if integer else "")
    bounds = _bounds_text(low, high, low_open, high_open, low_name, high_name)
    condition = " ".join(part for part in (kind, bounds) if part)
    number = isinstance(value, Real) and not isinstance(value, bool) and not math.isnan(value)
    if not number or (math.isinf(value) and not allow_inf):
        what = "a number" if allow_inf else "a finite number"
        raise ValueError(f"{owner}.{name} must be {what}{' ' + condition if condition else ''}{unit}, got {value!r}")
    inside = ((low is None or (value > low if low_open else value >= low))
              and (high is None or (value < high if high_open else value <= high))
              and (not integer or float(value).is_integer()))
    if not inside:
        raise ValueError(f"{owner}.{name} must be {condition}{unit}, got {value!r}")


def check_choice(owner: str, name: str, value: object, choices: tuple[str, ...]) -> None:
    """Raise ``ValueError("Owner.name must be one of ..., got value")`` unless ``value`` is one of ``choices``."""
    if value not in choices:
        raise ValueError(f"{owner}.{name} must be one of {', '.join(choices)}, got {value!r}")
