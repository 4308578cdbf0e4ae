"""Pieces the commands share: parsing option values into one-line usage errors."""

from __future__ import annotations

import argparse

from ..outputs import UsageError

EXIT_USAGE = 2


def positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: expected an integer >= 1")
    return value


def int_list(text: str, option: str, low: int, high: int) -> list[int]:
    try:
        values = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        values = []
    if not values or any(not low <= v <= high for v in values):
        raise UsageError(f"{option} {text!r}: expected comma-separated integers in [{low}, {high}], e.g. 3,5,10,20")
    return list(dict.fromkeys(values))


def number(text: str | None, option: str, kind, low, default):
    """A number option parsed here (not by argparse) so that a bad value is one UsageError line."""
    if text is None:
        return default
    try:
        value = kind(text)
    except ValueError:
        value = None
    if value is None or not value >= low or value != value:
        raise UsageError(f"{option} {text!r}: expected {'an integer' if kind is int else 'a number'} >= {low}")
    return value


def override_item(item: str) -> tuple[str, str, object]:
    """'table.key=value' (value in TOML syntax; a bare word is a string) -> (table, key, value)."""
    import re
    import tomllib

    head, sep, value = item.partition("=")
    table, dot, key = head.strip().partition(".")
    try:
        parsed = tomllib.loads(f"v = {value.strip()}")["v"] if sep and dot and key and table else None
    except tomllib.TOMLDecodeError:
        parsed = value.strip() if re.fullmatch(r"[A-Za-z_][A-Za-z0-9_-]*", value.strip()) else None
    if parsed is None:
        raise UsageError(f"--set {item!r}: expected TABLE.KEY=VALUE with a TOML value, e.g. planar_mpc.r=1.0")
    return table, key.strip(), parsed
