// Checkpoint files from disk (h5::File::open): see fuzz_checkpoint.h.
#include "fuzz/fuzz_checkpoint.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string path = diva::fuzz::write_scratch(data, size, ".h5");
  const diva::fuzz::Hdf5HandlesClosed handles;
  diva::fuzz::load_every_way([&] { return diva::h5::File::open(path); });
  return 0;
}
