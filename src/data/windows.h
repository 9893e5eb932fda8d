#pragma once
// Sliding windows over clips, batched into tensors for training (DESIGN.md §7).
//
// Shapes: B windows, T = 29 input frames. Every window is computed in both reference
// frames (§3.2); the batch also carries the rotation that re-expresses R_traj quantities
// in R_proj, which the B-model needs (§3.7).
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "data/augment.h"
#include "data/clip.h"
#include "data/features.h"
#include "nn/hdf5.h"
#include "nn/rng.h"
#include "nn/tensor.h"

namespace diva::data {

struct Batch {
  int64_t size = 0;
  nn::Tensor x_proj, x_traj;                        // (B, T, 81) inputs
  nn::Tensor y_proj, y_traj;                        // (B, T, 207) full body: [upper 135 | lower 72]
  nn::Tensor y_prev_lower_proj, y_prev_lower_traj;  // (B, T, 72) lower body one frame earlier
  nn::Tensor contacts;                              // (B, T, 2) left, right (0/1)
  nn::Tensor traj_to_proj;                          // (B, 3, 3) v_proj = D v_traj
  nn::Tensor x_world;                               // (B, T, 54) AvatarPoser's input (avatarposer_features)
  nn::Tensor proj_to_world;                         // (B, 3, 3) R_proj's axes in the world: v_world = P v_proj
  std::vector<WindowFrames> frames;                 // (B) the windows' reference frames
  std::vector<int32_t> category;                    // (B) category of the window's last frame
  std::vector<int32_t> clip;                        // (B) clip index in the dataset
  std::vector<int64_t> start;                       // (B) first raw frame
};

// Per-channel input normalisation, computed once on the training split (§7) and stored
// with the model. Channels that never vary (the projected head's height, the y parts of
// its yaw-only rotation) keep std = 1 so they pass through unchanged.
struct NormStats {
  std::vector<float> mean_proj, std_proj, mean_traj, std_traj;  // 81 each
  bool empty() const { return mean_proj.empty(); }
  void apply(Batch& b) const;  // x <- (x - mean) / std, both frames
  // Stored as datasets <group>/{mean_proj, std_proj, mean_traj, std_traj}.
  void save(h5::File& f, const std::string& group) const;
  static NormStats load(const h5::File& f, const std::string& group);
};

// The sums behind NormStats over a sample of windows: the frames counted and, per stream,
// each channel's sum and sum of squares. The sums of several datasets (the shares of a
// sharded run), added in a fixed order, give the statistics of their samples together;
// one dataset's alone give exactly its compute_stats.
struct NormSums {
  double frames = 0;
  std::vector<double> sum[2], sumsq[2];  // [0] R_proj, [1] R_traj; kFeatureDim each
  NormSums();
  void add(const NormSums& o);
  NormStats stats() const;
  // As a row of kRow doubles (frames, then the sums), to gather across ranks.
  static constexpr int64_t kRow = 1 + 4 * kFeatureDim;
  void to_row(double* row) const;
  static NormSums from_row(const double* row);
};

struct WindowOptions {
  int stride = 1;  // raw frames between consecutive window starts
  model::FeatureOptions features;
  // Training augmentation (data/augment.h): each window's tracker input perturbed with a
  // fresh draw, when fill() is given an augment seed. Targets are never perturbed.
  TrackerPerturbation augment;
};

struct WindowRef {
  int32_t clip;
  int64_t start;
};

class WindowDataset {
 public:
  // Builds the per-frame tables of every clip; clips shorter than 30 frames add no window.
  // All clips must share one frame rate (features are per-frame finite differences).
  WindowDataset(const std::vector<Clip>& clips, const WindowOptions& opt = {});

  int64_t size() const { return int64_t(windows_.size()); }
  int num_clips() const { return int(tables_.size()); }
  const WindowRef& window(int64_t i) const { return windows_[size_t(i)]; }
  const std::string& subject(int clip) const { return subjects_[size_t(clip)]; }
  const std::vector<std::string>& category_names() const { return category_names_; }
  double fps() const { return fps_; }
  const WindowOptions& options() const { return opt_; }
  // A clip's per-frame table (its windows' source; e.g. for data::WindowInputs).
  const FrameTable& table(int clip) const;

