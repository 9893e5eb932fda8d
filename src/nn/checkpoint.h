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
// Versions (docs/FORMAT.md, "Versions"); the newest is written, all listed are read, with
// the same checks (h5::File's, and every value finite), others refused naming the version.
//   1  written in the HDF5 1.6 file format (no metadata checksums), which h5::File::open
//      refuses before libhdf5 parses it; the same file rewritten in the 1.8 format
//      (`h5repack -L`) is read. Same datasets and attributes as 2.
//   2  HDF5 1.8 file format: superblock 2 and object headers with checksums.
// A new version adds a line here and a case to check_checkpoint_format / load_checkpoint.
constexpr int64_t kCheckpointVersion = 2;
constexpr int64_t kCheckpointOldestReadable = 1;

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

// Checks format and version attributes (and that a version-2 file has checksummed
// metadata); throws naming the file otherwise. Returns the version.
int64_t check_checkpoint_format(const h5::File& file);

// Writes / strictly reads the state of `model` under `group` (used by the above). Reading
// lists the group's datasets first (each object once: a link cycle is an error), compares
// names and shapes with the model, then reads every tensor at the model's shape, finite.
void write_state(h5::File& f, const std::string& group, const Module& model);
void read_state(const h5::File& f, const std::string& group, Module& model);

}  // namespace diva::nn
