#pragma once
// Shared by the fuzz targets (fuzz/README.md): a per-process scratch file for readers that
// take a path, and the one rule every target checks: bad input is a diva::Error, never a
// crash, a hang, a leak or another exception (anything else escapes to libFuzzer, which
// reports it).
#include <hdf5.h>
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

// Every HDF5 identifier our code opens is closed again: the counts of open files, groups,
// datasets, attributes, datatypes, dataspaces and property lists are the same after an
// input as before it. (LeakSanitizer cannot tell our handle leaks from libhdf5's own
// error-path leaks, which fuzz/lsan.supp suppresses; this can.)
class Hdf5HandlesClosed {
 public:
  Hdf5HandlesClosed() {
    H5open();  // the library registers its predefined types once, before the first count
    count(before_);
  }
  ~Hdf5HandlesClosed() {
    hsize_t after[kTypes];
    count(after);
    for (int i = 0; i < kTypes; ++i)
      if (after[i] != before_[i]) {
        std::fprintf(stderr, "HDF5 identifiers of type %d: %llu open before the input, %llu after\n", int(types()[i]),
                     static_cast<unsigned long long>(before_[i]), static_cast<unsigned long long>(after[i]));
        require(false, "every HDF5 identifier opened for an input is closed");
      }
  }

 private:
  static constexpr int kTypes = 7;
  static const H5I_type_t* types() {
    static const H5I_type_t t[kTypes] = {H5I_FILE,  H5I_GROUP,     H5I_DATASET,    H5I_ATTR,
                                          H5I_DATATYPE, H5I_DATASPACE, H5I_GENPROP_LST};
    return t;
  }
  static void count(hsize_t* out) {
    for (int i = 0; i < kTypes; ++i) {
      out[i] = 0;
      H5Inmembers(types()[i], &out[i]);
    }
  }
  hsize_t before_[kTypes];
};

}  // namespace diva::fuzz
