// PyTorch parity of the inference path at full size: tests/fixtures/fmodel_eval_paper.h5 and
// fmodel_eval_shipped.h5 are written by the twin (/usr/bin/python3 tools/fmodel_twin.py
// --eval; PyTorch 1.13, float64) for configs/paper.toml (d 256, 8 heads, 3 layers, ff 1024,
// latent 256, decoders 128 x 29; 23 M parameters) and configs/shipped.toml (d 96, 2 layers,
// ff 192; 2 M), in eval mode: BatchNorm on its running statistics, dropout off (the
// configs' 0.1 is not applied: our forward gets no Rng, so any dropout in eval would
// throw), z = 0, use_contacts as the config, for each B-Model form: paper (both configs'
// own), residual (configs/quick.toml's, whose model is the shipped size) and weights (at
// the shipped size only, see check_config). The weights are not stored: both sides compute
// them from the fixture's seed and each tensor's name (tests/support/formula_weights.h),
// BatchNorm running statistics and the input normalisation included; the raw features are
// normalised by the model. The fixture holds the inputs (float32), the P-Models' outputs
// over the window (float32) and the blended last frame, full body and contacts, per form
// (float64).
//
// Tolerances (max-norm relative error, test::rel_err), from the twin's float64:
//   float64  1e-9: the weights and inputs are the same float32 numbers on both sides, so
//            only summation order differs (measured 1e-15); the float32-stored window
//            outputs carry their own rounding, 6e-8, so they get 1e-6 (measured 5e-8).
//   float32  1e-4: every output passes three transformer stacks in series (UC encoder, L
//            decoder, B encoder: 3 post-norm layers each at the paper's size) and sums of
//            up to 7424 float32 products (the decoders' first conv, d 256 x kernel 29; ff
//            1024, d 256 elsewhere), each rounding at 6e-8 relative. Measured: 4e-7 at
//            worst (printed each run). A real mistake is orders above: BatchNorm on batch
//            statistics gave 1.1 on the last frame, the residual form without its mean
//            term 0.86 (both tried by breaking the code).
// To compare another inference path (e.g. a one-step last-frame API) with the same
// fixtures, add a line to kPaths (f64 false for a float32-only path, as the runtime's).
#include <catch2/catch.hpp>

#include <cstdio>
#include <functional>
#include <map>
#include <memory>
#include <set>
#include <sstream>

#include "model/networks.h"
#include "nn/checkpoint.h"
#include "nn/nn.h"
#include "support/formula_weights.h"
#include "support/helpers.h"
#include "train/config.h"

using namespace diva;
using namespace diva::model;
using nn::DType;
using nn::Tensor;
namespace ops = nn::ops;

using diva::test::rel_err;

