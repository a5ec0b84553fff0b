#!/usr/bin/env bash
# Fetch real, freely licensed music (Debian main game soundtracks + Frets on Fire song packs)
# for LMD-Synth 2 (issue 13). Installs nothing: `apt-get download` + `dpkg-deb -x` into a cache.
#
#   bash scripts/fetch_music.sh [DEST]          DEST defaults to $JUSTLMD_MUSIC_DIR or data/music
#
# Produces DEST/train/<pkg>__<track>.<ext> (symlinks into the cache), DEST/test/<song_id>/
# {audio.ogg, beats.json, notes.mid, song.ini, stems/}, DEST/licences/<pkg>.copyright and
# DEST/manifest.json. The tracks are fixed in scripts/music_tracks.txt. Idempotent: packages
# already unpacked are skipped, and so are mixes, grids and tempo estimates already made.
# Env: JUSTLMD_MUSIC_CACHE (default DEST/.cache), PYTHON (default .venv/bin/python or python3),
# FORCE=1 to recompute mixes/grids/tempi, KEEP_DEBS=1 to keep the .debs (0.66 GB) after unpacking.
# Disk: ~0.7 GB unpacked + 80 MB of test mixes (peak ~1.3 GB while a .deb and its tree coexist).
set -euo pipefail

REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
DEST="${1:-${JUSTLMD_MUSIC_DIR:-$REPO/data/music}}"
mkdir -p "$DEST"
DEST="$(cd "$DEST" && pwd)"
CACHE="${JUSTLMD_MUSIC_CACHE:-$DEST/.cache}"
TRACKS="$REPO/scripts/music_tracks.txt"
if [[ -z "${PYTHON:-}" ]]; then
  if [[ -x "$REPO/.venv/bin/python" ]]; then PYTHON="$REPO/.venv/bin/python"; else PYTHON=python3; fi
fi
for tool in apt-get dpkg-deb; do
  command -v "$tool" >/dev/null || { echo "fetch_music: $tool not found (Debian/Ubuntu only)" >&2; exit 1; }
done

start=$(date +%s)
mkdir -p "$CACHE/debs" "$CACHE/unpacked"
mapfile -t PKGS < <(grep -v '^[[:space:]]*#' "$TRACKS" | awk -F'\t' 'NF>=4 {print $2}' | sort -u)
echo "fetch_music: ${#PKGS[@]} packages -> $DEST (cache $CACHE)"

updated=0
try_download() { (cd "$CACHE/debs" && apt-get download -q "$1" >"$CACHE/apt.log" 2>&1) || return 1; }
download() {  # download one .deb into $CACHE/debs; refresh apt lists once if it is not found
  local pkg="$1"
  try_download "$pkg" && return 0
  if [[ $updated == 0 && $(id -u) == 0 ]]; then
    echo "fetch_music: $pkg not found, running apt-get update once" >&2
    apt-get update -qq || true
    updated=1
    try_download "$pkg" && return 0
  fi
  cat "$CACHE/apt.log" >&2
  echo "fetch_music: could not download $pkg (try: apt-get update)" >&2
  return 1
}

for pkg in "${PKGS[@]}"; do
  out="$CACHE/unpacked/$pkg"
  if [[ -f "$out/.done" ]]; then
    echo "  $pkg $(cat "$out/.version") (unpacked already)"
    continue
  fi
  deb="$(ls "$CACHE/debs/${pkg}"_*.deb 2>/dev/null | sort -V | tail -1 || true)"
  if [[ -z "$deb" ]]; then
    download "$pkg"
    deb="$(ls "$CACHE/debs/${pkg}"_*.deb | sort -V | tail -1)"
  fi
  rm -rf "$out.tmp"
  dpkg-deb -x "$deb" "$out.tmp"
  dpkg-deb -f "$deb" Version > "$out.tmp/.version"
  rm -rf "$out"
  mv "$out.tmp" "$out"
  touch "$out/.done"
  echo "  $pkg $(cat "$out/.version") unpacked ($(du -sh "$deb" | cut -f1) .deb)"
  [[ "${KEEP_DEBS:-0}" == 1 ]] || rm -f "$deb"   # the unpacked tree is all that is used
done

force=()
[[ "${FORCE:-0}" == 1 ]] && force=(--force)
cd "$REPO"
OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}" "$PYTHON" -m justlmd.lmd_dataset.ingest.music_library build \
  --root "$DEST" --cache "$CACHE" --tracks "$TRACKS" "${force[@]}"
echo "fetch_music: done in $(( $(date +%s) - start )) s; manifest: $DEST/manifest.json"
