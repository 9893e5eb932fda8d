#pragma once
// The config keys, one table (issue 17). Each key has its name, its TOML type, its allowed
// values, its meaning and its binding to a TrainConfig field; reading
// (TrainConfig::from_toml), writing (to_toml), validation (validate) and docs/CONFIG.md
// (config_doc, `divatrain config-doc`) all walk this table, so a key is added, bounded and
// documented in one place. The model's keys are defined in model/model_config.cpp and
// lifted here, bound through TrainConfig::model. Defaults are the structs' own.
#include <string>
#include <vector>

#include "nn/config_key.h"
#include "train/config.h"

namespace diva::train {

// A key of the train table: bound to a TrainConfig field (nn/config_key.h has the
// description, the makers and how a model key is lifted through TrainConfig::model).
using ConfigKey = nn::ConfigKey<TrainConfig>;

struct ConfigSection {
  std::string name;  // "model"; "" for the top-level keys
  std::string doc;   // what its keys are for (a paragraph of docs/CONFIG.md); may be empty
};

// Every key, the sections' keys together in config_sections() order, legacy keys last.
const std::vector<ConfigKey>& config_keys();
const std::vector<ConfigSection>& config_sections();
// The key of this name; throws naming it when there is none.
const ConfigKey& config_key(const std::string& name);

// docs/CONFIG.md as generated from the tables (`divatrain config-doc > docs/CONFIG.md`);
// tests/train/test_config.cpp checks that the committed file equals it.
std::string config_doc();

}  // namespace diva::train
