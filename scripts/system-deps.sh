#!/usr/bin/env bash
# Installs the Debian packages drystack needs (only those missing): Open3D's libusb and OpenMP
# runtime; Chromium (and a font) for the headless test of `drystack view`'s page; npm, where no
# npm is on PATH, to vendor three.js for that page (scripts/vendor-three.sh).
set -euo pipefail
need=()
for pkg in libusb-1.0-0 libgomp1 chromium fonts-dejavu-core; do
    dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || need+=("$pkg")
done
command -v npm >/dev/null || need+=(npm)
[ ${#need[@]} -eq 0 ] && exit 0
if [ "$(id -u)" -ne 0 ]; then
    echo "drystack needs the Debian packages: ${need[*]} (run as root, or install them with apt-get)" >&2
    exit 1
fi
export DEBIAN_FRONTEND=noninteractive
apt-get update -qq
apt-get install -y -qq --no-install-recommends "${need[@]}" >/dev/null
