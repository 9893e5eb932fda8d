#include "train/data_source.h"

#include <cerrno>
#include <climits>
#include <cmath>
#include <cstring>
#include <fcntl.h>
#include <filesystem>
#include <sys/file.h>
#include <unistd.h>

#include "data/synth.h"
#include "train/evaluate.h"
#include "train/metrics.h"
#include "train/train_step.h"

namespace diva::train {

namespace fs = std::filesystem;

namespace {

// An exclusive flock(2) on a file, held for the object's life.
class GenerationLock {
 public:
  explicit GenerationLock(const std::string& path) : fd_(::open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644)) {
    DIVA_CHECK(fd_ >= 0, "data.gen_dir: cannot open the lock file ", path, ": ", std::strerror(errno));
    while (::flock(fd_, LOCK_EX) != 0) {
      if (errno == EINTR) continue;
      const int e = errno;
      ::close(fd_);
      DIVA_FAIL("data.gen_dir: cannot lock ", path, ": ", std::strerror(e));
    }
  }
  ~GenerationLock() { ::close(fd_); }  // closing releases the lock
  GenerationLock(const GenerationLock&) = delete;
  GenerationLock& operator=(const GenerationLock&) = delete;

 private:
  int fd_;
};

}  // namespace

std::string ensure_dataset(const DataConfig& d, const LogFn& log) {
  if (!d.dir.empty()) {
    DIVA_CHECK(fs::exists(d.dir + "/manifest.tsv"), "data.dir '", d.dir,
               "': no manifest.tsv (convert recordings with divadata convert, or generate with divadata gen)");
    return d.dir;
  }
  const std::string dir = d.gen_dir;
  // One process at a time checks and generates (another run, or instance, may be making
  // the same folder); the manifest is written last, so a folder with one is complete.
  fs::create_directories(dir);
  const GenerationLock lock(dir + "/.generate.lock");
  data::GenOptions g;
  g.seed = d.gen_seed;
  g.subjects = d.gen_subjects;
  g.test_subjects = d.gen_test_subjects;
  g.val_subjects = d.gen_val_subjects;
  g.hours = d.gen_hours;
  g.clip_seconds = d.gen_clip_seconds;
  if (fs::exists(dir + "/manifest.tsv")) {
    if (!fs::exists(dir + "/generator.txt")) {
      log("data: using generated dataset " + dir + " (it predates generator.txt: its generation options are not checked)");
      return dir;
    }
    const std::vector<std::string> diff = data::generator_mismatches(dir, g);
    if (!diff.empty()) {
      std::string msg;
      for (const std::string& s : diff) msg += "\n  " + s;
      DIVA_FAIL("data.gen_dir '", dir, "' holds a dataset generated with other options than this config's data.gen_*:",
                msg, "\nDelete the folder to regenerate it, or point data.gen_dir elsewhere.");
    }
    log("data: using generated dataset " + dir);
    return dir;
  }
  log("data: generating " + format_number("%.2f", d.gen_hours) + " h of synthetic Xsens motion, " +
      std::to_string(d.gen_subjects) + " subjects, into " + dir);
  data::GenSummary s = data::generate_dataset(dir, g);
  log("data: " + std::to_string(s.clips.size()) + " clips, " + format_number("%.0f", s.seconds_of_motion) +
      " s of motion in " + format_number("%.1f", s.wall_seconds) + " s");
  return dir;
}

namespace {

// Share k's own seed from a base seed: the shares of one run draw apart.
uint64_t share_seed(uint64_t base, int share) { return base ^ (0xC2B2AE3D27D4EB4Full * uint64_t(share + 1)); }

}  // namespace

