// PyTorch parity of the runtime path: diva::Tracker with the shipped config's F-Model
// (configs/shipped.toml) in each B-Model form (paper: the config's; residual: that of
// configs/quick.toml, whose model has the shipped one's size; weights), weights from the
// seeded formula of tests/support/formula_weights.h in a checkpoint image, pushed a
// generated clip with keep_window; at three ticks its NetworkWindow (the inputs it built:
// raw features in R_proj and R_traj, the fed-back lower bodies, R_traj -> R_proj; and the
// outputs: the newest frame's body and contacts, both P-Models' lower bodies) is compared
// with the twin (tools/fmodel_twin.py) run on those same inputs in float64, eval mode, z = 0.
// The forms share the P-Models' weights, so their windows' inputs are the same.
//
// The fixture tests/fixtures/tracker_eval_shipped.h5 holds the clip's frames as pushed
// (stored, so a change to the synthetic generator does not touch this test), the windows'
// inputs and the twin's outputs. It is made in two steps:
//   build/test_runtime "[.tracker_windows]"     # the frames and the Tracker's window inputs
//       -> build/test_tmp/tracker_windows_shipped.h5
//   /usr/bin/python3 tools/fmodel_twin.py --tracker build/test_tmp/tracker_windows_shipped.h5
//       -> tests/fixtures/tracker_eval_shipped.h5 (the same plus the twin's outputs)
// A change to what the Tracker feeds the network (features, feedback, frames) fails the
// input comparison below and needs both steps again; a change to the network's numbers
// fails the output comparison.
//
// Tolerances (max-norm relative): the inputs 1e-5, as the Tracker builds them in float64
// and stores float32 (the fed-back lower bodies are float32 network outputs, so a
// different kernel table may move them by a few 1e-7; measured 0 where the fixture was
// made); the outputs 1e-4, the float32 bound of tests/model/test_fmodel_eval_parity.cpp
// (measured: 6e-7). The residual form's last frame without the streams' mean (the
// Tracker's own addition broken on purpose) gave 0.87, its decoders' BatchNorm without
// the running mean 0.45.
#include <catch2/catch.hpp>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <functional>
#include <tuple>

#include "model/networks.h"
#include "nn/checkpoint.h"
#include "runtime/motion_io.h"
#include "runtime/runtime_fixtures.h"
#include "support/formula_weights.h"
#include "support/helpers.h"
#include "train/config.h"
#include "model/model_file.h"

using namespace diva;
namespace fs = std::filesystem;

