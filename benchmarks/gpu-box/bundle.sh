#!/usr/bin/env bash
# Make the offline bundle for the GPU box in .device/ (git-ignored), from the project root:
#     bash benchmarks/gpu-box/bundle.sh
# The box reaches no package registry and one call carries at most 64 MiB, so the bundle is:
#   .device/bin/    the installer (setup.sh, sourced by benchmarks/gpu-box/run.sh) - carry it every call
#   .device/gl/     OpenGL/EGL/OpenCL loader .debs (the box's driver mount has the vendor libraries)
#   .device/whl/    Python 3.12 wheels the box lacks: pyopencl, moderngl and their needs
#   .device/warpK/  warp-lang, repacked as an xz tarball (no CPU JIT, no tests) and split into as
#                   many parts as a call leaves room for beside the tracked tree (~40 MiB in Dec 2026:
#                   5 parts of 19 MiB): part 1 travels with gl/ and whl/, part K on call K; warp
#                   installs once all of them are there. Run this again when the tree has grown.
# Warp's CPU compiler (warp-clang.so, 69 MB) is left out: on the box warp runs on CUDA only, and
# without it the whole wheel compresses to ~83 MB.
set -euo pipefail
root=$(git rev-parse --show-toplevel)
cd "$root"
here=benchmarks/gpu-box
grep -qx '/.device/' .git/info/exclude 2>/dev/null || echo '/.device/' >> .git/info/exclude
mkdir -p .device/gl .device/whl .device/bin /tmp/amd64/partial
apt_opts='-oAPT::Architecture=amd64 -oAPT::Architectures=amd64 -oDir::State::Lists=/tmp/amd64'
if ! ls .device/gl/*.deb >/dev/null 2>&1; then
  # shellcheck disable=SC2086
  apt-get $apt_opts update >/dev/null
  # shellcheck disable=SC2086
  (cd .device/gl && apt-get $apt_opts download libegl1 libglvnd0 libopengl0 libgl1 libglx0 libgles2 \
     ocl-icd-libopencl1 clinfo >/dev/null)
fi
platform="--only-binary=:all: --python-version 3.12 --implementation cp"
for tag in manylinux_2_28_x86_64 manylinux_2_27_x86_64 manylinux_2_17_x86_64 manylinux2014_x86_64 \
           manylinux1_x86_64 manylinux_2_5_x86_64; do platform="$platform --platform $tag"; done
# numpy, jax, cupy, scipy, opencv, matplotlib, rich, nvidia-ml-py are on the box already.
# shellcheck disable=SC2086
python3 -m pip download -q --no-deps $platform -d .device/whl \
  pyopencl pytools platformdirs siphash24 moderngl glcontext ${EXTRA_WHEELS:-}
warp_version=${WARP_VERSION:-$(python3 -c 'import warp; print(warp.__version__)' 2>/dev/null || echo 1.20.1)}
# A call carries 64 MiB: the tracked tree, bin/gl/whl (~2 MiB) and one part, with 2 MiB to spare.
tree_mib=$(git ls-files -z | xargs -0 stat -c %s | awk '{s += $1} END {print int(s / 1048576) + 1}')
part_mib=$(( 64 - tree_mib - 2 - 2 ))
if [ "$part_mib" -lt 4 ]; then
  echo "bundle: the tracked tree is $tree_mib MiB: a 64 MiB call has no room left for warp" >&2; exit 1
fi
tmp=$(mktemp -d)
# the parts already here (in the order of their own names), joined again, if they are this
# version's whole tarball
if [ "$(cat .device/warp1/VERSION 2>/dev/null)" = "$warp_version" ] \
   && cat $(ls .device/warp[0-9]*/warp.part.* | awk -F/ '{print $NF, $0}' | sort | cut -d' ' -f2) \
        > "$tmp/warp.tar.xz" 2>/dev/null \
   && cp "$(ls .device/warp[0-9]*/SHA256 | head -1)" "$tmp/" && (cd "$tmp" && sha256sum -c --quiet SHA256); then
  echo "bundle: warp $warp_version already here"
else
  rm -f "$tmp"/*
  # shellcheck disable=SC2086
  python3 -m pip download -q --no-deps $platform -d "$tmp" "warp-lang==$warp_version"
  (cd "$tmp" && mkdir site && python3 -m zipfile -e warp_lang-*.whl site \
     && rm -rf site/warp/bin/warp-clang.so site/warp/tests \
     && tar -C site -cf - . | xz -T0 -6 > warp.tar.xz && sha256sum warp.tar.xz > SHA256)
fi
rm -rf .device/warp[0-9]*
(cd "$tmp" && split -b "${part_mib}M" -d -a 2 warp.tar.xz warp.part.)
parts=$(ls "$tmp"/warp.part.* | wc -l)
k=1
for part in "$tmp"/warp.part.*; do
  mkdir -p ".device/warp$k"
  mv "$part" ".device/warp$k/"
  cp "$tmp/SHA256" ".device/warp$k/"
  echo "$parts" > ".device/warp$k/PARTS"
  k=$((k + 1))
done
echo "$warp_version" > .device/warp1/VERSION
rm -rf "$tmp"
cp "$here/setup.sh" .device/bin/setup.sh
du -sh .device/*
echo "bundle ready: call 1 carries .device/bin .device/gl .device/whl .device/warp1; call K (2..$parts)"
echo ".device/bin .device/warpK; warp installs on call $parts"
