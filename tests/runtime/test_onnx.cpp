// The ONNX export (`divatrain export`) against diva::Tracker: the same windows through
// ONNX Runtime (the npm package onnxruntime-node under tools/web, run with Node.js) and
// through our runtime, plus Debian's python3-onnx checker on the file. The ONNX Runtime
// case is the hidden test "[.onnxruntime]", which CMake registers as the ctest
// onnx_runtime_equality: without Node.js, the package or python3-onnx it prints
// "SKIPPED: <why>" and ctest reports it skipped (scripts/ci/web.sh installs them).
#include <catch2/catch.hpp>
#include <sys/wait.h>

#include <cstdio>
#include <cstring>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iterator>

#include "model/model_file.h"
#include "model/onnx_export.h"
#include "nn/checkpoint.h"
#include "runtime/motion_io.h"
#include "runtime/runtime_fixtures.h"
#include "support/helpers.h"
#include "train/config.h"
#include "train/onnx_file.h"

using namespace diva;
namespace fs = std::filesystem;
using diva::test::untrained_checkpoint;

namespace {

fs::path tmp_dir() {
  const fs::path d = fs::path(DIVA_BINARY_DIR) / "test_tmp" / "onnx";
  fs::create_directories(d);
  return d;
}

// An untrained model of the ci config, edited, whose BatchNorm statistics and affine
// parameters and input normalisation are random: the untrained defaults (0 and 1) would
// make the folding and the normalisation identities that no mistake could show.
std::string perturbed_checkpoint(const std::string& tag, const std::function<void(train::TrainConfig&)>& edit) {
  train::TrainConfig cfg = train::TrainConfig::from_checkpoint(untrained_checkpoint());
  edit(cfg);
  nn::Rng rng(cfg.train.seed + 17);
  model::FModel m(cfg.model.net, rng);
  auto uniform = [&](nn::Tensor t, double lo, double hi) {
    for (int64_t i = 0; i < t.numel(); ++i) t.set(i, rng.uniform(lo, hi));
  };
  for (auto& [name, t] : m.state()) {
    if (name.find(".bn.") == std::string::npos) continue;
    if (name.size() > 12 && name.compare(name.size() - 12, 12, "running_mean") == 0) uniform(t, -0.5, 0.5);
    if (name.size() > 11 && name.compare(name.size() - 11, 11, "running_var") == 0) uniform(t, 0.3, 2.0);
    if (name.size() > 6 && name.compare(name.size() - 6, 6, "weight") == 0) uniform(t, 0.5, 1.5);
    if (name.size() > 4 && name.compare(name.size() - 4, 4, "bias") == 0) uniform(t, -0.3, 0.3);
  }
  nn::Tensor mean = nn::Tensor::zeros({model::kInputDim}), sd = nn::Tensor::zeros({model::kInputDim});
  uniform(mean, -0.5, 0.5);
  uniform(sd, 0.5, 2.0);
  nn::Tensor mean2 = mean.clone(), sd2 = sd.clone();
  uniform(mean2, -0.5, 0.5);
  m.set_normalization(mean, sd, mean2, sd2);
  m.eval();
  const std::string path = (tmp_dir() / ("perturbed_" + tag + ".h5")).string();
  nn::CheckpointInfo info;
  info.config = cfg.to_toml();
  info.step = 1;
  nn::save_checkpoint(path, m, nullptr, info, [](h5::File& f) { model::write_training_meta(f, 60); });
  return path;
}

// The network windows of every tick of the runtime clip (with the lower-body feedback).
std::vector<NetworkWindow> tracker_windows(const std::string& checkpoint, int max_windows) {
  TrackerOptions opt;
  opt.keep_window = true;
  opt.threads = 1;
  Tracker tr = Tracker::from_file(checkpoint, opt);
  std::vector<NetworkWindow> out;
  for (const TrackerFrame& f : runtime::frames_from_clip(test::runtime_clip())) {
    const TrackerPose& p = tr.push(f);
    REQUIRE(tr.last_window() != nullptr);
    if (p.ticks == 1 && tr.last_window()->time == p.time) out.push_back(*tr.last_window());
    if (int(out.size()) == max_windows) break;
  }
  return out;
}

std::vector<float> read_f32(const fs::path& p) {
  std::ifstream f(p, std::ios::binary);
  const std::string b((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
  std::vector<float> v(b.size() / 4);
  for (size_t i = 0; i < v.size(); ++i) {
    uint32_t u = 0;
    for (int k = 0; k < 4; ++k) u |= uint32_t(uint8_t(b[i * 4 + size_t(k)])) << (8 * k);
    std::memcpy(&v[i], &u, 4);
  }
  return v;
}

// Runs a shell command; its exit status and what it printed (stdout and stderr).
std::pair<int, std::string> shell(const std::string& cmd) {
  std::string out;
  FILE* p = popen((cmd + " 2>&1").c_str(), "r");
  if (!p) return {-1, "popen failed"};
  char buf[512];
  while (fgets(buf, sizeof buf, p)) out += buf;
  const int st = pclose(p);
  return {WIFEXITED(st) ? WEXITSTATUS(st) : -1, out};
}

// Why the ONNX Runtime comparison cannot run here; empty when it can.
std::string missing_tools(std::string& node) {
  const char* env = std::getenv("DIVA_NODE");
  node = env && *env ? env : "node";
  if (shell(node + " --version").first != 0) return "Node.js not found (" + node + "; set DIVA_NODE)";
  if (!fs::exists(fs::path(DIVA_SOURCE_DIR) / "tools/web/node_modules/onnxruntime-node"))
    return "npm package onnxruntime-node missing (tools/web/install.sh installs it)";
  if (shell("/usr/bin/python3 -c 'import onnx'").first != 0) return "python3-onnx missing (apt-get install python3-onnx)";
  return "";
}

struct Errors {
  double full = 0, contact = 0, lower = 0;  // max |ORT - ours| per output group
};

// Each window's outputs from ONNX Runtime (flattened as runtime::window_outputs) against ours.
Errors compare(const std::vector<float>& ort, const std::vector<NetworkWindow>& windows) {
  Errors e;
  const size_t per = runtime::window_outputs(windows[0]).size();
  REQUIRE(ort.size() == per * windows.size());
  for (size_t w = 0; w < windows.size(); ++w) {
    const std::vector<float> ours = runtime::window_outputs(windows[w]);
    for (size_t i = 0; i < per; ++i) {
      double d = std::abs(double(ort[w * per + i]) - double(ours[i]));
      if (!std::isfinite(d)) {
        FAIL_CHECK("window " << w << ", output value " << i << ": ONNX Runtime " << ort[w * per + i] << ", ours "
                             << ours[i]);
        d = 1e30;
      }
      double& slot = i < size_t(NetworkWindow::kFull) ? e.full : i < size_t(NetworkWindow::kFull + 2) ? e.contact : e.lower;
      slot = std::max(slot, d);
    }
  }
  return e;
}

}  // namespace

TEST_CASE("ONNX export: the baseline is refused, the file is deterministic, bad paths are named", "[onnx]") {
  model::LoadedFModel lm = model::load_fmodel(untrained_checkpoint());
  const model::OnnxExport a = model::export_onnx(*lm.model), b = model::export_onnx(*lm.model);
  CHECK(a.bytes == b.bytes);
  CHECK(a.nodes > 100);
  // The baseline architecture has no L- or B-Model: refused, as diva::Tracker refuses it.
  train::TrainConfig cfg = train::TrainConfig::from_checkpoint(untrained_checkpoint());
  cfg.model.net.arch = model::Arch::AvatarPoser;
  nn::Rng rng(1);
  model::FModel baseline(cfg.model.net, rng);
  CHECK_THAT(test::error_of([&] { model::export_onnx(baseline); }), Catch::Contains("is a baseline (model.arch = avatarposer)"));
  // A single stream (Table 5) has no B-Model: refused too.
  cfg.model.net.arch = model::Arch::DivaTrack;
  cfg.model.net.streams = model::Streams::Proj;
  model::FModel single(cfg.model.net, rng);
  CHECK_THAT(test::error_of([&] { model::export_onnx(single); }), Catch::Contains("one stream (model.streams = proj)"));
  CHECK_THAT(test::error_of([&] { train::export_onnx_file(untrained_checkpoint(), "/nonexistent/dir/m.onnx"); }),
             Catch::Contains("/nonexistent/dir/m.onnx"));
  // The metadata carries the model's frame rate (the checkpoint's training rate, issue 13):
  // an entry "diva.fps" -> "60", as protobuf writes a StringStringEntryProto's value
  // (field 2, length-delimited: 0x12, length, bytes) right after its key.
  const fs::path onnx = tmp_dir() / "fps.onnx";
  train::export_onnx_file(untrained_checkpoint(), onnx.string());
  std::ifstream in(onnx, std::ios::binary);
  const std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  CHECK(model::load_fmodel(untrained_checkpoint()).fps == 60.0);
  CHECK(bytes.find(std::string("diva.fps") + '\x12' + '\x02' + "60") != std::string::npos);
}

TEST_CASE("Tracker::last_window: the windows the export takes, kept only when asked", "[onnx]") {
  Tracker plain = Tracker::from_file(untrained_checkpoint());
  const std::vector<TrackerFrame> frames = runtime::frames_from_clip(test::runtime_clip());
  plain.push(frames[0]);
  CHECK(plain.last_window() == nullptr);
  const std::vector<NetworkWindow> w = tracker_windows(untrained_checkpoint(), 40);
  REQUIRE(w.size() == 40);
  // The feedback: each window's prev_lower is the previous window's lower body
  // re-expressed (not zero) once the history runs, and zero at the protocol's first window.
  double prev = 0;
  for (float v : w[35].prev_lower_proj[0]) prev += std::abs(v);
  CHECK(prev > 0);
  // The outputs the tracker reconstructed its pose from: finite, probabilities in (0, 1).
  for (const NetworkWindow& x : w) {
    CHECK(x.contact[0] > 0);
    CHECK(x.contact[0] < 1);
  }
  const fs::path dir = tmp_dir() / "case_written";
  runtime::write_network_windows(dir.string(), w);
  CHECK(read_f32(dir / "inputs.f32").size() == w.size() * runtime::window_inputs(w[0]).size());
  CHECK(read_f32(dir / "outputs.f32") == [&] {
    std::vector<float> all;
    for (const NetworkWindow& x : w) {
      const std::vector<float> o = runtime::window_outputs(x);
      all.insert(all.end(), o.begin(), o.end());
    }
    return all;
  }());
  std::vector<NetworkWindow> sampled = {w[0]};
  sampled[0].sampled_z = true;
  CHECK_THAT(test::error_of([&] { runtime::write_network_windows(dir.string(), sampled); }), Catch::Contains("z = 0"));
}

// Tolerance: float32 through two implementations that sum in different orders (our
// packed GEMMs and double-accumulated last-frame decoder against ORT's MLAS kernels, our
// BatchNorm after the conv against its folded weights) through the transformer stacks
// of both streams and the B-Model; both take the same window inputs, so the feedback loop
// cannot amplify a difference. Measured: at most 1.7e-6 over the ci variants and the
// shipped model (the printed lines). 5e-5 is 30 times that, and 0.05 mm on positions: a
// LayerNorm epsilon of 1e-2 instead of 1e-5 already shows as 3e-3.
TEST_CASE("ONNX export equals diva::Tracker under ONNX Runtime", "[.][onnxruntime]") {
  std::string node;
  const std::string why = missing_tools(node);
  if (!why.empty()) {
    std::printf("SKIPPED: %s\n", why.c_str());
    return;
  }
  const double tol = 5e-5;
  struct Case {
    std::string name, checkpoint;
  };
  std::vector<Case> cases = {
      {"ci (post-norm, BatchNorm and normalisation random)", perturbed_checkpoint("post", [](train::TrainConfig&) {})},
      {"ci, residual B-Model", perturbed_checkpoint("residual", [](train::TrainConfig& c) { c.model.net.blend = model::BlendForm::Residual; })},
      {"ci, weights B-Model", perturbed_checkpoint("weights", [](train::TrainConfig& c) { c.model.net.blend = model::BlendForm::Weights; })},
      {"ci, pre-norm", perturbed_checkpoint("prenorm", [](train::TrainConfig& c) { c.model.net.norm_first = true; })},
      {"ci, no contacts in the condition", perturbed_checkpoint("nocontacts", [](train::TrainConfig& c) { c.model.use_contacts = false; })},
  };
  const fs::path shipped = fs::path(DIVA_SOURCE_DIR) / "models/divatrack.h5";
  if (fs::exists(shipped)) cases.push_back({"shipped model (trained)", shipped.string()});
  for (const Case& c : cases) {
    INFO(c.name);
    const fs::path dir = tmp_dir() / ("ort_" + std::to_string(&c - cases.data()));
    fs::remove_all(dir);
    const std::vector<NetworkWindow> windows = tracker_windows(c.checkpoint, 60);
    REQUIRE(windows.size() == 60);
    runtime::write_network_windows(dir.string(), windows);
    const std::string onnx = (dir / "model.onnx").string();
    const train::OnnxFileSummary s = train::export_onnx_file(c.checkpoint, onnx);
    const auto check = shell("/usr/bin/python3 " + std::string(DIVA_SOURCE_DIR) + "/tools/onnx_check.py " + onnx);
    INFO(check.second);
    REQUIRE(check.first == 0);
    const auto run = shell(node + " " + std::string(DIVA_SOURCE_DIR) + "/tools/web/onnx_run.mjs " + onnx + " " +
                           dir.string());
    INFO(run.second);
    REQUIRE(run.first == 0);
    const Errors one = compare(read_f32(dir / "outputs_b1.f32"), windows);
    const Errors batched = compare(read_f32(dir / "outputs_batched.f32"), windows);
    std::printf("onnxruntime vs diva::Tracker, %s: %zu windows, %.1f kB, %ld nodes; max |diff| full %.2e, contact "
                "%.2e, lower %.2e (batch 1), %.2e %.2e %.2e (batch %zu)\n",
                c.name.c_str(), windows.size(), double(s.bytes) / 1e3, long(s.nodes), one.full, one.contact, one.lower,
                batched.full, batched.contact, batched.lower, windows.size());
    CHECK(one.full < tol);
    CHECK(one.contact < tol);
    CHECK(one.lower < tol);
    CHECK(batched.full < tol);
    CHECK(batched.contact < tol);
    CHECK(batched.lower < tol);
  }
}
