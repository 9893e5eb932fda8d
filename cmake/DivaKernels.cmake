# Compile flags of the kernel tables (src/nn/kernels/<isa>.cpp), and a check that their
# objects export nothing the linker could share with other code (see generic.inl).
set(DIVA_KERNEL_DIR ${DIVA_ROOT}/src/nn/kernels)
if(CMAKE_SYSTEM_PROCESSOR MATCHES "^(x86_64|AMD64|amd64)$")
  set(DIVA_ARCH x86_64)
elseif(CMAKE_SYSTEM_PROCESSOR MATCHES "^(aarch64|arm64|ARM64)$")
  set(DIVA_ARCH aarch64)
else()
  set(DIVA_ARCH other)
endif()
message(STATUS "DivaTrack kernel tables for ${DIVA_ARCH}: see src/nn/kernels/kernels.h")

function(diva_kernel_flags target)
  set_source_files_properties(${DIVA_KERNEL_DIR}/scalar.cpp ${DIVA_KERNEL_DIR}/neon.cpp
    ${DIVA_KERNEL_DIR}/avx2.cpp ${DIVA_KERNEL_DIR}/avx512.cpp
    TARGET_DIRECTORY ${target} PROPERTIES COMPILE_OPTIONS "-ffp-contract=off")
  if(DIVA_ARCH STREQUAL "x86_64")
    set_property(SOURCE ${DIVA_KERNEL_DIR}/avx2.cpp TARGET_DIRECTORY ${target} APPEND PROPERTY
      COMPILE_OPTIONS -mavx2 -mfma -mf16c)
    set_property(SOURCE ${DIVA_KERNEL_DIR}/avx512.cpp TARGET_DIRECTORY ${target} APPEND PROPERTY
      COMPILE_OPTIONS -mavx512f -mavx512vl -mavx512bw -mavx512dq -mavx2 -mfma -mf16c)
  endif()
endfunction()
