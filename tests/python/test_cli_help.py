"""Every argument of every command says what it is and shows an example in its --help (issue 18)."""
import argparse
import subprocess
import sys

import pytest

from cgp.cli import build_parser


def _commands():
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices


@pytest.mark.parametrize("command", sorted(_commands()))
def test_each_argument_has_help_with_an_example(command):
    p = _commands()[command]
    lacking = []
    for a in p._actions:
        if a.dest in ("help", "quiet"):
            continue
        h = a.help or ""
        if "e.g. " not in h or h.startswith("None") or len(h.split("e.g. ")[0].strip(" ,")) < 5:
            lacking.append("/".join(a.option_strings) or a.dest)
    assert not lacking, f"cgp {command}: no help with an example for {lacking}"


def test_the_printed_help_shows_the_examples():
    r = subprocess.run([sys.executable, "-m", "cgp.cli", "batch", "--help"], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    text = " ".join(r.stdout.split())
    assert "e.g. --out sadder/" in text and "e.g. --workers 8" in text
    assert text.count("e.g.") >= 10
