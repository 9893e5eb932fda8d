# libdivatrack: the runtime as a shared library that engines load (Unity and Godot through
# P/Invoke, Unreal as a third-party library, Python through ctypes; docs/USER_GUIDE.md §3).
# It exports the C API of src/runtime/diva_c.h and nothing else, and carries an F-Model and
# a calibration model (diva_create_embedded, diva_calibrate_embedded: DIVA_EMBED_SOURCE and
# DIVA_EMBED_CALIB_SOURCE of cmake/DivaEmbed.cmake), so it is the one file an engine ships.
#
# It bundles the static libraries below it (diva_runtime and what that links: diva_data,
# diva_model, diva_nn; not diva_train, but for the one call CMakeLists.txt notes), which
# CMAKE_POSITION_INDEPENDENT_CODE compiles position-independent. Its own code is compiled
# with hidden visibility (DIVA_API marks the C API), and the version script
# cmake/divatrack.map keeps every symbol of the bundled libraries local, so the dynamic
# symbol table is the C API (ctest libdivatrack_exports). In the build tree it is
# build/lib/libdivatrack.so.
#
# cmake --install (--prefix P) places:
#   P/include/divatrack/diva_c.h                       (#include <divatrack/diva_c.h>)
#   P/lib/libdivatrack.so.<version>, libdivatrack.so.<DIVA_SOVERSION> (the SONAME), libdivatrack.so
#   P/lib/cmake/DivaTrack/DivaTrack{Config,ConfigVersion,Targets,Targets-<config>}.cmake
#                                                      (find_package(DivaTrack) -> DivaTrack::divatrack)
#   P/lib/pkgconfig/divatrack.pc                       (pkg-config --cflags --libs divatrack)
# (lib is CMAKE_INSTALL_LIBDIR: lib/<multiarch> under /usr on Debian.)
include(GNUInstallDirs)
include(CMakePackageConfigHelpers)

# As a subdirectory of an application (add_subdirectory), libdivatrack is built only when
# asked for, and installs nothing unless DIVA_INSTALL is on.
option(DIVA_INSTALL "cmake --install places libdivatrack, its header, CMake package and pkg-config file" ${_diva_top})

# The SONAME's number: raised when the C ABI changes incompatibly (a struct's layout, a
# function's signature or meaning); adding a function keeps it.
set(DIVA_SOVERSION 0)
set(_diva_map ${DIVA_ROOT}/cmake/divatrack.map)

# diva_c_embedded.cpp is compiled here as well as in diva_runtime: it is what pulls the C
# API (diva_c.cpp's object) out of the static diva_runtime into the shared library.
add_library(divatrack_shared SHARED ${DIVA_ROOT}/src/runtime/diva_c_embedded.cpp)
if(NOT _diva_top)
  set_target_properties(divatrack_shared PROPERTIES EXCLUDE_FROM_ALL ON)
endif()
set_target_properties(divatrack_shared PROPERTIES
  OUTPUT_NAME divatrack EXPORT_NAME divatrack
  VERSION ${PROJECT_VERSION} SOVERSION ${DIVA_SOVERSION}
  LIBRARY_OUTPUT_DIRECTORY ${DIVA_BUILD_ROOT}/lib
  C_VISIBILITY_PRESET hidden CXX_VISIBILITY_PRESET hidden VISIBILITY_INLINES_HIDDEN ON
  LINK_DEPENDS ${_diva_map})
target_link_options(divatrack_shared PRIVATE "LINKER:--version-script=${_diva_map}")
# Every symbol resolved at link time (the sanitizers' runtimes are linked into executables
# only, so those builds leave this out).
if(NOT DIVA_SANITIZE AND NOT DIVA_FUZZ)
  target_link_options(divatrack_shared PRIVATE "LINKER:--no-undefined")
