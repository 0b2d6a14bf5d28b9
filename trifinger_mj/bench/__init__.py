"""Benchmark and experiment commands: `python -m trifinger_mj.bench NAME` (`--help` lists them)."""

from __future__ import annotations

import argparse
from collections.abc import Container


def choices(parser: argparse.ArgumentParser, name: str, text: str, known: Container[str]) -> list[str]:
    """A comma-separated option's values; an unknown one ends the command with the allowed values named."""
    chosen = text.split(",")
    unknown = [c for c in chosen if c not in known]
    if unknown:
        parser.error(f"unknown {name}(s) {unknown}; allowed: {list(known)}")
    return chosen
