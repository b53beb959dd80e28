#!/usr/bin/env bash
# Installs the SLI runtime on a robot (Debian/Ubuntu with systemd), from this source tree:
#   /opt/sli/venv                        virtualenv with `pip install .` (the runtime: no torch)
#   /opt/sli/doc/robot-setup.md          the set-up guide
#   /etc/systemd/system/                 sli-runtime.service, sli-record@.service
#   /etc/udev/rules.d/99-sli-robot.rules /dev/kobuki and /dev/hokuyo
#   /etc/modules-load.d/sli-robot.conf   the USB serial drivers, loaded at boot
#   /etc/sli/*.env, /etc/sli/robot.toml  configuration, never overwritten (defaults in *.default)
# and creates the system user `sli` (group dialout). Safe to run again: unchanged files are left
# alone, and udev/systemd are reloaded only when their files changed.
set -euo pipefail
umask 022

readonly PREFIX=/opt/sli
readonly SERVICE_USER=sli
SRC=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
ROOT=${DESTDIR:-}
DRY_RUN=0
WITH_VENV=1
PYTHON=python3
FIND_LINKS=
UNITS_CHANGED=0
RULES_CHANGED=0
MODULES_CHANGED=0

usage() {
  cat <<EOF
usage: $0 [--root DIR] [--dry-run] [--no-venv] [--python PYTHON] [--find-links DIR]

  --root DIR        install under DIR instead of / (also: DESTDIR=DIR); nothing on this machine
                    is touched: no user is created, udev and systemd are not reloaded. A venv
                    built there has its scripts pointing into DIR: use --no-venv for a staging root.
  --dry-run         print what would change, change nothing
  --no-venv         leave /opt/sli/venv alone (update units, rules, docs and config only)
  --python PYTHON   interpreter for the venv (Python >= 3.11; default python3)
  --find-links DIR  install from a local wheel directory only (robots without internet)
EOF
}

die() {
  printf 'install.sh: %s\n' "$1" >&2
  exit "${2:-1}"
}

say() { printf '%s\n' "$*"; }