endif()
target_link_libraries(divatrack_shared PRIVATE diva_runtime)
target_include_directories(divatrack_shared INTERFACE $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
diva_embed_weights(divatrack_shared ${DIVA_EMBED_SOURCE})
diva_embed_calibration(divatrack_shared ${DIVA_EMBED_CALIB_SOURCE})
message(STATUS "libdivatrack embeds: ${DIVA_EMBED_SOURCE} and ${DIVA_EMBED_CALIB_SOURCE}")
# The slimmed F-Model it embeds and the calibration model, as files (for the tests that
# compare the embedded trackers with the same checkpoints loaded from disk).
get_filename_component(_diva_emb_name ${DIVA_EMBED_SOURCE} NAME_WE)
set(DIVA_LIB_EMBEDDED_FMODEL ${DIVA_BUILD_ROOT}/embedded/divatrack_shared/${_diva_emb_name}.h5)
set(DIVA_LIB_EMBEDDED_CALIB ${DIVA_EMBED_CALIB_SOURCE})

if(DIVA_INSTALL)
  install(TARGETS divatrack_shared EXPORT DivaTrackTargets
    LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR})
  install(FILES ${DIVA_ROOT}/src/runtime/diva_c.h DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/divatrack)
  set(_diva_cmakedir ${CMAKE_INSTALL_LIBDIR}/cmake/DivaTrack)
  install(EXPORT DivaTrackTargets NAMESPACE DivaTrack:: DESTINATION ${_diva_cmakedir})
  configure_package_config_file(${DIVA_ROOT}/cmake/DivaTrackConfig.cmake.in
    ${DIVA_BUILD_ROOT}/package/DivaTrackConfig.cmake INSTALL_DESTINATION ${_diva_cmakedir})
  write_basic_package_version_file(${DIVA_BUILD_ROOT}/package/DivaTrackConfigVersion.cmake
    VERSION ${PROJECT_VERSION} COMPATIBILITY SameMajorVersion)
  install(FILES ${DIVA_BUILD_ROOT}/package/DivaTrackConfig.cmake ${DIVA_BUILD_ROOT}/package/DivaTrackConfigVersion.cmake
    DESTINATION ${_diva_cmakedir})
  # pkg-config: the prefix from the .pc file's own place (${pcfiledir}), so the file is right
  # wherever --prefix puts the tree.
  if(IS_ABSOLUTE ${CMAKE_INSTALL_LIBDIR})
    message(FATAL_ERROR "libdivatrack: CMAKE_INSTALL_LIBDIR must be relative to the prefix (is ${CMAKE_INSTALL_LIBDIR})")
  endif()
  file(RELATIVE_PATH DIVA_PC_TO_PREFIX /_p/${CMAKE_INSTALL_LIBDIR}/pkgconfig /_p)
  configure_file(${DIVA_ROOT}/cmake/divatrack.pc.in ${DIVA_BUILD_ROOT}/package/divatrack.pc @ONLY)
  install(FILES ${DIVA_BUILD_ROOT}/package/divatrack.pc DESTINATION ${CMAKE_INSTALL_LIBDIR}/pkgconfig)
endif()

if(DIVA_BUILD_TESTS)
  add_dependencies(divatrack_shared diva_untrained_models)  # the fixtures of the tests below
  # The dynamic symbol table is the C API; the SONAME; no text relocations.
  add_test(NAME libdivatrack_exports
    COMMAND bash ${DIVA_ROOT}/cmake/check_exports.sh ${CMAKE_NM} ${CMAKE_READELF} $<TARGET_FILE:divatrack_shared>
      ${DIVA_ROOT}/src/runtime/diva_c.h libdivatrack.so.${DIVA_SOVERSION})
  set_tests_properties(libdivatrack_exports PROPERTIES LABELS engines)
  set(_diva_engine_args $<TARGET_FILE:divatrack_shared> ${DIVA_UNTRAINED_CHECKPOINT} ${DIVA_UNTRAINED_CALIB}
    ${DIVA_LIB_EMBEDDED_FMODEL} ${DIVA_LIB_EMBEDDED_CALIB})
endif()
# The loaders below run a Python, Mono or example process that has no sanitizer runtime:
# not in DIVA_SANITIZE builds.
if(DIVA_BUILD_TESTS AND NOT DIVA_SANITIZE)
  # The C example's flow (tests/runtime/c_api_test.c) from Python through ctypes.
  find_program(DIVA_PYTHON3 python3)
  if(DIVA_PYTHON3)
    add_test(NAME c_api_python COMMAND ${DIVA_PYTHON3} ${DIVA_ROOT}/tests/runtime/engines/c_api_test.py ${_diva_engine_args})
  else()
    add_test(NAME c_api_python COMMAND ${CMAKE_COMMAND} -E echo "SKIPPED: python3 not found at configure time")
    set_tests_properties(c_api_python PROPERTIES SKIP_REGULAR_EXPRESSION "SKIPPED: ")
  endif()
  # The same from C# under Mono through [DllImport("divatrack")]; exit 77 (skipped) without
  # Debian's mono-mcs and mono-runtime.
  add_test(NAME c_api_mono COMMAND bash ${DIVA_ROOT}/tests/runtime/engines/run_mono.sh ${DIVA_BUILD_ROOT}/mono
    ${_diva_engine_args})
  set_tests_properties(c_api_python c_api_mono PROPERTIES ENVIRONMENT "OMP_NUM_THREADS=2")
  set_tests_properties(c_api_mono PROPERTIES SKIP_RETURN_CODE 77)
  set_tests_properties(c_api_python c_api_mono PROPERTIES LABELS engines)
endif()
if(DIVA_BUILD_TESTS AND NOT DIVA_SANITIZE AND DIVA_INSTALL)
  # cmake --install into a scratch prefix, then examples/c_tracker built against it alone
  # (find_package(DivaTrack), and a pkg-config compile line) and run.
  add_test(NAME libdivatrack_installed_example
    COMMAND bash ${DIVA_ROOT}/tests/runtime/engines/install_test.sh ${CMAKE_COMMAND} ${DIVA_BUILD_ROOT}
      ${DIVA_BUILD_ROOT}/install_test ${DIVA_ROOT}/examples/c_tracker)
  set_tests_properties(libdivatrack_installed_example PROPERTIES ENVIRONMENT "OMP_NUM_THREADS=2"
    PASS_REGULAR_EXPRESSION "install_test: passed")
  set_tests_properties(libdivatrack_installed_example PROPERTIES LABELS engines)
endif()
