#!/bin/sh
# Per-robot command keys (controller/signing.py, docs/security.md "Signed commands"):
#   deploy/security/make-keys.sh OUT_DIR
# writes OUT_DIR/hal.keys (every role the hal accepts), controller.keys (the
# controller's key only) and operator.keys (the operator's only: it may rearm, not
# drive), mode 0600. Make one set per robot, on a trusted machine; copy hal.keys to
# the robot, controller.keys to the controller's machine, operator.keys to whoever
# may rearm; point each peer at its own with STRATA_KEY_FILE=/etc/strata/NAME.keys.
set -eu
out=${1:?usage: make-keys.sh OUT_DIR}
umask 077
mkdir -p "$out"
ctl=$(od -An -tx1 -N32 /dev/urandom | tr -d ' \n')
op=$(od -An -tx1 -N32 /dev/urandom | tr -d ' \n')
printf 'controller %s\n' "$ctl" > "$out/controller.keys"
printf 'operator %s\n' "$op" > "$out/operator.keys"
printf 'controller %s\noperator %s\n' "$ctl" "$op" > "$out/hal.keys"
chmod 600 "$out"/*.keys
echo "keys in $out: hal.keys (robot), controller.keys, operator.keys"
