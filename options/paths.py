"""Output file options, checked before any work is done, so that a run never ends with results
it cannot write."""

from __future__ import annotations

import argparse
import os
from pathlib import Path


def writable_file(text: str) -> Path:
    """A path that names a file (not a folder) in an existing folder that this process may
    write to."""
    path = Path(text)
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{text} is a directory, not a file")
    folder = path.parent
    if not folder.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: folder {folder} does not exist")
    if not os.access(folder, os.W_OK | os.X_OK) or (path.exists() and not os.access(path, os.W_OK)):
        raise argparse.ArgumentTypeError(f"{text}: not writable")
    return path
