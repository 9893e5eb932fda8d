#include "train/config.h"

#include <algorithm>
#include <sstream>

#include "model/model_file.h"
#include "nn/error.h"
#include "train/config_keys.h"

namespace diva::train {

// Every key is read, written and checked the way its entry in the table says
// (config_keys.cpp).
TrainConfig TrainConfig::from_toml(const nn::Toml& t) {
  TrainConfig c;
  for (const ConfigKey& k : config_keys()) k.read(t, c);
  t.check_all_used();
  // The rules between keys (each key's own range was checked as it was read).
  for (const ConfigKey& k : config_keys())
    if (!k.ok(c)) DIVA_FAIL(t.where(k.name), ": key '", k.name, "' must be ", k.allowed(), ", got ", k.write(c));
  return c;
}

TrainConfig TrainConfig::load(const std::string& path) { return from_toml(nn::Toml::load(path)); }

TrainConfig TrainConfig::from_checkpoint(const h5::File& f) { return from_toml(model::stored_config(f)); }

TrainConfig TrainConfig::from_checkpoint(const std::string& path) { return from_checkpoint(h5::File::open(path)); }

namespace {
// A schedule's form with its base rate and length: the one place a rate enters a schedule.
nn::LrSchedule with_rate(nn::LrSchedule form, double lr, int64_t steps) {
  form.base_lr = lr;
  form.total_steps = steps;
  return form;
}
}  // namespace

nn::LrSchedule TrainConfig::lr_schedule() const { return with_rate(optim.schedule, optim.lr, train.steps); }

nn::LrSchedule CalibConfig::lr_schedule() const {
  nn::LrSchedule cosine;
  cosine.kind = nn::LrSchedule::Kind::Cosine;
  return with_rate(cosine, lr, steps);
}

double CvaeConfig::rollout_prob(int64_t step) const {
  if (prev_rollout_ramp <= 0 || step >= prev_rollout_ramp) return prev_rollout;
  return prev_rollout * double(std::max<int64_t>(step, 0)) / double(prev_rollout_ramp);
}

// For configs built in code: the same checks as reading.
void TrainConfig::validate() const {
  for (const ConfigKey& k : config_keys())
    DIVA_CHECK(k.ok(*this), "config: key '", k.name, "' must be ", k.allowed(), ", got ", k.write(*this));
}

// The sections in order, each key of the table in its section, legacy keys never.
std::string TrainConfig::to_toml() const {
  std::ostringstream s;
  for (const ConfigSection& sec : config_sections()) {
    if (!sec.name.empty()) s << "\n[" << sec.name << "]\n";
    for (const ConfigKey& k : config_keys())
      if (!k.legacy && k.section() == sec.name) s << k.leaf() << " = " << k.write(*this) << "\n";
  }
  return s.str();
}

}  // namespace diva::train
