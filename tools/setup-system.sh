#!/bin/sh
# Debian/Ubuntu packages kinrig needs: Python with venv (Debian 12 and Ubuntu 23.04+ refuse pip installs into
# the system Python, PEP 668, so kinrig goes into a virtual environment, and `python3 -m venv` needs
# python3-venv), offscreen GL for rendering (always); with --test also Xvfb, xdotool and ImageMagick for the
# viewer tests, the Khronos glTF Validator (node; npm ci --prefix tools/gltf) and Blender (its own glTF importer,
# with the system numpy it runs on) for the export tests.
# Uses sudo when not root. Safe to run again.
set -eu
here="$(dirname "$0")"
packages="python3 python3-venv libegl1 libegl-mesa0 libgl1-mesa-dri libopengl0 libosmesa6 ffmpeg"
if [ "${1:-}" = "--test" ]; then
  packages="$packages xvfb xdotool imagemagick x11-utils libglx-mesa0 libxcursor1 libxi6 libxinerama1 libxrandr2 libxxf86vm1 blender python3-numpy"
  command -v node >/dev/null 2>&1 || packages="$packages nodejs npm"
fi
validator() {
  if [ "${1:-}" = "--test" ] && [ ! -d "$here/gltf/node_modules/gltf-validator" ]; then
    # node trusts only its own CA list; add the system's, as pip and curl use it (a proxy's CA lives there)
    bundle=/etc/ssl/certs/ca-certificates.crt
    if [ -z "${NODE_EXTRA_CA_CERTS:-}" ] && [ -f "$bundle" ]; then export NODE_EXTRA_CA_CERTS="$bundle"; fi
    npm ci --prefix "$here/gltf" --no-audit --no-fund --loglevel=error
  fi
}
if ! command -v apt-get >/dev/null 2>&1; then
  echo "setup-system: no apt-get here; install the equivalents of: $packages" >&2
  validator "${1:-}"
  exit 0
fi
missing=""
for p in $packages; do
  dpkg -s "$p" >/dev/null 2>&1 || missing="$missing $p"
done
if [ -z "$missing" ]; then validator "${1:-}"; exit 0; fi
sudo=""
[ "$(id -u)" = 0 ] || sudo="sudo"
$sudo apt-get update -qq
DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends $missing >/dev/null
validator "${1:-}"
