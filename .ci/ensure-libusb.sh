#!/usr/bin/env bash
# open3d's Python module links against libusb-1.0; install it when missing and we are root.
set -u
if ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then exit 0; fi
if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
  echo "installing libusb-1.0-0 (needed by open3d)"
  (apt-get install -y -qq libusb-1.0-0 >/dev/null 2>&1 || { apt-get update -qq >/dev/null 2>&1 && apt-get install -y -qq libusb-1.0-0 >/dev/null; }) \
    || { echo "error: could not install libusb-1.0-0; open3d will not import" >&2; exit 1; }
else
  echo "warning: libusb-1.0 is missing and open3d needs it; run: sudo apt-get install libusb-1.0-0" >&2
fi
