#!/usr/bin/env bash
# Provision fieldste on the robot's Jetson Xavier NX (JetPack 5: Ubuntu 20.04, system Python 3.8, aarch64).
#
#   sudo deploy/install.sh [--prefix /opt/fieldste] [--user fieldste] [--config-dir /etc/fieldste] [--no-enable]
#   deploy/install.sh --dry-run        # print every action and change nothing (unprivileged, any Linux)
#
# What it does, each step checking first so that a second run changes nothing (run it again after `git pull`
# to upgrade): a service user in dialout; a venv under PREFIX with the runtime dependencies only (no extras,
# so no torch; onnxruntime CPU 1.16.3 and eclipse-zenoh 1.5.1 pinned on Python 3.8, the newest cp38 aarch64
# wheels); the ONNX models; example configs in CONFIG_DIR (an edited one is never overwritten: the shipped
# version is put beside it as *.new); udev rules for /dev/limo and /dev/scd30; nvgetty disabled if enabled
# (it runs a console on the Jetson's UARTs); the systemd unit, enabled but NOT started (starting it moves the
# robot: `sudo systemctl start fieldste`).
set -euo pipefail

PREFIX=/opt/fieldste
SVC_USER=fieldste
CONF_DIR=/etc/fieldste
PYTHON=python3
DRY_RUN=0
ENABLE=1
STATE_DIR=/var/lib/fieldste
UDEV_RULES=/etc/udev/rules.d/99-fieldste.rules
UNIT_NAME=fieldste.service
UNIT_PATH=/etc/systemd/system/$UNIT_NAME
CONFIGS=(lab-limo.yaml sim.yaml zenoh-monitor-acl.json5)
# Newest wheels for cp38 on aarch64 (newer eclipse-zenoh ships cp39-abi3 only; onnxruntime-gpu has no aarch64
# wheel on PyPI). The markers keep the pins off a newer Python.
PINS=('onnxruntime==1.16.3; python_version < "3.9"' 'eclipse-zenoh==1.5.1; python_version < "3.9"')

SCRIPT_DIR=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
SRC_DIR=$(cd "$SCRIPT_DIR/.." && pwd)

usage() {
    cat <<EOF
usage: install.sh [--dry-run] [--prefix DIR] [--user NAME] [--config-dir DIR] [--python EXE] [--no-enable]
  --dry-run         print every action instead of doing it (no root needed, nothing changes)
  --prefix DIR      install root; the venv is DIR/venv (default $PREFIX)
  --user NAME       service user, created as a system user in dialout (default $SVC_USER)
  --config-dir DIR  where the example configs go (default $CONF_DIR)
  --python EXE      interpreter for the venv (default $PYTHON: the system Python 3.8 on JetPack 5)
  --no-enable       install the systemd unit without enabling it at boot
EOF
}

die() { printf 'install.sh: %s\n' "$*" >&2; exit 2; }

while [ $# -gt 0 ]; do
    case "$1" in
        --dry-run) DRY_RUN=1 ;;
        --no-enable) ENABLE=0 ;;
        --prefix|--user|--config-dir|--python)
            [ $# -ge 2 ] || die "$1 needs a value"
            case "$1" in
                --prefix) PREFIX=$2 ;;
                --user) SVC_USER=$2 ;;
                --config-dir) CONF_DIR=$2 ;;
                --python) PYTHON=$2 ;;
            esac
            shift ;;
        --prefix=*) PREFIX=${1#*=} ;;
        --user=*) SVC_USER=${1#*=} ;;
        --config-dir=*) CONF_DIR=${1#*=} ;;
        --python=*) PYTHON=${1#*=} ;;
        -h|--help) usage; exit 0 ;;
        *) usage >&2; die "unknown option: $1" ;;
    esac
    shift
done

