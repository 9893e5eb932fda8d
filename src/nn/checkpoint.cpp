#include "nn/checkpoint.h"

#include <map>
#include <set>

namespace diva::nn {


void write_state(h5::File& f, const std::string& group, const Module& model) {
  f.create_group(group);
  for (const auto& [name, t] : model.state()) f.write_tensor(group + "/" + name_to_path(name), t);
}

void read_state(const h5::File& f, const std::string& group, Module& model) {
  DIVA_CHECK(f.exists(group), f.path(), ": no model state (group ", group, ")");
  const NamedTensors want = model.state();
  std::set<std::string> stored;
  for (const std::string& d : f.datasets(group)) stored.insert(path_to_name(d));
  std::string missing, unexpected, misshaped;
  std::set<std::string> expected;
  for (const auto& [name, t] : want) {
    expected.insert(name);
    if (!stored.count(name)) {
      missing += "\n  missing: " + name + " " + t.shape().str();
      continue;
    }
    const h5::Dims d = f.dims(group + "/" + name_to_path(name));
    if (d != t.shape().vec())
      misshaped += "\n  mis-shaped: " + name + " is " + Shape(d).str() + " in the file, the model has " +
                   t.shape().str();
  }
  for (const std::string& s : stored)
    if (!expected.count(s)) unexpected += "\n  unexpected: " + s;
  DIVA_CHECK(missing.empty() && unexpected.empty() && misshaped.empty(), f.path(),
             ": checkpoint does not match the model (", model.type_name(), "):", missing, unexpected,
             misshaped);
  // Read everything first so a failure half-way leaves the model untouched.
  std::vector<Tensor> values;
  values.reserve(want.size());
  for (const auto& [name, t] : want)
    values.push_back(f.read_tensor(group + "/" + name_to_path(name), t.dtype(), t.shape().vec()));
  for (size_t i = 0; i < want.size(); ++i) {
    Tensor dst = want[i].second;
    dst.copy_from(values[i]);
  }
}

int64_t check_checkpoint_format(const h5::File& f) {
  DIVA_CHECK(f.has_attr("/", "format"), f.path(), ": not a DivaTrack checkpoint (no 'format' attribute)");
  const std::string fmt = f.attr_string("/", "format");
  DIVA_CHECK(fmt == kCheckpointFormat, f.path(), ": not a DivaTrack checkpoint (format '", fmt,
             "', expected '", kCheckpointFormat, "')");
  const int64_t v = f.attr_int("/", "format_version");
  DIVA_CHECK(v >= kCheckpointOldestReadable && v <= kCheckpointVersion, f.path(), ": checkpoint format version ", v,
             ", this build reads versions ", kCheckpointOldestReadable, " to ", kCheckpointVersion);
  return v;
}

void save_checkpoint(const std::string& path, const Module& model, const Adam* opt,
                     const CheckpointInfo& info, const std::function<void(h5::File&)>& extra) {
  h5::write_atomically(path, [&](h5::File& f) {
    f.set_attr("/", "format", std::string(kCheckpointFormat));
    f.set_attr("/", "format_version", kCheckpointVersion);
    f.set_attr("/", "model_type", model.type_name());
    f.set_attr("/", "step", info.step);
    f.set_attr("/", "config", info.config);
    if (info.has_rng) {
      std::vector<int64_t> s;
      for (uint64_t w : info.rng_state) s.push_back(int64_t(w));
      f.set_attr("/", "rng_state", s);
    }
    write_state(f, "model", model);
    if (opt) opt->save(f, "optim");
    if (extra) extra(f);
  });
}

CheckpointInfo load_checkpoint(const h5::File& f, Module& model, Adam* opt) {
  check_checkpoint_format(f);
  CheckpointInfo info;
  info.step = f.attr_int("/", "step");
  info.config = f.attr_string("/", "config");
  if (f.has_attr("/", "rng_state")) {
    const std::vector<int64_t> s = f.attr_ints("/", "rng_state", 4);
    DIVA_CHECK(s.size() == 4, f.path(), ": attribute rng_state has ", s.size(), " words, expected 4");
    for (size_t i = 0; i < 4; ++i) info.rng_state[i] = uint64_t(s[i]);
    info.has_rng = true;
  }
  if (opt) {
    // Validate the optimizer state before touching the model.
    DIVA_CHECK(f.exists("optim"), f.path(), ": checkpoint has no optimizer state (needed to resume)");
  }
  read_state(f, "model", model);
  if (opt) opt->load(f, "optim");
  return info;
}

CheckpointInfo load_checkpoint(const std::string& path, Module& model, Adam* opt) {
  h5::File f = h5::File::open(path);
  return load_checkpoint(f, model, opt);
}

}  // namespace diva::nn
