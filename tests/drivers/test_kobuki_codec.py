"""Kobuki codec, command conversion and odometry against PROTOCOLS.md and a real frame."""

import json
import math

import pytest

from sli.drivers.kobuki.codec import (
    METRES_PER_TICK,
    BaseControl,
    BasicSensor,
    CliffAdc,
    CommandFrame,
    ControllerInfo,
    Current,
    DockingIR,
    Feedback,
    FirmwareVersion,
    GetControllerGain,
    GpInput,
    GpOutput,
    HardwareVersion,
    Inertial,
    MalformedPayload,
    RawGyro,
    RequestExtra,
    SetControllerGain,
    Sound,
    SoundSequence,
    UniqueId,
    UnknownSubPayload,
    checksum,
    encode_frame,
    encode_records,
)
from sli.drivers.kobuki.commands import base_control, body_velocity
from sli.drivers.kobuki.decode import decode_bytes
from sli.drivers.kobuki.odometry import KobukiOdometry, tick_delta
from sli.drivers.kobuki.parser import command_parser, feedback_parser


@pytest.fixture(scope="module")
def real_frame(real_data):
    return (real_data / "kobuki" / "feedback_real_1.bin").read_bytes()


def test_real_frame_decodes_to_documented_values(real_frame):
    assert len(real_frame) == 81 and real_frame[:3] == b"\xaa\x55\x4d"
    assert real_frame[-1] == 0x62 == checksum(real_frame[2:-1])
    assert checksum(real_frame[2:]) == 0  # XOR over LEN..CS is zero
    parser = feedback_parser()
    [fb] = parser.feed(real_frame, stamp_ns=123)
    assert parser.counters.total_errors() == 0 and parser.counters.garbage_bytes == 0
    assert fb.stamp_ns == 123
    b = fb.basic_sensor
    assert (b.timestamp_ms, b.left_encoder, b.right_encoder) == (2984, 65532, 62447)
    assert (b.bumper, b.wheel_drop, b.cliff, b.charger, b.overcurrent) == (0, 0, 0, 0, 0)
    assert b.battery == 157 and b.battery_v == pytest.approx(15.7)
    assert fb.docking_ir == DockingIR(0, 0, 0)
    assert fb.inertial.angle == -6245 and fb.inertial.angle_rate == 0
    assert fb.inertial.angle_rad == pytest.approx(math.radians(-62.45))
    assert fb.cliff_adc == CliffAdc(1673, 1965, 1609)
    assert fb.current == Current(0, 0)
    assert fb.raw_gyro.frame_id == 0xEE
    assert fb.raw_gyro.samples == ((42, -110, -68), (35, -104, -71))
    assert fb.raw_gyro.rates_rad_s()[0][0] == pytest.approx(math.radians(42 * 0.00875))
    assert fb.gp_input.digital == 0 and fb.gp_input.analog == (4095,) * 4
    assert fb.hardware_version is None and fb.unknown == () and fb.malformed == ()
    assert fb.encode() == real_frame  # every byte is kept, unused ones included


@pytest.mark.parametrize(
    "record,frame_hex",
    [
        (BaseControl(0, 0), "aa 55 06 01 04 00 00 00 00 03"),
        (BaseControl(100, 0), "aa 55 06 01 04 64 00 00 00 67"),
        (BaseControl(115, 1), "aa 55 06 01 04 73 00 01 00 71"),
        (RequestExtra(0x0B), "aa 55 04 09 02 0b 00 04"),
        (SoundSequence(0), "aa 55 03 04 01 00 06"),
    ],
)
def test_command_vectors(record, frame_hex):
    frame = bytes.fromhex(frame_hex)
    assert encode_records(record) == frame
    [decoded] = command_parser().feed(frame)
    assert decoded.commands == (record,)


@pytest.mark.parametrize(
    "v,omega,expected",
    [
        (0.0, 0.0, (0, 0)),
        (0.1, 0.0, (100, 0)),
        (0.0, 1.0, (115, 1)),  # pure rotation: speed = 1000 b ω / 2
        (0.0, -1.0, (-115, 1)),
        (0.2, 0.5, (257, 400)),  # (R + 500 b) ω = 515 * 0.5 = 257.5, truncated
        (0.2, -0.5, (257, -400)),  # (R - 500 b) ω = -515 * -0.5: forward, arc to the right
        (-0.2, 0.5, (-257, -400)),
        (0.0005, 0.6, (69, 1)),  # |R| <= 1 mm: rotation
        (0.3, 0.00005, (300, 0)),  # |ω| < 1e-4: straight
        (40.0, 0.0, (32767, 0)),  # clamp before truncation
        (-40.0, 0.0, (-32768, 0)),
        (40.0, 0.01, (32767, 32767)),  # large v with small ω overflows int16: clamp both
    ],
)
def test_velocity_to_base_control(v, omega, expected):
    cmd = base_control(v, omega)
    assert (cmd.speed, cmd.radius) == expected


