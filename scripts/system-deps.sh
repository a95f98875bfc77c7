#!/usr/bin/env bash
# Installs the Debian packages drystack needs (only those missing): Open3D's libusb and OpenMP runtime.
set -euo pipefail
need=()
for pkg in libusb-1.0-0 libgomp1; do
    dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || need+=("$pkg")
done
[ ${#need[@]} -eq 0 ] && exit 0
if [ "$(id -u)" -ne 0 ]; then
    echo "drystack needs the Debian packages: ${need[*]} (run as root, or install them with apt-get)" >&2
    exit 1
fi
export DEBIAN_FRONTEND=noninteractive
apt-get update -qq
apt-get install -y -qq --no-install-recommends "${need[@]}" >/dev/null
