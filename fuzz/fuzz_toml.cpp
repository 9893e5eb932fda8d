// TOML configs (nn::Toml, TrainConfig): any text is a config or a diva::Error naming
// the line; a valid config's to_toml() reads back as the same config.
#include <string>

#include "fuzz/fuzz_common.h"
#include "nn/error.h"
#include "train/config.h"
#include "nn/toml.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  try {
    const diva::train::TrainConfig c = diva::train::TrainConfig::from_toml(diva::nn::Toml::parse(text, "fuzzed.toml"));
    const std::string out = c.to_toml();
    const diva::train::TrainConfig r = diva::train::TrainConfig::from_toml(diva::nn::Toml::parse(out, "to_toml"));
    diva::fuzz::require(r.to_toml() == out, "a valid config's to_toml() reads back as the same config");
  } catch (const diva::Error&) {
  }
  return 0;
}