def test_base_control_rejects_non_finite():
    with pytest.raises(ValueError):
        base_control(float("nan"), 0.0)


@pytest.mark.parametrize("v,omega", [(0.3, 0.0), (0.0, 0.8), (0.25, 0.4), (0.4, -0.9), (-0.1, 0.3)])
def test_body_velocity_inverts_base_control(v, omega):
    back_v, back_omega = body_velocity(base_control(v, omega))
    assert back_v == pytest.approx(v, abs=2e-3)
    assert back_omega == pytest.approx(omega, abs=1e-2)


ALL_FEEDBACK = Feedback(
    basic_sensor=BasicSensor(65535, 7, 3, 5, 1, 65535, -128, 127, 7, 0x16, 165, 3),
    docking_ir=DockingIR(1, 2, 3),
    inertial=Inertial(-18000, 9000, b"\x01\x02\x03"),
    cliff_adc=CliffAdc(1, 2, 4095),
    current=Current(12, 250),
    hardware_version=HardwareVersion.of(1, 0, 4),
    firmware_version=FirmwareVersion.of(1, 2, 0),
    raw_gyro=RawGyro(9, ((1, -2, 3), (-32768, 32767, 0), (5, 6, 7))),
    gp_input=GpInput(0x000F, (0, 1, 2, 4095), (9, 8, 7)),
    unique_id=UniqueId(0xDEADBEEF, 1, 2),
    controller_info=ControllerInfo(1, 100_000, 100, 2_000),
    unknown=(UnknownSubPayload(99, b"\x00\xff"),),
)


def test_every_feedback_record_round_trips():
    frame = ALL_FEEDBACK.encode()
    [fb] = feedback_parser().feed(frame)
    assert fb == ALL_FEEDBACK
    assert str(fb.hardware_version) == "1.0.4" and str(fb.firmware_version) == "1.2.0"
    assert fb.firmware_version.major == 1 and fb.firmware_version.minor == 2
    assert str(fb.unique_id) == "deadbeef-00000001-00000002"
    assert fb.basic_sensor.battery_v == pytest.approx(16.5)
    json.dumps(fb.to_dict())  # JSON-ready


def test_every_command_round_trips():
    commands = (
        BaseControl(-300, -1200),
        Sound.tone(1000.0, 50),
        SoundSequence(4),
        RequestExtra(0x0B),
        GpOutput(0x0F0F),
        SetControllerGain(1, 100_000, 100, 2_000),
        GetControllerGain(),
    )
    [frame] = command_parser().feed(encode_records(*commands))
    assert frame.commands == commands
    assert frame.commands[1].note == 364  # 1 / (1000 Hz * 2.75 us)
    assert frame.commands[1].frequency_hz == pytest.approx(1000.0, rel=1e-3)


def test_command_layouts():
    assert SetControllerGain(1, 2, 3, 4).to_bytes() == bytes.fromhex(
        "0d0d01020000000300000004000000"
    )
    assert GetControllerGain().to_bytes() == bytes.fromhex("0e0100")
    assert GpOutput(0x0F00).to_bytes() == bytes.fromhex("0c02000f")
    assert Sound(364, 50).to_bytes() == bytes.fromhex("0303" + "6c0132")


def test_legacy_two_byte_versions():
    payload = bytes.fromhex("0a026800" + "0b027b00")  # hardware 104, firmware 123
    fb = Feedback.decode(payload)
    assert str(fb.hardware_version) == "1.0.4" and fb.hardware_version.legacy == 104
    assert str(fb.firmware_version) == "1.0.0"
    assert fb.hardware_version.to_bytes() == bytes.fromhex("0a026800")  # re-encodes as sent
    assert str(Feedback.decode(bytes.fromhex("0b027527")).firmware_version) == "1.1.1"  # 10101


def test_malformed_records_are_kept_apart():
    # basic sensor with 14 bytes, raw gyro with a wrong word count, then a good current record
    payload = bytes([1, 14, *range(14), 13, 8, 0, 2, *range(6), 6, 2, 5, 6])
    fb = Feedback.decode(payload)
    assert fb.basic_sensor is None and fb.raw_gyro is None and fb.current == Current(5, 6)
    assert [m.id for m in fb.malformed] == [1, 13]
    parser = feedback_parser()
    assert parser.feed(encode_frame(payload)) == [fb]
    assert parser.counters.malformed == 2
    with pytest.raises(MalformedPayload):
        Feedback.decode(bytes([1, 15, 0, 0]))  # runs past the payload
    assert CommandFrame.decode(bytes([1, 3, 0, 0, 0])).malformed[0].id == 1


