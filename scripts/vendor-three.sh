#!/usr/bin/env bash
# Vendors three.js (MIT licence) for `drystack view` from its npm package into
# src/drystack/view/vendor/three/ (git-ignored; ~2 MB of JavaScript the page embeds compressed).
# The tarball is fetched once with `npm pack` (which checks it against the registry's integrity
# hash) into drystack's cache folder; a rerun with the files in place does nothing.
set -euo pipefail
VERSION=0.187.0
cd "$(dirname "$0")/.."
dest=src/drystack/view/vendor/three
if [ -f "$dest/VERSION" ] && [ "$(cat "$dest/VERSION")" = "$VERSION" ]; then
    exit 0
fi
if ! command -v npm >/dev/null; then
    echo "drystack view needs three.js from the npm registry: install npm (apt-get install npm) and rerun $0" >&2
    exit 1
fi
cache="${DRYSTACK_CACHE_DIR:-${XDG_CACHE_HOME:-$HOME/.cache}/drystack}/npm"
mkdir -p "$cache"
tgz="$cache/three-$VERSION.tgz"
if [ ! -f "$tgz" ]; then
    (cd "$cache" && npm pack "three@$VERSION" --silent >/dev/null)
fi
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
tar -xzf "$tgz" -C "$tmp" package/LICENSE package/package.json package/build/three.core.js \
    package/build/three.module.js package/examples/jsm/controls/OrbitControls.js
if ! grep -q '"license": "MIT"' "$tmp/package/package.json"; then
    echo "three@$VERSION: not under the MIT licence any more; not vendored" >&2
    exit 1
fi
mkdir -p "$tmp/out"
cp "$tmp/package/LICENSE" "$tmp/package/build/three.core.js" "$tmp/package/build/three.module.js" \
    "$tmp/package/examples/jsm/controls/OrbitControls.js" "$tmp/out/"
echo "$VERSION" > "$tmp/out/VERSION"
rm -rf "$dest"
mkdir -p "$(dirname "$dest")"
mv "$tmp/out" "$dest"
