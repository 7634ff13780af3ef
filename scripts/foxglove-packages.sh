#!/usr/bin/env bash
# Installs what scripts/foxglove/*.mjs need (scripts/foxglove/README.md), unless it is there:
# Debian's Chromium (/usr/bin/chromium) and the npm packages pinned by
# scripts/foxglove/package.json + package-lock.json — Foxglove Studio 1.48.0
# (@foxglove/studio-base, with React 17), puppeteer-core, @mcap/core, @mcap/support,
# protobufjs, ajv, @foxglove/ws-protocol. The packages go outside the checkout, into
# $GAZE_FOXGLOVE_CACHE (default $HOME/.cache/gaze/foxglove): node_modules/ and the npm
# cache (npm-cache/) there. `npm ci` runs only when the lock file's hash differs from the
# stamp the last successful install left (.installed-lock-sha256). Needs root (or sudo) only
# to install Chromium. Prints the cache directory on stdout.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
src="$here/foxglove"
cache="${GAZE_FOXGLOVE_CACHE:-$HOME/.cache/gaze/foxglove}"
log() { echo "scripts/foxglove-packages.sh: $*" >&2; }

if [[ ! -x /usr/bin/chromium ]]; then
    sudo=()
    if [[ $(id -u) -ne 0 ]]; then
        sudo=(sudo)
    fi
    log "installing Debian's chromium"
    "${sudo[@]}" apt-get update -qq
    DEBIAN_FRONTEND=noninteractive "${sudo[@]}" apt-get install -y -qq chromium >/dev/null
fi

if ! command -v node >/dev/null || ! command -v npm >/dev/null; then
    log "node and npm are needed (Node 20 or later)"
    exit 1
fi
node_major="$(node -p 'process.versions.node.split(".")[0]')"
if (( node_major < 18 )); then
    log "Node $(node --version) is too old: puppeteer-core 24 needs Node 18 or later"
    exit 1
fi

want="$(cat "$src/package.json" "$src/package-lock.json" | sha256sum | cut -d' ' -f1)"
stamp="$cache/.installed-lock-sha256"
if [[ -f "$stamp" && "$(cat "$stamp")" == "$want" \
    && -f "$cache/node_modules/@foxglove/studio-base/assets/index.js" \
    && -f "$cache/node_modules/puppeteer-core/package.json" ]]; then
    echo "$cache"
    exit 0
fi

mkdir -p "$cache"
rm -f "$stamp"
cp "$src/package.json" "$src/package-lock.json" "$cache/"
log "npm ci into $cache (Foxglove Studio 1.48.0 is a 36 MB package; about a minute)"
# --ignore-scripts: nothing here needs an install script, and none may download anything.
(cd "$cache" && npm ci --ignore-scripts --no-audit --no-fund --loglevel=error \
    --cache "$cache/npm-cache" >&2)
echo "$want" > "$stamp"
echo "$cache"
