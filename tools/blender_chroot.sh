#!/usr/bin/env bash
# A Debian 13 "trixie" chroot holding Debian's own `blender` package (4.3.x,
# system Python 3.13), to test the Orient extension with a real Blender
# binary instead of the PyPI bpy module (tests/test_blender_binary.py).
#
#   tools/blender_chroot.sh [build]   build it, or reuse it when already built (root)
#   tools/blender_chroot.sh dir       print its directory
#   tools/blender_chroot.sh run [-b HOST:GUEST]... [-r HOST:GUEST]... -- CMD [ARG]...
#                                     run CMD inside it (root): /proc and /dev
#                                     mounted, HOST bound at GUEST (-r: read-only)
#
# Directory: .blender-trixie/ beside the repository (git-ignored), or
# $ORIENT_BLENDER_CHROOT.  Mirror: $ORIENT_DEBIAN_MIRROR (default
# http://deb.debian.org/debian).  Needs root and, to build, the network.
#
# Every mount (the build's and each `run`'s) lives in a private mount
# namespace (unshare -m): it disappears when the command ends, however it
# ends, and is never visible to other processes (nobody's `grep -r` walks
# into a bound /proc).
#
# A finished build writes DIR/.orient-ready (the versions and the timings);
# without it the build continues a half-built chroot: debootstrap again only
# when DIR has no complete base system, then the packages are (re)installed.
# Packages (all --no-install-recommends): blender, and what the extension and
# scripts/orient_convert.py use from the system Python: numpy (Debian's
# Blender uses the system numpy), scipy and pyserial (python3-scipy,
# python3-serial; the extension bundles its own wheels, but see
# docs/blender-build.md on Python 3.13).
set -euo pipefail

ROOT="$(cd "$(dirname "$0")/.." && pwd)"
SELF="$ROOT/tools/blender_chroot.sh"
DIR="${ORIENT_BLENDER_CHROOT:-$ROOT/.blender-trixie}"
MIRROR="${ORIENT_DEBIAN_MIRROR:-http://deb.debian.org/debian}"
SUITE=trixie
PACKAGES=(blender python3-numpy python3-scipy python3-serial)
MARKER="$DIR/.orient-ready"
GUEST_PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin

need_root() {
  if [ "$(id -u)" -ne 0 ]; then echo "blender_chroot: error: needs root (chroot, mount)" >&2; exit 1; fi
}

cmd_run() {
  need_root
  if [ ! -x "$DIR/usr/bin/env" ]; then echo "blender_chroot: error: no chroot at $DIR (run: $SELF build)" >&2; exit 1; fi
  # the rest happens in a private mount namespace, in __inner
  exec unshare --mount --propagation private -- "$SELF" __inner "$@"
}

cmd_inner() {
  local binds=() spec host guest ro
  while [ $# -gt 0 ]; do
    case "$1" in
      -b|-r) binds+=("$1 $2"); shift 2 ;;
      --) shift; break ;;
      *) echo "blender_chroot run: unexpected $1 (expected -b/-r HOST:GUEST or --)" >&2; exit 2 ;;
    esac
  done
  [ $# -gt 0 ] || { echo "blender_chroot run: no command" >&2; exit 2; }
  mount --rbind /dev "$DIR/dev"
  mount -t proc proc "$DIR/proc"
  mount -t tmpfs tmpfs "$DIR/tmp"
  for spec in ${binds[@]+"${binds[@]}"}; do
    ro="${spec%% *}"; spec="${spec#* }"
    host="${spec%%:*}"; guest="${spec#*:}"
    mkdir -p "$DIR$guest"
    mount --bind "$host" "$DIR$guest"
    if [ "$ro" = "-r" ]; then mount -o remount,bind,ro "$DIR$guest"; fi
  done
  exec chroot "$DIR" /usr/bin/env -i PATH="$GUEST_PATH" HOME=/root LANG=C.UTF-8 TERM=dumb "$@"
}

cmd_build() {
  if [ -f "$MARKER" ]; then
    echo "blender_chroot: ready (cached): $DIR: $(cat "$MARKER")"
    return 0
  fi
  need_root
  local t0 t1 t2 version pyver size
  t0=$(date +%s)
  if ! command -v debootstrap >/dev/null 2>&1; then
    echo "blender_chroot: installing debootstrap on the host"
    DEBIAN_FRONTEND=noninteractive apt-get install -y -q debootstrap >/dev/null 2>&1 ||
      { apt-get update -q >/dev/null && DEBIAN_FRONTEND=noninteractive apt-get install -y -q debootstrap >/dev/null; }
  fi
  mkdir -p "$DIR"
  if [ ! -x "$DIR/usr/bin/apt-get" ] || [ ! -x "$DIR/usr/bin/env" ] || [ -d "$DIR/debootstrap" ]; then
    echo "blender_chroot: debootstrap --variant=minbase $SUITE $DIR $MIRROR"
    unshare --mount --propagation private -- debootstrap --variant=minbase "$SUITE" "$DIR" "$MIRROR"
  fi
  t1=$(date +%s)
  cp -L /etc/resolv.conf "$DIR/etc/resolv.conf" 2>/dev/null || true
  # a real system's /etc/mtab (Blender's file browser lists the mounts; it warns without one)
  [ -e "$DIR/etc/mtab" ] || [ -L "$DIR/etc/mtab" ] || ln -s ../proc/self/mounts "$DIR/etc/mtab"
  # no services start in a chroot
  printf '#!/bin/sh\nexit 101\n' > "$DIR/usr/sbin/policy-rc.d"; chmod +x "$DIR/usr/sbin/policy-rc.d"
  echo "blender_chroot: apt-get install --no-install-recommends ${PACKAGES[*]}"
  "$SELF" run -- sh -ec "
    export DEBIAN_FRONTEND=noninteractive LC_ALL=C
    apt-get update -q >/dev/null
    apt-get install -y -q --no-install-recommends ${PACKAGES[*]} >/dev/null
    apt-get clean"
  version="$("$SELF" run -- dpkg-query -W -f='${Version}' blender)"
  pyver="$("$SELF" run -- python3 -c 'import sys; print("%d.%d.%d" % sys.version_info[:3])')"
  t2=$(date +%s)
  size="$(du -sh --one-file-system "$DIR" | cut -f1)"
  echo "blender $version, python $pyver; debootstrap $((t1 - t0)) s, packages $((t2 - t1)) s; $size" > "$MARKER"
  echo "blender_chroot: ready: $DIR: $(cat "$MARKER")"
}

case "${1:-build}" in
  build) cmd_build ;;
  dir) echo "$DIR" ;;
  run) shift; cmd_run "$@" ;;
  __inner) shift; cmd_inner "$@" ;;
  -h|--help|help) sed -n '2,12p' "$SELF" | sed 's/^# \{0,1\}//' ;;
  *) echo "blender_chroot: unknown command $1 (build, dir, run)" >&2; exit 2 ;;
esac
