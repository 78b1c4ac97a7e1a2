#!/bin/sh
# Install the Debian packages the tests use, only if missing. Safe to run repeatedly.
set -e
need=""
command -v xvfb-run >/dev/null 2>&1 || need="$need xvfb xauth"
[ -e /usr/share/vulkan/icd.d/lvp_icd.x86_64.json ] || [ -e /usr/share/vulkan/icd.d/lvp_icd.json ] || need="$need mesa-vulkan-drivers"
# OpenGL with Mesa's software rasteriser for MuJoCo's viewer under Xvfb (--device viewer tests)
[ -e /usr/lib/x86_64-linux-gnu/libGL.so.1 ] || need="$need libgl1 libglx-mesa0"
[ -e /usr/lib/x86_64-linux-gnu/dri/swrast_dri.so ] || need="$need libgl1-mesa-dri"
command -v ip >/dev/null 2>&1 || need="$need iproute2"
command -v iptables >/dev/null 2>&1 || need="$need iptables"
[ -z "$need" ] && exit 0
if [ "$(id -u)" != "0" ]; then
  echo "sysdeps: missing$need (not root: tests that need them will be skipped)"; exit 0
fi
if ! command -v apt-get >/dev/null 2>&1; then
  echo "sysdeps: missing$need and no apt-get (tests that need them will be skipped)"; exit 0
fi
echo "sysdeps: installing$need"
apt-get update -qq >/dev/null
DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $need >/dev/null
