#!/usr/bin/env bash
# Puts the ETH/UCY split files and the VRU real-world tracks into data/.
#
#   scripts/fetch-data.sh [--from DIR] [--dest DIR]
#
# With --from DIR (or PEDCAST_DATA_MIRROR=DIR) it copies DIR/eth_ucy and
# DIR/real_world/vru from a local mirror; otherwise it downloads them from their
# public sources: the ETH/UCY split files of the Trajectron++ repository
# (StanfordASL/Trajectron-plus-plus, experiments/pedestrians/raw) and the VRU
# pedestrian tracks of the OpenTraj repository (crowdbotp/OpenTraj, datasets/VRU).
# Idempotent: a source that is already complete is left alone. At the end it checks
# the file counts and the test-split window counts and says what failed.
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
mirror="${PEDCAST_DATA_MIRROR:-}"
dest="$here/data"
while [ $# -gt 0 ]; do
  case "$1" in
    --from) mirror="${2:?--from needs a folder}"; shift 2 ;;
    --dest) dest="${2:?--dest needs a folder}"; shift 2 ;;
    -h|--help) sed -n '2,13p' "$0"; exit 0 ;;
    *) echo "fetch-data.sh: unknown argument '$1' (use --from DIR or --dest DIR)" >&2; exit 2 ;;
  esac
done
mkdir -p "$dest"

scenes=(eth hotel univ zara1 zara2)
all_files=(biwi_eth biwi_hotel crowds_zara01 crowds_zara02 crowds_zara03 students001 students003 uni_examples)
own_files() {
  case "$1" in
    eth) echo biwi_eth ;; hotel) echo biwi_hotel ;; univ) echo students001 students003 ;;
    zara1) echo crowds_zara01 ;; zara2) echo crowds_zara02 ;;
  esac
}
declare -A expected_windows=([eth]=364 [hotel]=1197 [univ]=24334 [zara1]=2356 [zara2]=5910)
declare -A expected_vru=([moving]=288 [starting]=336 [stopping]=185 [waiting]=259)

# Windows of 20 consecutive samples (frames 10 apart) in ETH/UCY text files.
count_windows() {
  awk '{ f = $1 + 0; p = FILENAME ":" $2;
         if ((p in last) && f - last[p] == 10) run[p]++;
         else { if (p in run && run[p] >= 20) n += run[p] - 19; run[p] = 1 }
         last[p] = f }
       END { for (p in run) if (run[p] >= 20) n += run[p] - 19; print n + 0 }' "$@"
}

eth_ucy_complete() {
  local s
  for s in "${scenes[@]}"; do
    for split in train val test; do
      compgen -G "$dest/eth_ucy/$s/$split/*.txt" > /dev/null || return 1
    done
  done
  [ "$(ls "$dest/eth_ucy/all_data"/*.txt 2>/dev/null | wc -l)" -eq 8 ]
}

vru_complete() {
  local b
  for b in "${!expected_vru[@]}"; do
    [ "$(ls "$dest/real_world/vru/$b"/*.csv 2>/dev/null | wc -l)" -eq "${expected_vru[$b]}" ] || return 1
  done
}

download() { # url file
  mkdir -p "$(dirname "$2")"
  curl -fsSL --retry 3 -o "$2.part" "$1" && mv "$2.part" "$2"
}

fetch_eth_ucy() {
  if eth_ucy_complete; then echo "eth_ucy: already present in $dest/eth_ucy"; return 0; fi
  if [ -n "$mirror" ]; then
    [ -d "$mirror/eth_ucy" ] || { echo "eth_ucy: no eth_ucy/ folder in mirror $mirror" >&2; return 1; }
    mkdir -p "$dest/eth_ucy"
    cp -R "$mirror/eth_ucy/." "$dest/eth_ucy/"
    chmod -R u+w "$dest/eth_ucy"
    echo "eth_ucy: copied from $mirror/eth_ucy"
    return 0
  fi
  local base="https://raw.githubusercontent.com/StanfordASL/Trajectron-plus-plus/master/experiments/pedestrians/raw"
  local s f own
  for s in "${scenes[@]}"; do
    own=" $(own_files "$s") "
    for f in "${all_files[@]}"; do
      if [[ "$own" == *" $f "* ]]; then
        download "$base/$s/test/$f.txt" "$dest/eth_ucy/$s/test/$f.txt"
      else
        download "$base/$s/train/${f}_train.txt" "$dest/eth_ucy/$s/train/${f}_train.txt"
        download "$base/$s/val/${f}_val.txt" "$dest/eth_ucy/$s/val/${f}_val.txt"
      fi
    done
  done
  for f in "${all_files[@]}"; do
    download "$base/raw/all_data/$f.txt" "$dest/eth_ucy/all_data/$f.txt"
  done
  echo "eth_ucy: downloaded from the Trajectron++ repository"
}

fetch_vru() {
  if vru_complete; then echo "vru: already present in $dest/real_world/vru"; return 0; fi
  if [ -n "$mirror" ]; then
    [ -d "$mirror/real_world/vru" ] || { echo "vru: no real_world/vru/ folder in mirror $mirror" >&2; return 1; }
    mkdir -p "$dest/real_world/vru"
    cp -R "$mirror/real_world/vru/." "$dest/real_world/vru/"
    chmod -R u+w "$dest/real_world/vru"
    echo "vru: copied from $mirror/real_world/vru"
    return 0
  fi
  local tmp
  tmp="$(mktemp -d)"
  trap 'rm -rf "$tmp"' RETURN
  curl -fsSL --retry 3 "https://codeload.github.com/crowdbotp/OpenTraj/tar.gz/refs/heads/master" \
    | tar -xz -C "$tmp" --wildcards '*/datasets/VRU/pedestrians/*'
  mkdir -p "$dest/real_world/vru"
  cp -R "$tmp"/*/datasets/VRU/pedestrians/. "$dest/real_world/vru/"
  echo "vru: downloaded from the OpenTraj repository"
}

failed=0
fetch_eth_ucy || { echo "eth_ucy: FAILED to fetch (give a mirror with --from DIR, or check the network)" >&2; failed=1; }
fetch_vru || { echo "vru: FAILED to fetch (give a mirror with --from DIR, or check the network)" >&2; failed=1; }

# Check what we got.
for s in "${scenes[@]}"; do
  got=$(count_windows "$dest/eth_ucy/$s/test/"*.txt 2>/dev/null || echo 0)
  if [ "$got" != "${expected_windows[$s]}" ]; then
    echo "eth_ucy/$s: test split has $got windows, expected ${expected_windows[$s]}" >&2; failed=1
  fi
done
for b in moving starting stopping waiting; do
  got=$(ls "$dest/real_world/vru/$b"/*.csv 2>/dev/null | wc -l)
  if [ "$got" -ne "${expected_vru[$b]}" ]; then
    echo "vru/$b: $got files, expected ${expected_vru[$b]}" >&2; failed=1
  fi
done
if [ "$failed" -ne 0 ]; then
  echo "fetch-data.sh: data in $dest is incomplete (see above)" >&2
  exit 1
fi
echo "fetch-data.sh: data complete in $dest (ETH/UCY test windows: eth 364, hotel 1197, univ 24334, zara1 2356, zara2 5910; VRU files: 288/336/185/259)"
