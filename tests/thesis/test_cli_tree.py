"""The one ``jaxaero`` command tree: every subcommand is there, has an example in its --help, reports bad
input in one line with exit status 2, and runs."""

import json
import subprocess
import sys

import pytest

from jaxaero import cli

COMMANDS = ["demo", "train", "eval", "mc", "roa", "tune", "identify", "reproduce"]
NESTED = {
    "tune": ["full", "outer", "outer-full", "outer-through-inner"],
    "identify": ["gc", "sweep", "observability"],
    "reproduce": ["ch3", "ch3-lti", "ch3-gc", "ch4", "ch5", "ch6", "ch6-authors", "sitl", "compare", "breakdown"],
}


def _sub(parser):
    import argparse

    return next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices


def test_every_command_is_in_one_tree_with_an_example():
    top = _sub(cli.build_parser())
    assert set(COMMANDS) <= set(top)
    for name in ("mc", "roa", "tune", "identify", "reproduce", "demo"):
        assert "example" in (top[name].epilog or ""), name
    for name, subs in NESTED.items():
        nested = _sub(top[name])
        assert set(subs) <= set(nested), name
        for s in subs:
            assert "example:\n  jaxaero " in (nested[s].epilog or ""), (name, s)


def test_bad_input_is_one_line_and_exit_status_2(capsys):
    assert cli.main(["mc", "--n", "4", "--out", "unused", "--kinds", "QSF_9"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--kinds" in err[0] and "QSF_0" in err[0]


def test_mc_runs_and_writes_its_study(tmp_path):
    out = tmp_path / "mc"
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "jaxaero",
            "mc",
            "--n",
            "2",
            "--chunk",
            "2",
            "--t-final",
            "0.05",
            "--dt",
            "0.005",
            "--kinds",
            "GC",
            "--out",
            str(out),
            "--no-progress",
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert (out / "GC").is_dir() and any((out / "GC").glob("chunk_*.npz"))
    summary = json.loads((out / "summary.json").read_text())
    assert "GC" in json.dumps(summary)


@pytest.mark.parametrize("argv", [["reproduce", "ch3", "--help"], ["tune", "outer", "--help"]])
def test_help_exits_zero(argv):
    r = subprocess.run([sys.executable, "-m", "jaxaero", *argv], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "example" in r.stdout
