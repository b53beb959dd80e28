"""The systemd units, checked by the real `systemd-analyze`, and the install script run into a
temporary root.

`systemd-analyze verify --root=ROOT` loads a unit the way the service manager would, with every
path (ExecStart=, the units it depends on) looked up inside ROOT. The test roots hold a copy of
this machine's own system units and stand-in executables at the installed paths, so the unit
files are verified byte for byte as installed, without touching /etc or /opt here. verify exits 0
on many real mistakes (unknown keys, unparsable values: "ignoring"), so any output fails too.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import tomllib
from pathlib import Path

import pytest
from locations import ROOT

SYSTEMD_DIR = ROOT / "systemd"
INSTALL = SYSTEMD_DIR / "install.sh"
UNITS = ["sli-runtime.service", "sli-record@.service"]
VENV_BIN = "opt/sli/venv/bin"
MACHINE_COMMANDS = ["useradd", "usermod", "systemctl", "udevadm", "modprobe"]


def _systemd_analyze() -> str:
    path = shutil.which("systemd-analyze")
    if path is None:
        pytest.fail("systemd-analyze not found: apt-get install systemd (.ci/run does)")
    return path


def _host_unit_dir() -> Path:
    for candidate in (Path("/usr/lib/systemd/system"), Path("/lib/systemd/system")):
        if (candidate / "sysinit.target").exists():
            return candidate
    pytest.fail("this machine has no systemd system units (sysinit.target): install systemd")


def _add_verify_support(root: Path) -> Path:
    """Makes `root` loadable by systemd-analyze: the system's own units (the default dependencies
    sysinit.target, basic.target, ...) and executables at the paths the units start."""
    shutil.copytree(_host_unit_dir(), root / "usr/lib/systemd/system", symlinks=True)
    bin_dir = root / VENV_BIN
    bin_dir.mkdir(parents=True, exist_ok=True)
    for name in ("sli-runtime", "sli-record"):
        exe = bin_dir / name
        exe.write_text("#!/bin/sh\nexit 0\n")
        exe.chmod(0o755)
    return root


def _unit_root(tmp_path: Path, units: dict[str, str]) -> Path:
    root = tmp_path / "root"
    unit_dir = root / "etc/systemd/system"
    unit_dir.mkdir(parents=True)
    for name, text in units.items():
        (unit_dir / name).write_text(text)
    return _add_verify_support(root)


def _verify(root: Path, *units: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [_systemd_analyze(), "verify", f"--root={root}", *units],
        capture_output=True,
        text=True,
        timeout=60,
    )


def _assert_clean(result: subprocess.CompletedProcess[str]) -> None:
    output = (result.stdout + result.stderr).strip()
    assert result.returncode == 0 and not output, f"rc={result.returncode}\n{output}"


def _shipped_units() -> dict[str, str]:
    return {name: (SYSTEMD_DIR / name).read_text() for name in UNITS}


def _settings(text: str) -> dict[str, dict[str, list[str]]]:
    """Unit file as {section: {key: [values in order]}}; repeated keys (DeviceAllow=) keep all."""
    sections: dict[str, dict[str, list[str]]] = {}
    current: dict[str, list[str]] = {}
    for raw in text.splitlines():
        line = raw.strip()
        if not line or line.startswith(("#", ";")):
            continue
        if line.startswith("["):
            current = sections.setdefault(line.strip("[]"), {})
            continue
        key, _, value = line.partition("=")
        current.setdefault(key.strip(), []).append(value.strip())
    return sections


# -- the unit files ---------------------------------------------------------------------------


def test_shipped_units_verify_clean(tmp_path: Path) -> None:
    root = _unit_root(tmp_path, _shipped_units())
    # A template verifies through an instance.
    _assert_clean(_verify(root, "sli-runtime.service", "sli-record@corridor-1.service"))


BREAKAGES = {
    "misspelt key": ("ProtectSystem=strict", "ProtectSytem=strict", "Unknown key"),
    "bad value": ("Type=notify", "Type=notifyy", "Failed to parse"),
    "bad time span": ("WatchdogSec=2s", "WatchdogSec=2 parsecs", "Failed to parse"),
    "missing executable": (
        "ExecStart=/opt/sli/venv/bin/sli-runtime",
        "ExecStart=/opt/sli/venv/bin/sli-runtimee",
        "is not executable",
    ),
    "key in the wrong section": (
        "StartLimitBurst=5",
        "StartLimitBurst=5\n[Service]\nAfter=network.target",
        "Unknown key",
    ),
}


@pytest.mark.parametrize("breakage", sorted(BREAKAGES))
def test_verify_catches_a_broken_unit(tmp_path: Path, breakage: str) -> None:
    good, bad, message = BREAKAGES[breakage]
    text = (SYSTEMD_DIR / "sli-runtime.service").read_text()
    assert good in text
    root = _unit_root(tmp_path, {"sli-runtime.service": text.replace(good, bad, 1)})
    result = _verify(root, "sli-runtime.service")
    output = result.stdout + result.stderr
    assert message in output
    with pytest.raises(AssertionError):
        _assert_clean(result)


def test_runtime_unit_has_the_required_settings() -> None:
    s = _settings((SYSTEMD_DIR / "sli-runtime.service").read_text())
    unit, service = s["Unit"], s["Service"]
    expected = {
        "Type": ["notify"],
        "NotifyAccess": ["main"],
        "Restart": ["on-failure"],
        "User": ["sli"],
        "SupplementaryGroups": ["dialout"],
        "EnvironmentFile": ["/etc/sli/sli-runtime.env"],
        "ExecStart": ["/opt/sli/venv/bin/sli-runtime $SLI_ARGS"],
        "NoNewPrivileges": ["yes"],
        "ProtectSystem": ["strict"],
        "ProtectHome": ["yes"],
        "PrivateTmp": ["yes"],
        "DevicePolicy": ["closed"],
        "DeviceAllow": ["char-ttyUSB rw", "char-ttyACM rw"],
        "ProtectKernelTunables": ["yes"],
        "ProtectControlGroups": ["yes"],
        "LockPersonality": ["yes"],
        "RestrictAddressFamilies": ["AF_UNIX AF_INET AF_INET6 AF_NETLINK"],
        "LimitMEMLOCK": ["infinity"],
    }
    for key, values in expected.items():
        assert service.get(key) == values, key
    assert int(service["LimitRTPRIO"][0]) >= 50
    assert "sli/recordings" in service["StateDirectory"][0].split()
    assert service["WatchdogSec"] and service["RestartSec"]
    assert unit["StartLimitBurst"] and unit["StartLimitIntervalSec"]
    # The runtime chooses its own real-time policy; these would forbid or force it.
    forbidden = ("RestrictRealtime", "CPUSchedulingPolicy", "PrivateDevices", "PrivateNetwork")
    for key in forbidden:
        assert key not in service, key
    # The syscall filter keeps what --realtime needs (sched_setscheduler, mlockall).
    assert service["SystemCallFilter"][0] == "@system-service"
    assert not any("@resources" in f or "@memlock" in f for f in service["SystemCallFilter"])


def test_units_start_declared_console_scripts() -> None:
    scripts = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
    for name, text in _shipped_units().items():
        exec_start = _settings(text)["Service"]["ExecStart"][0]
        program = Path(exec_start.split()[0])
        assert program.parent == Path("/") / VENV_BIN, name
        assert program.name in scripts, name


def test_security_exposure_stays_low(tmp_path: Path) -> None:
    root = _unit_root(tmp_path, _shipped_units())
    levels = {}
    for unit in ("sli-runtime.service", "sli-record@x.service"):
        result = subprocess.run(
            [_systemd_analyze(), "security", "--offline=yes", f"--root={root}", unit],
            capture_output=True,
            text=True,
            timeout=60,
        )
        match = re.search(r"Overall exposure level for \S+: ([0-9.]+) (\w+)", result.stdout)
        assert match, result.stdout + result.stderr
        levels[unit] = float(match.group(1))
        print(match.group(0))
    # 1.7 and 1.3 when written; the real-time and device needs keep it above 1.
    assert levels["sli-runtime.service"] <= 2.5
    assert levels["sli-record@x.service"] <= 2.5


# -- the install script -----------------------------------------------------------------------


@pytest.fixture
def fake_machine(tmp_path: Path) -> tuple[dict[str, str], Path]:
    """Environment whose PATH shadows every command that would change this machine with one that
    only writes down that it was called."""
    bin_dir = tmp_path / "fake-bin"
    bin_dir.mkdir()
    log = tmp_path / "machine-commands.log"
    for name in MACHINE_COMMANDS:
        fake = bin_dir / name
        fake.write_text(f'#!/bin/sh\necho "{name} $*" >> "{log}"\n')
        fake.chmod(0o755)
    env = {**os.environ, "PATH": f"{bin_dir}:{os.environ['PATH']}"}
    env.pop("DESTDIR", None)
    return env, log


def _install(env: dict[str, str], *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        ["bash", str(INSTALL), *args], capture_output=True, text=True, env=env, timeout=60
    )


def _tree(root: Path) -> dict[str, tuple[bytes, int, int]]:
    """Every file under root: content, mode and modification time."""
    return {
        str(p.relative_to(root)): (p.read_bytes(), p.stat().st_mode, p.stat().st_mtime_ns)
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


INSTALLED = {
    "etc/systemd/system/sli-runtime.service": "systemd/sli-runtime.service",
    "etc/systemd/system/sli-record@.service": "systemd/sli-record@.service",
    "etc/udev/rules.d/99-sli-robot.rules": "systemd/99-sli-robot.rules",
    "etc/modules-load.d/sli-robot.conf": "systemd/sli-robot-modules.conf",
    "etc/sli/sli-runtime.env": "systemd/sli-runtime.env",
    "etc/sli/sli-runtime.env.default": "systemd/sli-runtime.env",
    "etc/sli/sli-record.env": "systemd/sli-record.env",
    "etc/sli/sli-record.env.default": "systemd/sli-record.env",
    "etc/sli/robot.toml": "systemd/robot.toml",
    "etc/sli/robot.toml.default": "systemd/robot.toml",
    "opt/sli/doc/robot-setup.md": "docs/robot-setup.md",
}


def test_install_into_a_root_creates_the_files_and_touches_nothing_else(
    tmp_path: Path, fake_machine
) -> None:
    env, log = fake_machine
    root = tmp_path / "target"
    result = _install(env, "--root", str(root), "--no-venv")
    assert result.returncode == 0, result.stderr
    tree = _tree(root)
    assert sorted(tree) == sorted(INSTALLED)
    for dest, src in INSTALLED.items():
        content, mode, _ = tree[dest]
        assert content == (ROOT / src).read_bytes(), dest
        assert mode & 0o777 == 0o644, dest
    assert not log.exists(), log.read_text()
    assert "Next steps" in result.stdout
    # What was installed is what systemd loads.
    _assert_clean(_verify(_add_verify_support(root), "sli-runtime.service", "sli-record@a.service"))


def test_install_is_idempotent_and_keeps_the_operators_config(tmp_path: Path, fake_machine) -> None:
    env, log = fake_machine
    root = tmp_path / "target"
    assert _install(env, "--root", str(root), "--no-venv").returncode == 0
    first = _tree(root)

    second = _install(env, f"--root={root}", "--no-venv")
    assert second.returncode == 0, second.stderr
    assert _tree(root) == first
    assert "installed" not in second.stdout
    assert second.stdout.count("unchanged") == 8

    # The operator's configuration survives; a changed unit and a changed mode are put back.
    config = root / "etc/sli/sli-runtime.env"
    config.write_text('SLI_ARGS="--robot kobuki --kobuki-port /dev/ttyUSB3"\n')
    unit = root / "etc/systemd/system/sli-runtime.service"
    unit.write_text("[Service]\nExecStart=/bin/false\n")
    rules = root / "etc/udev/rules.d/99-sli-robot.rules"
    rules.chmod(0o600)
    third = _install(env, "--root", str(root), "--no-venv")
    assert third.returncode == 0, third.stderr
    assert config.read_text() == 'SLI_ARGS="--robot kobuki --kobuki-port /dev/ttyUSB3"\n'
    assert "kept       /etc/sli/sli-runtime.env" in third.stdout
    assert unit.read_bytes() == (SYSTEMD_DIR / "sli-runtime.service").read_bytes()
    assert rules.stat().st_mode & 0o777 == 0o644
    assert not log.exists()


def test_destdir_is_the_same_as_root(tmp_path: Path, fake_machine) -> None:
    env, log = fake_machine
    root = tmp_path / "target"
    result = _install({**env, "DESTDIR": str(root)}, "--no-venv")
    assert result.returncode == 0, result.stderr
    assert sorted(_tree(root)) == sorted(INSTALLED)
    assert not log.exists()


def test_dry_run_changes_nothing(tmp_path: Path, fake_machine) -> None:
    env, log = fake_machine
    root = tmp_path / "target"
    result = _install(env, "--root", str(root), "--dry-run")
    assert result.returncode == 0, result.stderr
    assert not root.exists()
    assert "would install /etc/systemd/system/sli-runtime.service" in result.stdout
    assert "would run: " in result.stdout  # the venv and pip steps
    assert not log.exists()


def test_dry_run_on_this_machine_only_describes_the_machine_steps(
    tmp_path: Path, fake_machine
) -> None:
    env, log = fake_machine
    result = _install(env, "--dry-run", "--no-venv")
    assert result.returncode == 0, result.stderr
    # Whatever this machine already has, a dry run calls none of the commands that change it.
    assert not log.exists(), log.read_text()
    assert "/etc/systemd/system/sli-runtime.service" in result.stdout


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--frobnicate"], "unknown option: --frobnicate"),
        (["--root"], "--root needs a directory"),
        (["--python"], "--python needs an interpreter"),
    ],
)
def test_bad_options_exit_2_with_one_line(args: list[str], message: str, fake_machine) -> None:
    env, _ = fake_machine
    result = _install(env, *args)
    assert result.returncode == 2
    assert result.stderr.strip().splitlines()[-1] == f"install.sh: {message}"


def test_an_unusable_python_is_refused(tmp_path: Path, fake_machine) -> None:
    env, _ = fake_machine
    result = _install(env, "--root", str(tmp_path / "t"), "--python", "/nonexistent/python3")
    assert result.returncode == 1
    assert "missing or older than Python 3.11" in result.stderr
    assert not (tmp_path / "t/opt/sli/venv").exists()
