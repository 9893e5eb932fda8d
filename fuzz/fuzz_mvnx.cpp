// MVNX import (data::import_mvnx, streamed XML): any bytes give a validated clip or a
// diva::Error.
#include "data/import.h"
#include "fuzz/fuzz_common.h"
#include "nn/error.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string path = diva::fuzz::write_scratch(data, size, ".mvnx");
  try {
    diva::data::ImportReport rep;
    const diva::data::Clip c = diva::data::import_mvnx(path, {}, &rep);
    diva::data::validate_clip(c, "fuzzed mvnx");  // what the importer returns is a valid clip
  } catch (const diva::Error&) {
  }
  return 0;
}