while (($#)); do
  case $1 in
    --root) (($# >= 2)) || die "--root needs a directory" 2; ROOT=$2; shift ;;
    --root=*) ROOT=${1#--root=} ;;
    --dry-run) DRY_RUN=1 ;;
    --no-venv) WITH_VENV=0 ;;
    --python) (($# >= 2)) || die "--python needs an interpreter" 2; PYTHON=$2; shift ;;
    --find-links) (($# >= 2)) || die "--find-links needs a directory" 2; FIND_LINKS=$2; shift ;;
    -h | --help) usage; exit 0 ;;
    *) usage >&2; die "unknown option: $1" 2 ;;
  esac
  shift
done

ROOT=${ROOT%/}
[[ -z $ROOT || $ROOT == /* ]] || ROOT=$(pwd)/$ROOT
[[ -f $SRC/pyproject.toml && -f $SRC/systemd/sli-runtime.service ]] ||
  die "cannot find the source tree (expected $SRC/pyproject.toml)"

# Installing onto this machine, as opposed to into a staging root.
on_machine() { [[ -z $ROOT ]]; }

if on_machine && ((!DRY_RUN)) && ((EUID != 0)); then
  die "run as root to install onto this machine (or use --root DIR or --dry-run)"
fi

# Runs a command that changes the machine, or shows it in a dry run.
run() {
  if ((DRY_RUN)); then
    say "would run:$(printf ' %q' "$@")"
  else
    "$@"
  fi
}

# install_file SRC DEST MODE: copy unless DEST already has this content and mode; the copy is
# atomic (temp file + rename) so a reader never sees half a unit file. Returns 1 if unchanged.
install_file() {
  local src=$1 dest=$ROOT$2 mode=$3
  if [[ -f $dest ]] && cmp -s "$src" "$dest" && [[ $(stat -c %a "$dest") == "${mode#0}" ]]; then
    say "unchanged  $2"
    return 1
  fi
  if ((DRY_RUN)); then
    say "would install $2"
    return 0
  fi
  mkdir -p "$(dirname "$dest")"
  install -m "$mode" "$src" "$dest.tmp.$$"
  mv -f "$dest.tmp.$$" "$dest"
  say "installed  $2"
}

# install_config SRC DEST: the shipped default always goes to DEST.default; DEST itself only when
# absent, because it is the operator's configuration.
install_config() {
  local src=$1 dest=$2
  install_file "$src" "$dest.default" 0644 || true
  if [[ -e $ROOT$dest ]]; then
    say "kept       $dest (your configuration; compare with $dest.default)"
  else
    install_file "$src" "$dest" 0644 || true
  fi
}

create_user() {
  if ! on_machine; then
    say "skipped    user $SERVICE_USER (staging root: created on the robot)"
    return
  fi
  if ! id -u "$SERVICE_USER" >/dev/null 2>&1; then
    run useradd --system --user-group --groups dialout --home-dir /var/lib/sli --no-create-home \
      --shell /usr/sbin/nologin --comment "SLI robot runtime" "$SERVICE_USER"
    ((DRY_RUN)) || say "created    user $SERVICE_USER (groups: $(id -nG "$SERVICE_USER"))"
  elif [[ " $(id -nG "$SERVICE_USER") " != *" dialout "* ]]; then
    run usermod --append --groups dialout "$SERVICE_USER"
  else
    say "unchanged  user $SERVICE_USER"
  fi
}

install_venv() {
  local venv=$ROOT$PREFIX/venv
  if ((!WITH_VENV)); then
    say "skipped    $PREFIX/venv (--no-venv)"
    return
  fi
  "$PYTHON" -c 'import sys; sys.exit(sys.version_info < (3, 11))' 2>/dev/null ||
    die "$PYTHON is missing or older than Python 3.11 (choose one with --python)"
  if [[ ! -x $venv/bin/python ]]; then
    run "$PYTHON" -m venv "$venv" ||
      die "could not create $venv (on Debian/Ubuntu: apt-get install python3-venv)"
  fi
  local pip_args=(--quiet --disable-pip-version-check)
  [[ -z $FIND_LINKS ]] || pip_args+=(--no-index --find-links "$FIND_LINKS")
  run "$venv/bin/pip" install "${pip_args[@]}" --upgrade "$SRC" ||
    die "pip could not install $SRC into $venv"
  ((DRY_RUN)) && return
  "$venv/bin/python" -c 'import sli.runtime' || die "the installed package does not import"
  if "$venv/bin/python" -c 'import importlib.util as u, sys; sys.exit(u.find_spec("torch") is None)'; then
    say "warning: torch is installed in $PREFIX/venv; the robot runtime does not need it" >&2
  fi
  say "installed  $PREFIX/venv ($("$venv/bin/pip" --disable-pip-version-check list 2>/dev/null |
    awk '$1 == "sli-runtime" {print $1 " " $2}'))"
}

reload_services() {
  if ! on_machine; then
    say "skipped    udev and systemd reload (staging root)"
    return
  fi
  if ((MODULES_CHANGED)); then
    run modprobe --all ftdi_sio cdc_acm || say "warning: could not load ftdi_sio/cdc_acm now" >&2
  fi
  if ((RULES_CHANGED)); then
    if command -v udevadm >/dev/null 2>&1; then
      run udevadm control --reload-rules
      # Devices already plugged in get their names and latency timer now, not at the next plug.
      run udevadm trigger --action=change --subsystem-match=tty
    else
      say "warning: udevadm not found; the rules apply once udev runs" >&2
    fi
  fi
  if ((UNITS_CHANGED)); then
    if [[ -d /run/systemd/system ]]; then
      run systemctl daemon-reload
    else
      say "warning: systemd is not running here; units load at the next boot" >&2
    fi
  fi
}

create_user
install_venv
install_file "$SRC/docs/robot-setup.md" "$PREFIX/doc/robot-setup.md" 0644 || true
for unit in sli-runtime.service sli-record@.service; do
  if install_file "$SRC/systemd/$unit" "/etc/systemd/system/$unit" 0644; then UNITS_CHANGED=1; fi
done
if install_file "$SRC/systemd/99-sli-robot.rules" /etc/udev/rules.d/99-sli-robot.rules 0644; then
  RULES_CHANGED=1
fi
if install_file "$SRC/systemd/sli-robot-modules.conf" /etc/modules-load.d/sli-robot.conf 0644; then
  MODULES_CHANGED=1
fi
install_config "$SRC/systemd/sli-runtime.env" /etc/sli/sli-runtime.env
install_config "$SRC/systemd/sli-record.env" /etc/sli/sli-record.env
install_config "$SRC/systemd/robot.toml" /etc/sli/robot.toml
reload_services

cat <<EOF

Next steps (details in $PREFIX/doc/robot-setup.md):
  1. Set the robot's configuration in /etc/sli/robot.toml.
  2. Plug in the base and the laser: ls -l /dev/kobuki /dev/hokuyo
  3. systemctl enable --now sli-runtime.service
  4. systemctl status sli-runtime.service; journalctl -u sli-runtime.service -f
EOF
