#!/usr/bin/env bash
# Stop the one-node test SLURM cluster started by start-cluster.sh.
# Stops slurmd, slurmctld, slurmdbd, MariaDB and munged (only those started
# from their own pid files / by exact process name), waiting until each is gone.
# Usage: stop-cluster.sh [--purge]   (--purge also deletes SLURM state/spool
#        dirs and the accounting database, for a from-scratch restart)
set -euo pipefail

PURGE=0
[[ "${1:-}" == "--purge" ]] && PURGE=1

log() { printf '[stop-cluster] %s\n' "$*" >&2; }

# stop_daemon NAME PIDFILE   (PIDFILE may be "")
stop_daemon() {
  local name="$1" pidfile="$2" pids i
  pids="$( [[ -n "$pidfile" ]] && cat "$pidfile" 2>/dev/null || true) $(pgrep -x "$name" || true)"
  pids="$(echo $pids | tr ' ' '\n' | sort -u | tr '\n' ' ')"
  [[ -n "${pids// /}" ]] || return 0
  log "stopping $name ($pids)"
  kill $pids 2>/dev/null || true
  for ((i = 0; i < 30; i++)); do
    pgrep -x "$name" >/dev/null || { [[ -z "$pidfile" ]] || rm -f "$pidfile"; return 0; }
    sleep 1
  done
  log "$name still running after 30s, sending SIGKILL"
  kill -9 $(pgrep -x "$name") 2>/dev/null || true
  [[ -z "$pidfile" ]] || rm -f "$pidfile"
}

stop_daemon slurmd    /run/slurm/slurmd.pid
stop_daemon slurmctld /run/slurm/slurmctld.pid
stop_daemon slurmdbd  /run/slurm/slurmdbd.pid

if pgrep -x mariadbd >/dev/null || pgrep -x mysqld >/dev/null; then
  log "stopping MariaDB"
  if [[ $PURGE == 1 ]]; then
    mariadb --protocol=socket -e 'DROP DATABASE IF EXISTS slurm_acct_db' 2>/dev/null || true
  fi
  mariadb-admin --protocol=socket shutdown 2>/dev/null || true
  stop_daemon mysqld_safe ""
  stop_daemon mariadbd /run/mysqld/mysqld.pid
fi

stop_daemon munged /run/munge/munged.pid

if [[ $PURGE == 1 ]]; then
  log "purging SLURM state"
  rm -rf /var/lib/slurm/slurmctld /var/lib/slurm/slurmd
fi
log "stopped"