case "$PREFIX" in /*) ;; *) die "--prefix must be an absolute path, got '$PREFIX'" ;; esac
case "$CONF_DIR" in /*) ;; *) die "--config-dir must be an absolute path, got '$CONF_DIR'" ;; esac
[[ "$SVC_USER" =~ ^[a-z_][a-z0-9_-]{0,30}$ ]] || die "--user '$SVC_USER' is not a valid user name"
PREFIX=${PREFIX%/}
CONF_DIR=${CONF_DIR%/}
VENV=$PREFIX/venv

# --------------------------------------------------------------------------------------------------- helpers
say() { printf '%s\n' "$*"; }
ok() { say "ok:        $*"; }
warn() { say "WARNING:   $*"; }

# Shell-quote for display: plain words as they are, anything else in single quotes.
shq() {
    local a out=""
    for a in "$@"; do
        if [[ "$a" =~ ^[A-Za-z0-9_./:=@%+,-]+$ ]]; then
            out+=" $a"
        else
            out+=" '${a//\'/\'\\\'\'}'"
        fi
    done
    printf '%s' "${out# }"
}

# run CMD...: print the command; execute it unless --dry-run.
run() {
    if [ "$DRY_RUN" = 1 ]; then
        say "would run: $(shq "$@")"
    else
        say "run:       $(shq "$@")"
        "$@"
    fi
}

# install_file SRC DEST MODE: copy SRC to DEST unless DEST already has the same content. Returns 0 if it
# changed (or would change) DEST, 1 if DEST was up to date.
install_file() {
    local src=$1 dest=$2 mode=$3
    if [ -f "$dest" ] && cmp -s "$src" "$dest"; then
        ok "$dest is up to date"
        return 1
    fi
    run install -D -m "$mode" "$src" "$dest"
    return 0
}

# write_file DEST MODE CONTENT: like install_file, for generated content.
write_file() {
    local dest=$1 mode=$2 content=$3 tmp
    if [ -f "$dest" ] && [ "$(cat "$dest")" = "$content" ]; then
        ok "$dest is up to date"
        return 1
    fi
    if [ "$DRY_RUN" = 1 ]; then
        say "would write: $dest (mode $mode):"
        printf '%s\n' "$content" | sed 's/^/    | /'
    else
        say "write:     $dest (mode $mode)"
        tmp=$(mktemp)
        printf '%s\n' "$content" >"$tmp"
        install -D -m "$mode" "$tmp" "$dest"
        rm -f "$tmp"
    fi
    return 0
}

# install_config SRC DEST: a config the operator may have edited: create it if missing, never overwrite it.
install_config() {
    local src=$1 dest=$2
    if [ ! -e "$dest" ]; then
        run install -m 0644 "$src" "$dest"
    elif cmp -s "$src" "$dest"; then
        ok "$dest is up to date"
    else
        say "keep:      $dest (edited locally); the shipped version goes to $dest.new"
        run install -m 0644 "$src" "$dest.new"
    fi
}

have() { command -v "$1" >/dev/null 2>&1; }

# unit_state UNIT: "enabled", "disabled", "masked", ... or "absent" (also where systemd is not running).
unit_state() {
    local s
    have systemctl || { echo absent; return; }
    s=$(systemctl is-enabled "$1" 2>/dev/null) || true
    echo "${s:-absent}"
}

unit_active() { have systemctl && systemctl is-active --quiet "$1" 2>/dev/null; }

# --------------------------------------------------------------------------------------------------- preflight
say "fieldste install: source $SRC_DIR -> prefix $PREFIX, user $SVC_USER, configs $CONF_DIR"
[ "$DRY_RUN" = 1 ] && say "DRY RUN: printing every action; nothing is changed."
[ -f "$SRC_DIR/pyproject.toml" ] || die "no pyproject.toml in $SRC_DIR (run the script from a fieldste checkout)"
if [ "$DRY_RUN" = 0 ] && [ "$(id -u)" != 0 ]; then
    die "run as root (sudo deploy/install.sh), or use --dry-run"
fi
arch=$(uname -m)
[ "$arch" = aarch64 ] || warn "this script targets the Jetson (aarch64); this machine is $arch"
if [ -r /etc/os-release ]; then
    # shellcheck disable=SC1091
    os=$(. /etc/os-release && echo "${ID:-?} ${VERSION_ID:-?}")
    [ "$os" = "ubuntu 20.04" ] || warn "JetPack 5 is Ubuntu 20.04; this is $os"
fi
if have "$PYTHON"; then
    pyver=$("$PYTHON" -c 'import sys; print("%d.%d" % sys.version_info[:2])')
    [ "$pyver" = 3.8 ] || warn "JetPack 5's system Python is 3.8; $PYTHON is $pyver (the 3.8 pins do not apply)"
else
    pyver=none
    warn "$PYTHON not found"
fi

# --------------------------------------------------------------------------------------------------- 1. packages
say "--- 1. system packages"
if [ "$pyver" != none ] && "$PYTHON" -c 'import ensurepip, venv' >/dev/null 2>&1; then
    ok "$PYTHON has venv and ensurepip"
else
    run apt-get update
    run apt-get install -y python3 python3-venv
fi

# --------------------------------------------------------------------------------------------------- 2. user
say "--- 2. service user"
if id -u "$SVC_USER" >/dev/null 2>&1; then
    ok "user $SVC_USER exists"
else
    run useradd --system --user-group --home-dir "$STATE_DIR" --no-create-home --shell /usr/sbin/nologin \
        "$SVC_USER"
fi
if id -nG "$SVC_USER" 2>/dev/null | tr ' ' '\n' | grep -qx dialout; then
    ok "$SVC_USER is in dialout"
else
    run usermod -aG dialout "$SVC_USER"
fi
# the I2C buses (an SCD30 on I2C) belong to group i2c (99-fieldste.rules)
if getent group i2c >/dev/null 2>&1; then
    ok "group i2c exists"
else
    run groupadd --system i2c
fi
if id -nG "$SVC_USER" 2>/dev/null | tr ' ' '\n' | grep -qx i2c; then
    ok "$SVC_USER is in i2c"
else
    run usermod -aG i2c "$SVC_USER"
fi

# --------------------------------------------------------------------------------------------------- 3. venv
say "--- 3. Python environment (runtime dependencies only: no extras, no torch)"
if [ -x "$VENV/bin/python" ]; then
    ok "venv $VENV exists ($("$VENV/bin/python" -c 'import sys; print(sys.version.split()[0])'))"
else
    run install -d -m 0755 "$PREFIX"
    run "$PYTHON" -m venv "$VENV"
fi
run "$VENV/bin/python" -m pip install --upgrade pip
run "$VENV/bin/python" -m pip install --upgrade --prefer-binary "$SRC_DIR" "${PINS[@]}"
if [ "$DRY_RUN" = 1 ]; then
    say "would check: torch is absent from $VENV; onnxruntime, zenoh, serial import; '$VENV/bin/fieldste --help' runs"
else
    if "$VENV/bin/python" -c 'import importlib.util as u, sys; sys.exit(u.find_spec("torch") is not None)'; then
        ok "torch is not installed in $VENV"
    else
        warn "torch is installed in $VENV; the robot does not need it (pip uninstall torch)"
    fi
    "$VENV/bin/python" -c 'import onnxruntime, serial, zenoh; print("ok:        onnxruntime", onnxruntime.__version__)'
    "$VENV/bin/fieldste" --help >/dev/null
    ok "$VENV/bin/fieldste runs"
fi

# --------------------------------------------------------------------------------------------------- 4. models
say "--- 4. policy models"
shopt -s nullglob
models=("$SRC_DIR"/models/*.onnx)
shopt -u nullglob
if [ ${#models[@]} -eq 0 ]; then
    ok "no ONNX model shipped in $SRC_DIR/models (the default policy is infotaxis)"
fi
for m in "${models[@]}"; do
    install_file "$m" "$PREFIX/models/$(basename "$m")" 0644 || true
done

# --------------------------------------------------------------------------------------------------- 5. configs
say "--- 5. configs in $CONF_DIR (an edited config is never overwritten)"
if [ -d "$CONF_DIR" ]; then
    ok "$CONF_DIR exists"
else
    run install -d -m 0755 "$CONF_DIR"
fi
for f in "${CONFIGS[@]}"; do
    if [ -f "$SCRIPT_DIR/$f" ]; then
        install_config "$SCRIPT_DIR/$f" "$CONF_DIR/$f"
    else
        warn "deploy/$f is missing from the checkout; not installed"
    fi
done

# --------------------------------------------------------------------------------------------------- 6. udev
say "--- 6. udev rules: /dev/limo, /dev/scd30 (MODE 0660, GROUP dialout)"
if install_file "$SCRIPT_DIR/99-fieldste.rules" "$UDEV_RULES" 0644; then
    run udevadm control --reload-rules
    run udevadm trigger --subsystem-match=tty
    run udevadm trigger --subsystem-match=i2c-dev
fi

# --------------------------------------------------------------------------------------------------- 7. UART
say "--- 7. free the UART from serial consoles"
for unit in nvgetty.service serial-getty@ttyTHS0.service; do
    state=$(unit_state "$unit")
    if [ "$state" = enabled ] || unit_active "$unit"; then
        run systemctl disable --now "$unit"
    else
        ok "$unit is $state"
    fi
done

# --------------------------------------------------------------------------------------------------- 8. systemd
say "--- 8. systemd unit $UNIT_PATH"
unit=$(sed -e "s|@PREFIX@|$PREFIX|g" -e "s|@USER@|$SVC_USER|g" -e "s|@CONFDIR@|$CONF_DIR|g" \
    "$SCRIPT_DIR/fieldste.service")
if write_file "$UNIT_PATH" 0644 "$unit"; then
    run systemctl daemon-reload
fi
if [ "$ENABLE" = 1 ]; then
    if [ "$(unit_state "$UNIT_NAME")" = enabled ]; then
        ok "$UNIT_NAME is enabled"
    else
        run systemctl enable "$UNIT_NAME"
    fi
else
    ok "$UNIT_NAME left as it is (--no-enable)"
fi

say "---"
if [ "$DRY_RUN" = 1 ]; then
    say "dry run finished: nothing was changed."
else
    say "done. Check a config without moving the robot:"
    say "  sudo -u $SVC_USER $VENV/bin/fieldste mission --check --config $CONF_DIR/lab-limo.yaml"
    say "Start a mission (the robot moves): sudo systemctl start fieldste; follow it: journalctl -u fieldste -f"
fi
