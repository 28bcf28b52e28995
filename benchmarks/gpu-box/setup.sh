# The GPU box's installer, sourced at the start of every command there (benchmarks/gpu-box/run.sh
# does it); bundle.sh copies it into .device/bin/. Idempotent: installs what the carried parts of
# the bundle allow and says what is still missing. State that must outlive one call lives in /tmp,
# which a warm box keeps between calls. Off the box (no NVIDIA driver mount) it installs nothing, so
# sourcing it by mistake on a workstation cannot unpack loaders over the system's own.
if [ ! -d /usr/local/nvidia ]; then
  echo "gpu-box setup: not on the GPU box (no /usr/local/nvidia); nothing installed"
  return 0 2>/dev/null || exit 0
fi
for deb in .device/gl/*.deb; do [ -f "$deb" ] && dpkg -x "$deb" / ; done 2>/dev/null
ldconfig 2>/dev/null
export PYTHONUNBUFFERED=1
export PYTHONPATH=/tmp/site${PYTHONPATH:+:$PYTHONPATH}
# NVIDIA's OpenCL driver is in the driver mount but has no ICD file: give it one (and keep PoCL's).
mkdir -p /tmp/icd
nv_ocl=$(ls /usr/local/nvidia/lib64/libnvidia-opencl.so.1 2>/dev/null || ls /usr/local/nvidia/lib64/libnvidia-opencl.so* 2>/dev/null | head -1)
[ -n "$nv_ocl" ] && echo "$nv_ocl" > /tmp/icd/nvidia.icd
[ -f /etc/OpenCL/vendors/pocl.icd ] && cp /etc/OpenCL/vendors/pocl.icd /tmp/icd/
export OCL_ICD_VENDORS=/tmp/icd
nv_egl=/usr/local/nvidia/share/glvnd/egl_vendor.d/10_nvidia.json
[ -f "$nv_egl" ] && export __EGL_VENDOR_LIBRARY_FILENAMES=$nv_egl
if ls .device/whl/*.whl >/dev/null 2>&1 && [ ! -f /tmp/site/.small-wheels ]; then
  python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target /tmp/site \
    .device/whl/*.whl && touch /tmp/site/.small-wheels
fi
mkdir -p /tmp/warp-parts
for part in .device/warp[0-9]*; do
  [ -d "$part" ] && cp -n "$part"/warp.part.* "$part"/SHA256 "$part"/PARTS /tmp/warp-parts/ 2>/dev/null
done
if [ ! -d /tmp/site/warp ]; then
  have=$(ls /tmp/warp-parts/warp.part.* 2>/dev/null | wc -l)
  need=$(cat /tmp/warp-parts/PARTS 2>/dev/null || echo "?")
  if [ "$have" = "$need" ] && [ -f /tmp/warp-parts/SHA256 ]; then
    cat /tmp/warp-parts/warp.part.* > /tmp/warp-parts/warp.tar.xz
    if (cd /tmp/warp-parts && sha256sum -c --quiet SHA256); then
      mkdir -p /tmp/site && python3 -c 'import sys, tarfile; tarfile.open(sys.argv[1]).extractall(sys.argv[2])' \
        /tmp/warp-parts/warp.tar.xz /tmp/site && echo "gpu-box setup: warp installed"
    else echo "gpu-box setup: warp parts do not match their checksum"; fi
  else
    echo "gpu-box setup: warp not installed yet ($have of $need parts here); carry .device/warp$((have + 1)) next"
  fi
fi
python3 - <<'PY' 2>/dev/null
import importlib.util as u
print("gpu-box setup:", ", ".join(f"{m}={'yes' if u.find_spec(m) else 'no'}"
                                  for m in ("pyopencl", "moderngl", "warp", "jax", "cupy", "pynvml", "numpy")))
PY
