"""Hokuyo laser scanners over SCIP 2.0 (UTM-30LX, URG-04LX): codec, driver, emulator.

    device = HokuyoDevice("/dev/hokuyo", raw_tap=recorder.tap)  # tap(direction, ns, bytes)
    device.start(); device.wait_streaming(5.0)
    scan = device.latest_scan()  # sli.drivers.base.Scan or None, never blocks

The emulator (`sli.drivers.hokuyo.emulator`) is imported on its own: it is a test and demo
device, not part of the driver.
"""

from sli.drivers.hokuyo.decode import decode_bytes
from sli.drivers.hokuyo.device import HokuyoDevice, HokuyoStatus, RawTap
from sli.drivers.hokuyo.geometry import ScanGeometry
from sli.drivers.hokuyo.parser import Reply, ReplyParser, decode_scan_reply
from sli.drivers.hokuyo.scip import ScanRequest, ScipError
from sli.drivers.hokuyo.session import ScipOutput, ScipSession, SensorInfo

__all__ = [
    "HokuyoDevice",
    "HokuyoStatus",
    "RawTap",
    "Reply",
    "ReplyParser",
    "ScanGeometry",
    "ScanRequest",
    "ScipError",
    "ScipOutput",
    "ScipSession",
    "SensorInfo",
    "decode_bytes",
    "decode_scan_reply",
]