namespace {

constexpr uint64_t kSeed = 1703;
// The pushes (0-based) whose windows are compared: the first after start-up (the 30th
// frame: no kWarmingUp, the feedback restarts from zero) and two later ones with fed-back
// lower bodies.
const std::vector<int> kPushes = {29, 37, 45};
constexpr int kFrameValues = 1 + kTrackerDevices * 10;  // time, then per device p 3, q 4, a 3

const std::vector<model::BlendForm> kForms = {model::BlendForm::Paper, model::BlendForm::Residual,
                                             model::BlendForm::Weights};

// The shipped config's F-Model in blend form `form` with the formula weights, as a
// checkpoint image (bytes).
std::string formula_checkpoint_image(model::BlendForm form) {
  train::TrainConfig cfg = train::TrainConfig::load(std::string(DIVA_SOURCE_DIR) + "/configs/shipped.toml");
  cfg.model.net.blend = form;
  nn::Rng init(1);
  model::FModel m(cfg.model.net, init);
  test::fill_formula(m, kSeed);
  m.eval();
  const fs::path dir = fs::path(DIVA_BINARY_DIR) / "test_tmp";
  fs::create_directories(dir);
  const std::string path = (dir / "tracker_formula_shipped.h5").string();
  nn::CheckpointInfo info;
  info.config = cfg.to_toml();
  info.step = 1;
  nn::save_checkpoint(path, m, nullptr, info, [](h5::File& f) { model::write_training_meta(f, 60); });
  std::ifstream in(path, std::ios::binary);
  std::string image(size_t(fs::file_size(path)), '\0');
  in.read(image.data(), std::streamsize(image.size()));
  REQUIRE(in.gcount() == std::streamsize(image.size()));
  return image;
}

// The windows of the pushes in kPushes.
std::vector<NetworkWindow> tracker_windows(const std::vector<TrackerFrame>& frames, model::BlendForm form) {
  const std::string image = formula_checkpoint_image(form);
  TrackerOptions opt;
  opt.keep_window = true;
  opt.threads = 1;
  Tracker tr = Tracker::from_memory(image.data(), image.size(), opt, "formula weights (shipped config)");
  REQUIRE(tr.info().step == 1);
  std::vector<NetworkWindow> out;
  for (int i = 0; i <= kPushes.back(); ++i) {
    const TrackerPose& p = tr.push(frames.at(size_t(i)));
    if (std::find(kPushes.begin(), kPushes.end(), i) == kPushes.end()) continue;
    INFO("push " << i);
    REQUIRE(p.ticks == 1);
    REQUIRE((p.status & kWarmingUp) == 0);
    REQUIRE(tr.last_window() != nullptr);
    REQUIRE(tr.last_window()->time == p.time);
    REQUIRE(!tr.last_window()->sampled_z);
    out.push_back(*tr.last_window());
  }
  return out;
}

std::vector<double> pack_frames(const std::vector<TrackerFrame>& frames) {
  std::vector<double> v;
  for (const TrackerFrame& f : frames) {
    v.push_back(f.time);
    for (const DeviceSample& d : f.device) {
      REQUIRE(d.valid == 1);
      v.insert(v.end(), d.position, d.position + 3);
      v.insert(v.end(), d.rotation, d.rotation + 4);
      v.insert(v.end(), d.acceleration, d.acceleration + 3);
    }
  }
  return v;
}

std::vector<TrackerFrame> unpack_frames(const std::vector<double>& v) {
  std::vector<TrackerFrame> frames(v.size() / kFrameValues);
  for (size_t i = 0; i < frames.size(); ++i) {
    const double* p = v.data() + i * kFrameValues;
    frames[i].time = *p++;
    for (DeviceSample& d : frames[i].device) {
      std::copy(p, p + 3, d.position);
      std::copy(p + 3, p + 7, d.rotation);
      std::copy(p + 7, p + 10, d.acceleration);
      p += 10;
    }
  }
  return frames;
}

// A field of every window as one (W, ...) float32 array.
template <size_t N>
std::vector<float> gather(const std::vector<NetworkWindow>& ws, float (NetworkWindow::*field)[N]) {
  std::vector<float> v;
  for (const NetworkWindow& w : ws) v.insert(v.end(), w.*field, w.*field + N);
  return v;
}
template <size_t N, size_t M>
std::vector<float> gather(const std::vector<NetworkWindow>& ws, float (NetworkWindow::*field)[N][M]) {
  std::vector<float> v;
  for (const NetworkWindow& w : ws) v.insert(v.end(), &(w.*field)[0][0], &(w.*field)[0][0] + N * M);
  return v;
}

struct Field {
  const char* name;
  std::function<std::vector<float>(const std::vector<NetworkWindow>&)> get;
  h5::Dims dims;  // per window
};

const std::vector<Field>& input_fields() {
  using W = NetworkWindow;
  static const std::vector<Field> f = {
      {"x_proj", [](const auto& ws) { return gather(ws, &W::x_proj); }, {W::kFrames, W::kFeatures}},
      {"x_traj", [](const auto& ws) { return gather(ws, &W::x_traj); }, {W::kFrames, W::kFeatures}},
      {"prev_lower_proj", [](const auto& ws) { return gather(ws, &W::prev_lower_proj); }, {W::kFrames, W::kLower}},
      {"prev_lower_traj", [](const auto& ws) { return gather(ws, &W::prev_lower_traj); }, {W::kFrames, W::kLower}},
      {"traj_to_proj", [](const auto& ws) { return gather(ws, &W::traj_to_proj); }, {3, 3}},
  };
  return f;
}

// The outputs; full and contact differ by form (outputs/<form>/...), the P-Models' lower
// bodies do not (outputs/...).
const std::vector<Field>& output_fields() {
  using W = NetworkWindow;
  static const std::vector<Field> f = {
      {"full", [](const auto& ws) { return gather(ws, &W::full); }, {W::kFull}},
      {"contact", [](const auto& ws) { return gather(ws, &W::contact); }, {2}},
      {"lower_proj", [](const auto& ws) { return gather(ws, &W::lower_proj); }, {W::kFrames, W::kLower}},
      {"lower_traj", [](const auto& ws) { return gather(ws, &W::lower_traj); }, {W::kFrames, W::kLower}},
  };
  return f;
}

bool per_form(const Field& f) { return std::string(f.name) == "full" || std::string(f.name) == "contact"; }

h5::Dims with_windows(int64_t W, const h5::Dims& d) {
  h5::Dims out{W};
  out.insert(out.end(), d.begin(), d.end());
  return out;
}

double rel_err(const std::vector<float>& ours, const std::vector<double>& want) {
  REQUIRE(ours.size() == want.size());
  double num = 0, den = 0;
  for (size_t i = 0; i < ours.size(); ++i) {
    num = std::max(num, std::abs(double(ours[i]) - want[i]));
    den = std::max(den, std::abs(want[i]));
  }
  return den > 0 ? num / den : num;
}

}  // namespace

