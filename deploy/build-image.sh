#!/usr/bin/env bash
# Build the grasp container image without pulling anything: compile the binaries with cargo,
# then assemble an image FROM scratch holding exactly the binaries, the shared libraries they
# load (found with ldd), the dynamic loader, and the few files name lookups and a non-root user
# need. For machines that can pull base images, deploy/Dockerfile is the ordinary build.
#   deploy/build-image.sh [TAG [--binaries DIR]]      (default tag: grasp:local)
# With --binaries, the image holds the grasp and grasp-worker already built in DIR (the test
# suite passes its own build: one build serves the tests and the image) instead of a release
# build; their debug information is stripped.
set -euo pipefail
cd "$(dirname "$0")/.."
tag=${1:-grasp:local}
binaries=
case "${2:-}" in
  "") ;;
  --binaries) binaries=${3:?--binaries needs a folder} ;;
  *) echo "usage: deploy/build-image.sh [TAG [--binaries DIR]]" >&2; exit 2 ;;
esac
if [ -z "$binaries" ]; then
  cargo build --release --locked --bin grasp --bin grasp-worker
  binaries=target/release
fi
for bin in grasp grasp-worker; do
  [ -x "$binaries/$bin" ] || { echo "no $bin in $binaries" >&2; exit 2; }
done
context=$(mktemp -d)
trap 'rm -rf "$context"' EXIT
# rootfs/ is the image's file system (owned by root); work/ becomes /work, the non-root user's
# writable working folder (results of a one-off `grasp plan` go there); store/ becomes
# /var/lib/grasp, where the coordinator keeps its job store (a volume in compose, a
# PersistentVolumeClaim in Kubernetes).
root=$context/rootfs
mkdir -p "$root/usr/local/bin" "$root/etc" "$root/tmp" "$context/work" "$context/store"
chmod 1777 "$root/tmp"
cp "$binaries/grasp" "$binaries/grasp-worker" "$root/usr/local/bin/"
if [ "$binaries" != target/release ] && command -v strip >/dev/null; then
  strip --strip-debug "$root/usr/local/bin/grasp" "$root/usr/local/bin/grasp-worker"
fi
# Every shared library the binaries load, and the loader, at their own paths.
for lib in $(ldd "$binaries/grasp" "$binaries/grasp-worker" \
    | awk '$2 == "=>" && $3 ~ /^\// {print $3} $1 ~ /^\// && $1 !~ /:$/ {print $1}' | sort -u); do
  mkdir -p "$root$(dirname "$lib")"
  cp -L "$lib" "$root$lib"
done
# Name lookups (service names in compose or Kubernetes) go through glibc's NSS: files, then DNS.
printf 'hosts: files dns\n' > "$root/etc/nsswitch.conf"
printf 'root:x:0:0:root:/:/sbin/nologin\ngrasp:x:10001:10001:grasp:/work:/sbin/nologin\n' > "$root/etc/passwd"
printf 'root:x:0:\ngrasp:x:10001:\n' > "$root/etc/group"
cp -r examples "$context/work/examples"
# The runtime settings (user, working folder, ports, health check, entry point) are the final
# stage of deploy/Dockerfile from its USER line on, so the two builds cannot drift apart.
{
  printf 'FROM scratch\nCOPY rootfs/ /\nCOPY --chown=10001:10001 work/ /work/\n'
  printf 'COPY --chown=10001:10001 store/ /var/lib/grasp/\n'
  sed -n '/^USER /,$p' deploy/Dockerfile
} > "$context/Dockerfile"
docker build --quiet -t "$tag" "$context" >/dev/null
echo "built $tag"
