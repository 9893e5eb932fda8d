cmake_minimum_required(VERSION 3.18)
project(DivaTrack LANGUAGES C CXX VERSION 0.1.0)

# Release is the default: -O3 for the baseline ISA of the target (x86-64, ARMv8-A), so one
# binary runs on every machine of its architecture; the kernels for wider ISAs are compiled
# on their own (src/nn/kernels) and chosen at run time. CI builds Release so the tests run
# fast.
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

option(DIVA_NATIVE "Compile everything with -march=native (the binary then runs only on CPUs like this one)" OFF)
option(DIVA_SANITIZE "Build with AddressSanitizer + UBSan (use with Debug)" OFF)
option(DIVA_WERROR "Treat compiler warnings as errors (CI builds with GCC and clang so)" OFF)
# This tree may also be a subdirectory of an application (add_subdirectory): paths are
# relative to it, and tests and benchmarks are off unless it is the top-level project.
set(DIVA_ROOT ${CMAKE_CURRENT_SOURCE_DIR} CACHE INTERNAL "DivaTrack source tree")
set(DIVA_BUILD_ROOT ${CMAKE_CURRENT_BINARY_DIR} CACHE INTERNAL "DivaTrack build tree")
if(CMAKE_CURRENT_SOURCE_DIR STREQUAL CMAKE_SOURCE_DIR)
  set(_diva_top ON)
else()
  set(_diva_top OFF)
endif()
option(DIVA_BUILD_TESTS "Build the Catch2 tests" ${_diva_top})
option(DIVA_BUILD_BENCH "Build the benchmarks in bench/" ${_diva_top})

set(CMAKE_CXX_FLAGS_RELEASE "-O3 -DNDEBUG")
set(CMAKE_CXX_FLAGS_DEBUG "-O0 -g")
add_compile_options(-Wall -Wextra)
if(DIVA_WERROR)
  add_compile_options(-Werror)
endif()
if(DIVA_NATIVE)
  add_compile_options(-march=native)
endif()
if(DIVA_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined)
endif()

# Fuzz targets (fuzz/, cmake/DivaFuzz.cmake): a clang build with libFuzzer + ASan + UBSan.
option(DIVA_FUZZ "Build the libFuzzer targets in fuzz/ (clang only; a build of its own)" OFF)
if(DIVA_FUZZ)
  set(DIVA_FUZZ_STAGE flags)
  include(${CMAKE_CURRENT_SOURCE_DIR}/cmake/DivaFuzz.cmake)
endif()

find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(OpenMP REQUIRED)
# HDF5's C library. A cross build whose target HDF5 headers cannot be installed beside the
# host's (Debian's libhdf5-dev is not multi-arch) names an unpacked copy: DIVA_HDF5_ROOT
# holds usr/include/hdf5/serial, and the target's libhdf5_serial is in its multiarch dir.
set(DIVA_HDF5_ROOT "" CACHE PATH "Cross builds: root of an unpacked libhdf5-dev of the target")
if(DIVA_HDF5_ROOT)
  find_library(DIVA_HDF5_LIBRARY NAMES hdf5_serial libhdf5_serial.so.103 REQUIRED)
  set(HDF5_C_INCLUDE_DIRS ${DIVA_HDF5_ROOT}/usr/include/hdf5/serial)
  set(HDF5_C_LIBRARIES ${DIVA_HDF5_LIBRARY})
  message(STATUS "HDF5 (cross): ${HDF5_C_LIBRARIES}, headers ${HDF5_C_INCLUDE_DIRS}")
else()
  find_package(HDF5 REQUIRED COMPONENTS C)
endif()
find_package(CLI11 QUIET CONFIG)
find_package(EXPAT REQUIRED)  # MVNX import (src/data), streamed

# GEMM route: OpenBLAS (OpenMP build, same libgomp runtime as ours). Its runtime CPU
# detection picks its kernels when the environment sets nothing (see bench/). Debian puts
# the OpenMP build under the multiarch directory of the target (x86_64-linux-gnu,
# aarch64-linux-gnu, ...); a cross build's sysroot or CMAKE_PREFIX_PATH is searched too.
set(_diva_multiarch ${CMAKE_LIBRARY_ARCHITECTURE})
# The OpenMP build first (HINTS come before the default paths, whose libopenblas.so is
# whichever build update-alternatives points at), then any OpenBLAS.
find_path(OPENBLAS_INCLUDE_DIR cblas.h
  HINTS /usr/include/${_diva_multiarch}/openblas-openmp /usr/include/openblas-openmp
  PATH_SUFFIXES openblas)
