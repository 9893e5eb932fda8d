// What the B-Model forms can learn (§3.7, issue 14): fed the ground-truth streams, the
// weights form gives the ground truth (the paper's form does not, even after a fit); and
// when one stream is right and the other wrong, frame by frame as its input says, the
// weights form learns to take the right one.
#include <catch2/catch.hpp>

#include <cmath>

#include "data/synth.h"
#include "data/windows.h"
#include "model/networks.h"
#include "nn/nn.h"
#include "support/helpers.h"

using namespace diva;
using namespace diva::model;
using nn::Tensor;
namespace ops = nn::ops;

namespace {

NetOptions small(BlendForm form) {
  NetOptions o;
  o.dim = 16;
  o.heads = 2;
  o.layers = 1;
  o.ff = 32;
  o.dropout = 0.0;
  o.dec_hidden = 16;
  o.dec_kernel = 5;
  o.blend = form;
  return o;
}

// Real windows (generated walking, side steps and a squat): inputs, and both streams' ground
// truth as P-Model outputs (pose | contacts), the R_traj one re-expressed in R_proj.
struct Windows {
  Tensor x, p_proj, p_traj, gt_full, gt_contact;
};

const Windows& windows() {
  static const Windows w = [] {
    nn::Rng rng(3);
    data::GenClipOptions go;
    go.seconds = 6;
    std::vector<data::Clip> clips = {data::generate_clip(data::sample_subject("s01", rng),
                                                         {data::Category::Walk, data::Category::SideStep,
                                                          data::Category::Squat},
                                                         4, go, "blend")};
    data::WindowDataset ds(clips);
    const data::NormStats ns = ds.compute_stats(500, 1);
    std::vector<int64_t> idx;
    for (int64_t i = 0; i < 12; ++i) idx.push_back(i * (ds.size() / 12));
    data::Batch b;
    ds.fill(idx.data(), int64_t(idx.size()), b);
    Windows r;
    r.gt_full = b.y_proj;
    r.gt_contact = b.contacts;
    r.p_proj = ops::concat({b.y_proj, b.contacts}, 2);
    r.p_traj = rotate_pose(ops::concat({b.y_traj, b.contacts}, 2), b.traj_to_proj);
    ns.apply(b);
    r.x = b.x_proj;
    return r;
  }();
  return w;
}

// Adam on the B-Model's L1 error of the full body and the contacts; returns the mean
// absolute error of the full body (eval mode) after `steps`.
double fit(BModel& m, const Tensor& x, const Tensor& pp, const Tensor& pt, const Tensor& full, const Tensor& contact,
           int steps, double lr) {
  nn::AdamOptions ao;
  ao.lr = lr;
  nn::Adam adam(m.named_parameters(), ao);
  m.train();
  for (int s = 0; s < steps; ++s) {
    adam.zero_grad();
    BModel::Out o = m.forward(x, pp, pt, nullptr);
    nn::backward(ops::add(ops::l1_loss(o.full, full), ops::l1_loss(o.contact, contact)));
    adam.step();
  }
  m.eval();
  nn::NoGrad ng;
  return diva::test::mean_abs_diff(m.forward(x, pp, pt, nullptr).full, full);
}

}  // namespace

TEST_CASE("B-Model: fed the ground-truth streams, the weights form gives the ground truth; the paper's does not",
          "[networks][blend]") {
  const Windows& w = windows();
  // The two ground truths agree once R_traj's is re-expressed (what the B-Model relies on).
  REQUIRE(diva::test::max_abs_diff(w.p_proj, w.p_traj) < 1e-5);
  nn::Rng rng(1);
  BModel weights(small(BlendForm::Weights), rng);
  {
    nn::NoGrad ng;
    weights.eval();
    const BModel::Out o = weights.forward(w.x, w.p_proj, w.p_traj, nullptr);  // untrained: any weights copy
    CHECK(diva::test::max_abs_diff(o.full, w.gt_full) < 1e-5);
    CHECK(diva::test::max_abs_diff(o.contact, w.gt_contact) < 1e-5);
  }
  const double e_weights = fit(weights, w.x, w.p_proj, w.p_traj, w.gt_full, w.gt_contact, 100, 3e-3);
  BModel paper(small(BlendForm::Paper), rng);
  const double e_paper = fit(paper, w.x, w.p_proj, w.p_traj, w.gt_full, w.gt_contact, 100, 3e-3);
  INFO("mean |error| of the full body after 100 steps: weights " << e_weights << ", paper " << e_paper);
  CHECK(e_weights < 1e-5);
  CHECK(e_paper > 100 * e_weights);
}

TEST_CASE("B-Model: the weights form learns to take, frame by frame, the stream its input says is right",
          "[networks][blend]") {
  const Windows& w = windows();
  const int64_t B = w.x.size(0), T = w.x.size(1);
  // Per (window, frame) one stream is the ground truth and the other is off by noise (its
  // contacts flipped); the first input channel says which (+2: R_proj, -2: R_traj).
  nn::Rng rng(9);
  Tensor x = w.x.clone(), pp = w.p_proj.clone(), pt = w.p_traj.clone();
  for (int64_t bt = 0; bt < B * T; ++bt) {
    const bool proj_right = rng.bernoulli(0.5);
    x.data<float>()[bt * kInputDim] = proj_right ? 2.f : -2.f;
    float* wrong = (proj_right ? pt : pp).data<float>() + bt * kCondDim;
    for (int64_t c = 0; c < kFullDim; ++c) wrong[c] += float(0.2 * rng.normal());
    for (int64_t c = kFullDim; c < kCondDim; ++c) wrong[c] = 1.f - wrong[c];
  }
  nn::Rng init(2);
  BModel weights(small(BlendForm::Weights), init);
  double e0;
  {
    nn::NoGrad ng;
    weights.eval();
    e0 = diva::test::mean_abs_diff(weights.forward(x, pp, pt, nullptr).full, w.gt_full);
  }
  const double e_weights = fit(weights, x, pp, pt, w.gt_full, w.gt_contact, 200, 1e-2);
  BModel residual(small(BlendForm::Residual), init);
  const double e_residual = fit(residual, x, pp, pt, w.gt_full, w.gt_contact, 200, 1e-2);
  INFO("mean |error| of the full body: untrained weights form " << e0 << "; after 200 steps weights " << e_weights
                                                                << ", residual " << e_residual);
  CHECK(e_weights < 0.05 * e0);
  CHECK(e_weights < 0.25 * e_residual);
}
