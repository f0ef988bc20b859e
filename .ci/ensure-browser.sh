#!/usr/bin/env bash
# The MLflow UI test drives Debian's Chromium through its chromedriver (no browser download);
# install both when missing and we are root.
set -u
if command -v chromium >/dev/null 2>&1 && command -v chromedriver >/dev/null 2>&1; then exit 0; fi
if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
  echo "installing chromium and chromium-driver (for the MLflow UI test)"
  (apt-get install -y -qq chromium chromium-driver >/dev/null 2>&1 || { apt-get update -qq >/dev/null 2>&1 && apt-get install -y -qq chromium chromium-driver >/dev/null; }) \
    || { echo "error: could not install chromium and chromium-driver" >&2; exit 1; }
else
  echo "error: the UI test needs Chromium and its driver; run: sudo apt-get install chromium chromium-driver" >&2
  exit 1
fi
