"""`sli-train` parses its command line and checks a --ray address before it loads torch, so that
a bad address is refused in the time Python takes to start, not the time torch takes to load."""

from __future__ import annotations

import socket
import subprocess
import sys

from sli.models import ARCHS
from sli.train.commands import ARCH_CHOICES


def test_the_arch_choices_are_the_model_architectures():
    assert sorted(ARCH_CHOICES) == sorted(ARCHS)


def test_an_unreachable_ray_address_is_refused_before_torch_loads(tmp_path):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # closed once the block ends
    out = tmp_path / "run"
    code = (
        "import sys\n"
        "from sli.train.cli import main\n"
        f"status = main(['all', '--out', {str(out)!r}, '--ray', '127.0.0.1:{port}'])\n"
        "print(status, 'torch' in sys.modules)\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.stdout.split() == ["2", "False"], result.stderr
    assert len(result.stderr.strip().splitlines()) == 1 and not out.exists()