DataSource::DataSource(const TrainConfig& cfg, const LogFn& log, bool validation, const dist::World& world)
    : cfg_(cfg), dir_(ensure_dataset(cfg.data, log)) {
  std::vector<data::ManifestEntry> entries = data::split_entries(dir_, "train");
  int count = 1;
  per_batch_ = cfg.train.batch;
  if (cfg.data.shard) {
    DIVA_CHECK(cfg.train.chunk > 0, "data.shard needs train.chunk > 0: one share of the training clips per gradient chunk");
    const ChunkShare cs = ChunkShare::of(cfg, world);
    num_shares_ = int(cs.chunks);
    first_share_ = int(cs.first);
    count = int(cs.count);
    per_batch_ = cs.chunk;
  }
  const std::vector<int> dealt = data::deal_clips(entries, num_shares_, cfg.data.stride);
  std::vector<int64_t> dealt_to(size_t(num_shares_), 0);  // every share, so every rank fails alike
  for (int k : dealt) ++dealt_to[size_t(k)];
  for (int k = 0; k < num_shares_; ++k)
    DIVA_CHECK(dealt_to[size_t(k)] > 0, dir_, ": data.shard deals ", entries.size(), " training clips into ",
               num_shares_, " shares (one per gradient chunk), and share ", k,
               " gets none; use fewer chunks (a larger train.chunk) or more clips");
  data::WindowOptions wo;
  wo.stride = cfg.data.stride;
  wo.features = cfg.model.features;
  wo.augment = cfg.augment;
  int64_t clips_here = 0, windows_here = 0;
  for (int k = first_share_; k < first_share_ + count; ++k) {
    std::vector<data::ManifestEntry> mine;
    for (size_t i = 0; i < entries.size(); ++i)
      if (dealt[i] == k) mine.push_back(entries[i]);
    Share sh;
    sh.index = k;
    sh.clips = data::load_clips(dir_, mine);
    sh.ds = std::make_unique<data::WindowDataset>(sh.clips, wo);
    DIVA_CHECK(sh.ds->size() >= per_batch_, dir_, ": ",
               cfg.data.shard ? "data.shard's share " + std::to_string(k) + " (" + std::to_string(mine.size()) +
                                    " clips) has "
                              : std::string("the training set has "),
               sh.ds->size(), " windows, fewer than ", cfg.data.shard ? "a chunk of " : "one batch of ", per_batch_,
               cfg.data.shard ? "; use fewer chunks (a larger train.chunk) or more clips" : "");
    DIVA_CHECK(shares_.empty() || std::abs(sh.ds->fps() - shares_.front().ds->fps()) < 1e-9, dir_, ": share ", k,
               "'s clips are at ", sh.ds->fps(), " Hz, share ", first_share_, "'s at ", shares_.front().ds->fps(),
               " Hz; resample on import (divadata convert --fps)");
    clips_here += int64_t(sh.clips.size());
    windows_here += sh.ds->size();
    shares_.push_back(std::move(sh));
  }
  if (validation) {
    try {
      val_ = data::load_split(dir_, "val");
    } catch (const Error&) {
      log("data: no validation split; validation is skipped");
    }
  }
  if (cfg.augment.any()) log("data: augmenting the tracker input per window: " + cfg.augment.describe());
  if (!cfg.data.shard) {
    log("data: " + std::to_string(clips_here) + " training clips, " + std::to_string(windows_here) + " windows; " +
        std::to_string(val_.size()) + " validation clips");
  } else {
    // Per rank: the frame rate, then each share's clips and windows.
    std::vector<double> here = {shares_.front().ds->fps()};
    for (const Share& sh : shares_) here.push_back(double(sh.clips.size())), here.push_back(double(sh.ds->size()));
    const std::vector<double> all = world.allgather(here.data(), int64_t(here.size()));
    const size_t row = here.size();
    int64_t windows = 0, least = INT64_MAX, most = 0;
    for (int r = 0; r < world.size(); ++r) {
      DIVA_CHECK(std::abs(all[size_t(r) * row] - all[0]) < 1e-9, dir_, ": rank ", r, "'s training clips are at ",
                 all[size_t(r) * row], " Hz, rank 0's at ", all[0], " Hz; resample on import (divadata convert --fps)");
      for (int c = 0; c < count; ++c) {
        const int64_t w = int64_t(all[size_t(r) * row + 2 + 2 * size_t(c)]);
        windows += w, least = std::min(least, w), most = std::max(most, w);
      }
    }
    std::string line = "data: " + std::to_string(entries.size()) + " training clips, " + std::to_string(windows) +
                       " windows, dealt into " + std::to_string(num_shares_) + " shares (one per gradient chunk) of " +
                       std::to_string(least) + "-" + std::to_string(most) + " windows; " + std::to_string(val_.size()) +
                       " validation clips";
    if (double(most) > 1.25 * double(least))
      line += "\ndata: a window of the smallest share is drawn " + format_number("%.1f", double(most) / double(least)) +
              "x as often as one of the largest (more clips, or fewer chunks, even them out)";
    for (int r = 0; r < world.size(); ++r) {
      int64_t c_here = 0, w_here = 0;
      for (int c = 0; c < count; ++c)
        c_here += int64_t(all[size_t(r) * row + 1 + 2 * size_t(c)]), w_here += int64_t(all[size_t(r) * row + 2 + 2 * size_t(c)]);
      line += "\ndata: rank " + std::to_string(r) + " reads shares " + std::to_string(r * count) + "-" +
              std::to_string((r + 1) * count - 1) + ": " + std::to_string(c_here) + " clips, " + std::to_string(w_here) +
              " windows";
    }
    log(line);
  }
  start_at(0);
}

