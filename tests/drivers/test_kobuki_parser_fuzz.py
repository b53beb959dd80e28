"""Property-based fuzzing of the Kobuki stream parser.

Properties, on random and mutated byte streams fed in random chunks:
- no exception escapes; every byte is accounted for (accepted frames + garbage = bytes fed);
- the result does not depend on how the stream was chunked;
- every intact frame interleaved with garbage (random bytes, fake headers, bad lengths, bad
  checksums, truncated and mutated frames) is recovered, in order.

Volume: each hypothesis example checks a batch of streams built from the example's seed, so the
default profile covers ~10^5 streams in well under a minute; `SLI_FUZZ_PROFILE=kobuki-deep`
runs ten times more.
"""

import os
import random

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sli.drivers.kobuki.codec import (
    FEEDBACK_TYPES,
    HEADER,
    MAX_PAYLOAD,
    Feedback,
    FirmwareVersion,
    HardwareVersion,
    RawGyro,
    SubPayload,
    UnknownSubPayload,
    encode_frame,
    encode_records,
)
from sli.drivers.kobuki.parser import feedback_parser

settings.register_profile(
    "kobuki-ci", max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
settings.register_profile(
    "kobuki-deep", max_examples=4000, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
FUZZ = settings.get_profile(os.environ.get("SLI_FUZZ_PROFILE", "kobuki-ci"))
STREAMS_PER_EXAMPLE = 125  # x 400 examples x 2 bulk tests = 10^5 streams

SEEDS = st.integers(min_value=0, max_value=2**64 - 1)
RECORD_TYPES = list(FEEDBACK_TYPES.values())
UNKNOWN_IDS = [i for i in (0, 2, 7, 30, 99, 200, 255) if i not in FEEDBACK_TYPES]


def random_record(rng: random.Random, cls: type[SubPayload]) -> bytes:
    """The bytes of one record of type `cls` with random contents (every content is valid)."""
    if cls is RawGyro:
        n = rng.randrange(4)
        data = bytes((rng.randrange(256), 3 * n)) + rng.randbytes(6 * n)
    elif cls in (HardwareVersion, FirmwareVersion) and rng.random() < 0.3:
        data = rng.randbytes(2)  # legacy 2-byte version
    else:
        data = rng.randbytes(cls.STRUCT.size)
    return bytes((cls.ID, len(data))) + data


def random_frame(rng: random.Random) -> bytes:
    """A valid feedback frame of random records (repeats and unknown IDs included) with no header
    after its own and no 0xAA checksum: a frame could, by design, lose to a valid frame that
    starts inside it (a following 0x55 would make its checksum byte a header)."""
    while True:
        payload = b""
        for _ in range(rng.randrange(1, 9)):
            if rng.random() < 0.15:
                data = rng.randbytes(rng.randrange(12))
                record = bytes((rng.choice(UNKNOWN_IDS), len(data))) + data
            else:
                record = random_record(rng, rng.choice(RECORD_TYPES))
            if len(payload) + len(record) <= MAX_PAYLOAD:
                payload += record
        frame = encode_frame(payload)
        if HEADER not in frame[1:] and frame[-1] != 0xAA:
            return frame


def noisy_bytes(rng: random.Random, n: int) -> bytes:
    """Random bytes rich in header bytes, so that fake headers are common."""
    if rng.random() < 0.5:
        return rng.randbytes(n)
    return bytes(rng.choice((0xAA, 0x55, 0xAA, 0x00, rng.randrange(256))) for _ in range(n))


def garbage(rng: random.Random) -> bytes:
    kind = rng.randrange(7)
    if kind == 0:
        return noisy_bytes(rng, rng.randrange(1, 40))
    if kind == 1:  # header with an impossible LEN (0xAA misread as LEN among them)
        return HEADER + bytes(
            (rng.choice([0, 1, 0xAA, 0xFF, rng.randrange(MAX_PAYLOAD + 1, 256)]),)
        )
    if kind == 2:  # header with a plausible LEN and random bytes
        return HEADER + bytes((rng.randrange(2, MAX_PAYLOAD + 1),)) + noisy_bytes(rng, 5)
    frame = bytearray(random_frame(rng))
    if kind == 3:  # bad checksum
        frame[-1] ^= rng.randrange(1, 256)
    elif kind == 4:  # truncated anywhere, header included
        del frame[rng.randrange(1, len(frame)) :]
    elif kind == 5:  # one payload byte changed
        frame[rng.randrange(3, len(frame) - 1)] ^= rng.randrange(1, 256)
    else:  # a few random mutations: insert, delete, overwrite
        for _ in range(rng.randrange(1, 4)):
            i = rng.randrange(len(frame) + 1)
            op = rng.randrange(3)
            if op == 0:
                frame[i:i] = noisy_bytes(rng, rng.randrange(1, 4))
            elif op == 1 and len(frame) > 1:
                del frame[i : i + rng.randrange(1, 4)]
            else:
                frame[i : i + 1] = bytes((rng.choice((0xAA, 0x55, rng.randrange(256))),))
    return bytes(frame)


def chunks(rng: random.Random, data: bytes) -> list[bytes]:
    out, i = [], 0
    while i < len(data):
        n = rng.choice((1, 2, 7, 64, 81, 500))
        out.append(data[i : i + n])
        i += n
    return out


def parse(pieces: list[bytes]) -> tuple[list[Feedback], dict[str, int], int]:
    parser = feedback_parser()
    frames = []
    for piece in pieces:
        frames += parser.feed(piece)
    frames += parser.finish()
    assert parser.buffered == 0
    return frames, parser.counters.as_dict(), parser.frame_bytes


def check_stream(rng: random.Random, data: bytes) -> list[Feedback]:
    """Parse whole and chunked; both must agree and account for every byte."""
    whole = parse([data])
    chunked = parse(chunks(rng, data))
    assert chunked == whole
    frames, counts, frame_bytes = whole
    assert frame_bytes + counts["garbage_bytes"] == len(data)
    return frames


def is_subsequence(wanted: list[Feedback], got: list[Feedback]) -> bool:
    it = iter(got)
    return all(any(w == g for g in it) for w in wanted)


def interleaved_stream(rng: random.Random) -> tuple[bytes, list[Feedback]]:
    data, intact = bytearray(), []
    for _ in range(rng.randrange(1, 8)):
        for _ in range(rng.randrange(3)):
            data += garbage(rng)
        frame = random_frame(rng)
        data += frame
        intact.append(Feedback.decode(frame[3:-1]))
    if rng.random() < 0.5:
        data += garbage(rng)
    return bytes(data), intact


@FUZZ
@given(SEEDS)
def test_random_streams_never_raise_and_account_for_every_byte(seed):
    rng = random.Random(seed)
    for _ in range(STREAMS_PER_EXAMPLE):
        pieces = [noisy_bytes(rng, rng.randrange(200))]
        if rng.random() < 0.5:
            pieces.append(garbage(rng))
        check_stream(rng, b"".join(pieces))


@FUZZ
@given(SEEDS)
def test_intact_frames_are_recovered_from_garbage(seed):
    rng = random.Random(seed)
    for _ in range(STREAMS_PER_EXAMPLE):
        data, intact = interleaved_stream(rng)
        frames = check_stream(rng, data)
        assert is_subsequence(intact, frames), data.hex()


@settings(FUZZ, max_examples=min(FUZZ.max_examples, 300))
@given(st.binary(max_size=400), st.lists(st.integers(0, 2**32 - 1), max_size=6), SEEDS)
def test_hypothesis_bytes_with_frames_spliced_in(noise, cuts, seed):
    """Hypothesis-shaped garbage (it shrinks well) with intact frames spliced in at `cuts`."""
    rng = random.Random(seed)
    positions = sorted({c % (len(noise) + 1) for c in cuts})
    data, intact, last = bytearray(), [], 0
    for pos in positions:
        data += noise[last:pos]
        frame = random_frame(rng)
        data += frame
        intact.append(Feedback.decode(frame[3:-1]))
        last = pos
    data += noise[last:]
    frames = check_stream(rng, bytes(data))
    assert is_subsequence(intact, frames)


def test_frame_holding_a_header_waits_only_until_decidable():
    """A payload may hold AA 55 with a plausible LEN: the frame is kept back until the bytes
    after it show that no longer valid frame starts there, then accepted."""
    payload = bytes((99, 6, 0xAA, 0x55, 0x20, 1, 2, 3))
    frame = encode_records(UnknownSubPayload(99, payload[2:]))
    parser = feedback_parser()
    assert parser.feed(frame) == []  # the inner candidate (LEN 0x20) is still incomplete
    [fb] = parser.feed(bytes(40))
    assert fb.unknown == (UnknownSubPayload(99, payload[2:]),)
    assert parser.counters.total_errors() == 0
