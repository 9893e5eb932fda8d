#pragma once
// Checkpoints (HDF5, docs/FORMAT.md): one dataset per parameter and buffer at the path of
// its dotted name under /model (dots become slashes), the optimizer's moments under
// /optim, and the step, RNG state, config text and format version as root attributes.
// Saving goes to a temporary file that is renamed into place. Loading is strict and
// all-or-nothing: every mismatch is listed in one message and the model is untouched.
#include <array>
#include <functional>
#include <string>

#include "nn/hdf5.h"
#include "nn/module.h"
#include "nn/optim.h"

namespace diva::nn {

constexpr const char* kCheckpointFormat = "divatrack-checkpoint";
constexpr int64_t kCheckpointVersion = 1;

struct CheckpointInfo {
  int64_t step = 0;
  bool has_rng = false;
  std::array<uint64_t, 4> rng_state{};
  std::string config;  // the full config text the run used
};

// Writes model (+ optimizer when given) atomically. `extra` may add datasets of its own
// (normalisation statistics, say) outside /model and /optim.
void save_checkpoint(const std::string& path, const Module& model, const Adam* opt,
                     const CheckpointInfo& info,
                     const std::function<void(h5::File&)>& extra = nullptr);

// Validates the format, then loads every parameter and buffer (converted to the model's
// dtypes) and the optimizer state when `opt` is given. Returns the stored info.
CheckpointInfo load_checkpoint(const std::string& path, Module& model, Adam* opt = nullptr);
CheckpointInfo load_checkpoint(const h5::File& file, Module& model, Adam* opt = nullptr);

// Checks format and version attributes; throws naming the file otherwise.
void check_checkpoint_format(const h5::File& file);

// Writes / strictly reads the state of `model` under `group` (used by the above).
void write_state(h5::File& f, const std::string& group, const Module& model);
void read_state(const h5::File& f, const std::string& group, Module& model);

}  // namespace diva::nn
