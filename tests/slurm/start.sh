#!/usr/bin/env bash
# Start a one-node SLURM cluster on this machine for tests/test_slurm.py: munged, slurmctld and slurmd, as root,
# with partitions cpu (default) and gpu, no GRES and no accounting. Needs Debian's slurm-wlm and munge
# (apt-get install -y slurm-wlm munge). Stop it with tests/slurm/stop.sh.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
conf=/etc/slurm/slurm.conf
[ "$(id -u)" = 0 ] || { echo "start.sh: run as root" >&2; exit 1; }
for tool in munged slurmctld slurmd sinfo scontrol; do
    command -v "$tool" >/dev/null || { echo "start.sh: $tool missing (apt-get install -y slurm-wlm munge)" >&2; exit 1; }
done
if [ -e "$conf" ] && ! grep -q '^# hhor test cluster' "$conf"; then
    echo "start.sh: $conf exists and is not the test cluster's; not touching it" >&2; exit 1
fi

# munge: a key if the package did not make one, then the daemon as user munge
if [ ! -s /etc/munge/munge.key ]; then
    mungekey --create --keyfile=/etc/munge/munge.key 2>/dev/null || dd if=/dev/urandom of=/etc/munge/munge.key bs=1 count=1024 status=none
fi
chown munge:munge /etc/munge/munge.key && chmod 400 /etc/munge/munge.key
install -d -o munge -g munge -m 0755 /run/munge
install -d -o munge -g munge -m 0700 /var/lib/munge /var/log/munge
if ! munge -n 2>/dev/null | unmunge >/dev/null 2>&1; then
    runuser -u munge -- munged
    for _ in $(seq 50); do munge -n 2>/dev/null | unmunge >/dev/null 2>&1 && break; sleep 0.1; done
fi
munge -n | unmunge >/dev/null

# slurm.conf for this node: its short host name, its CPUs and (a little less than) its memory
host="$(hostname -s)"
cpus="$(nproc)"
memory="$(slurmd -C | sed -n 's/.*RealMemory=\([0-9]*\).*/\1/p' | head -1)"
memory=$(( memory * 9 / 10 ))
mkdir -p /etc/slurm /var/spool/slurmctld /var/spool/slurmd /var/log/slurm
sed -e "s/@HOST@/$host/g" -e "s/@CPUS@/$cpus/g" -e "s/@MEMORY@/$memory/g" "$here/slurm.conf.in" > "$conf"

pgrep -x slurmctld >/dev/null || slurmctld
pgrep -x slurmd >/dev/null || slurmd
# the node comes up (idle) once slurmd has registered with slurmctld
for _ in $(seq 60); do
    state="$(sinfo -h -n "$host" -o %T 2>/dev/null | head -1)"
    case "$state" in
        idle*|mixed*|allocated*) break ;;
        down*|drain*) scontrol update nodename="$host" state=resume 2>/dev/null || true ;;
    esac
    sleep 0.5
done
sinfo
case "$state" in idle*|mixed*|allocated*) ;; *) echo "start.sh: node $host is '$state'; see /var/log/slurm/" >&2; exit 1 ;; esac
