"""Numbers as the user typed them: ASCII decimal text only (re-exported by :mod:`vrtcosim.files`)."""
from __future__ import annotations

import re

#: a decimal number as the user typed it: ASCII digits only (no '1_2', no full-width or other digits that
#: Python's float() and int() accept), an optional sign, fraction and exponent; 'inf' and 'nan' spelled out
_NUMBER = re.compile(r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?|[+-]?(?:inf|infinity|nan)", re.I)
_INTEGER = re.compile(r"[+-]?[0-9]+")


def is_number_text(text: str) -> bool:
    return isinstance(text, str) and _NUMBER.fullmatch(text.strip(" \t")) is not None


def is_integer_text(text: str) -> bool:
    return isinstance(text, str) and _INTEGER.fullmatch(text.strip(" \t")) is not None


def strict_float(text: str) -> float:
    """``float(text)`` for plain ASCII decimal text only; ValueError otherwise (the caller names the option)."""
    if not is_number_text(text):
        raise ValueError(f"{text!r} is not a decimal number")
    return float(text)


def strict_int(text: str) -> int:
    if not is_integer_text(text):
        raise ValueError(f"{text!r} is not a decimal integer")
    return int(text)
