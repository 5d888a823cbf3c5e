"""The code blocks of README.md, for the tests that run or check them as doc examples."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"

_FENCE = re.compile(r"^```(\w+)\n(.*?)^```$", re.S | re.M)
_SEPARATORS = {";", "&&", "||", "|", "&", ">", ">>", "<"}
_SUBSTITUTION = re.compile(r"^\w+=\$\(")  # ID=$(curl …


def blocks(language: str) -> list[str]:
    """The README's fenced blocks in ``language`` (``python``, ``bash``), in order."""
    return [body for lang, body in _FENCE.findall(README.read_text()) if lang == language]


def shell_commands(program: str) -> list[list[str]]:
    """The argument lists of every ``program …`` command in the README's bash blocks, also inside
    ``VAR=$(…)`` (comments, line continuations, redirections and the rest of a pipeline removed)."""
    out = []
    for block in blocks("bash"):
        for line in block.replace("\\\n", " ").splitlines():
            lexer = shlex.shlex(line, posix=True, punctuation_chars=";&|<>")
            lexer.whitespace_split, lexer.commenters = True, "#"
            command: list[str] = []
            for token in [*lexer, ";"]:
                if token not in _SEPARATORS:
                    command.append(_SUBSTITUTION.sub("", token) if not command else token)
                    continue
                if command and command[0] == program:
                    out.append(command[1:])
                command = [] if token != ">" else ["(redirect target)"]
    return out