namespace {

struct EvalFixture {
  std::string config;
  h5::File file;
  NetOptions net;  // the config's model section
  bool use_contacts = true;
  uint64_t seed = 0;
  int64_t batch = 0;
  std::vector<BlendForm> forms;
};

EvalFixture open_fixture(const std::string& config) {
  const std::string dir = std::string(DIVA_SOURCE_DIR);
  EvalFixture fx{config, h5::File::open_fixture(dir + "/tests/fixtures/fmodel_eval_" + config + ".h5"), {}, true, 0, 0, {}};
  const train::TrainConfig cfg = train::TrainConfig::load(dir + "/configs/" + config + ".toml");
  fx.net = cfg.model.net;
  fx.use_contacts = cfg.model.use_contacts;
  const h5::File& f = fx.file;
  // The fixture describes the config as it is: a changed config needs a new fixture.
  INFO("fixture of configs/" << config << ".toml (rerun /usr/bin/python3 tools/fmodel_twin.py --eval if it changed)");
  REQUIRE(f.attr_string("/", "config") == config);
  CHECK(f.attr_int("/", "frames") == fx.net.frames);
  CHECK(f.attr_int("/", "dim") == fx.net.dim);
  CHECK(f.attr_int("/", "heads") == fx.net.heads);
  CHECK(f.attr_int("/", "layers") == fx.net.layers);
  CHECK(f.attr_int("/", "ff") == fx.net.ff);
  CHECK(f.attr_double("/", "dropout") == fx.net.dropout);
  CHECK(f.attr_int("/", "latent") == fx.net.latent);
  CHECK(f.attr_int("/", "dec_hidden") == fx.net.dec_hidden);
  CHECK(f.attr_int("/", "dec_kernel") == fx.net.dec_kernel);
  CHECK((f.attr_int("/", "norm_first") != 0) == fx.net.norm_first);
  CHECK(f.attr_string("/", "config_blend") == blend_form_name(fx.net.blend));
  CHECK((f.attr_int("/", "use_contacts") != 0) == fx.use_contacts);
  REQUIRE(fx.net.arch == Arch::DivaTrack);
  REQUIRE(fx.net.streams == Streams::Both);
  fx.seed = uint64_t(f.attr_int("/", "seed"));
  fx.batch = f.attr_int("/", "batch");
  std::stringstream forms(f.attr_string("/", "forms"));
  for (std::string s; std::getline(forms, s, ',');) fx.forms.push_back(parse_blend_form(s));
  REQUIRE(fx.forms.size() == 3);
  return fx;
}

// The config's F-Model with the blend form `form` and the formula weights, float32, in eval mode.
std::unique_ptr<FModel> formula_model(const EvalFixture& fx, BlendForm form) {
  NetOptions o = fx.net;
  o.blend = form;
  nn::Rng init(1);
  auto m = std::make_unique<FModel>(o, init);
  test::fill_formula(*m, fx.seed);
  // Each tensor's sum against the twin's, so a formula mismatch is named before any output.
  const std::vector<std::string> names = fx.file.read_strings("weights/names", 1 << 16);
  const std::vector<double> sums = fx.file.read<double>("weights/sums", {int64_t(names.size())});
  std::map<std::string, double> want;
  for (size_t i = 0; i < names.size(); ++i) want[names[i]] = sums[i];
  std::set<std::string> ours;
  for (auto& [name, t] : m->state()) {
    if (name.find("num_batches_tracked") != std::string::npos) continue;
    ours.insert(name);
    auto it = want.find(name);
    if (it == want.end()) {
      CHECK(form == BlendForm::Weights);  // the fixture's sums are the paper form's state
      CHECK(name.rfind("blend.", 0) == 0);
      continue;
    }
    double s = 0;
    const float* v = t.data<float>();  // the model is float32 until the caller converts it
    for (int64_t i = 0; i < t.numel(); ++i) s += v[i];
    INFO("formula tensor " << name << ": sum " << s << ", twin " << it->second);
    CHECK(std::abs(s - it->second) <= 1e-9 * std::max(1.0, std::abs(it->second)));
  }
  if (form != BlendForm::Weights) CHECK(ours.size() == want.size());
  m->eval();
  return m;
}

FModelInputs eval_inputs(const EvalFixture& fx, DType dt) {
  FModelInputs in;
  for (auto [s, p] : {std::pair<std::string, PModelInputs*>{"proj", &in.proj}, {"traj", &in.traj}}) {
    p->x = fx.file.read_tensor("inputs/" + s + "/x", dt, {fx.batch, fx.net.frames, kInputDim});
    p->prev_lower = fx.file.read_tensor("inputs/" + s + "/prev_lower", dt, {fx.batch, fx.net.frames, kLowerDim});
    p->zero_z = true;
    p->use_contacts = fx.use_contacts;
  }
  in.traj_to_proj = fx.file.read_tensor("inputs/traj_to_proj", dt, {fx.batch, 3, 3});
  return in;
}

// What an inference path gives, as the fixture stores it: the blended last frame (B, 207),
// (B, 2) and, where the path computes them, the P-Models' outputs over the window (the
// lower bodies are what the runtime feeds back); undefined ones are not compared.
struct EvalResult {
  Tensor full_last, contact_last;
  std::map<std::string, Tensor> streams;  // "proj/upper", "traj/lower", ...
};

Tensor last_frame(const Tensor& t) {
  const int64_t B = t.size(0), T = t.size(1), C = t.size(2);
  return ops::reshape(ops::slice(t, 1, T - 1, T), {B, C});
}

// An FModelOut as an EvalResult: full and contact over the window or for the last frame
// alone (T = 1), the P-Models' outputs over the window.
EvalResult result_of(const FModelOut& out) {
  EvalResult r{last_frame(out.full), last_frame(out.contact), {}};
  for (auto [s, p] : {std::pair<std::string, const PModelOut*>{"proj", &out.proj}, {"traj", &out.traj}}) {
    r.streams[s + "/upper"] = p->upper;
    r.streams[s + "/lower"] = p->lower;
    r.streams[s + "/contact"] = p->contact;
  }
  return r;
}

struct EvalPath {
  const char* name;
  bool f64;  // runs in float64 too (else float32 only)
  std::function<EvalResult(FModel&, const FModelInputs&)> run;
};
const std::vector<EvalPath> kPaths = {
    // No Rng: eval mode draws nothing (dropout would throw).
    {"FModel::forward", true, [](FModel& m, const FModelInputs& in) { return result_of(m.forward(in, nullptr)); }},
    // The one online step (the runtime's and evaluate_online's), float32 only.
    {"FModel::forward_last_frame", false,
     [](FModel& m, const FModelInputs& in) { return result_of(m.forward_last_frame(in)); }},
    {"FModel::forward_last_frame (two threads)", false,
     [](FModel& m, const FModelInputs& in) { return result_of(m.forward_last_frame(in, true)); }},
};

struct Worst {
  std::map<std::string, double> by_category;
  void add(const std::string& c, double e) { by_category[c] = std::max(by_category[c], e); }
};

void compare(const EvalFixture& fx, BlendForm form, const EvalResult& got, DType dt, Worst& worst) {
  const bool f64 = dt == DType::F64;
  const double tol_last = f64 ? 1e-9 : 1e-4, tol_streams = f64 ? 1e-6 : 1e-4;
  const std::string fname = blend_form_name(form);
  auto cmp = [&](const std::string& what, const Tensor& ours, const std::string& dataset, double tol) {
    const Tensor want = fx.file.read_tensor(dataset, DType::F64);
    REQUIRE(ours.defined());
    REQUIRE(ours.shape() == want.shape());
    const double e = rel_err(ours.to(DType::F64), want);
    worst.add(what, e);
    INFO(what << " (" << dataset << ") rel err " << e << ", tolerance " << tol);
    CHECK(e < tol);
  };
  cmp("last frame full", got.full_last, "last/" + fname + "/full", tol_last);
  cmp("last frame contact", got.contact_last, "last/" + fname + "/contact", tol_last);
  for (const auto& [name, t] : got.streams)
    if (t.defined()) cmp("streams (window)", t, "streams/" + name, tol_streams);
}

// Compares every form of the fixture in each dtype. full_size: one model for the paper and
// residual forms (they hold the same parameters, networks.h: the built paper-form model's
// B-Model is switched to the residual form), and the weights form left to the smaller
// config, where every form is built from its options: three 23 M-parameter models would
// triple the test's time for no path that the smaller size does not run.
void check_config(const std::string& config, const std::vector<DType>& dtypes, bool full_size) {
  const EvalFixture fx = open_fixture(config);
  std::map<DType, Worst> worst;
  std::unique_ptr<FModel> m;
  for (BlendForm form : fx.forms) {
    if (full_size && form == BlendForm::Weights) continue;
    if (full_size && form == BlendForm::Residual) {
      REQUIRE(m->blend->form == BlendForm::Paper);
      m->to(DType::F32);
      m->blend->form = BlendForm::Residual;
    } else {
      m = formula_model(fx, form);  // float32, then each dtype in turn
    }
    for (DType dt : dtypes) {
      m->to(dt);
      const FModelInputs in = eval_inputs(fx, dt);
      for (const EvalPath& path : kPaths) {
        if (dt == DType::F64 && !path.f64) continue;
        INFO("configs/" << config << ".toml, blend " << blend_form_name(form) << ", " << path.name << ", "
                        << nn::dtype_name(dt));
        compare(fx, form, path.run(*m, in), dt, worst[dt]);
      }
    }
  }
  for (DType dt : dtypes) {
    std::printf("eval parity %s %s, max rel err:", config.c_str(), nn::dtype_name(dt));
    for (const auto& [c, e] : worst[dt].by_category) std::printf("  %s %.2e", c.c_str(), e);
    std::printf("\n");
  }
}

}  // namespace

TEST_CASE("eval parity: the paper config's inference path (paper and residual blend) vs the PyTorch twin",
          "[parity][networks][eval]") {
  // float32, the runtime's dtype: float64 at this size would double the test's time.
  check_config("paper", {DType::F32}, true);
}

TEST_CASE("eval parity: the shipped config's inference path (3 blend forms, float32 and float64) vs the PyTorch twin",
          "[parity][networks][eval]") {
  check_config("shipped", {DType::F32, DType::F64}, false);
}
