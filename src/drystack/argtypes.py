"""Argument types for the command line: numbers checked at parse time, with one-line messages.

Kept free of drystack's heavier modules so that every subsystem's commands can use them while
the parser is being built.
"""

from __future__ import annotations

import argparse
import math


def _number(text: str, kind, what: str):
    try:
        return kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {what}, got '{text}'") from None


def positive_float(text: str) -> float:
    v = _number(text, float, "a number")
    if not (v > 0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text}")
    return v


def non_negative_float(text: str) -> float:
    v = _number(text, float, "a number")
    if not (v >= 0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {text}")
    return v


def positive_int(text: str) -> int:
    v = _number(text, int, "a whole number")
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected at least 1, got {text}")
    return v


def non_negative_int(text: str) -> int:
    v = _number(text, int, "a whole number")
    if v < 0:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 0, got {text}")
    return v


def course_numbers(text: str) -> tuple[int, ...]:
    """Course numbers, 1 for the first, comma-separated ("1" or "1,3"); "" for none."""
    if not text.strip():
        return ()
    numbers = tuple(positive_int(part.strip()) for part in text.split(","))
    if len(set(numbers)) != len(numbers):
        raise argparse.ArgumentTypeError(f"a course is named twice in '{text}'")
    return tuple(sorted(numbers))
