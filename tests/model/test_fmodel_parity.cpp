// PyTorch parity of the whole F-Model and the loss of Eq. 1: tests/fixtures/fmodel_tiny.h5 is
// written by tools/fmodel_twin.py, an independent PyTorch 1.13 implementation of the
// documented architecture, at a tiny size in float64. With its weights, inputs and noise
// (eps, the previous-lower-body keep mask, the contact flips) our forward, every loss term,
// the total, every parameter gradient, the input gradients and the BatchNorm running
// statistics after the call must agree to 1e-5 relative (max-norm) in float64 and 1e-4 in
// float32.
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>
#include <set>

#include "model/loss.h"
#include "model/networks.h"
#include "nn/checkpoint.h"
#include "nn/nn.h"
#include "support/helpers.h"

using namespace diva;
using namespace diva::model;
using nn::DType;
using nn::Tensor;
namespace ops = nn::ops;

using diva::test::rel_err;

namespace {

std::string fixture_path() { return std::string(DIVA_SOURCE_DIR) + "/tests/fixtures/fmodel_tiny.h5"; }

NetOptions options_of(const h5::File& f) {
  NetOptions o;
  o.frames = f.attr_int("/", "frames");
  o.dim = f.attr_int("/", "dim");
  o.heads = f.attr_int("/", "heads");
  o.layers = f.attr_int("/", "layers");
  o.ff = f.attr_int("/", "ff");
  o.dropout = f.attr_double("/", "dropout");
  o.latent = f.attr_int("/", "latent");
  o.dec_hidden = f.attr_int("/", "dec_hidden");
  o.dec_kernel = f.attr_int("/", "dec_kernel");
  o.norm_first = f.attr_int("/", "norm_first") != 0;
  return o;
}

// The largest error seen in each category, for the summary line.
struct Worst {
  std::map<std::string, double> by_category;
  void add(const std::string& category, double e) {
    double& w = by_category[category];
    w = std::max(w, e);
  }
};

void check_parity(DType dt, double tol, Worst& worst) {
  h5::File f = h5::File::open_fixture(fixture_path());
  const NetOptions o = options_of(f);
  REQUIRE(o.dropout == 0.0);  // the twin's dropout masks cannot be shared; the fixture has none
  nn::Rng init(1);
  FModel m(o, init);
  m.to(DType::F64);
  nn::read_state(f, "params", m);  // strict: every name and shape must match the twin's
  m.to(dt);
  m.train();
  m.zero_grad();

  auto rd = [&](const std::string& name) { return f.read_tensor(name, dt); };
  FModelInputs in;
  for (auto [s, p] : {std::pair<std::string, PModelInputs*>{"proj", &in.proj}, {"traj", &in.traj}}) {
    p->x = rd("inputs/" + s + "/x");
    p->x.set_requires_grad(true);
    p->prev_lower = rd("inputs/" + s + "/prev_lower");
    p->gt_lower = rd("inputs/" + s + "/gt_lower");
    p->gt_upper = rd("inputs/" + s + "/gt_upper");
    p->gt_contact = rd("inputs/" + s + "/gt_contact");
    // The paper's training conditioning (§3.5), our defaults and the twin's.
    p->upper_source = ConditionSource::Predicted;
    p->contact_source = ConditionSource::GroundTruth;
    p->noise.eps = rd("noise/" + s + "/eps");
    p->noise.prev_keep = rd("noise/" + s + "/prev_keep");
    p->noise.prev_drop = f.attr_double("/", "prev_drop");
    p->noise.flip = rd("noise/" + s + "/flip");
  }
  in.traj_to_proj = rd("inputs/traj_to_proj");
  LossTargets t;
  t.upper_proj = rd("targets/upper_proj");
  t.lower_proj = rd("targets/lower_proj");
  t.upper_traj = rd("targets/upper_traj");
  t.lower_traj = rd("targets/lower_traj");
  t.contact = rd("targets/contact");
  t.offsets = rd("targets/offsets");
  LossWeights w;
  w.pose = f.attr_double("/", "w_pose");
  w.vel = f.attr_double("/", "w_vel");
  w.contact = f.attr_double("/", "w_contact");
  w.consist = f.attr_double("/", "w_consist");
  w.kl = f.attr_double("/", "w_kl");

  nn::Rng rng(2);  // unused: dropout is 0, but the training path may ask for an Rng
  FModelOut out = m.forward(in, &rng);
  INFO("dtype " << nn::dtype_name(dt));

  auto cmp = [&](const std::string& category, const std::string& what, const Tensor& got, const Tensor& want) {
    const double e = rel_err(got, want);
    worst.add(category, e);
    INFO(what << " rel err " << e);
    CHECK(e < tol);
  };
  for (auto [s, p] : {std::pair<std::string, PModelOut*>{"proj", &out.proj}, {"traj", &out.traj}}) {
    cmp("outputs", s + " upper", p->upper, rd("outputs/" + s + "/upper"));
    cmp("outputs", s + " lower", p->lower, rd("outputs/" + s + "/lower"));
    cmp("outputs", s + " contact", p->contact, rd("outputs/" + s + "/contact"));
    cmp("outputs", s + " mu", p->mu, rd("outputs/" + s + "/mu"));
    cmp("outputs", s + " logvar", p->logvar, rd("outputs/" + s + "/logvar"));
  }
  cmp("outputs", "blended full", out.full, rd("outputs/full"));
  cmp("outputs", "blended contact", out.contact, rd("outputs/contact"));

  LossTerms L = fmodel_loss(out, t, w);
  REQUIRE(L.terms.size() == 16);
  std::set<std::string> stored;
  for (const std::string& d : f.datasets("loss")) stored.insert(d);
  REQUIRE(stored.size() == 18);  // 16 terms, total, total_paper
  double total_paper = 0;
  const LossWeights paper;
  for (const auto& [name, v] : L.terms) {
    REQUIRE(stored.count(name));
    cmp("loss terms", "loss " + name, v, f.read_tensor("loss/" + name, DType::F64).to(dt));
    const double wt = name.rfind("vel_", 0) == 0 ? paper.vel : name.rfind("contact_", 0) == 0 ? paper.contact
                      : name == "consist" ? paper.consist : name.rfind("kl_", 0) == 0 ? paper.kl : paper.pose;
    total_paper += wt * v.item();
  }
  cmp("total", "total", L.total, rd("loss/total"));
  const double want_paper = f.read_tensor("loss/total_paper", DType::F64).item();
  worst.add("total", std::abs(total_paper - want_paper) / std::abs(want_paper));
  CHECK(std::abs(total_paper - want_paper) < tol * std::abs(want_paper));

  nn::backward(L.total);
  size_t n_grads = 0;
  auto max_abs = [](const Tensor& a) {
    double m = 0;
    for (int64_t i = 0; i < a.numel(); ++i) m = std::max(m, std::abs(a.get(i)));
    return m;
  };
  for (auto& [pname, p] : m.named_parameters()) {
    INFO("parameter " << pname);
    REQUIRE(p.grad().defined());
    const Tensor want = rd("grads/" + diva::nn::name_to_path(pname));
    const std::string bias_before_bn = "_dec.conv1.bias";
    if (pname.size() > bias_before_bn.size() &&
        pname.compare(pname.size() - bias_before_bn.size(), bias_before_bn.size(), bias_before_bn) == 0) {
      // A decoder's first conv feeds a training-mode BatchNorm, whose batch mean cancels
      // the bias: its exact gradient is zero and both sides hold rounding noise (1e-17 in
      // PyTorch's float64), so a relative error means nothing. Both must be zero on the
      // scale of the same conv's weight gradient.
      const std::string wname = pname.substr(0, pname.size() - 4) + "weight";
      const double scale = max_abs(f.read_tensor("grads/" + diva::nn::name_to_path(wname), DType::F64));
      const double e = std::max(max_abs(p.grad()), max_abs(want)) / scale;
      worst.add("zero grads (conv bias before BatchNorm, vs weight grad)", e);
      INFO("|grad| / max |grad " << wname << "| = " << e);
      CHECK(e < tol);
    } else {
      cmp("parameter grads", "grad " + pname, p.grad(), want);
    }
    ++n_grads;
  }
  CHECK(n_grads == f.datasets("grads").size());
  cmp("input grads", "d total / d proj x", in.proj.x.grad(), rd("grad_inputs/proj/x"));
  cmp("input grads", "d total / d traj x", in.traj.x.grad(), rd("grad_inputs/traj/x"));
  for (auto& [bname, b] : m.named_buffers())
    cmp("buffers after", "buffer " + bname, b, rd("after/" + diva::nn::name_to_path(bname)));
}

}  // namespace

TEST_CASE("parity: F-Model outputs, every Eq. 1 term and every gradient vs the PyTorch twin",
          "[parity][networks][loss]") {
  for (auto [dt, tol] : {std::pair{DType::F64, 1e-5}, std::pair{DType::F32, 1e-4}}) {
    Worst worst;
    check_parity(dt, tol, worst);
    std::printf("fmodel parity %s (tolerance %.0e), max rel err:", nn::dtype_name(dt), tol);
    for (const auto& [c, e] : worst.by_category) std::printf("  %s %.2e", c.c_str(), e);
    std::printf("\n");
  }
}
