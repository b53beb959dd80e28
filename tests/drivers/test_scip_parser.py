"""The streaming SCIP reply parser on hand-made streams: each recovery rule, one at a time."""

from __future__ import annotations

import numpy as np

from sli.drivers.hokuyo.emulator import MODELS, sample_md_scan_bytes
from sli.drivers.hokuyo.parser import MAX_LINE, ReplyParser
from sli.drivers.hokuyo.scip import (
    ScanRequest,
    encode_reply,
    encode_value,
    parameter_line,
    scan_data_lines,
    with_checksum,
)

QT = encode_reply(b"QT", "00")
PP = encode_reply(b"PP", "00", [parameter_line(k, v) for k, v in MODELS["UTM-30LX"].pp.items()])
TM1 = encode_reply(b"TM1", "00", [with_checksum(encode_value(16777000, 4))])
SCAN = sample_md_scan_bytes("UTM-30LX", seed=0)


def feed_all(parser: ReplyParser, *chunks: bytes):
    out = []
    for chunk in chunks:
        out += parser.feed(chunk)
    return out


def test_reply_kinds_are_parsed():
    parser = ReplyParser()
    qt, pp, tm1, scan = feed_all(parser, QT + PP + TM1 + SCAN)
    assert (qt.command, qt.status, qt.data) == ("QT", "00", b"")
    assert pp.parameters == MODELS["UTM-30LX"].pp
    assert tm1.command == "TM1" and tm1.timestamp == 16777000
    assert scan.command == "MD" and scan.status == "99" and len(scan.values()) == 1081
    assert parser.replies == 4 and parser.error_total() == 0


def test_scip11_one_character_status():
    (reply,) = ReplyParser().feed(b"QT\nE\n\n")
    assert reply.status == "E"


def test_crlf_split_between_reads_is_one_line_end():
    data = QT.replace(b"\n", b"\r\n")
    parser = ReplyParser()
    out = feed_all(parser, data[:3], data[3:4], data[4:8], data[8:])  # "QT\r" | "\n" | ...
    assert [r.echo for r in out] == [b"QT"] and parser.error_total() == 0


def test_garbage_run_into_an_echo_is_skipped():
    parser = ReplyParser()
    out = feed_all(parser, b"\x00\xff#junk" + QT)
    assert [r.command for r in out] == ["QT"]
    assert parser.garbage_bytes == 7


def test_garbage_lines_are_counted_as_unexpected():
    parser = ReplyParser()
    out = feed_all(parser, b"hello\nworld\n\n" + QT)
    assert len(out) == 1 and parser.errors["unexpected"] == 2


def test_bad_checksum_drops_only_that_reply():
    bad = bytearray(SCAN)
    bad[100] = ord("0") if bad[100] != ord("0") else ord("1")
    parser = ReplyParser()
    out = feed_all(parser, QT, bytes(bad), QT)
    assert [r.command for r in out] == ["QT", "QT"]
    assert parser.errors["checksum"] == 1


def test_truncated_reply_followed_by_a_new_one():
    parser = ReplyParser()
    out = feed_all(parser, SCAN[: len(SCAN) // 2], SCAN, PP[:40], QT)
    assert [r.command for r in out] == ["MD", "QT"]
    assert parser.errors["truncated"] == 2


def test_wrong_data_length_is_malformed():
    request = ScanRequest("GD", 0, 9, 1)
    short = encode_reply(request.command(), "00", scan_data_lines(5, np.arange(100, 109), 3))
    parser = ReplyParser()
    assert feed_all(parser, short, QT)[0].command == "QT"
    assert parser.errors["malformed"] == 1


def test_status_error_reply_has_no_data():
    (reply,) = ReplyParser().feed(encode_reply(b"MD0000108001000", "04"))
    assert reply.status == "04" and reply.scan is None


def test_endless_garbage_keeps_memory_bounded_and_still_finds_the_echo():
    parser = ReplyParser()
    for _ in range(100):
        parser.feed(bytes(range(32, 127)) * 3)  # no line end at all
    assert len(parser._partial) <= MAX_LINE
    out = parser.feed(QT)
    assert [r.command for r in out] == ["QT"]


def test_mid_reply_at_end_of_data():
    parser = ReplyParser()
    parser.feed(SCAN[:-1])
    assert parser.mid_reply
    parser.feed(SCAN[-1:])
    assert not parser.mid_reply


def test_lf_after_a_later_chunk_is_a_line_end_not_half_of_crlf():
    # "junk\r" | "QT" (no line end) | "\n00P\n\n": the LF ends the QT line.
    parser = ReplyParser()
    out = feed_all(parser, b"junk\r", b"QT", b"\n00P\n\n")
    assert [r.command for r in out] == ["QT"]
