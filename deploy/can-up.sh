#!/usr/bin/env bash
# Bring up a SocketCAN interface for the ODrives: ./can-up.sh [IFACE] [BITRATE]
# Defaults: can0 at 500000 bit/s (must equal the ODrives' can.config.baud_rate).
# restart-ms: the kernel recovers from bus-off by itself after 100 ms; txqueuelen: room
# for a burst of setpoints (the drive retries a full queue briefly, then drops).
set -euo pipefail
IFACE="${1:-can0}"
BITRATE="${2:-500000}"
case "$BITRATE" in
  125000|250000|500000|1000000) ;;
  *) echo "can-up: bitrate must be one the ODrive supports (125000, 250000, 500000, 1000000), got $BITRATE" >&2; exit 2 ;;
esac
if ! ip link show "$IFACE" >/dev/null 2>&1; then
  echo "can-up: no interface $IFACE (is the CAN adapter plugged in and its driver loaded?)" >&2
  exit 1
fi
ip link set "$IFACE" down
ip link set "$IFACE" type can bitrate "$BITRATE" restart-ms 100
ip link set "$IFACE" txqueuelen 1000
ip link set "$IFACE" up
ip -details link show "$IFACE" | sed -n '1,4p'
echo "can-up: $IFACE up at $BITRATE bit/s"