def test_decode_bytes_is_json_ready(real_frame):
    data = b"\x00garbage" + real_frame + real_frame[:40] + real_frame
    records, counts = decode_bytes(data)
    assert len(records) == 2 and counts["frames"] == 2
    assert counts["garbage_bytes"] == 8 + 40 and counts["bad_checksum"] == 1
    assert records[0]["basic_sensor"]["battery_v"] == pytest.approx(15.7)
    assert records[0]["basic_sensor"]["left_encoder"] == 65532
    assert records[0]["inertial"]["angle_deg"] == pytest.approx(-62.45)
    lines = [json.dumps(r) for r in records]
    assert json.loads(lines[1])["raw_gyro"]["samples"][1] == [35, -104, -71]
    assert decode_bytes(b"")[0] == [] and decode_bytes(b"\xaa\x55\x4d\x01")[1]["truncated"] == 1


def test_tick_delta_wraps():
    assert tick_delta(5, 65530) == 11
    assert tick_delta(65530, 5) == -11
    assert tick_delta(100, 100) == 0


def test_odometry_straight_with_encoder_wrap():
    odo = KobukiOdometry()
    odo.update(65500, 65500, 0, gyro_angle=0.3, device_ms=65500)
    ticks = round(0.1 / METRES_PER_TICK)  # 10 cm on both wheels, across the 16-bit wrap
    wrapped = (65500 + ticks) & 0xFFFF
    o = odo.update(wrapped, wrapped, 10**8, gyro_angle=0.3, device_ms=(65500 + 100) & 0xFFFF)
    assert o.x == pytest.approx(0.1, abs=1e-4) and o.y == pytest.approx(0.0, abs=1e-9)
    assert o.yaw == pytest.approx(0.0)  # gyro angle minus the angle at start
    assert o.v == pytest.approx(1.0, rel=1e-3)  # 0.1 m in 100 device ms (the ms counter wraps)


def test_odometry_prefers_gyro_and_falls_back_to_wheels():
    gyro = KobukiOdometry()
    gyro.update(0, 0, 0, gyro_angle=1.0, device_ms=0)
    o = gyro.update(0, 0, 20_000_000, gyro_angle=1.5, device_ms=20)  # wheels still: slip
    assert o.yaw == pytest.approx(0.5) and o.omega == pytest.approx(25.0)
    wheels = KobukiOdometry()
    wheels.update(0, 0, 0)
    arc = round(0.23 * 0.5 / 2 / METRES_PER_TICK)  # rotate 0.5 rad in place
    o = wheels.update((-arc) & 0xFFFF, arc, 10**9)
    assert o.yaw == pytest.approx(0.5, abs=1e-3) and o.x == pytest.approx(0.0, abs=1e-9)


def test_odometry_rebaseline_keeps_pose():
    odo = KobukiOdometry()
    odo.update(0, 0, 0, gyro_angle=0.0)
    ticks = round(0.2 / METRES_PER_TICK)
    odo.update(ticks, ticks, 1, gyro_angle=0.4)
    before = odo.update(ticks, ticks, 2, gyro_angle=0.4)
    odo.rebaseline()  # the base came back with fresh counters and gyro
    after = odo.update(7, 9, 3, gyro_angle=-2.0)
    assert (after.x, after.y, after.yaw) == pytest.approx((before.x, before.y, before.yaw))
    moved = odo.update(7 + ticks, 9 + ticks, 4, gyro_angle=-2.0)
    assert moved.x - after.x == pytest.approx(0.2 * math.cos(0.4), abs=1e-4)


def test_odometry_resume_keeps_the_motion_made_while_away():
    odo = KobukiOdometry()
    odo.update(100, 100, 0, gyro_angle=0.0, device_ms=1000)
    odo.resume()  # link lost for 2 s; the base drove 0.5 m meanwhile
    ticks = round(0.5 / METRES_PER_TICK)
    o = odo.update(100 + ticks, 100 + ticks, 2 * 10**9, gyro_angle=0.0, device_ms=3000)
    assert o.x == pytest.approx(0.5, abs=1e-4)


@pytest.mark.parametrize(
    "left,device_ms",
    [
        (round(0.5 / METRES_PER_TICK), 120),  # the millisecond clock restarted
        (round(1.8 / METRES_PER_TICK), 3000),  # 1.8 m in 2 s: faster than the wheels go
    ],
)
def test_odometry_resume_detects_a_power_cycled_base(left, device_ms):
    odo = KobukiOdometry()
    odo.update(100, 100, 0, gyro_angle=0.0, device_ms=1000)
    odo.update(100, 100, 10**6, gyro_angle=0.0, device_ms=1001)
    odo.resume()
    o = odo.update(left, 0, 2 * 10**9, gyro_angle=0.7, device_ms=device_ms)
    assert (o.x, o.y, o.yaw) == (0.0, 0.0, 0.0)  # new baseline, same pose
    ticks = round(0.1 / METRES_PER_TICK)
    o = odo.update(
        left + ticks, ticks, 2 * 10**9 + 10**8, gyro_angle=0.7, device_ms=device_ms + 100
    )
    assert o.x == pytest.approx(0.1, abs=1e-4) and o.yaw == pytest.approx(0.0)
