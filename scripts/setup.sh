#!/usr/bin/env bash
# Installs the Debian 12 packages loopvla needs, only those that are missing.
set -euo pipefail

packages=(
  build-essential cmake ninja-build pkg-config bc ccache
  libeigen3-dev libopencv-dev libpng-dev libjpeg62-turbo-dev libceres-dev libsuitesparse-dev
  nlohmann-json3-dev libcli11-dev libgtest-dev libgmock-dev libbenchmark-dev
  python3 python3-numpy python3-torch python3-regex python3-yaml
  libpcre2-dev libutf8proc-dev libicu-dev
  libyaml-cpp-dev libboost-dev libmsgpack-cxx-dev python3-websockets python3-msgpack
)

missing=()
for p in "${packages[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done

if [ ${#missing[@]} -eq 0 ]; then
  echo "setup: all ${#packages[@]} packages present"
  exit 0
fi

echo "setup: installing ${missing[*]}"
sudo_cmd=()
if [ "$(id -u)" -ne 0 ]; then sudo_cmd=(sudo); fi
"${sudo_cmd[@]}" apt-get update -qq
DEBIAN_FRONTEND=noninteractive "${sudo_cmd[@]}" apt-get install -y -qq --no-install-recommends "${missing[@]}"
