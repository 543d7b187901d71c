#!/usr/bin/env bash
# Start a real one-node SLURM cluster (slurmctld + slurmd + slurmdbd/MariaDB
# accounting) on this machine, for testing the Snakemake SLURM executor.
#
# - Must run as root (Debian 12 container; no systemd: daemons started by hand).
# - Idempotent: if the cluster already answers (sinfo shows the node usable and
#   sacct works), exits 0 immediately.
# - Installs the Debian packages if missing (apt-get, noninteractive).
#
# Environment knobs (all optional):
#   SLURM_CLUSTER_NAME   cluster name            (default: kappamap)
#   SLURM_ACCOUNT        account to create       (default: kappamap)
#   SLURM_PARTITION      default partition name  (default: debug)
#   SLURM_WAIT_SECONDS   bound for each wait     (default: 120)
#
# Logs: /var/log/slurm/{slurmctld,slurmd,slurmdbd,mariadb}.log, /var/log/munge/munged.log
set -euo pipefail

CLUSTER="${SLURM_CLUSTER_NAME:-kappamap}"
ACCOUNT="${SLURM_ACCOUNT:-kappamap}"
PARTITION="${SLURM_PARTITION:-debug}"
WAIT="${SLURM_WAIT_SECONDS:-120}"
DB_NAME=slurm_acct_db
DB_USER=slurm
DB_PASS=kappamap-slurmdbd
LOG_DIR=/var/log/slurm
ETC=/etc/slurm
NODE="$(hostname -s 2>/dev/null || true)"
NODE="${NODE:-localhost}"

log() { printf '[start-cluster] %s\n' "$*" >&2; }

dump_logs() {
  local f
  for f in "$LOG_DIR"/mariadb.log /var/log/munge/munged.log "$LOG_DIR"/slurmdbd.log \
           "$LOG_DIR"/slurmctld.log "$LOG_DIR"/slurmd.log; do
    if [[ -s "$f" ]]; then
      printf '\n===== tail -n 60 %s =====\n' "$f" >&2
      tail -n 60 "$f" >&2 || true
    fi
  done
}

die() {
  printf '[start-cluster] ERROR: %s\n' "$*" >&2
  dump_logs
  exit 1
}

# wait_for SECONDS DESCRIPTION COMMAND...  (polls every second)
wait_for() {
  local secs="$1" what="$2"; shift 2
  local i
  for ((i = 0; i < secs; i++)); do
    if "$@" >/dev/null 2>&1; then return 0; fi
    sleep 1
  done
  die "timed out after ${secs}s waiting for: $what"
}

[[ "$(id -u)" == 0 ]] || { echo "start-cluster.sh must run as root" >&2; exit 1; }

# ---------------------------------------------------------------- fast path
node_usable() {
  # idle / mixed / allocated (maybe with a trailing * or ~ etc.)
  sinfo -h -N -n "$NODE" -o '%T' 2>/dev/null | grep -Eq '^(idle|mixed|allocated|completing)'
}

if command -v sinfo >/dev/null 2>&1 && command -v sacct >/dev/null 2>&1 \
   && pgrep -x slurmctld >/dev/null && pgrep -x slurmd >/dev/null \
   && pgrep -x slurmdbd >/dev/null \
   && node_usable && sacct -n -X -S now-1minutes >/dev/null 2>&1; then
  log "cluster already running (node $NODE usable, accounting answers)"
  exit 0
fi

