"""The udev rules: parsed with udev's own key/operator rules, and checked for the device facts.

The udev of this Debian (systemd 252) has no `udevadm verify` (it came in 253), and
`udevadm test` applies permissions to real device nodes, so the check here is a parser written
to udev-rules.c's table of keys and operators, kept slightly stricter than udev: it also demands
the comma between tokens that newer udev warns about. It rejects what udev rejects ("Invalid
key", "Invalid operator for ...") and what udev silently mis-reads (unquoted values).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import pytest
from locations import ROOT

RULES = ROOT / "systemd" / "99-sli-robot.rules"

MATCH = frozenset({"==", "!="})
ASSIGN = frozenset({"=", "+=", "-=", ":="})
# key -> (operators udev accepts, whether it takes {attribute}: True required, None optional).
KEYS: dict[str, tuple[frozenset[str], bool | None]] = {
    "ACTION": (MATCH, False),
    "DEVPATH": (MATCH, False),
    "KERNEL": (MATCH, False),
    "KERNELS": (MATCH, False),
    "SUBSYSTEM": (MATCH, False),
    "SUBSYSTEMS": (MATCH, False),
    "DRIVER": (MATCH, False),
    "DRIVERS": (MATCH, False),
    "TAGS": (MATCH, False),
    "RESULT": (MATCH, False),
    "ATTRS": (MATCH, True),
    "CONST": (MATCH, True),
    "TEST": (MATCH, None),
    "PROGRAM": (MATCH | {"="}, False),
    "IMPORT": (MATCH | {"="}, True),
    "NAME": (MATCH | {"=", ":="}, False),
    "SYMLINK": (MATCH | {"=", "+=", ":="}, False),
    "TAG": (MATCH | ASSIGN, False),
    "ENV": (MATCH | {"=", "+=", ":="}, True),
    "ATTR": (MATCH | {"=", ":="}, True),
    "SYSCTL": (MATCH | {"=", ":="}, True),
    "OWNER": (frozenset({"=", ":="}), False),
    "GROUP": (frozenset({"=", ":="}), False),
    "MODE": (frozenset({"=", ":="}), False),
    "SECLABEL": (frozenset({"=", "+=", ":="}), True),
    "RUN": (frozenset({"=", "+=", ":="}), None),
    "OPTIONS": (frozenset({"=", "+=", ":="}), False),
    "LABEL": (frozenset({"="}), False),
    "GOTO": (frozenset({"="}), False),
}
TOKEN = re.compile(
    r'\s*(?P<key>[A-Z_]+)(?:\{(?P<attr>[^{}"]+)\})?\s*(?P<op>==|!=|\+=|-=|:=|=)\s*"(?P<value>[^"]*)"\s*'
)


@dataclass(frozen=True)
class Token:
    key: str
    attr: str | None
    op: str
    value: str


class RuleError(ValueError):
    pass


def parse_rules(text: str) -> list[list[Token]]:
    """Rules as lists of tokens; raises RuleError naming the line of the first mistake."""
    rules = []
    for number, line in _logical_lines(text):
        try:
            rules.append(_parse_rule(line))
        except RuleError as error:
            raise RuleError(f"line {number}: {error}") from None
    return rules


def _logical_lines(text: str) -> list[tuple[int, str]]:
    """Non-comment lines with backslash continuations joined, each with its first line number."""
    lines, pending, start = [], "", 0
    for number, raw in enumerate(text.splitlines(), 1):
        if not pending:
            start = number
            if not raw.strip() or raw.lstrip().startswith("#"):
                continue
        if raw.endswith("\\"):
            pending += raw[:-1]
            continue
        lines.append((start, pending + raw))
        pending = ""
    if pending:
        raise RuleError(f"line {start}: continuation at the end of the file")
    return lines


def _parse_rule(line: str) -> list[Token]:
    tokens, pos = [], 0
    while pos < len(line):
        match = TOKEN.match(line, pos)
        if match is None:
            raise RuleError(f"cannot parse {line[pos:].strip()[:40]!r}")
        tokens.append(_check(Token(match["key"], match["attr"], match["op"], match["value"])))
        pos = match.end()
        if pos < len(line):
            if line[pos] != ",":
                raise RuleError(f"expected ',' before {line[pos:].strip()[:40]!r}")
            pos += 1
            if not line[pos:].strip():
                raise RuleError("trailing ','")
    # LABEL="x" alone is a GOTO target; any other rule needs something to match.
    if not any(t.op in MATCH or t.key == "LABEL" for t in tokens):
        raise RuleError("a rule without a match key applies to every device")
    return tokens


def _check(token: Token) -> Token:
    if token.key not in KEYS:
        raise RuleError(f"invalid key {token.key!r}")
    operators, takes_attr = KEYS[token.key]
    if token.op not in operators:
        raise RuleError(f"invalid operator {token.op!r} for {token.key}")
    if takes_attr is True and token.attr is None:
        raise RuleError(f"{token.key} needs an {{attribute}}")
    if takes_attr is False and token.attr is not None:
        raise RuleError(f"{token.key} takes no {{attribute}}")
    if token.key == "MODE" and not re.fullmatch(r"0?[0-7]{3,4}", token.value):
        raise RuleError(f"MODE {token.value!r} is not octal")
    return token


def _rule_with_symlink(name: str) -> list[Token]:
    rules = [r for r in parse_rules(RULES.read_text()) if Token("SYMLINK", None, "+=", name) in r]
    assert len(rules) == 1, f"exactly one rule must create /dev/{name}"
    return rules[0]


def test_rules_file_parses() -> None:
    assert len(parse_rules(RULES.read_text())) == 2


def test_kobuki_rule() -> None:
    rule = _rule_with_symlink("kobuki")
    for token in [
        Token("SUBSYSTEM", None, "==", "tty"),
        Token("ATTRS", "idVendor", "==", "0403"),
        Token("ATTRS", "idProduct", "==", "6001"),
        Token("ATTRS", "serial", "==", "kobuki*"),
        Token("ATTR", "device/latency_timer", "=", "1"),
        Token("GROUP", None, "=", "dialout"),
        Token("ENV", "ID_MM_DEVICE_IGNORE", "=", "1"),
    ]:
        assert token in rule, token


def test_hokuyo_rule() -> None:
    rule = _rule_with_symlink("hokuyo")
    for token in [
        Token("SUBSYSTEM", None, "==", "tty"),
        Token("KERNEL", None, "==", "ttyACM[0-9]*"),
        Token("ATTRS", "idVendor", "==", "15d1"),
        Token("GROUP", None, "=", "dialout"),
        Token("ENV", "ID_MM_DEVICE_IGNORE", "=", "1"),
    ]:
        assert token in rule, token


def test_ports_are_not_world_writable() -> None:
    for name in ("kobuki", "hokuyo"):
        modes = [t.value for t in _rule_with_symlink(name) if t.key == "MODE"]
        assert modes == ["0660"], name


@pytest.mark.parametrize(
    ("line", "message"),
    [
        ('SUBSYSTEM=="tty", ATTRS{idVendor}="0403", SYMLINK+="x"', "invalid operator '='"),
        ('SUBSYSTEM=="tty", MODE=="0660"', "invalid operator '=='"),
        ('SUBSYSTEM=="tty", FOO=="bar"', "invalid key 'FOO'"),
        ('SUBSYSTEM=="tty" GROUP="dialout"', "expected ','"),
        ('SUBSYSTEM=="tty", GROUP=dialout', "cannot parse"),
        ('SUBSYSTEM=="tty", ATTR="1"', "needs an {attribute}"),
        ('SUBSYSTEM{x}=="tty", GROUP="dialout"', "takes no {attribute}"),
        ('SUBSYSTEM=="tty", MODE="rw-rw----"', "not octal"),
        ('GROUP="dialout", SYMLINK+="x"', "without a match key"),
        ('SUBSYSTEM=="tty", GROUP+="dialout"', "invalid operator '+='"),
        ('SUBSYSTEM=="tty", SYMLINK-="kobuki"', "invalid operator '-='"),
        ('SUBSYSTEM=="tty", GROUP="dialout",', "trailing ','"),
        ('SUBSYSTEM=="tty", \\', "continuation at the end"),
    ],
)
def test_parser_rejects_broken_rules(line: str, message: str) -> None:
    with pytest.raises(RuleError, match=re.escape(message)):
        parse_rules(f"# a comment\n\n{line}\n")


def test_parser_reports_the_line_of_a_continued_rule() -> None:
    text = RULES.read_text().replace('GROUP="dialout", MODE="0660", \\', 'GROUP="dialout" \\', 1)
    with pytest.raises(RuleError, match=r"line 9: expected ','"):
        parse_rules(text)


def test_parser_accepts_the_rest_of_udev_syntax() -> None:
    text = "\n".join(
        [
            'ACTION!="add|change", GOTO="sli_end"',
            'SUBSYSTEM=="tty", ENV{ID_BUS}=="usb", IMPORT{builtin}="usb_id", TAG+="systemd"',
            'KERNEL=="ttyUSB*", TAG-="old", OWNER:="root", RUN+="/bin/true %k"',
            'SUBSYSTEMS=="usb", DRIVERS=="ftdi_sio", TEST{0644}=="latency_timer", NAME="x"',
            'LABEL="sli_end"',
        ]
    )
    assert [len(rule) for rule in parse_rules(text)] == [2, 4, 4, 4, 1]
