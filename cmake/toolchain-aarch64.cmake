# Cross build for ARM64 Linux with Debian's g++-aarch64-linux-gnu and the arm64 multiarch
# libraries (scripts/arm64.sh installs them and runs the tests under qemu-aarch64).
#   cmake -S . -B build-arm64 -DCMAKE_TOOLCHAIN_FILE=cmake/toolchain-aarch64.cmake \
#         -DDIVA_HDF5_ROOT=<the unpacked libhdf5-dev:arm64>
set(CMAKE_SYSTEM_NAME Linux)
set(CMAKE_SYSTEM_PROCESSOR aarch64)
set(CMAKE_LIBRARY_ARCHITECTURE aarch64-linux-gnu)
set(CMAKE_C_COMPILER aarch64-linux-gnu-gcc)
set(CMAKE_CXX_COMPILER aarch64-linux-gnu-g++)
# Libraries and headers of the target: the multiarch directories of this Debian system.
set(CMAKE_FIND_ROOT_PATH /usr/aarch64-linux-gnu /)
set(CMAKE_FIND_ROOT_PATH_MODE_PROGRAM NEVER)
set(CMAKE_FIND_ROOT_PATH_MODE_LIBRARY ONLY)
set(CMAKE_FIND_ROOT_PATH_MODE_INCLUDE BOTH)
set(CMAKE_FIND_ROOT_PATH_MODE_PACKAGE BOTH)
# Tests (ctest, and Catch's test discovery) run the arm64 binaries under user-mode qemu,
# with the loader and libc of the multiarch libc6:arm64 (-L /), the ones the arm64
# libraries (OpenBLAS, HDF5, libgomp) were built with. Not the cross toolchain's
# /usr/aarch64-linux-gnu: its ld.so (libc6-arm64-cross 2.36-8) with the multiarch libc
# (2.36-9+deb12u*) never returns from the first pthread_create, so any test with two
# threads hung there.
set(CMAKE_CROSSCOMPILING_EMULATOR qemu-aarch64 -L /)
# pkg-config (FindEXPAT asks it) must describe the target's libraries, not the host's.
set(ENV{PKG_CONFIG_LIBDIR} /usr/lib/aarch64-linux-gnu/pkgconfig:/usr/share/pkgconfig)
set(ENV{PKG_CONFIG_PATH} "")
