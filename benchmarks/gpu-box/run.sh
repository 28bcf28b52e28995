#!/usr/bin/env bash
# The one job the GPU box runs (see README "On the GPU box"). From the project root there:
#     bash benchmarks/gpu-box/run.sh [--deadline S] STEP...
# STEP is `verify` (every variant of every workload, once, on the GPU devices; `verify:warp` on one
# backend's, for a backend that arrived later), `devices`, `gl-residency` (gl_residency.py),
# `gl-read-size` (gl_read_size.py), or a matrix file (gpu-bars, gpu-headline, gpu, ..., or a path)
# to run with --resume.
# Everything runs under one deadline (default 540 s, inside the box's 10-minute limit per command):
# a matrix gets SIGINT at the deadline, which the harness turns into "interrupted, cells kept".
# Whatever happened, the databases, the logs and `gpgpu devices` end up in $OUT, so every call
# returns what it measured. A warm box keeps /tmp between calls; a fresh one starts from the
# databases carried in .device/state/ (copy the last call's $OUT there), so resuming survives both.
# Only GPU devices are selected (slugs with nvidia or cuda): the box's 16-core PoCL would spend the
# deadline on 8192^2 cells.
set -uo pipefail
deadline=540
steps=()
while [ $# -gt 0 ]; do
  case "$1" in
    --deadline) deadline=$2; shift 2 ;;
    *) steps+=("$1"); shift ;;
  esac
done
[ ${#steps[@]} -gt 0 ] || steps=(devices gpu-bars verify)
start=$(date +%s)
out=${OUT:-/tmp/gpu-box/out}
state=/tmp/gpu-box
mkdir -p "$out" "$state"
log=$out/gpu-box.log
exec > >(tee -a "$log") 2>&1

keep_results() {
  cp "$state"/*.sqlite "$out"/ 2>/dev/null
  ls -la "$out"
}
trap keep_results EXIT

for carried in .device/state/*.sqlite; do
  [ -f "$carried" ] && [ ! -f "$state/$(basename "$carried")" ] && cp "$carried" "$state/"
done
# shellcheck disable=SC1091
source .device/bin/setup.sh
export PYTHONPATH=$PWD${PYTHONPATH:+:$PYTHONPATH}
export XDG_CACHE_HOME=$state/cache  # kernel binaries survive between calls on a warm box
nvidia-smi --query-gpu=name,memory.total,driver_version,clocks.max.sm,clocks.max.mem --format=csv 2>&1 | tee "$out/nvidia-smi.txt"

remaining() { echo $(( deadline - ($(date +%s) - start) )); }

python3 -m gpgpu devices --json > "$state/devices.json" 2> "$state/devices.err"
python3 -m gpgpu devices > "$out/devices.txt" 2>&1
gpu_devices=()
while read -r slug; do gpu_devices+=(--device "$slug"); done < <(python3 - "$state/devices.json" <<'PY'
import json, sys
found = json.load(open(sys.argv[1]))
for entry in found.values():
    for d in entry["devices"]:
        if "nvidia" in d["slug"] or "cuda" in d["slug"]:
            print(d["slug"])
PY
)
echo "gpu-box: devices ${gpu_devices[*]}"
if [ ${#gpu_devices[@]} -eq 0 ]; then
  echo "gpu-box: no GPU device found (see devices.txt); nothing measured"; exit 1
fi

for step in "${steps[@]}"; do
  left=$(remaining)
  if [ "$left" -lt 20 ]; then echo "gpu-box: deadline reached before $step"; break; fi
  case "$step" in
    devices) cat "$out/devices.txt" ;;
    gl-residency)  # where NVIDIA's GL keeps a shader's buffers (see the script's docstring)
      echo "gpu-box: gl-residency (${left} s left)"
      timeout -s INT -k 10 "$left" python3 benchmarks/gpu-box/gl_residency.py --out "$out/gl-residency.json" \
        > "$out/gl-residency.txt" 2>&1
      echo "gpu-box: gl-residency exit $?"; cat "$out/gl-residency.txt" ;;
    gl-read-size)  # why GL reads 1 GiB slower than 512 MiB (see the script's docstring)
      echo "gpu-box: gl-read-size (${left} s left)"
      timeout -s INT -k 10 "$left" python3 benchmarks/gpu-box/gl_read_size.py --out "$out/gl-read-size.json" \
        > "$out/gl-read-size.txt" 2>&1
      echo "gpu-box: gl-read-size exit $?"; cat "$out/gl-read-size.txt" ;;
    gl-read-fresh)  # each single-buffer size of gl-read-size in a process of its own, largest first
      echo "gpu-box: gl-read-fresh (${left} s left)"
      for mib in 1024 768 512 256; do
        timeout -s INT -k 10 "$(remaining)" python3 benchmarks/gpu-box/gl_read_size.py --only "total $mib MiB" \
          --out "$out/gl-read-fresh-$mib.json" >> "$out/gl-read-fresh.txt" 2>&1
      done
      echo "gpu-box: gl-read-fresh exit $?"; cat "$out/gl-read-fresh.txt" ;;
    verify|verify:*)
      only=(); name=verify
      if [ "$step" != verify ]; then only=(--backend "${step#verify:}"); name=verify-${step#verify:}; fi
      echo "gpu-box: $step (${left} s left)"
      timeout -s INT -k 15 "$left" python3 -m gpgpu verify "${gpu_devices[@]}" "${only[@]}" \
        --db "$state/$name.sqlite" --timeout 120 > "$out/$name.txt" 2>&1
      echo "gpu-box: $step exit $?"; tail -40 "$out/$name.txt" ;;
    *)
      name=$(basename "$step" .toml)
      db=$state/$name.sqlite
      source=(--matrix "$step")
      if [ -f "$db" ]; then source=(--resume --retry); fi  # the stored plan, extended to new devices
      echo "gpu-box: $step (${left} s left) ${source[*]}"
      timeout -s INT -k 20 "$left" python3 -m gpgpu run "${source[@]}" "${gpu_devices[@]}" --db "$db" \
        > "$state/$name.txt" 2>&1
      echo "gpu-box: $step exit $?"
      cp "$state/$name.txt" "$out/$name.txt"; tail -60 "$state/$name.txt" ;;
  esac
done
