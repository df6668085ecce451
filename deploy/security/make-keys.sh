#!/bin/sh
# Per-robot command keys (controller/signing.py, docs/security.md "Signed commands"):
#   deploy/security/make-keys.sh OUT_DIR [ROBOT]
# writes OUT_DIR/hal.keys (every role the hal accepts), controller.keys (the
# controller's key only) and operator.keys (the operator's only: it may rearm, not
# drive), mode 0600. Make one set per robot, on a trusted machine; copy hal.keys to
# the robot, controller.keys to the controller's machine, operator.keys to whoever
# may rearm; point each peer at its own with STRATA_KEY_FILE=/etc/strata/NAME.keys.
# With ROBOT (its robot.id) every line is ROLE@ROBOT: the keys serve that robot's
# key expressions only, so one controller driving several robots holds all their
# controller.keys in one file (cat r0/controller.keys r1/controller.keys > ...).
set -eu
out=${1:?usage: make-keys.sh OUT_DIR [ROBOT]}
case ${2-} in
  *[/*\$#?[:space:]]*) echo "make-keys.sh: '$2' is not a robot id (no / * \$ # ? or spaces)" >&2; exit 2 ;;
esac
at=${2:+@$2}
umask 077
mkdir -p "$out"
ctl=$(od -An -tx1 -N32 /dev/urandom | tr -d ' \n')
op=$(od -An -tx1 -N32 /dev/urandom | tr -d ' \n')
printf 'controller%s %s\n' "$at" "$ctl" > "$out/controller.keys"
printf 'operator%s %s\n' "$at" "$op" > "$out/operator.keys"
printf 'controller%s %s\noperator%s %s\n' "$at" "$ctl" "$at" "$op" > "$out/hal.keys"
chmod 600 "$out"/*.keys
echo "keys in $out: hal.keys (robot), controller.keys, operator.keys"
