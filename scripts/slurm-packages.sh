#!/usr/bin/env bash
# Installs Debian's Slurm (slurm-wlm: slurmctld, slurmd and the client commands) and munge,
# which the Slurm tests run against on a throwaway single-node cluster (scripts/slurm-cluster.sh),
# unless they are there. Needs root (or sudo) only to install.
#
# The packages' maintainer scripts would start the system's munge (slurmctld and slurmd need a
# slurm.conf first) and enable all three services for boot. The tests never use those:
# slurm-cluster.sh runs its own munged and daemons out of a state directory, and system ones
# holding the default ports and munge socket would only get in the way. So starting services is
# refused for the length of the install by a policy-rc.d that exits 101 (the Debian way, honoured
# by invoke-rc.d; the previous one, if any, is put back afterwards), and the services are then
# disabled, systemd units and SysV links alike, so a machine booted later does not start them.
set -euo pipefail
packages=(slurm-wlm munge)
have() {
    command -v "$1" >/dev/null 2>&1 || [[ -x /usr/sbin/$1 ]]
}
if have slurmctld && have slurmd && have sbatch && have munged; then
    exit 0
fi
sudo=()
if [[ $(id -u) -ne 0 ]]; then
    sudo=(sudo)
fi
policy=/usr/sbin/policy-rc.d
saved=
restore_policy() {
    if [[ -n $saved ]]; then
        "${sudo[@]}" mv -f "$saved" "$policy"
    else
        "${sudo[@]}" rm -f "$policy"
    fi
}
if [[ -e $policy ]]; then
    saved=$("${sudo[@]}" mktemp "$policy.saved.XXXXXX")
    "${sudo[@]}" cp -p "$policy" "$saved"
fi
trap restore_policy EXIT
printf '#!/bin/sh\n# scripts/slurm-packages.sh: start no services while installing\nexit 101\n' \
    | "${sudo[@]}" tee "$policy" >/dev/null
"${sudo[@]}" chmod 0755 "$policy"
echo "scripts/slurm-packages.sh: installing ${packages[*]}" >&2
"${sudo[@]}" apt-get update -qq
"${sudo[@]}" env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${packages[@]}" >/dev/null
for service in munge slurmctld slurmd; do
    if command -v systemctl >/dev/null; then
        # Works without a running systemd (edits the links) and syncs the SysV ones too.
        "${sudo[@]}" systemctl disable --quiet "$service.service" 2>/dev/null || true
    else
        "${sudo[@]}" update-rc.d "$service" disable >/dev/null 2>&1 || true
    fi
done
