#!/usr/bin/env bash
# Installs the Debian/Ubuntu packages the workspace builds against, only those that are missing,
# so a second run costs a few dpkg queries. Needs root or sudo when something is missing.
set -euo pipefail

PACKAGES=(
  pkg-config cmake clang libclang-dev          # bindgen for the opencv crate
  libopencv-dev libopencv-contrib-dev          # overhead camera: ArUco, calibration, PnP
  libapriltag-dev                              # overhead camera: AprilTag
)

missing=()
for package in "${PACKAGES[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$package" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$package")
  fi
done

if ((${#missing[@]} > 0)); then
  echo "install-deps: installing ${missing[*]}" >&2
  if [[ $(id -u) -eq 0 ]]; then
    SUDO=()
  elif command -v sudo >/dev/null; then
    SUDO=(sudo)
  else
    echo "install-deps: missing packages (${missing[*]}) and neither root nor sudo: install them and retry" >&2
    exit 1
  fi
  "${SUDO[@]}" apt-get update -qq
  DEBIAN_FRONTEND=noninteractive "${SUDO[@]}" apt-get install -y -qq --no-install-recommends "${missing[@]}" >&2
else
  echo "install-deps: all system packages present" >&2
fi

if ! command -v cargo >/dev/null; then
  echo "install-deps: cargo not found: install Rust (https://rustup.rs) and retry" >&2
  exit 1
fi
