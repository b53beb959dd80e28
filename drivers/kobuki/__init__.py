"""Kobuki base: protocol codec, streaming parser, odometry, serial driver and device emulator."""