# ---------------------------------------------------------------- packages
PKGS=(slurm-wlm slurm-client slurmdbd munge mariadb-server mariadb-client procps)
missing=()
for p in "${PKGS[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q 'install ok installed' || missing+=("$p")
done
if ((${#missing[@]})); then
  log "installing: ${missing[*]}"
  export DEBIAN_FRONTEND=noninteractive
  # Keep package maintainer scripts from trying to start services (there is no
  # init system here); docker images usually have this file already.
  created_policy=0
  if [[ ! -e /usr/sbin/policy-rc.d ]]; then
    printf '#!/bin/sh\nexit 101\n' >/usr/sbin/policy-rc.d
    chmod 755 /usr/sbin/policy-rc.d
    created_policy=1
  fi
  : >/tmp/start-cluster-apt.log
  # apt lists are absent in a fresh image: update first then.
  if ! compgen -G '/var/lib/apt/lists/*_Packages*' >/dev/null; then
    log "apt lists empty: apt-get update"
    apt-get update -q >/tmp/start-cluster-apt.log 2>&1 || { tail -n 20 /tmp/start-cluster-apt.log >&2; die "apt-get update failed"; }
  fi
  # If the lists are stale (404 on a package), update once and retry.
  if ! apt-get install -y -q --no-install-recommends "${missing[@]}" >>/tmp/start-cluster-apt.log 2>&1; then
    apt-get update -q >>/tmp/start-cluster-apt.log 2>&1 || true
    apt-get install -y -q --no-install-recommends "${missing[@]}" >>/tmp/start-cluster-apt.log 2>&1 \
      || { tail -n 40 /tmp/start-cluster-apt.log >&2; ((created_policy)) && rm -f /usr/sbin/policy-rc.d; die "apt-get install failed"; }
  fi
  if ((created_policy)); then rm -f /usr/sbin/policy-rc.d; fi
fi

getent passwd slurm >/dev/null || die "no 'slurm' user after installing packages"
getent passwd munge >/dev/null || die "no 'munge' user after installing packages"

mkdir -p "$LOG_DIR" "$ETC" /var/lib/slurm/slurmctld /var/lib/slurm/slurmd /run/slurm
chown slurm:slurm "$LOG_DIR" /var/lib/slurm /var/lib/slurm/slurmctld /run/slurm
chmod 755 "$LOG_DIR"

# ---------------------------------------------------------------- munge
if [[ ! -s /etc/munge/munge.key ]]; then
  log "creating munge key"
  mkdir -p /etc/munge
  if command -v mungekey >/dev/null 2>&1; then
    mungekey --create --keyfile=/etc/munge/munge.key --force
  else
    dd if=/dev/urandom of=/etc/munge/munge.key bs=1024 count=1 status=none
  fi
fi
chown munge:munge /etc/munge /etc/munge/munge.key
chmod 700 /etc/munge
chmod 400 /etc/munge/munge.key
mkdir -p /run/munge /var/lib/munge /var/log/munge
chown munge:munge /run/munge /var/lib/munge /var/log/munge
chmod 755 /run/munge
if ! pgrep -x munged >/dev/null; then
  log "starting munged"
  rm -f /run/munge/munge.socket.2 /run/munge/munge.socket.2.lock
  runuser -u munge -- /usr/sbin/munged --force --log-file=/var/log/munge/munged.log \
    || die "munged failed to start"
fi
wait_for "$WAIT" "munge round trip" bash -c 'munge -n | unmunge'

# ---------------------------------------------------------------- MariaDB
mariadb_up() { mariadb-admin --protocol=socket ping >/dev/null 2>&1; }
if ! mariadb_up; then
  mkdir -p /run/mysqld
  chown mysql:mysql /run/mysqld
  if [[ ! -d /var/lib/mysql/mysql ]]; then
    log "initialising MariaDB data directory"
    mariadb-install-db --user=mysql --datadir=/var/lib/mysql >"$LOG_DIR/mariadb-install.log" 2>&1 \
      || { cat "$LOG_DIR/mariadb-install.log" >&2; die "mariadb-install-db failed"; }
  fi
  log "starting MariaDB"
  touch "$LOG_DIR/mariadb.log"; chown mysql:mysql "$LOG_DIR/mariadb.log"
  # setsid + nohup: detach fully so the daemon survives this script's shell.
  setsid nohup mysqld_safe --user=mysql --log-error="$LOG_DIR/mariadb.log" \
    --innodb-buffer-pool-size=128M --bind-address=127.0.0.1 \
    </dev/null >/dev/null 2>&1 &
  wait_for "$WAIT" "MariaDB to answer" mariadb_up
fi
mariadb --protocol=socket <<SQL || die "could not create the accounting database/user"
CREATE DATABASE IF NOT EXISTS ${DB_NAME};
CREATE USER IF NOT EXISTS '${DB_USER}'@'localhost' IDENTIFIED BY '${DB_PASS}';
ALTER USER '${DB_USER}'@'localhost' IDENTIFIED BY '${DB_PASS}';
GRANT ALL PRIVILEGES ON ${DB_NAME}.* TO '${DB_USER}'@'localhost';
FLUSH PRIVILEGES;
SQL

# ---------------------------------------------------------------- config files
CPUS="$(nproc)"
MEM_MB="$(free -m | awk '/^Mem:/ {print $2}')"
# Leave headroom: if RealMemory exceeds what slurmd measures, the node is drained.
REAL_MEM=$(( MEM_MB * 95 / 100 ))
DEF_MEM_PER_CPU=$(( REAL_MEM / CPUS / 2 ))

cat >"$ETC/slurmdbd.conf" <<EOF
# Written by tests/slurm/start-cluster.sh
AuthType=auth/munge
DbdHost=localhost
DbdAddr=127.0.0.1
SlurmUser=slurm
DebugLevel=info
LogFile=$LOG_DIR/slurmdbd.log
PidFile=/run/slurm/slurmdbd.pid
StorageType=accounting_storage/mysql
StorageHost=localhost
StoragePort=3306
StorageUser=${DB_USER}
StoragePass=${DB_PASS}
StorageLoc=${DB_NAME}
EOF
chown slurm:slurm "$ETC/slurmdbd.conf"
chmod 600 "$ETC/slurmdbd.conf"

cat >"$ETC/slurm.conf" <<EOF
# Written by tests/slurm/start-cluster.sh: one-node test cluster.
ClusterName=${CLUSTER}
SlurmctldHost=${NODE}(127.0.0.1)
SlurmUser=slurm
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
MpiDefault=none
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
ReturnToService=2
SlurmctldPidFile=/run/slurm/slurmctld.pid
SlurmdPidFile=/run/slurm/slurmd.pid
StateSaveLocation=/var/lib/slurm/slurmctld
SlurmdSpoolDir=/var/lib/slurm/slurmd
SlurmctldLogFile=$LOG_DIR/slurmctld.log
SlurmdLogFile=$LOG_DIR/slurmd.log
SlurmctldDebug=info
SlurmdDebug=info
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_Core_Memory
# Without this a job that does not ask for memory gets the whole node.
DefMemPerCPU=${DEF_MEM_PER_CPU}
AccountingStorageType=accounting_storage/slurmdbd
AccountingStorageHost=localhost
JobAcctGatherType=jobacct_gather/linux
JobAcctGatherFrequency=30
JobCompType=jobcomp/none
InactiveLimit=0
KillWait=30
MinJobAge=300
SlurmctldTimeout=120
SlurmdTimeout=300
Waittime=0
NodeName=${NODE} NodeAddr=127.0.0.1 CPUs=${CPUS} RealMemory=${REAL_MEM} State=UNKNOWN
PartitionName=${PARTITION} Nodes=${NODE} Default=YES MaxTime=INFINITE State=UP
EOF
chmod 644 "$ETC/slurm.conf"

# ---------------------------------------------------------------- slurmdbd
if ! pgrep -x slurmdbd >/dev/null; then
  log "starting slurmdbd"
  slurmdbd || die "slurmdbd failed to start"
fi
wait_for "$WAIT" "slurmdbd to answer (sacctmgr list cluster)" sacctmgr -n list cluster

# ---------------------------------------------------------------- associations
if ! sacctmgr -n -P list cluster format=cluster | grep -qx "$CLUSTER"; then
  sacctmgr -i add cluster "$CLUSTER" >/dev/null || die "sacctmgr add cluster failed"
fi
if ! sacctmgr -n -P list account "$ACCOUNT" format=account | grep -qx "$ACCOUNT"; then
  sacctmgr -i add account "$ACCOUNT" Cluster="$CLUSTER" \
    Description="kappamap tests" Organization=kappamap >/dev/null \
    || die "sacctmgr add account failed"
fi
if ! sacctmgr -n -P list assoc user=root account="$ACCOUNT" cluster="$CLUSTER" format=user \
     | grep -qx root; then
  sacctmgr -i add user root Account="$ACCOUNT" Cluster="$CLUSTER" >/dev/null \
    || die "sacctmgr add user failed"
fi
sacctmgr -i modify user where name=root set DefaultAccount="$ACCOUNT" >/dev/null 2>&1 || true

# ---------------------------------------------------------------- slurmctld / slurmd
if ! pgrep -x slurmctld >/dev/null; then
  log "starting slurmctld"
  slurmctld || die "slurmctld failed to start"
fi
wait_for "$WAIT" "slurmctld to answer (scontrol ping)" bash -c 'scontrol ping | grep -q UP'

if ! pgrep -x slurmd >/dev/null; then
  log "starting slurmd"
  slurmd || die "slurmd failed to start"
fi

# The node may come up drained/down from an earlier state: resume it.
for ((i = 0; i < WAIT; i++)); do
  if node_usable; then break; fi
  state="$(sinfo -h -N -n "$NODE" -o '%T' 2>/dev/null || true)"
  case "$state" in
    drain*|down*) scontrol update NodeName="$NODE" State=RESUME >/dev/null 2>&1 || true ;;
  esac
  sleep 1
done
node_usable || { sinfo -N -l >&2 || true; scontrol show node "$NODE" >&2 || true; \
                 die "node $NODE not idle after ${WAIT}s"; }

wait_for "$WAIT" "sacct to answer" sacct -n -X -S now-1minutes
log "cluster up: $(sinfo -h -N -o '%N %P %T %c CPUs %m MB')"
