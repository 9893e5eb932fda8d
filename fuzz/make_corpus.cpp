// Writes the fuzz seed corpus (fuzz/corpus/<target>/) with the project's own generators
// and writers: short generated clips (write_clip), tiny checkpoints (save_checkpoint),
// MVNX (data::write_mvnx, divadata export's), BVH (runtime::write_bvh), tracker
// CSV (format_tracker_csv), the configs, and C-API frame streams. scripts/fuzz.sh
// --make-corpus runs it; the result is committed (a few hundred KB). The v1_* files are
// the version-1 writers' output (commit 353d964) and are kept as they are.
//
//   make_corpus SOURCE_DIR OUT_DIR
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "data/clip.h"
#include "data/export.h"
#include "data/synth.h"
#include "model/model_file.h"
#include "model/networks.h"
#include "nn/checkpoint.h"
#include "nn/layers.h"
#include "runtime/motion_io.h"
#include "train/config.h"

using namespace diva;
namespace fs = std::filesystem;

namespace {

data::Clip short_clip(double seconds, bool calibration, uint64_t seed) {
  nn::Rng rng(seed);
  data::GenClipOptions opt;
  opt.seconds = seconds;
  opt.calibration = calibration;
  return data::generate_clip(data::sample_subject("s01", rng), {data::Category::Walk}, seed, opt, "seed");
}

train::TrainConfig tiny_config(model::Arch arch) {
  train::TrainConfig cfg;
  cfg.model.name = "fuzz-tiny";
  cfg.model.net.arch = arch;
  cfg.model.net.dim = 4, cfg.model.net.heads = 1, cfg.model.net.layers = 1, cfg.model.net.ff = 4, cfg.model.net.latent = 2;
  cfg.model.net.dec_hidden = 2, cfg.model.net.dec_kernel = 3;
  cfg.model.calib_hidden = 4;
  return cfg;
}

void write_bytes(const std::string& path, const std::string& bytes) {
  std::ofstream(path, std::ios::binary).write(bytes.data(), std::streamsize(bytes.size()));
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 3) {
    std::fprintf(stderr, "usage: make_corpus SOURCE_DIR OUT_DIR\n");
    return 2;
  }
  const std::string src = argv[1], out = argv[2];
  try {
    for (const char* d : {"clip", "checkpoint", "mvnx", "bvh", "tracker_csv", "toml", "c_api"})
      fs::create_directories(out + "/" + d);

    // Clips: with and without calibration poses.
    data::write_clip(out + "/clip/walk_calib.h5", short_clip(0.25, true, 3));
    data::write_clip(out + "/clip/walk.h5", short_clip(0.25, false, 4));

    // Checkpoints: a tiny F-Model (with its mean pose), the baseline, a calibration model,
    // and a Linear with Adam state (what the fuzz target's resume path loads).
    for (const model::Arch arch : {model::Arch::DivaTrack, model::Arch::AvatarPoser}) {
      const train::TrainConfig cfg = tiny_config(arch);
      nn::Rng rng(1);
      model::FModel m(cfg.model.net, rng);
      nn::CheckpointInfo info;
      info.config = cfg.to_toml();
      const std::vector<float> mean_pose(model::kFullDim, 0.1f);
      nn::save_checkpoint(out + "/checkpoint/" + (arch == model::Arch::DivaTrack ? "fmodel.h5" : "avatarposer.h5"), m,
                          nullptr, info, [&](h5::File& f) {
                            f.write("train/mean_pose", mean_pose.data(), {model::kFullDim});
                            model::write_training_meta(f, 60);
                          });
    }
    {
      const train::TrainConfig cfg = tiny_config(model::Arch::DivaTrack);
      nn::Rng rng(1);
      model::CalibModel c(cfg.model.calib_hidden, rng);
      nn::CheckpointInfo info;
      info.config = cfg.to_toml();
      nn::save_checkpoint(out + "/checkpoint/calib.h5", c, nullptr, info, [](h5::File& f) { model::write_calib_meta(f); });
      nn::LinearOptions lo;
      lo.in = 3, lo.out = 2;
      nn::Linear lin(lo, rng);
      nn::Adam adam(lin.named_parameters(), {});
      info.step = 3;
      info.has_rng = true;
      info.rng_state = {1, 2, 3, 4};
      nn::save_checkpoint(out + "/checkpoint/linear_adam.h5", lin, &adam, info);
    }

    // MVNX (v4 with everything, v3 without contacts or accelerations) and BVH, 6 frames.
    const data::Clip c = short_clip(0.1, true, 5);
    data::write_mvnx(out + "/mvnx/v4.mvnx", c);
    data::Clip derived = c;  // the writer leaves out what was derived, not measured
    derived.acc_derived = derived.contacts_derived = true;
    data::MvnxExportOptions v3;
    v3.version = 3;
    data::write_mvnx(out + "/mvnx/v3_no_acc.mvnx", derived, v3);
    runtime::PoseSequence seq;
    seq.fps = c.fps;
    seq.skeleton = c.offsets;
    for (int64_t t = 0; t < c.frames; ++t) {
      TrackerPose p;
      for (int j = 0; j < model::kNumSegments; ++j) {
        const model::Vec3 x = c.pos(t, j);
        const model::Quat q = c.quat(t, j);
        for (int k = 0; k < 3; ++k) p.joint[j].position[k] = x[k];
        for (int k = 0; k < 4; ++k) p.joint[j].rotation[k] = q[k];
      }
      seq.poses.push_back(p);
    }
    runtime::write_bvh(out + "/bvh/walk.bvh", seq);

    // Tracker CSV: a header and 12 frames, the last with a dropped hand.
    std::vector<TrackerFrame> frames = runtime::frames_from_clip(short_clip(0.2, false, 6));
    frames.back().device[1].valid = 0;
    std::string csv = runtime::tracker_csv_header() + "\n";
    for (const TrackerFrame& f : frames) csv += runtime::format_tracker_csv(f) + "\n";
    write_bytes(out + "/tracker_csv/walk.csv", csv);

    // Configs: the shipped ones.
    for (const char* name : {"ci.toml", "quick.toml", "paper.toml"}) fs::copy_file(src + "/configs/" + name, out + "/toml/" + name, fs::copy_options::overwrite_existing);

    // C API streams (fuzz_c_api.cpp's layout): plausible frames at 60 Hz (mode bytes with
    // step 1), the same with the left hand dropped now and then, and the clip's frames as
    // raw doubles.
    std::string walk(1, '\0'), drops(1, '\0'), raw(1, '\0');
    for (int i = 0; i < 40; ++i) {
      walk += char(1 << 5);
      walk += std::string(30, '\0');
      drops += char((1 << 5) | (i % 7 == 3 ? 1 << 2 : 0));
      drops += std::string(30, char(i % 5));
    }
    for (const TrackerFrame& f : frames) {
      raw += char(1 | 0xe);
      double v[31];
      v[0] = f.time;
      for (int k = 0; k < 3; ++k) {
        for (int i = 0; i < 3; ++i) v[1 + 10 * k + i] = f.device[k].position[i], v[8 + 10 * k + i] = f.device[k].acceleration[i];
        for (int i = 0; i < 4; ++i) v[4 + 10 * k + i] = f.device[k].rotation[i];
      }
      raw.append(reinterpret_cast<const char*>(v), sizeof v);
    }
    write_bytes(out + "/c_api/walk.bin", walk);
    write_bytes(out + "/c_api/drops.bin", drops);
    write_bytes(out + "/c_api/raw.bin", raw);
    std::printf("make_corpus: wrote %s\n", out.c_str());
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "make_corpus: %s\n", e.what());
    return 1;
  }
}
