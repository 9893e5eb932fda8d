// BVH import (data::import_bvh): any bytes give a validated clip or a diva::Error.
#include "data/import.h"
#include "fuzz/fuzz_common.h"
#include "nn/error.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string path = diva::fuzz::write_scratch(data, size, ".bvh");
  try {
    const diva::data::Clip c = diva::data::import_bvh(path);
    diva::data::validate_clip(c, "fuzzed bvh");
  } catch (const diva::Error&) {
  }
  return 0;
}
