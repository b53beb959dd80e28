"""Progress lines on stderr: plain text, one line per update, safe in logs and CI."""

from __future__ import annotations

import sys
import time


def log(message: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {message}", file=sys.stderr, flush=True)


class Progress:
    """`update(k, n)` prints `name k/n (pct) elapsed, eta` at most every `every` seconds."""

    def __init__(self, name: str, total: int, every: float = 10.0):
        self.name, self.total, self.every = name, total, every
        self.start = time.monotonic()
        self._last = -float("inf")

    def update(self, done: int, total: int | None = None) -> None:
        total = total or self.total
        now = time.monotonic()
        if now - self._last < self.every and done < total:
            return
        self._last = now
        elapsed = now - self.start
        eta = elapsed / done * (total - done) if done else float("nan")
        log(
            f"{self.name} {done}/{total} ({100 * done / total:.0f}%) "
            f"{elapsed:.0f} s, eta {eta:.0f} s"
        )
