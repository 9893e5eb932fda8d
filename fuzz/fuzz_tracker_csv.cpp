// Tracker CSV lines (runtime::parse_tracker_csv, divatrack's input): a frame or a reason,
// never a crash; a parsed frame formats to a line that parses again.
#include <cmath>
#include <string>

#include "fuzz/fuzz_common.h"
#include "nn/error.h"
#include "runtime/motion_io.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  size_t a = 0;
  while (a <= text.size()) {
    const size_t b = std::min(text.find('\n', a), text.size());
    diva::TrackerFrame f;
    std::string err;
    if (diva::runtime::parse_tracker_csv(text.substr(a, b - a), f, &err)) {
      diva::TrackerFrame g;
      diva::fuzz::require(diva::runtime::parse_tracker_csv(diva::runtime::format_tracker_csv(f), g, &err),
                          "a parsed frame formats to a line that parses");
      for (int k = 0; k < 3; ++k) diva::fuzz::require(g.device[k].valid == f.device[k].valid, "validity round trips");
    }
    a = b + 1;
  }
  return 0;
}
