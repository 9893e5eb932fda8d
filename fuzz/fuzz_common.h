#pragma once
// Shared by the fuzz targets (fuzz/README.md): a per-process scratch file for readers that
// take a path, and the one rule every target checks: bad input is a diva::Error, never a
// crash, a hang, a leak or another exception (anything else escapes to libFuzzer, which
// reports it).
#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <string>

namespace diva::fuzz {

// Where scratch files go: memory (/dev/shm) when the machine has it.
inline std::string scratch_dir() {
  const char* t = std::getenv("TMPDIR");
  if (access("/dev/shm", W_OK) == 0) return "/dev/shm";
  return t && *t ? t : "/tmp";
}

// Writes the input to this process's scratch file with the given extension, returns its path.
inline std::string write_scratch(const uint8_t* data, size_t size, const std::string& ext) {
  const std::string path = scratch_dir() + "/diva_fuzz_" + std::to_string(getpid()) + ext;
  FILE* f = std::fopen(path.c_str(), "wb");
  if (!f) std::abort();  // the fuzzer's own environment is broken: stop loudly
  if (size && std::fwrite(data, 1, size, f) != size) std::abort();
  std::fclose(f);
  return path;
}

// Fails the run (libFuzzer reports the input) when an invariant does not hold.
inline void require(bool ok, const char* what) {
  if (!ok) {
    std::fprintf(stderr, "fuzz invariant violated: %s\n", what);
    std::abort();
  }
}

}  // namespace diva::fuzz