TEST_CASE("runtime: the Tracker's network windows vs the PyTorch twin on the same inputs (shipped config, 3 blend forms)",
          "[runtime][parity]") {
  const h5::File f = h5::File::open_fixture(std::string(DIVA_SOURCE_DIR) + "/tests/fixtures/tracker_eval_shipped.h5");
  REQUIRE(uint64_t(f.attr_int("/", "seed")) == kSeed);
  REQUIRE(f.attr_ints("/", "pushes") == std::vector<int64_t>(kPushes.begin(), kPushes.end()));
  const std::vector<TrackerFrame> frames = unpack_frames(f.read<double>("frames", {kPushes.back() + 1, kFrameValues}));
  for (model::BlendForm form : kForms) {
    const std::string fname = model::blend_form_name(form);
    const std::vector<NetworkWindow> ws = tracker_windows(frames, form);
    const int64_t W = int64_t(ws.size());
    std::printf("tracker twin parity (shipped config, blend %s, %d windows), max rel err:", fname.c_str(), int(W));
    for (const auto& [fields, group, tol] : {std::tuple{&input_fields(), "inputs", 1e-5}, {&output_fields(), "outputs", 1e-4}}) {
      for (const Field& fd : *fields) {
        const std::string name = std::string(group) + "/" + (per_form(fd) ? fname + "/" : "") + fd.name;
        const double e = rel_err(fd.get(ws), f.read<double>(name, with_windows(W, fd.dims)));
        std::printf("  %s %.2e", fd.name, e);
        INFO("blend " << fname << ": " << name << " rel err " << e << ", tolerance " << tol
                      << (std::string(group) == "inputs" ? " (the Tracker's inputs changed: remake the fixture, see the top of this file)" : ""));
        CHECK(e < tol);
      }
    }
    std::printf("\n");
  }
}

// The first step of the fixture's generation (see the top of this file); hidden.
TEST_CASE("runtime: write the Tracker's window inputs (step 1 of the fixture)", "[.tracker_windows]") {
  std::vector<TrackerFrame> frames = runtime::frames_from_clip(test::runtime_clip());
  REQUIRE(frames.size() > size_t(kPushes.back()));
  frames.resize(size_t(kPushes.back()) + 1);
  const std::vector<NetworkWindow> ws = tracker_windows(frames, kForms[0]);
  for (size_t k = 1; k < kForms.size(); ++k) {  // the forms' windows have the same inputs
    const std::vector<NetworkWindow> other = tracker_windows(frames, kForms[k]);
    for (const Field& fd : input_fields()) CHECK(fd.get(other) == fd.get(ws));
  }
  const int64_t W = int64_t(ws.size());
  const std::string path = (fs::path(DIVA_BINARY_DIR) / "test_tmp" / "tracker_windows_shipped.h5").string();
  h5::File out = h5::File::create(path);
  out.set_attr("/", "seed", int64_t(kSeed));
  out.set_attr("/", "pushes", std::vector<int64_t>(kPushes.begin(), kPushes.end()));
  const std::vector<double> packed = pack_frames(frames);
  out.write("frames", packed.data(), {int64_t(frames.size()), kFrameValues});
  out.create_group("inputs");
  for (const Field& fd : input_fields()) out.write(std::string("inputs/") + fd.name, fd.get(ws).data(), with_windows(W, fd.dims));
  out.close();
  std::printf("wrote %s (%d frames, %d windows)\n", path.c_str(), int(frames.size()), int(W));
}
