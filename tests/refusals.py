"""Checks that a command refused its arguments as the standards ask: exit code 2 and one line
on stderr that names the program and the option."""

from __future__ import annotations

import subprocess
from collections.abc import Callable


def refusal_line(err: str, prog: str, *words: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"{prog}: "), err[-2000:]
    for word in words:
        assert word in lines[0], lines[0]
    return lines[0]


def parse_refused(
    call: Callable[[list[str]], object], argv: list[str], capsys, prog: str, *words: str
) -> str:
    """`call(argv)` (a parser's parse_args or a CLI's main) ends with exit code 2, returned or
    raised as SystemExit, and one line naming `words`; returns that line."""
    try:
        code = call(argv)
    except SystemExit as exit_:
        code = exit_.code
    err = capsys.readouterr().err
    assert code == 2, err
    return refusal_line(err, prog, *words)


def run_refused(result: subprocess.CompletedProcess, prog: str, *words: str) -> str:
    """A finished command exited with code 2 and one line naming `words`."""
    assert result.returncode == 2, result.stderr[-2000:]
    return refusal_line(result.stderr, prog, *words)
