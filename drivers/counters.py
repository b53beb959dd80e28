"""Device counters that wrap (the Hokuyo's 24-bit and the Kobuki's 16-bit millisecond clocks)
extended to a count that does not."""

from __future__ import annotations


class CounterUnwrapper:
    """Unwraps a counter modulo `modulus`. A step back of less than half the range is taken as a
    small reordering (the count steps back with it), not as a wrap."""

    def __init__(self, modulus: int) -> None:
        self.modulus = modulus
        self._last_raw: int | None = None
        self._value = 0

    def unwrap(self, raw: int) -> int:
        raw %= self.modulus
        if self._last_raw is None:
            self._value = raw
        else:
            delta = (raw - self._last_raw) % self.modulus
            if delta >= self.modulus // 2:
                delta -= self.modulus
            self._value += delta
        self._last_raw = raw
        return self._value
