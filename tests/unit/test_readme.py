"""README.md's examples are doc tests: its Python blocks run as written (in a temporary directory),
its ``fpmflow`` commands parse, and the presets and parameters they name exist. The client
examples are checked against a real service in tests/service/test_readme.py."""

from __future__ import annotations

import pytest

from fpm_core.cli import build_parser, load_case
from fpm_core.presets import PRESETS

from ..readme import blocks, shell_commands

SOLVER_BLOCKS = [b for b in blocks("python") if "fpmflow_client" not in b]


def test_the_readme_has_the_examples_these_tests_cover():
    assert SOLVER_BLOCKS and len(shell_commands("fpmflow")) >= 8


@pytest.mark.parametrize("code", SOLVER_BLOCKS, ids=[f"block{i}" for i in range(len(SOLVER_BLOCKS))])
def test_python_block_runs(code, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    exec(compile(code, "README.md", "exec"), {"__name__": "__readme__"})
    assert capsys.readouterr().out  # each block shows what it computed


@pytest.mark.parametrize("argv", shell_commands("fpmflow"), ids=" ".join)
def test_fpmflow_command_parses(argv):
    try:
        args = build_parser().parse_args(argv)
    except SystemExit:
        pytest.fail(f"README: `fpmflow {' '.join(argv)}` is not a valid command line")
    if args.command == "run" and args.case in PRESETS:
        load_case(args.case, args.set)  # the preset's parameters and spec fields exist