uint64_t DataSource::sampler_seed(int share) const {
  const uint64_t base = cfg_.train.seed + 7;
  return cfg_.data.shard ? share_seed(base, share) : base;
}

std::vector<double> DataSource::statistic_sums() const {
  std::vector<double> rows(shares_.size() * size_t(kStatRow));
  const int64_t n = std::max<int64_t>(1, cfg_.data.norm_windows / num_shares_);
  for (size_t i = 0; i < shares_.size(); ++i) {
    const Share& sh = shares_[i];
    const uint64_t s3 = cfg_.train.seed + 3, s5 = cfg_.train.seed + 5;
    double* row = rows.data() + i * size_t(kStatRow);
    sh.ds->stat_sums(n, cfg_.data.shard ? share_seed(s3, sh.index) : s3).to_row(row);
    const std::vector<double> pose = last_frame_pose_sums(sh.clips, n, cfg_.data.shard ? share_seed(s5, sh.index) : s5);
    std::copy(pose.begin(), pose.end(), row + data::NormSums::kRow);
  }
  return rows;
}

std::vector<float> DataSource::normalise(model::FModel& net, const dist::World& world) const {
  const std::vector<double> local = statistic_sums();
  const std::vector<double> rows = world.allgather(local.data(), int64_t(local.size()));
  data::NormSums norm;
  std::vector<double> pose(size_t(data::kFullDim + 1), 0.0);
  for (size_t at = 0; at < rows.size(); at += size_t(kStatRow)) {
    norm.add(data::NormSums::from_row(rows.data() + at));
    for (size_t k = 0; k < pose.size(); ++k) pose[k] += rows[at + size_t(data::NormSums::kRow) + k];
  }
  const data::NormStats ns = norm.stats();
  auto t81 = [](const std::vector<float>& v) { return nn::Tensor::from_vector(v, {data::kFeatureDim}); };
  net.set_normalization(t81(ns.mean_proj), t81(ns.std_proj), t81(ns.mean_traj), t81(ns.std_traj));
  return mean_pose_of(pose);
}

void DataSource::start_at(int64_t step) {
  for (Share& sh : shares_) {
    sh.sampler = std::make_unique<data::BatchSampler>(*sh.ds, per_batch_, sampler_seed(sh.index));
    sh.sampler->skip(step);
  }
}

void DataSource::next(data::Batch& b, nn::Tensor& offsets) {
  DIVA_CHECK(!cfg_.data.shard, "DataSource::next: data.shard draws a batch chunk by chunk (draw, fill)");
  shares_.front().sampler->next(b);
  offsets = this->offsets(shares_.front(), b);
}

DataSource::Draw DataSource::draw() {
  Draw d;
  for (Share& sh : shares_) d.push_back(sh.sampler->draw());
  return d;
}

const data::WindowDataset& DataSource::fill(const Draw& d, int64_t first, int64_t n, data::Batch& b,
                                            nn::Tensor& offsets) const {
  DIVA_CHECK(d.size() == shares_.size(), "DataSource::fill: a draw of ", d.size(), " shares, this source holds ",
             shares_.size());
  size_t i = 0;
  if (cfg_.data.shard) {
    const int64_t k = first / per_batch_;
    DIVA_CHECK(first % per_batch_ == 0 && n == per_batch_ && k >= first_share_ && k < first_share_ + int64_t(shares_.size()),
               "DataSource::fill: windows [", first, ", ", first + n, ") are not one chunk of ", per_batch_,
               " of the shares held here (", first_share_, "-", first_share_ + int64_t(shares_.size()) - 1, ")");
    i = size_t(k - first_share_);
    first = 0;
  }
  const Share& sh = shares_[i];
  sh.sampler->fill(d[i], first, n, b);
  offsets = this->offsets(sh, b);
  return *sh.ds;
}

nn::Tensor DataSource::offsets(const Share& s, const data::Batch& b) const {
  nn::Tensor t = nn::Tensor::empty({b.size, model::kNumSegments, 3});
  for (int64_t i = 0; i < b.size; ++i) {
    const model::Offsets& o = s.clips[size_t(b.clip[size_t(i)])].offsets;
    float* d = t.data<float>() + i * model::kNumSegments * 3;
    for (int j = 0; j < model::kNumSegments; ++j)
      for (int k = 0; k < 3; ++k) d[j * 3 + k] = float(o(j, k));
  }
  return t;
}

}  // namespace diva::train
