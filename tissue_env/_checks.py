"""The package's checks of a value against what is allowed, one message format for all:
``<field> = <value> is invalid; allowed: <what is allowed>``, raised as ``ValueError`` before any state
changes.  Every module that checks a field by hand builds its message with :func:`invalid`; the common
cases (one of a few choices, an integer in a range, a flag) have their own function.
"""
from __future__ import annotations

import math
import numbers

import numpy as np


def invalid(field: str, value, allowed: str, width: int | None = None, why: str | None = None,
            error: type[ValueError] = ValueError) -> ValueError:
    """The error for a refused value (the caller raises it).

    :param field: the field's name as the user wrote it (``"TherapyConfig.sampler"``, ``"workers"``); a
        value read from a file names the file first (``"<file>: algo"``).
    :param value: the value given.
    :param allowed: what is allowed, in words.
    :param width: None, or the most characters of ``repr(value)`` shown (a long array).
    :param why: None, or what is wrong with it, shown in parentheses after the value (``"dtype object"``).
    :param error: the class raised: ValueError or a subclass (a file's own error, e.g.
        :class:`tissue_env._files.ModelFileError`).
    :returns: the error naming the field, the value and what is allowed.
    """
    shown = show(value) if width is None else f"{value!r:.{width}}"
    because = "" if why is None else f" ({why})"
    return error(f"{field} = {shown}{because} is invalid; allowed: {allowed}")


def choice(field: str, value, choices):
    """``value`` if it is one of ``choices``.

    :param field: the field's name.
    :param value: the value given.
    :param choices: the allowed values (shown as a list).
    :returns: ``value``.
    :raises ValueError: naming the field, the value and the choices.
    """
    if value not in choices:
        raise invalid(field, value, str(list(choices)))
    return value


def show(v):
    """``repr(v)``, except for an integer too long to print usefully (or at all: Python refuses str() of ints
    over 4300 digits).

    :param v: a value.
    :returns: its text for a message.
    """
    if isinstance(v, int) and not isinstance(v, bool) and v.bit_length() > 100:
        digits = int(v.bit_length() * math.log10(2)) + 1
        return f"{'-' if v < 0 else ''}<an integer of about {digits} digits>"
    return repr(v)


def real(v):
    """``v`` as a Python int or float if it is a real number (numpy scalars included, bools excluded).

    :param v: a value.
    :returns: the int or float, or None.
    """
    if isinstance(v, (bool, np.bool_)):
        return None
    if isinstance(v, numbers.Integral):
        return int(v)
    if isinstance(v, numbers.Real):
        return float(v)
    return None


def finite(name, v, lo=-math.inf, hi=math.inf, lo_open=False, hi_open=False):
    """Check a real number (int, float or numpy scalar) in the range.

    :param name: the field's name.
    :param v: the value given.
    :param lo: the lower bound.
    :param hi: the upper bound.
    :param lo_open: the lower bound is excluded.
    :param hi_open: the upper bound is excluded.
    :returns: the value as a Python int or float.
    :raises ValueError: naming the field, the value and the range.
    """
    x = real(v)
    try:
        fin = x is not None and math.isfinite(x)
    except OverflowError:   # an int beyond float range
        fin = False
    ok = fin and (x > lo if lo_open else x >= lo) and (x < hi if hi_open else x <= hi)
    if not ok:
        lb = "(" if lo_open else "["
        rb = ")" if hi_open else "]"
        what = "a real number" if x is None else "a finite number"
        where = "" if (lo == -math.inf and hi == math.inf) else f" in {lb}{lo:g}, {hi:g}{rb}"
        raise ValueError(f"{name} = {show(v)} is invalid; allowed: {what}{where}")
    return x


def integer(name, v, lo, hi=None):
    """Check an integer (int or numpy integer, not a bool) in [lo, hi].

    :param name: the field's name.
    :param v: the value given.
    :param lo: the least allowed value.
    :param hi: the largest allowed value (None: no bound).
    :returns: the value as a Python int.
    :raises ValueError: naming the field, the value and the range.
    """
    x = int(v) if isinstance(v, numbers.Integral) and not isinstance(v, (bool, np.bool_)) else None
    if x is None or x < lo or (hi is not None and x > hi):
        rng = f">= {lo}" if hi is None else f"in [{lo}, {hi}]"
        raise ValueError(f"{name} = {show(v)} is invalid; allowed: an integer {rng}")
    return x


def flag(field: str, value) -> bool:
    """``value`` if it is True or False.

    :param field: the field's name.
    :param value: the value given.
    :returns: ``value``.
    :raises ValueError: naming the field and the value; allowed: True/False.
    """
    if not isinstance(value, bool):
        raise invalid(field, value, "True/False")
    return value
