#!/usr/bin/env bash
# The kernel tables compiled with wider target flags (avx2, avx512, neon objects) must
# define no weak or unique symbols: the linker keeps one copy of each such symbol for the
# whole program, so an inline function or template compiled there with AVX-512 could be the
# copy every other caller runs, on any CPU (src/nn/kernels/generic.inl). Usage:
#   check_kernel_objects.sh NM OBJECT...
set -euo pipefail
nm=$1; shift
checked=0; bad=0
objects=()
for a in "$@"; do  # CMake may pass the list as one ;-separated argument
  IFS=';' read -r -a parts <<< "$a"
  objects+=("${parts[@]}")
done
for o in "${objects[@]}"; do
  case "$o" in */kernels/avx2.cpp.o|*/kernels/avx512.cpp.o|*/kernels/neon.cpp.o) ;; *) continue ;; esac
  checked=$((checked + 1))
  shared=$("$nm" -C --defined-only "$o" | awk '$2 ~ /^[WVuvw]$/' || true)
  if [ -n "$shared" ]; then
    echo "check_kernel_objects: $o defines symbols the linker may share with other code:"
    echo "$shared" | head -20
    bad=1
  fi
done
if [ "$checked" -eq 0 ]; then echo "check_kernel_objects: no kernel objects given"; exit 1; fi
[ "$bad" -eq 0 ] && echo "check_kernel_objects: $checked kernel objects define no shared symbols"
exit $bad
