"""argparse argument types shared by the subcommands of ``jaxaero`` (the errors name the allowed range)."""

from __future__ import annotations

import argparse
from typing import Callable


__all__ = ["int_at_least", "float_in"]


def int_at_least(lo: int) -> Callable[[str], int]:
    """argparse ``type``: an integer >= ``lo`` (the error names the allowed range)."""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be an integer >= {lo}, got {text!r}") from None
        if v < lo:
            raise argparse.ArgumentTypeError(f"must be an integer >= {lo}, got {v}")
        return v

    parse.__name__ = f"int>={lo}"
    return parse


def float_in(lo: float, hi: float, lo_open: bool = False) -> Callable[[str], float]:
    """argparse ``type``: a float in [lo, hi] (``(lo, hi]`` with ``lo_open``; NaN is refused)."""
    must = (
        f"must be a number {'>' if lo_open else '>='} {lo}"
        if hi == float("inf")
        else f"must be a number in {'(' if lo_open else '['}{lo}, {hi}]"
    )

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{must}, got {text!r}") from None
        if not (v > lo if lo_open else v >= lo) or not v <= hi:
            raise argparse.ArgumentTypeError(f"{must}, got {v}")
        return v

    parse.__name__ = "float"
    return parse