  // Fills `b` with the windows idx[0..n) (OpenMP over windows). Tensors are re-used when
  // `b` already has the right batch size. Applies `norm` to the inputs when non-empty.
  // A nonzero `augment_seed` perturbs the inputs by options().augment, window i of the
  // batch with Rng(augment_seed, first + i): the same for any thread count, and for any
  // split of a batch into parts filled apart (`first`: the part's first position in the
  // whole batch).
  void fill(const int64_t* idx, int64_t n, Batch& b, const NormStats* norm = nullptr, uint64_t augment_seed = 0,
            int64_t first = 0) const;
  // The same for windows given by clip and first raw frame (any start, not only those on
  // the stride; e.g. the windows before a batch's, for a rollout).
  void fill_refs(const WindowRef* refs, int64_t n, Batch& b, const NormStats* norm = nullptr,
                 uint64_t augment_seed = 0, int64_t first = 0) const;
  // Mean and std of the inputs over up to max_windows windows drawn with `seed`
  // (stat_sums(...).stats()).
  NormStats compute_stats(int64_t max_windows = 20000, uint64_t seed = 0) const;
  NormSums stat_sums(int64_t max_windows = 20000, uint64_t seed = 0) const;

 private:
  WindowOptions opt_;
  double fps_ = 0;
  std::vector<std::unique_ptr<FrameTable>> tables_;
  std::vector<std::vector<int32_t>> category_map_;  // clip-local -> dataset category
  std::vector<std::string> category_names_;
  std::vector<std::string> subjects_;
  std::vector<WindowRef> windows_;
};

// Seeded epochs over n items: a fresh permutation per epoch (Fisher-Yates from nn::Rng),
// so the order depends only on the seed and the epoch. BatchSampler draws the training
// windows with it, train_calibration the calibration sessions.
class EpochSampler {
 public:
  EpochSampler(int64_t n, int64_t batch_size, uint64_t seed, bool shuffle = true, bool drop_last = true);
  // The items of the next batch (indices[0..count)); starts a new epoch when the current
  // one is exhausted (drop_last: when fewer than a batch are left).
  struct Draw {
    const int64_t* indices;
    int64_t count;
  };
  Draw next();
  // Advances past n batches (resuming a run at step n): exactly as n calls of next().
  void skip(int64_t n);
  int64_t epoch() const { return epoch_; }
  int64_t batches() const { return batches_; }  // next() calls so far (and skipped)
  int64_t batches_per_epoch() const;

 private:
  void new_epoch();
  int64_t n_, batch_;
  uint64_t seed_;
  bool shuffle_, drop_last_;
  int64_t epoch_ = -1, pos_ = 0, batches_ = 0;
  std::vector<int64_t> order_;
};

// Batches of a dataset's windows in EpochSampler's order.
class BatchSampler {
 public:
  BatchSampler(const WindowDataset& ds, int64_t batch_size, uint64_t seed, bool shuffle = true,
               bool drop_last = true);
  // Fills the next batch; starts a new epoch when the current one is exhausted.
  void next(Batch& b, const NormStats* norm = nullptr);
  // The next batch's windows and augmentation seed without filling it (next() is draw()
  // then fill(d, 0, its size)); a data-parallel step fills only its chunks of it.
  struct BatchDraw {
    std::vector<int64_t> indices;
    uint64_t augment_seed = 0;
  };
  BatchDraw draw();
  // Windows [first, first + n) of a drawn batch, augmented as in the whole batch.
  void fill(const BatchDraw& d, int64_t first, int64_t n, Batch& b, const NormStats* norm = nullptr) const;
  // Advances past n batches without filling them (resuming a run at step n).
  void skip(int64_t n) { order_.skip(n); }
  int64_t epoch() const { return order_.epoch(); }
  int64_t batches() const { return order_.batches(); }  // next() calls so far (and skipped)
  int64_t batches_per_epoch() const { return order_.batches_per_epoch(); }

 private:
  const WindowDataset& ds_;
  uint64_t seed_;
  EpochSampler order_;
};

struct ManifestEntry;

// Clips of one split ("train", "val", "test") of a dataset directory with manifest.tsv.
std::vector<Clip> load_split(const std::string& dir, const std::string& split);
// The same in two parts: the split's manifest entries (in manifest order), and the clips
// of some of them (their files relative to `dir`), read in the order given.
std::vector<ManifestEntry> split_entries(const std::string& dir, const std::string& split);
std::vector<Clip> load_clips(const std::string& dir, const std::vector<ManifestEntry>& entries);

// Deals the clips of `entries` into `shares` fixed shares of about equal window counts
// (by the manifest's frame counts at `stride`): the longest clip first, each to the share
// with the fewest windows so far, then the fewest clips, then the lowest index. Returns
// the share of each entry; it depends on the manifest alone.
std::vector<int> deal_clips(const std::vector<ManifestEntry>& entries, int shares, int stride);
// Windows of stride `stride` in a clip of `frames` frames.
int64_t windows_in(int64_t frames, int stride);

// Calibration batch from clips with calibration poses: x (B, 6, 3, 9), y (B, 22, 3).
struct CalibrationBatch {
  nn::Tensor x, y;
};
CalibrationBatch calibration_batch(const std::vector<const Clip*>& clips);

}  // namespace diva::data
