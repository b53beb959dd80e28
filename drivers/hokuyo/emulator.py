"""A Hokuyo UTM-30LX / URG-04LX that speaks SCIP 2.0 on a pseudo-terminal.

The driver under test opens the pty slave (or a symlink to it, as udev's /dev/hokuyo would be)
exactly as it opens the real device. The emulator answers VV/PP/II/BM/QT/RS/RT/TM0-2/GD/GS/
MD/MS/SCIP2.0, streams MD scans at the model's scan rate with ranges from a callback (the
simulator) or scripted data, and injects faults: garbage, bad checksums, truncated replies,
stalls, unplug/replug (the symlink vanishes and comes back on a new pty), and bad start states
(SCIP 1.1 boot, still streaming, stuck in time-adjust mode).

    python -m sli.drivers.hokuyo.emulator --model UTM-30LX --link /tmp/hokuyo
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

import numpy as np

from sli.drivers.hokuyo.geometry import ScanGeometry
from sli.drivers.hokuyo.scip import (
    TIMESTAMP_CHARS,
    TIMESTAMP_MODULUS,
    ScanRequest,
    ScipError,
    command_code,
    encode_reply,
    encode_value,
    parameter_line,
    scan_data_lines,
    with_checksum,
)
from sli.drivers.pty_device import PtyDevice, PtyEmulator
from sli.options.numbers import integer
from sli.options.parser import OneLineParser

# host ns of step 0 → metres over AMIN..AMAX in the `Scan` convention: +inf = nothing within
# range, NaN = an invalid reading; each is sent as the model's error code for it
RangeSource = Callable[[int], np.ndarray]


@dataclass(frozen=True)
class ModelSpec:
    name: str
    pp: dict[str, str]
    vv: dict[str, str]
    boots_scip1: bool  # the URG-04LX powers up in SCIP 1.1
    no_echo_code: int  # value sent where nothing is within range (+inf, or beyond DMAX)
    too_near_code: int  # value sent for a return closer than DMIN
    invalid_code: int  # value sent for an invalid reading (NaN)

    @property
    def geometry(self) -> ScanGeometry:
        return ScanGeometry.from_pp(self.pp)


MODELS: dict[str, ModelSpec] = {
    "UTM-30LX": ModelSpec(
        name="UTM-30LX",
        pp={
            "MODL": "UTM-30LX",
            "DMIN": "23",
            "DMAX": "60000",
            "ARES": "1440",
            "AMIN": "0",
            "AMAX": "1080",
            "AFRT": "540",
            "SCAN": "2400",
        },
        vv={
            "VEND": "Hokuyo Automatic Co.,Ltd.",
            "PROD": "SOKUIKI Sensor TOP-URG UTM-30LX",
            "FIRM": "1.20.00(17/Jul./2013)",
            "PROT": "SCIP 2.0",
            "SERI": "H0000001",
        },
        boots_scip1=False,
        no_echo_code=1,  # "no object in the range"
        too_near_code=2,  # "object is too near"
        invalid_code=5,  # "other errors"
    ),
    "URG-04LX": ModelSpec(
        name="URG-04LX",
        pp={
            "MODL": "URG-04LX(Hokuyo Automatic Co.,Ltd.)",
            "DMIN": "20",
            "DMAX": "5600",
            "ARES": "1024",
            "AMIN": "44",
            "AMAX": "725",
            "AFRT": "384",
            "SCAN": "600",
        },
        vv={
            "VEND": "Hokuyo Automatic Co.,Ltd.",
            "PROD": "SOKUIKI Sensor URG-04LX",
            "FIRM": "3.4.03(17/Dec./2007)",
            "PROT": "SCIP 2.0",
            "SERI": "H0000002",
        },
        boots_scip1=True,
        # Its code table has no "no object" (the driver reads every code as NaN); 0 ("possibly
        # at 22 m") is the commonest code in the real capture in tests/data/real/hokuyo.
        no_echo_code=0,
        too_near_code=6,
        invalid_code=10,  # "others"
    ),
}


def room_ranges(geometry: ScanGeometry) -> RangeSource:
    """Scripted data: a static 6 m × 4 m room seen from 1 m off its centre, with a doorway
    (nothing within range: +inf) on the left and a glass pane (invalid readings: NaN) on the
    right, so distances, no-returns and invalid steps all occur."""
    n = geometry.n_steps
    angles = geometry.angles(geometry.amin, n).astype(np.float64)
    c, s = np.cos(angles), np.sin(angles)
    with np.errstate(divide="ignore"):
        tx = np.where(c > 0, 2.0 / c, np.where(c < 0, -4.0 / c, np.inf))
        ty = np.where(s > 0, 2.0 / s, np.where(s < 0, -2.0 / s, np.inf))
    ranges = np.minimum(tx, ty)
    ranges[(angles > 0.9) & (angles < 1.1)] = np.inf  # doorway: nothing within range
    ranges[(angles > -1.1) & (angles < -0.9)] = np.nan  # glass: no valid distance
    return lambda _t_ns: ranges


@dataclass
class ScanRecord:
    """What the emulator sent for one scan (tests compare the driver's view to this)."""

    sensor_ms: int  # 24-bit timestamp in the reply
    step0_ns: int  # host time the scan started (step 0)
    sent_ns: int  # host time the reply was handed to the pty
    values: np.ndarray  # integer values sent


@dataclass
class _Stream:
    request: ScanRequest
    next_start_ns: int
    remaining: int  # 0 = endless
    echo_tag: bytes = b""  # the command's ";tag", echoed with every scan


@dataclass
class _Faults:
    garbage: deque[bytes] = field(default_factory=deque)
    corrupt_scans: int = 0
    truncate_scans: int = 0
    stalled_until_ns: int = 0


class HokuyoEmulator(PtyEmulator):
    """One emulated sensor on a pty. `port` is the path a driver opens (the symlink if `link`
    is given). Start with `start()` (or as a context manager), stop with `close()`."""

    def __init__(
        self,
        model: str = "UTM-30LX",
        *,
        link: str | os.PathLike[str] | None = None,
        ranges: RangeSource | Sequence[np.ndarray] | None = None,
        start_time_ms: int = 0,
        clock_skew_ppm: float = 0.0,
        start_state: str = "boot",
        clock: Callable[[], int] = time.monotonic_ns,
    ) -> None:
        if model not in MODELS:
            raise ValueError(f"unknown model {model!r}; choose from {', '.join(MODELS)}")
        if start_state not in ("boot", "streaming", "time_adjust"):
            raise ValueError(f"unknown start state {start_state!r}")
        self.spec = MODELS[model]
        self.geometry = self.spec.geometry
        self._clock = clock
        self._ranges = self._range_source(ranges)
        self._start_time_ms = start_time_ms
        self._skew = 1.0 + clock_skew_ppm * 1e-6
        self._start_state = start_state
        self._lock = threading.Lock()
        self._faults = _Faults()
        self._pty = PtyDevice(self, self._lock, link, name="hokuyo-emulator", clock=clock)
        self.scans: deque[ScanRecord] = deque(maxlen=4000)
        self.commands: deque[bytes] = deque(maxlen=1000)
        self._power_on()

    # --- public API -------------------------------------------------------------------------

    def sensor_ms(self, now_ns: int | None = None) -> int:
        """The sensor's 24-bit millisecond counter at host time `now_ns`."""
        t = self._clock() if now_ns is None else now_ns
        elapsed_ms = (t - self._boot_ns) * self._skew / 1e6
        return int(self._timer_origin_ms + elapsed_ms) % TIMESTAMP_MODULUS

    @property
    def streaming(self) -> bool:
        return self._stream is not None

    # fault injection (thread-safe; takes effect in the emulator thread)

    def inject_garbage(self, data: bytes) -> None:
        with self._lock:
            self._faults.garbage.append(bytes(data))

    def corrupt_scans(self, n: int = 1) -> None:
        """The next `n` scans carry a wrong checksum on one data line."""
        with self._lock:
            self._faults.corrupt_scans += n

    def truncate_scans(self, n: int = 1) -> None:
        """The next `n` scans are cut off halfway (no rest, no empty line)."""
        with self._lock:
            self._faults.truncate_scans += n

    def stall(self, seconds: float) -> None:
        """Say nothing and ignore everything for `seconds` (the scan schedule keeps turning)."""
        with self._lock:
            self._faults.stalled_until_ns = self._clock() + int(seconds * 1e9)

    def unplug(self) -> None:
        """The device vanishes: pty closed, symlink removed. State is lost (power cycle)."""
        self._pty.unplug()

    def replug(self) -> None:
        """The device comes back on a new pty (the symlink points at it), freshly powered."""
        self._pty.replug(self._power_on)

    # --- device state -----------------------------------------------------------------------

    def _power_on(self) -> None:
        self._scip2 = not self.spec.boots_scip1
        self._laser_on = False
        self._time_adjust = False
        self._stream: _Stream | None = None
        self._inbuf = b""
        self._boot_ns = self._clock()
        self._timer_origin_ms = self._start_time_ms
        if self._start_state == "streaming":
            self._scip2, self._laser_on = True, True
            g = self.geometry
            request = ScanRequest("MD", g.amin, g.amax, 1, 0, 0)
            self._stream = _Stream(request, self._boot_ns, 0)
        elif self._start_state == "time_adjust":
            self._scip2, self._time_adjust = True, True

    def _range_source(self, ranges: RangeSource | Sequence[np.ndarray] | None) -> RangeSource:
        if ranges is None:
            return room_ranges(self.geometry)
        if callable(ranges):
            return ranges
        frames = [np.asarray(r, dtype=np.float64) for r in ranges]
        if not frames or any(f.shape != (self.geometry.n_steps,) for f in frames):
            raise ValueError(f"scripted ranges need {self.geometry.n_steps} values per scan")
        counter = iter(range(1 << 62))
        return lambda _t: frames[next(counter) % len(frames)]

    # --- the device model (`PtyDevice` calls these with the lock held) ---------------------

    def receive(self, data: bytes) -> bytes:
        """Command bytes from the host; the answers to every complete line."""
        if self._clock() < self._faults.stalled_until_ns:
            return b""  # stalled: deaf as well as silent
        self._inbuf += data
        out = bytearray()
        while True:
            cut = min(
                (i for i in (self._inbuf.find(b"\n"), self._inbuf.find(b"\r")) if i >= 0),
                default=-1,
            )
            if cut < 0:
                break
            line, self._inbuf = self._inbuf[:cut], self._inbuf[cut + 1 :]
            if line:
                self.commands.append(line)
                out += self._answer(line)
        self._inbuf = self._inbuf[-256:]
        return bytes(out)

    def poll(self, plugged: bool = True) -> bytes:
        """Injected garbage, and the scan that is due (if streaming)."""
        now = self._clock()
        if not plugged:
            self._stream_due(now)  # nobody hears it
            return b""
        garbage = b""
        if now >= self._faults.stalled_until_ns:
            garbage = b"".join(self._faults.garbage)
            self._faults.garbage.clear()
        return garbage + self._stream_due(now)

    def next_due_ns(self) -> int | None:
        stream = self._stream
        if stream is None:
            return None
        return stream.next_start_ns + int(self.geometry.scan_period_s * 1e9)

    # --- commands ---------------------------------------------------------------------------

    def _answer(self, line: bytes) -> bytes:
        body = line.split(b";", 1)[0]
        if not self._scip2:
            if body == b"SCIP2.0":
                self._scip2 = True
                return encode_reply(line, "0")
            return encode_reply(line, "E")
        try:
            code = command_code(body)
        except UnicodeDecodeError:
            return encode_reply(line, "0D")
        if self._time_adjust and code not in ("TM0", "TM1", "TM2"):
            return encode_reply(line, "0E")
        handler = self._HANDLERS.get(code)
        if handler is None:
            return encode_reply(line, "0E")
        return handler(self, line, body)

    def _params(self, line: bytes, params: dict[str, str]) -> bytes:
        return encode_reply(line, "00", [parameter_line(k, v) for k, v in params.items()])

    def _vv(self, line: bytes, _body: bytes) -> bytes:
        return self._params(line, self.spec.vv)

    def _pp(self, line: bytes, _body: bytes) -> bytes:
        return self._params(line, self.spec.pp)

    def _ii(self, line: bytes, _body: bytes) -> bytes:
        rpm = self.spec.pp["SCAN"]
        return self._params(
            line,
            {
                "MODL": self.spec.name,
                "LASR": "ON" if self._laser_on else "OFF",
                "SCSP": f"Initial({rpm}[rpm])",
                "MESM": "Measuring by Normal Mode",
                "SBPS": "USB only",
                "TIME": f"{self.sensor_ms():06X}",
                "STAT": "Stable 000 no error.",
            },
        )

    def _bm(self, line: bytes, _body: bytes) -> bytes:
        if self._laser_on:
            return encode_reply(line, "02")
        self._laser_on = True
        return encode_reply(line, "00")

    def _qt(self, line: bytes, _body: bytes) -> bytes:
        # A stream stops after the scan in progress, which still goes out first.
        last = self._scan_reply(self._stream.next_start_ns) if self._stream else b""
        self._laser_on, self._stream = False, None
        return last + encode_reply(line, "00")

    def _reset(self, line: bytes, body: bytes) -> bytes:
        self._laser_on, self._stream = False, None
        if body == b"RS":
            self._boot_ns, self._timer_origin_ms = self._clock(), 0
        return encode_reply(line, "00")

    def _tm(self, line: bytes, body: bytes) -> bytes:
        mode = body[2:3]
        if mode == b"0":
            if self._time_adjust:
                return encode_reply(line, "02")
            self._time_adjust, self._laser_on, self._stream = True, False, None
            return encode_reply(line, "00")
        if mode == b"1":
            if not self._time_adjust:
                return encode_reply(line, "04")
            stamp = encode_value(self.sensor_ms(), TIMESTAMP_CHARS)
            return encode_reply(line, "00", [with_checksum(stamp)])
        if not self._time_adjust:
            return encode_reply(line, "03")
        self._time_adjust = False
        return encode_reply(line, "00")

    def _scip20(self, line: bytes, _body: bytes) -> bytes:
        return encode_reply(line, "0E")

    def _scan_request(self, body: bytes) -> tuple[ScanRequest | None, str]:
        try:
            request = ScanRequest.from_echo(body)
        except ScipError:
            return None, "01"
        g = self.geometry
        if request.end > g.amax:
            return None, "04"
        if request.end < request.start or request.start < g.amin:
            return None, "05" if request.end < request.start else "04"
        return request, "00"

    def _gd(self, line: bytes, body: bytes) -> bytes:
        request, status = self._scan_request(body)
        if request is None:
            return encode_reply(line, status)
        if not self._laser_on:
            return encode_reply(line, "10")
        now = self._clock()
        values = self._values(request, now)
        return encode_reply(line, "00", scan_data_lines(self.sensor_ms(now), values, request.width))

    def _md(self, line: bytes, body: bytes) -> bytes:
        request, status = self._scan_request(body)
        if request is None:
            return encode_reply(line, status)
        self._laser_on = True
        self._stream = _Stream(request, self._clock(), request.count, line[len(body) :])
        return encode_reply(line, "00")

    _HANDLERS: ClassVar[dict[str, Callable[[HokuyoEmulator, bytes, bytes], bytes]]] = {
        "VV": _vv,
        "PP": _pp,
        "II": _ii,
        "BM": _bm,
        "QT": _qt,
        "RS": _reset,
        "RT": _reset,
        "TM0": _tm,
        "TM1": _tm,
        "TM2": _tm,
        "SCIP2.0": _scip20,
        "GD": _gd,
        "GS": _gd,
        "MD": _md,
        "MS": _md,
    }

    # --- scans ------------------------------------------------------------------------------

    def _values(self, request: ScanRequest, step0_ns: int) -> np.ndarray:
        g = self.geometry
        mm = np.round(np.asarray(self._ranges(step0_ns), dtype=np.float64) * 1000.0)
        spec = self.spec
        codes = np.select(
            [np.isnan(mm), mm > g.dmax_mm, mm < g.dmin_mm],
            [spec.invalid_code, spec.no_echo_code, spec.too_near_code],
            mm,
        )
        steps = codes[request.start - g.amin : request.end - g.amin + 1]
        c = max(request.cluster, 1)
        pad = (-len(steps)) % c
        padded = np.concatenate([steps, np.full(pad, np.inf)]) if pad else steps
        # A cluster reports its nearest valid distance, or an error code if it has none.
        groups = padded.reshape(-1, c)
        valid = np.where(groups >= g.dmin_mm, groups, np.inf)
        nearest = valid.min(axis=1)
        values = np.where(np.isfinite(nearest), nearest, groups[:, 0])
        return values.astype(np.int64)

    def _stream_due(self, now: int) -> bytes:
        """The scan due by `now` (the latest one, if several were), sent unless stalled."""
        stream = self._stream
        if stream is None:
            return b""
        period = int(self.geometry.scan_period_s * 1e9)
        if now < stream.next_start_ns + period:
            return b""
        missed = (now - stream.next_start_ns) // period - 1  # the sensor sends the latest scan
        step0 = stream.next_start_ns + missed * period
        stream.next_start_ns = step0 + period * (1 + stream.request.interval)
        if now < self._faults.stalled_until_ns:
            return b""
        reply = self._scan_reply(step0)
        if stream.request.count and stream.remaining == 0:
            self._stream = None
        return reply

    def _scan_reply(self, step0: int) -> bytes:
        """One MD/MS scan started at host time `step0`, with any pending fault applied."""
        stream = self._stream
        assert stream is not None
        request = stream.request
        if stream.remaining:
            stream.remaining -= 1
        echo = ScanRequest(
            request.code,
            request.start,
            request.end,
            request.cluster,
            request.interval,
            stream.remaining,
        ).command()
        values = self._values(request, step0)
        sensor_ms = self.sensor_ms(step0)
        lines = scan_data_lines(sensor_ms, values, request.width)
        if self._faults.corrupt_scans:
            self._faults.corrupt_scans -= 1
            bad = lines[1]
            lines[1] = bad[:-1] + bytes([(bad[-1] - 0x30 + 1) % 64 + 0x30])
        reply = encode_reply(echo + stream.echo_tag, "99", lines)
        if self._faults.truncate_scans:
            self._faults.truncate_scans -= 1
            reply = reply[: len(reply) // 2]
        self.scans.append(ScanRecord(sensor_ms, step0, self._clock(), values))
        return reply


def sample_md_scan_bytes(model: str = "UTM-30LX", seed: int = 0) -> bytes:
    """Raw bytes of one MD scan reply over the model's full field of view, with random ranges,
    about 10 % "nothing within range" and 5 % invalid, as the benchmarks feed the decoder."""
    spec = MODELS[model]
    g = spec.geometry
    rng = np.random.default_rng(seed)
    values = rng.integers(g.dmin_mm, g.dmax_mm, g.n_steps)
    draw = rng.random(g.n_steps)
    values[draw < 0.1] = spec.no_echo_code
    values[(draw >= 0.1) & (draw < 0.15)] = spec.invalid_code
    echo = ScanRequest("MD", g.amin, g.amax, 1, 0, 0).command()
    return encode_reply(echo, "99", scan_data_lines(int(rng.integers(0, 1 << 24)), values, 3))


def main(argv: list[str] | None = None) -> int:
    parser = OneLineParser(
        prog="python -m sli.drivers.hokuyo.emulator", description=__doc__.splitlines()[0]
    )
    parser.add_argument("--model", choices=sorted(MODELS), default="UTM-30LX")
    parser.add_argument("--link", help="symlink to create for the pty slave (e.g. /tmp/hokuyo)")
    parser.add_argument(
        "--start-state", choices=["boot", "streaming", "time_adjust"], default="boot"
    )
    parser.add_argument(
        "--start-time-ms",
        type=integer(0, TIMESTAMP_MODULUS - 1),
        default=0,
        help="initial sensor timer (e.g. 16777000 to cross the 24-bit wrap)",
    )
    args = parser.parse_args(argv)
    if args.link and Path(args.link).exists() and not Path(args.link).is_symlink():
        print(f"error: {args.link} exists and is not a symlink", file=sys.stderr)
        return 2
    emulator = HokuyoEmulator(
        args.model, link=args.link, start_state=args.start_state, start_time_ms=args.start_time_ms
    )
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    with emulator:
        print(f"{args.model} emulator on {emulator.port}", flush=True)
        stop.wait()
    return 0


if __name__ == "__main__":
    sys.exit(main())
