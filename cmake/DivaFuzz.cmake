# libFuzzer targets (fuzz/, fuzz/README.md): configure a separate build with clang and
#   CC=clang-14 CXX=clang++-14 cmake -S . -B build-fuzz -DDIVA_FUZZ=ON \
#       -DDIVA_BUILD_TESTS=OFF -DDIVA_BUILD_BENCH=OFF
#   cmake --build build-fuzz --target fuzzers
# scripts/fuzz.sh does this and runs them; scripts/ci/fuzz_smoke.sh is the CI smoke test.
#
# Included twice from CMakeLists.txt: first (DIVA_FUZZ_STAGE flags) before any target, so
# every library is compiled with coverage instrumentation and the sanitizers, then
# (DIVA_FUZZ_STAGE targets) at the end, for the fuzz executables.
if(DIVA_FUZZ_STAGE STREQUAL "flags")
  if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
    message(FATAL_ERROR "DIVA_FUZZ needs clang's libFuzzer: CC=clang-14 CXX=clang++-14 cmake -DDIVA_FUZZ=ON ...")
  endif()
  set(DIVA_FUZZ_SANITIZERS "address,undefined" CACHE STRING "Sanitizers the fuzz build uses besides libFuzzer")
  # UBSan findings abort (libFuzzer then reports the input); frame pointers and -g keep the
  # stacks readable.
  add_compile_options(-fsanitize=fuzzer-no-link,${DIVA_FUZZ_SANITIZERS} -fno-sanitize-recover=all
                      -fno-omit-frame-pointer -g -O2)
  add_link_options(-fsanitize=${DIVA_FUZZ_SANITIZERS})
  # The numeric kernels (GEMM, the ops) keep the sanitizers but not coverage: their loops
  # have no input-dependent branches worth guiding mutations, and comparison tracing in
  # them took a third of the C API target's time.
  file(GLOB _diva_kernels ${CMAKE_CURRENT_SOURCE_DIR}/src/nn/gemm.cpp ${CMAKE_CURRENT_SOURCE_DIR}/src/nn/ops/*.cpp)
  set_source_files_properties(${_diva_kernels} PROPERTIES COMPILE_OPTIONS -fno-sanitize=fuzzer-no-link)
  return()
endif()

set(DIVA_FUZZ_TARGETS mvnx bvh clip checkpoint checkpoint_image tracker_csv toml c_api)
set(_fuzzers)
foreach(t ${DIVA_FUZZ_TARGETS})
  add_executable(fuzz_${t} ${DIVA_ROOT}/fuzz/fuzz_${t}.cpp)
  target_include_directories(fuzz_${t} PRIVATE ${DIVA_ROOT})
  target_link_libraries(fuzz_${t} PRIVATE ${DIVA_ALL_LIBS})
  target_link_options(fuzz_${t} PRIVATE -fsanitize=fuzzer)
  list(APPEND _fuzzers fuzz_${t})
endforeach()
# The seed corpus' writer (a plain program: no libFuzzer main).
add_executable(make_corpus ${DIVA_ROOT}/fuzz/make_corpus.cpp)
target_link_libraries(make_corpus PRIVATE ${DIVA_ALL_LIBS})
add_custom_target(fuzzers DEPENDS ${_fuzzers} make_corpus)
