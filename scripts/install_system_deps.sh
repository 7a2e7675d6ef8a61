#!/usr/bin/env bash
# Install the Debian packages that poe's optional parts load at run time, if any is missing:
#   libusb-1.0-0                      open3d
#   libportaudio2 libasound2          sounddevice (PortAudio on ALSA)
#   libgomp1                          open3d, torch
#   libglu1-mesa libgl1 libegl1 libxcursor1 libxinerama1 libxft2   the gmsh wheel (the twin's volume mesher)
# Called by `make test` / `make reproduce`; on a system without apt-get it only prints what is needed.
set -euo pipefail
pkgs="libusb-1.0-0 libportaudio2 libasound2 libgomp1 libglu1-mesa libgl1 libegl1 libxcursor1 libxinerama1 libxft2"
missing=""
if command -v dpkg >/dev/null 2>&1; then
    for p in $pkgs; do
        dpkg -s "$p" >/dev/null 2>&1 || missing="$missing $p"
    done
else
    echo "poe: not a Debian system; make sure the equivalents of these are installed: $pkgs" >&2
    exit 0
fi
[ -z "$missing" ] && exit 0
if ! command -v apt-get >/dev/null 2>&1; then
    echo "poe: please install the Debian packages:$missing" >&2
    exit 0
fi
SUDO=""
if [ "$(id -u)" -ne 0 ]; then
    if command -v sudo >/dev/null 2>&1; then SUDO="sudo"; else
        echo "poe: run as root or install:$missing" >&2; exit 1
    fi
fi
echo "poe: installing Debian packages:$missing"
$SUDO apt-get update -qq
DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends $missing > /dev/null
