#!/usr/bin/env bash
# The real components the tests start themselves: Debian's Chromium and its driver (the MLflow UI
# test), slurm-wlm and munge (a one-node SLURM cluster), PostgreSQL (the team server). Installed
# when missing and we are root; otherwise the line to run is printed and the tests that need a
# missing part fail.
set -u
need=()
command -v chromium >/dev/null 2>&1 || need+=(chromium)
command -v chromedriver >/dev/null 2>&1 || need+=(chromium-driver)
[ -x /usr/sbin/slurmctld ] || need+=(slurm-wlm)
[ -x /usr/sbin/munged ] || need+=(munge)
ls /usr/lib/postgresql/*/bin/initdb >/dev/null 2>&1 || need+=(postgresql)
[ ${#need[@]} -eq 0 ] && exit 0
if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
  echo "installing ${need[*]} (for the UI, SLURM and team-server tests)"
  (apt-get install -y -qq "${need[@]}" >/dev/null 2>&1 || { apt-get update -qq >/dev/null 2>&1 && apt-get install -y -qq "${need[@]}" >/dev/null; }) \
    || { echo "error: could not install ${need[*]}" >&2; exit 1; }
  # the packages start their own daemons: the tests run theirs, on their own sockets and ports
  for svc in slurmctld slurmd munge postgresql; do
    (command -v systemctl >/dev/null 2>&1 && systemctl stop "$svc" >/dev/null 2>&1) || service "$svc" stop >/dev/null 2>&1 || true
  done
else
  echo "error: the tests need ${need[*]}; run: sudo apt-get install ${need[*]}" >&2
  exit 1
fi
