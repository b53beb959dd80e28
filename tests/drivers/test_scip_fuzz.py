"""Property-based fuzzing of the SCIP reply parser (hypothesis).

Each hypothesis example draws a stream and a seed; the seed then derives a batch of further
streams (random chunkings, mutations, garbage), so a default run covers well over 10^5 streams
in seconds. Properties: no exception escapes, memory stays bounded, every reply the parser
returns is internally consistent, and every intact reply interleaved with garbage is recovered.
"""

from __future__ import annotations

import random
import time

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sli.drivers.hokuyo.emulator import MODELS
from sli.drivers.hokuyo.parser import MAX_LINE, Reply, ReplyParser
from sli.drivers.hokuyo.scip import (
    ScanRequest,
    encode_reply,
    encode_value,
    parameter_line,
    scan_data_lines,
    with_checksum,
)

BATCH = 120  # derived streams per hypothesis example
EXAMPLES = 400
FUZZ = settings(
    max_examples=EXAMPLES,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


def _scan(code: str, start: int, end: int, cluster: int, stamp: int, seed: int) -> bytes:
    request = ScanRequest(code, start, end, cluster, 0, 0)
    limit = 4095 if request.width == 2 else 60000
    values = np.random.default_rng(seed).integers(0, limit, request.n_values)
    status = "00" if code[0] == "G" else "99"
    return encode_reply(request.command(), status, scan_data_lines(stamp, values, request.width))


def _corpus() -> list[bytes]:
    pp = MODELS["UTM-30LX"].pp
    return [
        encode_reply(b"QT", "00"),
        encode_reply(b"QT", "E"),
        encode_reply(b"BM", "02"),
        encode_reply(b"SCIP2.0", "0E"),
        encode_reply(b"TM0", "00"),
        encode_reply(b"TM1", "00", [with_checksum(encode_value(16777215, 4))]),
        encode_reply(b"VV", "00", [parameter_line(k, v) for k, v in MODELS["URG-04LX"].vv.items()]),
        encode_reply(b"PP", "00", [parameter_line(k, v) for k, v in pp.items()]),
        encode_reply(b"MD0000108001000", "00"),
        encode_reply(b"MD0000108001000", "04"),
        _scan("GD", 0, 0, 1, 7, 1),  # one value
        _scan("GD", 10, 30, 1, 9, 2),  # 63 characters: one line
        _scan("MD", 10, 31, 1, 11, 3),  # 66 characters: straddles two lines
        _scan("MS", 0, 99, 1, 13, 4),  # 2-character encoding
        _scan("GS", 0, 100, 7, 15, 5),  # clusters
        _scan("MD", 0, 1080, 1, 16777000, 6),  # a full UTM-30LX scan
    ]


CORPUS = _corpus()
CORPUS_REPLIES = [ReplyParser().feed(r)[0] for r in CORPUS]
SMALL = [i for i, r in enumerate(CORPUS) if len(r) < 400]


def _chunks(rng: random.Random, data: bytes) -> list[bytes]:
    cuts = sorted(rng.randrange(len(data) + 1) for _ in range(rng.randrange(0, 6)))
    return [data[a:b] for a, b in zip([0, *cuts], [*cuts, len(data)], strict=True)]


def _feed(data: bytes, rng: random.Random) -> tuple[list[Reply], ReplyParser]:
    parser = ReplyParser()
    out: list[Reply] = []
    for chunk in _chunks(rng, data):
        out += parser.feed(chunk)
        assert len(parser._partial) <= MAX_LINE
    return out, parser


def _consistent(reply: Reply) -> None:
    """Whatever the parser accepts decodes: a scan has exactly the values its echo implies."""
    if reply.scan is not None:
        assert reply.timestamp is not None
        assert len(reply.values()) == reply.scan.n_values


def _garbage(rng: random.Random) -> bytes:
    """Random bytes, biased towards what confuses a line parser (line ends, SCIP characters,
    command letters, fragments of real replies). Without ';', which would turn an echo that
    follows into a tag: an ambiguity of the wire format, not of the parser."""
    kind = rng.randrange(4)
    if kind == 0:
        data = rng.randbytes(rng.randrange(0, 80))
    elif kind == 1:
        alphabet = b"\n\r0123456789:PbMDGSQTVI\x00\xff" + bytes(range(0x30, 0x70))
        data = bytes(rng.choice(alphabet) for _ in range(rng.randrange(0, 80)))
    elif kind == 2:  # a cut-off real reply
        reply = rng.choice(CORPUS)
        data = reply[: rng.randrange(len(reply) - 1)]
    else:
        data = b""
    return data.replace(b";", b"")


def _mutate(rng: random.Random, data: bytes) -> bytes:
    buf = bytearray(data)
    for _ in range(rng.randrange(1, 6)):
        op = rng.randrange(5)
        pos = rng.randrange(len(buf) + 1)
        if op == 0 and buf:  # flip a bit
            i = min(pos, len(buf) - 1)
            buf[i] ^= 1 << rng.randrange(8)
        elif op == 1:  # delete a run
            del buf[pos : pos + rng.randrange(1, 40)]
        elif op == 2:  # insert random bytes
            buf[pos:pos] = rng.randbytes(rng.randrange(1, 20))
        elif op == 3:  # duplicate a run
            buf[pos:pos] = buf[pos : pos + rng.randrange(1, 200)]
        else:  # line ends swapped
            buf = bytearray(bytes(buf).replace(b"\n", rng.choice([b"\r", b"\r\n", b"\n"])))
    return bytes(buf)


def _report(name: str, streams: int, start: float) -> None:
    print(f"{name}: {streams} streams in {time.perf_counter() - start:.1f} s")


def test_random_byte_streams_never_raise():
    count = 0
    start = time.perf_counter()

    @FUZZ
    @given(st.binary(max_size=400), st.integers(0, 2**32))
    def run(data: bytes, seed: int) -> None:
        nonlocal count
        rng = random.Random(seed)
        streams = [data] + [
            rng.randbytes(rng.randrange(0, 300)) if i % 2 else _garbage(rng) * 3
            for i in range(BATCH)
        ]
        for stream in streams:
            out, _ = _feed(stream, rng)
            for reply in out:
                _consistent(reply)
        count += len(streams)

    run()
    _report("random", count, start)
    assert count >= EXAMPLES * BATCH


def test_mutated_streams_never_raise_and_accept_only_consistent_replies():
    count = 0
    start = time.perf_counter()

    @FUZZ
    @given(st.lists(st.sampled_from(SMALL), min_size=1, max_size=6), st.integers(0, 2**32))
    def run(indices: list[int], seed: int) -> None:
        nonlocal count
        rng = random.Random(seed)
        clean = b"".join(CORPUS[i] for i in indices)
        for _ in range(BATCH):
            out, parser = _feed(_mutate(rng, clean), rng)
            for reply in out:
                _consistent(reply)
            assert parser.replies == len(out)
        count += BATCH

    run()
    _report("mutated", count, start)
    assert count >= EXAMPLES * BATCH


def test_every_intact_reply_between_garbage_is_recovered():
    count = 0
    start = time.perf_counter()

    @FUZZ
    @given(
        st.lists(st.integers(0, len(CORPUS) - 1), min_size=1, max_size=5),
        st.binary(max_size=60),
        st.integers(0, 2**32),
    )
    def run(indices: list[int], first_garbage: bytes, seed: int) -> None:
        nonlocal count
        rng = random.Random(seed)
        for k in range(BATCH // 2):
            order = indices if k == 0 else [rng.randrange(len(CORPUS)) for _ in indices]
            parts = [first_garbage.replace(b";", b"") if k == 0 else _garbage(rng)]
            for i in order:
                parts += [CORPUS[i], _garbage(rng)]
            out, _ = _feed(b"".join(parts), rng)
            expected = iter(out)
            for i in order:  # the intact replies appear, in order, among what was parsed
                want = CORPUS_REPLIES[i]
                assert any(got == want for got in expected), (i, parts)
            count += 1

    run()
    _report("interleaved", count, start)
    assert count >= EXAMPLES * BATCH // 2
