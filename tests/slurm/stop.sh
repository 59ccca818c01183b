#!/usr/bin/env bash
# Stop the test cluster that tests/slurm/start.sh started: slurmd, slurmctld, then munged (by their pid files).
set -uo pipefail
conf=/etc/slurm/slurm.conf
stop() {  # pid file, name
    [ -s "$1" ] || return 0
    local pid; pid="$(cat "$1")"
    if [ "$(cat /proc/"$pid"/comm 2>/dev/null)" = "$2" ]; then
        kill "$pid"
        for _ in $(seq 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
    fi
}
stop /run/slurmd.pid slurmd
stop /run/slurmctld.pid slurmctld
stop /run/munge/munged.pid munged
if [ -e "$conf" ] && grep -q '^# hhor test cluster' "$conf"; then rm -f "$conf"; fi
exit 0
