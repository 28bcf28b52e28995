#!/usr/bin/env bash
# Make the offline bundle for the GPU box in .device/ (git-ignored), from the project root:
#     bash benchmarks/gpu-box/bundle.sh
# The box reaches no package registry and one call carries at most 64 MiB, so the bundle is:
#   .device/bin/    the installer (setup.sh, sourced by benchmarks/gpu-box/run.sh) - carry it every call
#   .device/gl/     OpenGL/EGL/OpenCL loader .debs (the box's driver mount has the vendor libraries)
#   .device/whl/    Python 3.12 wheels the box lacks: pyopencl, moderngl and their needs
#   .device/warp1/  warp-lang, repacked as an xz tarball (no CPU JIT, no tests) and split in three:
#   .device/warp2/  part 1 travels with gl/ and whl/, parts 2 and 3 on the next two calls; warp
#   .device/warp3/  installs once all three are there (the tracked tree itself is ~25 MiB of a call's 64).
# Warp's CPU compiler (warp-clang.so, 69 MB) is left out: on the box warp runs on CUDA only, and
# without it the whole wheel compresses to ~83 MB.
set -euo pipefail
root=$(git rev-parse --show-toplevel)
cd "$root"
here=benchmarks/gpu-box
grep -qx '/.device/' .git/info/exclude 2>/dev/null || echo '/.device/' >> .git/info/exclude
mkdir -p .device/gl .device/whl .device/bin .device/warp1 .device/warp2 .device/warp3 /tmp/amd64/partial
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
if [ "$(cat .device/warp1/VERSION 2>/dev/null)" != "$warp_version" ] || [ ! -s .device/warp3/warp.part.ac ]; then
  tmp=$(mktemp -d)
  # shellcheck disable=SC2086
  python3 -m pip download -q --no-deps $platform -d "$tmp" "warp-lang==$warp_version"
  (cd "$tmp" && mkdir site && python3 -m zipfile -e warp_lang-*.whl site \
     && rm -rf site/warp/bin/warp-clang.so site/warp/tests \
     && tar -C site -cf - . | xz -T0 -6 > warp.tar.xz \
     && split -n 3 -d warp.tar.xz warp.part. && mv warp.part.00 warp.part.aa \
     && mv warp.part.01 warp.part.ab && mv warp.part.02 warp.part.ac && sha256sum warp.tar.xz > SHA256)
  rm -f .device/warp*/warp.part.* .device/warp*/SHA256
  mv "$tmp"/warp.part.aa .device/warp1/; mv "$tmp"/warp.part.ab .device/warp2/; mv "$tmp"/warp.part.ac .device/warp3/
  cp "$tmp"/SHA256 .device/warp3/; echo "$warp_version" > .device/warp1/VERSION
  rm -rf "$tmp"
fi
cp "$here/setup.sh" .device/bin/setup.sh
du -sh .device/*
echo "bundle ready: call 1 carries .device/bin .device/gl .device/whl .device/warp1; call 2 .device/bin .device/warp2;"
echo "call 3 .device/bin .device/warp3"