find_library(OPENBLAS_LIBRARY NAMES openblas
  HINTS /usr/lib/${_diva_multiarch}/openblas-openmp /usr/lib/openblas-openmp)
if(NOT OPENBLAS_INCLUDE_DIR OR NOT OPENBLAS_LIBRARY)
  message(FATAL_ERROR "OpenBLAS (OpenMP build) not found: apt-get install libopenblas-openmp-dev")
endif()
message(STATUS "OpenBLAS: ${OPENBLAS_LIBRARY} (${OPENBLAS_INCLUDE_DIR})")

# One library target per src/ folder; sources are globbed so each folder owns its files.
function(diva_library name dir)
  file(GLOB_RECURSE srcs CONFIGURE_DEPENDS ${DIVA_ROOT}/src/${dir}/*.cpp)
  add_library(${name} STATIC ${srcs})
  target_include_directories(${name} PUBLIC ${DIVA_ROOT}/src)
  foreach(dep ${ARGN})
    target_link_libraries(${name} PUBLIC ${dep})
  endforeach()
endfunction()

diva_library(diva_nn nn Eigen3::Eigen OpenMP::OpenMP_CXX ${HDF5_C_LIBRARIES} ${OPENBLAS_LIBRARY})
# The kernel tables (src/nn/kernels): each ISA's file with its own target flags, nothing
# else with them; all without FMA contraction, so the only FMAs are the written ones (the
# tables are held bit for bit to the scalar reference).
include(${DIVA_ROOT}/cmake/DivaKernels.cmake)
diva_kernel_flags(diva_nn)
target_include_directories(diva_nn SYSTEM PRIVATE ${OPENBLAS_INCLUDE_DIR})
target_include_directories(diva_nn SYSTEM PUBLIC ${HDF5_C_INCLUDE_DIRS})

foreach(sub model data train)
  file(GLOB_RECURSE _has CONFIGURE_DEPENDS ${DIVA_ROOT}/src/${sub}/*.cpp)
  if(_has)
    set(DIVA_HAVE_${sub} ON)
  endif()
endforeach()
set(_deps diva_nn)
if(DIVA_HAVE_model)
  diva_library(diva_model model ${_deps})
  list(APPEND _deps diva_model)
endif()
if(DIVA_HAVE_data)
  diva_library(diva_data data ${_deps})
  target_link_libraries(diva_data PUBLIC EXPAT::EXPAT)
  list(APPEND _deps diva_data)
endif()
if(DIVA_HAVE_train)
  diva_library(diva_train train ${_deps})
  list(APPEND _deps diva_train)
  # Data-parallel training (src/train/dist.cpp; issue 16): MPI where it is found. Without
  # it divatrain trains in one process, as before. Not in the fuzz or cross builds.
  option(DIVA_MPI "Data-parallel divatrain over MPI (mpirun), where MPI is found" ON)
  set(DIVA_HAVE_MPI OFF)
  if(DIVA_MPI AND NOT DIVA_FUZZ AND NOT CMAKE_CROSSCOMPILING)
    find_package(MPI COMPONENTS C QUIET)
    if(MPI_C_FOUND)
      set(DIVA_HAVE_MPI ON)
      target_link_libraries(diva_train PRIVATE MPI::MPI_C)
      set_source_files_properties(${DIVA_ROOT}/src/train/dist.cpp PROPERTIES COMPILE_DEFINITIONS DIVA_HAVE_MPI)
      message(STATUS "MPI: ${MPI_C_LIBRARIES} (mpiexec ${MPIEXEC_EXECUTABLE})")
    else()
      message(STATUS "MPI: not found (apt-get install libopenmpi-dev openmpi-bin); divatrain trains in one process")
    endif()
  endif()
endif()
# The real-time runtime (diva::Tracker, its C API): src/runtime/tracker.h and diva_c.h. It
# links the layers below the trainer only (nn, model, data; issue 17): an application that
# embeds it links no training code. ctest runtime_needs_no_train checks that no runtime
# source includes a src/train header and that libdiva_runtime.a calls nothing of
# diva::train; libdivatrack's link (--no-undefined) fails on such a call.
if(DIVA_HAVE_train AND EXISTS ${DIVA_ROOT}/src/runtime/tracker.cpp)
  diva_library(diva_runtime runtime diva_nn diva_model diva_data)
  target_compile_definitions(diva_runtime PRIVATE DIVA_VERSION="${PROJECT_VERSION}")  # diva_version()
  list(APPEND _deps diva_runtime)
  set(DIVA_HAVE_runtime ON)
endif()
set(DIVA_ALL_LIBS ${_deps})

# The HTML report's viewer and chart code: the committed bundle src/train/web/report.bundle.js
# (tools/web/build.mjs makes it from tools/web/src; building needs no Node.js), compiled
# into diva_train as train::report_bundle().
if(DIVA_HAVE_train)
  set(_bundle ${DIVA_ROOT}/src/train/web/report.bundle.js)
  set(_bundle_cpp ${DIVA_BUILD_ROOT}/generated/report_bundle.cpp)
  add_custom_command(OUTPUT ${_bundle_cpp}
    COMMAND ${CMAKE_COMMAND} -DIN=${_bundle} -DOUT=${_bundle_cpp} -P ${DIVA_ROOT}/cmake/tools/embed_text.cmake
    DEPENDS ${_bundle} ${DIVA_ROOT}/cmake/tools/embed_text.cmake
    COMMENT "Embedding the HTML report's JavaScript bundle"
    VERBATIM)
  target_sources(diva_train PRIVATE ${_bundle_cpp})
  # The producer version written into ONNX exports.
  target_compile_definitions(diva_train PRIVATE DIVA_VERSION="${PROJECT_VERSION}")
endif()

# Apps: apps/<name>/*.cpp -> executable <name>, linked against every library.
file(GLOB _apps LIST_DIRECTORIES true CONFIGURE_DEPENDS ${DIVA_ROOT}/apps/*)
foreach(app_dir ${_apps})
  if(IS_DIRECTORY ${app_dir})
    get_filename_component(app ${app_dir} NAME)
    file(GLOB app_srcs CONFIGURE_DEPENDS ${app_dir}/*.cpp)
    if(app_srcs)
      add_executable(${app} ${app_srcs})
      target_link_libraries(${app} PRIVATE ${DIVA_ALL_LIBS})
      if(CLI11_FOUND)
        target_link_libraries(${app} PRIVATE CLI11::CLI11)
      endif()
    endif()
  endif()
endforeach()

# Checkpoints compiled into binaries: diva_embed_weights(), the untrained default model.
if(DIVA_HAVE_runtime)
  include(${DIVA_ROOT}/cmake/DivaEmbed.cmake)
  if(TARGET divatrack)
    diva_embed_weights(divatrack ${DIVA_EMBED_SOURCE})
  endif()
endif()

# libdivatrack, the shared runtime with the C API alone, its install rules, CMake package
# and pkg-config file, and its tests from C, Python, C# and an installed example.
if(DIVA_HAVE_runtime)
  include(${DIVA_ROOT}/cmake/DivaLibrary.cmake)
endif()

if(DIVA_BUILD_BENCH)
  file(GLOB _benches CONFIGURE_DEPENDS ${DIVA_ROOT}/bench/*.cpp)
  list(FILTER _benches EXCLUDE REGEX "/bench_hwy\\.cpp$")  # only with Highway: below
  foreach(b ${_benches})
    get_filename_component(bn ${b} NAME_WE)
    add_executable(${bn} ${b})
    target_link_libraries(${bn} PRIVATE ${DIVA_ALL_LIBS})
    target_include_directories(${bn} SYSTEM PRIVATE ${OPENBLAS_INCLUDE_DIR})
  endforeach()
endif()

if(DIVA_BUILD_TESTS)
  enable_testing()
  find_package(Catch2 REQUIRED)
  include(Catch)
  file(GLOB_RECURSE _support CONFIGURE_DEPENDS ${DIVA_ROOT}/tests/support/*.cpp)
  add_library(diva_test_support STATIC ${_support})
  target_link_libraries(diva_test_support PUBLIC ${DIVA_ALL_LIBS} Catch2::Catch2)
  target_include_directories(diva_test_support PUBLIC ${DIVA_ROOT}/tests ${DIVA_ROOT}/src)
  target_compile_definitions(diva_test_support PUBLIC
    DIVA_SOURCE_DIR="${DIVA_ROOT}" DIVA_BINARY_DIR="${DIVA_BUILD_ROOT}")
  # One test binary per tests/ folder (mirrors src/); every TEST_CASE becomes a ctest test.
  file(GLOB _tdirs LIST_DIRECTORIES true CONFIGURE_DEPENDS ${DIVA_ROOT}/tests/*)
  foreach(tdir ${_tdirs})
    get_filename_component(tname ${tdir} NAME)
    if(IS_DIRECTORY ${tdir} AND NOT tname STREQUAL "support" AND NOT tname STREQUAL "fixtures")
      file(GLOB tsrcs CONFIGURE_DEPENDS ${tdir}/*.cpp ${tdir}/*.c)
      if(tsrcs)
        add_executable(test_${tname} ${tsrcs})
        target_link_libraries(test_${tname} PRIVATE diva_test_support)
        # Cross builds list a binary's tests when ctest runs (under the emulator), not at
        # build time.
        if(CMAKE_CROSSCOMPILING)
          set(_diva_discovery DISCOVERY_MODE PRE_TEST)
        else()
          set(_diva_discovery)
        endif()
        catch_discover_tests(test_${tname} WORKING_DIRECTORY ${DIVA_ROOT} ${_diva_discovery}
          PROPERTIES ENVIRONMENT "OMP_NUM_THREADS=2" LABELS ${tname})
      endif()
    endif()
  endforeach()
  # Version-1 checkpoints rewritten in the HDF5 1.8 format (h5repack -L, what the refusal
  # of 1.6-format files advises) load, and a version-1 clip so rewritten is refused by its
  # version: tests/nn/test_optim_checkpoint.cpp, tests/data/test_clip_io.cpp.
  find_program(DIVA_H5REPACK h5repack)
  if(DIVA_H5REPACK AND NOT CMAKE_CROSSCOMPILING)
    foreach(t test_nn test_data)
      if(TARGET ${t})
        target_compile_definitions(${t} PRIVATE DIVA_H5REPACK="${DIVA_H5REPACK}")
      endif()
    endforeach()
  endif()
endif()

# The runtime needs no trainer: no src/runtime file includes "train/...", and the runtime's
# library leaves no diva::train symbol to resolve.
if(DIVA_BUILD_TESTS AND DIVA_HAVE_runtime)
  add_test(NAME runtime_needs_no_train
    COMMAND bash ${DIVA_ROOT}/cmake/check_runtime_layers.sh ${CMAKE_NM} ${DIVA_ROOT}/src/runtime
            $<TARGET_FILE:diva_runtime>)
endif()

# The kernel tables compiled with wider target flags share no symbol with other code.
if(DIVA_BUILD_TESTS)
  add_test(NAME kernel_objects_share_nothing
    COMMAND bash ${DIVA_ROOT}/cmake/check_kernel_objects.sh ${CMAKE_NM} $<TARGET_OBJECTS:diva_nn>)
endif()

# The ablation script's miniature (scripts/ablations.sh --mini): every variant trains a few
# steps, is evaluated, and lands in the printed tables.
if(DIVA_BUILD_TESTS)
  add_test(NAME ablations_mini
    COMMAND bash ${DIVA_ROOT}/scripts/ablations.sh --mini --threads 1 --out ${DIVA_BUILD_ROOT}/ablations)
  set_tests_properties(ablations_mini PROPERTIES ENVIRONMENT "DIVA_BIN=${DIVA_BUILD_ROOT}"
    PASS_REGULAR_EXPRESSION "ablations: all tables printed" FAIL_REGULAR_EXPRESSION "missing|divaeval failed|divatrain: error|awk: ")
  set_tests_properties(ablations_mini PROPERTIES FIXTURES_SETUP ablations_runs)
  # --tables on the miniature's runs: the same tables, nothing trained or evaluated again,
  # and a paired-difference cell recomputed from results.tsv.
  add_test(NAME ablations_tables
    COMMAND bash ${DIVA_ROOT}/scripts/ablations_tables_check.sh ${DIVA_BUILD_ROOT}/ablations)
  set_tests_properties(ablations_tables PROPERTIES ENVIRONMENT "DIVA_BIN=${DIVA_BUILD_ROOT}" FIXTURES_REQUIRED ablations_runs
    PASS_REGULAR_EXPRESSION "ablations: all tables printed" FAIL_REGULAR_EXPRESSION "missing|: training [0-9]+ steps|trained already|awk: |FAIL")
endif()

# The data-parallel checks (scripts/mpi_check.sh; issue 16): bitwise-equal weights for 1, 2
# and 4 ranks, resume across rank counts, SIGINT to one rank, a killed rank, data.shard.
if(DIVA_BUILD_TESTS AND DIVA_HAVE_MPI AND TARGET divatrain)
  foreach(_check equal resume signal killed shard)
    add_test(NAME mpi_${_check}
      COMMAND bash ${DIVA_ROOT}/scripts/mpi_check.sh --build ${DIVA_BUILD_ROOT} --out ${DIVA_BUILD_ROOT}/mpi_check_${_check}
              ${_check})
    set_tests_properties(mpi_${_check} PROPERTIES TIMEOUT 300 RUN_SERIAL ON
      PASS_REGULAR_EXPRESSION "mpi_check: ${_check} ok" FAIL_REGULAR_EXPRESSION "mpi_check: FAIL")
  endforeach()
endif()

# The headset-perturbation study's miniature (scripts/augment_study.sh --mini): both
# variants train a few steps and are evaluated under every perturbation.
if(DIVA_BUILD_TESTS)
  add_test(NAME augment_study_mini
    COMMAND bash ${DIVA_ROOT}/scripts/augment_study.sh --mini --threads 1 --out ${DIVA_BUILD_ROOT}/augment_study)
  set_tests_properties(augment_study_mini PROPERTIES ENVIRONMENT "DIVA_BIN=${DIVA_BUILD_ROOT}"
    PASS_REGULAR_EXPRESSION "augment_study: table printed" FAIL_REGULAR_EXPRESSION "divatrain: error|divaeval: error|awk: ")
endif()

# bench_hwy (issue 15): four kernel-table entries against the same ones over Google
# Highway 1.0.3's dynamic dispatch (bench/hwy). Only where libhwy-dev is found for the
# target (a cross build finds none unless the target's is installed); the tree itself does
# not use Highway. Its equality checks run in ctest (bench_hwy --check).
if(DIVA_BUILD_BENCH)
  find_path(DIVA_HWY_INCLUDE_DIR hwy/highway.h)
  find_library(DIVA_HWY_LIBRARY hwy)
  if(DIVA_HWY_INCLUDE_DIR AND DIVA_HWY_LIBRARY)
    message(STATUS "Highway (bench_hwy only): ${DIVA_HWY_LIBRARY}")
    add_executable(bench_hwy ${DIVA_ROOT}/bench/bench_hwy.cpp ${DIVA_ROOT}/bench/hwy/kernels_hwy.cpp)
    target_include_directories(bench_hwy PRIVATE ${DIVA_ROOT})
    target_include_directories(bench_hwy SYSTEM PRIVATE ${DIVA_HWY_INCLUDE_DIR})
    target_link_libraries(bench_hwy PRIVATE ${DIVA_ALL_LIBS} ${DIVA_HWY_LIBRARY})
    # As the kernel tables: the only FMAs are the written ones.
    set_source_files_properties(${DIVA_ROOT}/bench/hwy/kernels_hwy.cpp PROPERTIES COMPILE_OPTIONS -ffp-contract=off)
    if(DIVA_ARCH STREQUAL "aarch64")
      # Highway 1.0.3 also compiles its SVE targets there, whose vectors (sizeless types)
      # cannot be held in the arrays our register blocks are written with (bench/README.md).
      target_compile_definitions(bench_hwy PRIVATE "HWY_DISABLED_TARGETS=(HWY_SVE|HWY_SVE2|HWY_SVE_256|HWY_SVE2_128)")
    endif()
    if(DIVA_BUILD_TESTS)
      add_test(NAME bench_hwy_check COMMAND bench_hwy --check)
      set_tests_properties(bench_hwy_check PROPERTIES TIMEOUT 120
        PASS_REGULAR_EXPRESSION "every expected equality holds" FAIL_REGULAR_EXPRESSION "FAIL")
    endif()
  else()
    message(STATUS "Highway not found: bench_hwy is not built (apt-get install libhwy-dev)")
  endif()
endif()

if(TARGET bench_latency)
  target_compile_definitions(bench_latency PRIVATE DIVA_BENCH_SOURCE_DIR="${DIVA_ROOT}")
  # --help prints the usage and runs nothing (issue 18: it used to run the whole benchmark).
  if(DIVA_BUILD_TESTS)
    add_test(NAME bench_latency_help COMMAND bench_latency --help)
    set_tests_properties(bench_latency_help PROPERTIES TIMEOUT 20
      PASS_REGULAR_EXPRESSION "^usage: bench_latency" FAIL_REGULAR_EXPRESSION "RESULT|median")
  endif()
endif()

# The runtime tests: the untrained fixtures generated above, an embedded copy of one, and
# the C API driven by a C program (tests/runtime/c_api_test.c, also linked into
# test_runtime, where a Catch test calls it without its main()). The program links the
# shared libdivatrack, as an engine does, and also checks its embedded checkpoints.
if(DIVA_BUILD_TESTS AND DIVA_HAVE_runtime AND TARGET test_runtime)
  add_dependencies(test_runtime diva_untrained_models)
  target_compile_definitions(test_runtime PRIVATE
    DIVA_UNTRAINED_CHECKPOINT="${DIVA_UNTRAINED_CHECKPOINT}" DIVA_UNTRAINED_CALIB="${DIVA_UNTRAINED_CALIB}")
  diva_embed_weights(test_runtime ${DIVA_UNTRAINED_CHECKPOINT})
  add_executable(c_api_test ${DIVA_ROOT}/tests/runtime/c_api_test.c)
  target_compile_definitions(c_api_test PRIVATE DIVA_C_TEST_MAIN)
  target_include_directories(c_api_test PRIVATE ${DIVA_ROOT}/src)
  target_link_libraries(c_api_test PRIVATE divatrack_shared m)
  add_dependencies(c_api_test diva_untrained_models)
  add_test(NAME c_api_test COMMAND c_api_test ${DIVA_UNTRAINED_CHECKPOINT} ${DIVA_UNTRAINED_CALIB}
    ${DIVA_LIB_EMBEDDED_FMODEL} ${DIVA_LIB_EMBEDDED_CALIB})
  set_tests_properties(c_api_test PROPERTIES ENVIRONMENT "OMP_NUM_THREADS=2")
endif()

if(DIVA_FUZZ)
  set(DIVA_FUZZ_STAGE targets)
  include(${DIVA_ROOT}/cmake/DivaFuzz.cmake)
endif()

# The ONNX export under ONNX Runtime (tests/runtime/test_onnx.cpp's hidden case): needs
# Node.js with tools/web's npm packages (tools/web/install.sh) and python3-onnx; without
# them it prints "SKIPPED: <why>" and ctest reports it skipped.
if(DIVA_BUILD_TESTS AND TARGET test_runtime)
  add_test(NAME onnx_runtime_equality COMMAND test_runtime "[onnxruntime]" WORKING_DIRECTORY ${DIVA_ROOT})
  set_tests_properties(onnx_runtime_equality PROPERTIES ENVIRONMENT "OMP_NUM_THREADS=2"
    SKIP_REGULAR_EXPRESSION "SKIPPED: ")
endif()
if(TARGET bench_onnx)
  target_compile_definitions(bench_onnx PRIVATE DIVA_BENCH_SOURCE_DIR="${DIVA_ROOT}")
endif()

# The HTML report in headless Chromium (tools/web/test/run_report_test.sh): a short ci run's
# report and divaeval --html, checked by playwright-core; screenshots in build/web_test.
# Exit 77 (skipped) without Node.js, tools/web's npm packages or Chromium.
if(DIVA_BUILD_TESTS AND TARGET divatrain AND TARGET divaeval)
  add_test(NAME web_report_browser
    COMMAND bash ${DIVA_ROOT}/tools/web/test/run_report_test.sh ${DIVA_BUILD_ROOT} ${DIVA_BUILD_ROOT}/web_test
    WORKING_DIRECTORY ${DIVA_ROOT})
  set_tests_properties(web_report_browser PROPERTIES SKIP_RETURN_CODE 77 ENVIRONMENT "OMP_NUM_THREADS=2")
endif()
