#!/usr/bin/env bash
# System packages the build needs on a fresh Debian (run as root, or with sudo):
#   fonts-dejavu-core                             -> the plots' labels (DejaVuSans.ttf, read from its file)
#   libopencv-dev, pkg-config, clang, libclang-dev -> the vision process (OpenCV 4.6 ArUco via the opencv crate)
#   python3-numpy                                 -> the numpy peer of `supervisor bench-sim` (bench/peers)
#   python3-opencv                                -> the OpenCV-from-Python peer of `vision bench` (bench/peers)
#   iproute2, util-linux, mount                   -> the tests' hosts: network namespaces (ip netns), private mounts (unshare, nsenter, mount)
set -euo pipefail
pkgs=(pkg-config fonts-dejavu-core libopencv-dev clang libclang-dev python3-numpy python3-opencv iproute2 util-linux mount)
missing=()
for p in "${pkgs[@]}"; do
  dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  SUDO=""
  [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  export DEBIAN_FRONTEND=noninteractive
  $SUDO apt-get update -qq
  $SUDO apt-get install -y -qq "${missing[@]}"
fi
