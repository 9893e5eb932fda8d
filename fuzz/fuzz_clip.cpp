// Clip files (data::read_clip, docs/FORMAT.md): any bytes give a validated clip or a
// diva::Error; a clip that reads also writes and reads back unchanged.
#include "data/clip.h"
#include "fuzz/fuzz_common.h"
#include "nn/error.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string path = diva::fuzz::write_scratch(data, size, ".h5");
  const diva::fuzz::Hdf5HandlesClosed handles;
  try {
    const diva::data::Clip c = diva::data::read_clip(path);
    const std::string again = path + ".again.h5";
    diva::data::write_clip(again, c);
    const diva::data::Clip r = diva::data::read_clip(again);
    diva::fuzz::require(r.frames == c.frames && r.sensors == c.sensors && r.category_names == c.category_names &&
                            r.contacts == c.contacts && r.positions == c.positions,
                        "a clip read from a file writes and reads back the same");
  } catch (const diva::Error&) {
  }
  return 0;
}
