"""Scan geometry from a sensor's PP reply: step angles, valid distances, scan period, and what
the sensor's error codes mean.

Every number comes from the PP parameters the sensor reports, so one driver serves the
UTM-30LX (1081 steps, 40 Hz) and the URG-04LX (682 steps, 10 Hz). The one model-dependent
fact is which error code means "no object within range": Hokuyo's SCIP 2.0 specification
(C-42-03320B) gives two code tables. The UTM-30LX's (its Table 4) has code 1 "no object in
the range"; the URG-04LX / UBG-04LX-F01 / UHG-08LX table (Table 3) has no such code (its 0 is
"detected object is possibly at 22 m", 1-2 "reflected light has low intensity", the rest
errors). The table is chosen by the model name the sensor reports in PP (MODL).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

from sli.drivers.hokuyo.scip import ScipError

_INT = re.compile(r"-?\d+")
_PP_KEYS = ("DMIN", "DMAX", "ARES", "AMIN", "AMAX", "AFRT", "SCAN")

# PP MODL prefix -> the value that means "no object within range" (Table 4 of the SCIP 2.0
# specification, which names the UTM-30LX only; a variant whose MODL starts with the name,
# such as UTM-30LX-EW, is taken to share its table). Every other model: every error code is
# an invalid step.
NO_RETURN_CODES = {"UTM-30LX": 1}


def no_return_code_of(model: str) -> int | None:
    """The error code that means "nothing within range" for a sensor whose PP MODL is
    `model`, or None when its code table has none (or the model is unknown)."""
    name = model.strip().upper()
    return next((c for prefix, c in NO_RETURN_CODES.items() if name.startswith(prefix)), None)


def _leading_int(params: dict[str, str], key: str) -> int:
    """PP values are decimal, sometimes followed by text (`SCAN:2400` or `600(rpm)`)."""
    if key not in params:
        raise ScipError(f"PP reply lacks {key}")
    match = _INT.match(params[key].strip())
    if not match:
        raise ScipError(f"PP value {key}:{params[key]!r} is not a number")
    return int(match.group())


@dataclass(frozen=True)
class ScanGeometry:
    dmin_mm: int
    dmax_mm: int
    ares: int  # steps per full turn
    amin: int  # first measurable step
    amax: int  # last measurable step
    afrt: int  # step pointing straight ahead
    scan_rpm: int
    model: str = ""
    no_return_code: int | None = None  # error code for "no object within range" (-> +inf)

    @classmethod
    def from_pp(cls, params: dict[str, str]) -> ScanGeometry:
        values = {key: _leading_int(params, key) for key in _PP_KEYS}
        model = params.get("MODL", "").strip()
        code = no_return_code_of(model)
        if code is not None and code >= values["DMIN"]:
            code = None  # a value at or above DMIN is a distance, never a code
        geometry = cls(
            dmin_mm=values["DMIN"],
            dmax_mm=values["DMAX"],
            ares=values["ARES"],
            amin=values["AMIN"],
            amax=values["AMAX"],
            afrt=values["AFRT"],
            scan_rpm=values["SCAN"],
            model=model,
            no_return_code=code,
        )
        if not (
            0 < geometry.dmin_mm < geometry.dmax_mm
            and geometry.ares > 0
            and 0 <= geometry.amin <= geometry.afrt <= geometry.amax
            and geometry.scan_rpm > 0
        ):
            raise ScipError(f"PP parameters are inconsistent: {values}")
        return geometry

    @property
    def n_steps(self) -> int:
        return self.amax - self.amin + 1

    @property
    def scan_period_s(self) -> float:
        return 60.0 / self.scan_rpm

    @property
    def range_min_m(self) -> float:
        return self.dmin_mm / 1000.0

    @property
    def range_max_m(self) -> float:
        return self.dmax_mm / 1000.0

    def step_angle(self, step: float) -> float:
        """Angle of a step in rad, counter-clockwise, 0 = straight ahead (REP-103)."""
        return (step - self.afrt) * 2.0 * math.pi / self.ares

    def angles(self, start: int, n: int, cluster: int = 1) -> np.ndarray:
        """float32 angles of the `n` values of a scan from step `start` grouped by `cluster`.

        A cluster of c steps is reported at the centre of its steps.
        """
        c = max(cluster, 1)
        centres = start + np.arange(n, dtype=np.float64) * c + (c - 1) / 2.0
        return ((centres - self.afrt) * (2.0 * math.pi / self.ares)).astype(np.float32)

    def ranges_m(self, values: np.ndarray) -> np.ndarray:
        """float32 metres (the `Scan` convention): +inf where the value is the model's "no
        object within range" code, NaN where it is any other error code (< DMIN) or lies
        beyond DMAX."""
        ranges = values.astype(np.float32) * np.float32(0.001)
        ranges[(values < self.dmin_mm) | (values > self.dmax_mm)] = np.nan
        if self.no_return_code is not None:
            ranges[values == self.no_return_code] = np.inf
        return ranges
