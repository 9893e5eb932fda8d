// The DivaTrack networks and the loss of Eq. 1: shapes, parameter counts, the frame change,
// differentiable FK against the Eigen FK, and float64 gradient checks of every network and
// of the whole loss at a tiny size.
#include <catch2/catch.hpp>

#include "model/loss.h"
#include "model/networks.h"
#include "model/skeleton.h"
#include "nn/nn.h"
#include "support/gradcheck.h"
#include "support/helpers.h"

using namespace diva;
using namespace diva::model;
using nn::Tensor;
using V = std::vector<Tensor>;
namespace ops = nn::ops;

namespace {

NetOptions tiny() {
  NetOptions o;
  o.frames = 5;
  o.dim = 8;
  o.heads = 2;
  o.layers = 1;
  o.ff = 12;
  o.dropout = 0.0;
  o.latent = 4;
  o.dec_hidden = 4;
  o.dec_kernel = 3;
  return o;
}

Tensor rand(const nn::Shape& s, uint64_t seed, double scale = 1.0) {
  nn::Rng r(seed);
  return nn::randn(s, r, nn::DType::F64, scale);
}

Tensor bernoulli(const nn::Shape& s, uint64_t seed, double p) {
  nn::Rng r(seed);
  Tensor t = Tensor::zeros(s, nn::DType::F64);
  for (int64_t i = 0; i < t.numel(); ++i) t.set(i, r.bernoulli(p) ? 1.0 : 0.0);
  return t;
}

// Random rotations as (B, T, 23, 3, 3) and their 6D form inside a (B, T, 207) pose.
Tensor random_full_pose(int64_t B, int64_t T, uint64_t seed) {
  nn::Rng r(seed);
  Tensor full = Tensor::zeros({B, T, kFullDim}, nn::DType::F64);
  for (int64_t b = 0; b < B * T; ++b)
    for (int j = 0; j < kNumSegments; ++j) {
      Vec3 axis(r.normal(), r.normal(), r.normal());
      Mat3 R = axis_angle(axis.normalized(), r.uniform(-3, 3));
      double* p = full.data<double>() + b * kFullDim + j * 9;
      for (int k = 0; k < 3; ++k) p[k] = r.normal() * 0.3;
      matrix_to_6d(R, p + 3);
    }
  return full;
}

struct Batch {
  FModelInputs in;
  LossTargets t;
};

Batch make_batch(const NetOptions& o, int64_t B, uint64_t seed) {
  const int64_t T = o.frames;
  Batch b;
  for (PModelInputs* p : {&b.in.proj, &b.in.traj}) {
    p->x = rand({B, T, kInputDim}, seed++);
    p->prev_lower = rand({B, T, kLowerDim}, seed++, 0.3);
    p->gt_lower = rand({B, T, kLowerDim}, seed++, 0.3);
    p->gt_upper = rand({B, T, kUpperDim}, seed++, 0.3);
    p->gt_contact = bernoulli({B, T, 2}, seed++, 0.5);
    p->noise.eps = rand({B, o.latent}, seed++);
    p->noise.prev_keep = bernoulli({B, T, kLowerDim}, seed++, 0.3);
    p->noise.prev_drop = 0.7;
    p->noise.flip = bernoulli({B, T, 2}, seed++, 0.1);
  }
  b.in.traj.gt_contact = b.in.proj.gt_contact;
  Tensor R = Tensor::zeros({B, 3, 3}, nn::DType::F64);
  for (int64_t i = 0; i < B; ++i) {
    const Mat3 Ry = rot_y(0.3 + double(i));
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) R.set(i * 9 + r * 3 + c, Ry(r, c));
  }
  b.in.traj_to_proj = R;
  Tensor full = random_full_pose(B, T, seed++);
  b.t.upper_proj = ops::slice(full, 2, 0, kUpperDim);
  b.t.lower_proj = ops::slice(full, 2, kUpperDim, kFullDim);
  b.t.upper_traj = rand({B, T, kUpperDim}, seed++, 0.3);
  b.t.lower_traj = rand({B, T, kLowerDim}, seed++, 0.3);
  b.t.contact = b.in.proj.gt_contact;
  b.t.offsets = rand({B, kNumSegments, 3}, seed++, 0.2);
  return b;
}

void params_into(nn::Module& m, V& inputs) {
  for (auto& [n, p] : m.named_parameters()) inputs.push_back(p);
}

}  // namespace

TEST_CASE("networks: output shapes at a tiny size, train and eval", "[networks]") {
  const NetOptions o = tiny();
  nn::Rng rng(1);
  FModel f(o, rng);
  f.to(nn::DType::F64);
  Batch b = make_batch(o, 3, 10);
  FModelOut out = f.forward(b.in, &rng);
  CHECK(out.full.shape() == nn::Shape({3, 5, 207}));
  CHECK(out.contact.shape() == nn::Shape({3, 5, 2}));
  CHECK(out.proj.upper.shape() == nn::Shape({3, 5, 135}));
  CHECK(out.traj.lower.shape() == nn::Shape({3, 5, 72}));
  CHECK(out.proj.mu.shape() == nn::Shape({3, 4}));
  for (int64_t i = 0; i < out.contact.numel(); ++i) {
    CHECK(out.contact.get(i) > 0.0);
    CHECK(out.contact.get(i) < 1.0);
  }
  f.eval();
  nn::NoGrad ng;
  FModelOut inf = f.forward(b.in, nullptr);
  CHECK(!inf.proj.mu.defined());
  CHECK(inf.full.shape() == nn::Shape({3, 5, 207}));
  // Wrong input shapes name the network and the shape.
  FModelInputs bad = b.in;
  bad.proj.x = Tensor::zeros({3, 4, 81}, nn::DType::F64);
  try {
    f.forward(bad, nullptr);
    FAIL("no error");
  } catch (const Error& e) {
    CHECK(std::string(e.what()).find("UCModel: input (3, 4, 81) is not (B, 5, 81)") != std::string::npos);
  }
}

TEST_CASE("networks: paper configuration parameter counts per sub-network", "[networks]") {
  nn::Rng rng(1);
  FModel f(NetOptions{}, rng);
  const std::string s = f.summary(3);
  INFO(s);
  std::printf("%s", s.c_str());
  // Two identically-shaped P-Models with their own weights.
  CHECK(f.proj->num_parameters() == f.traj->num_parameters());
  CHECK(!f.proj->uc->embed->weight.same(f.traj->uc->embed->weight));
  // Encoder layer at d=256, ff=1024: 4 d^2 + 4 d + 2 d ff + ff + d + 4 d = 789,760.
  CHECK(f.proj->uc->encoder->layers[0]->num_parameters() == 789760);
  CHECK(f.num_parameters() > 18'000'000);
  CHECK(f.num_parameters() < 26'000'000);
}

// The loaders compare these with a checkpoint's size before building its model: they must
// stay below the real counts, and close to them where models are big (at the paper size;
// at tiny sizes the embeddings it leaves out dominate, and nothing is expensive).
TEST_CASE("networks: min_parameters bounds num_parameters from below, within 2x at the paper size", "[networks]") {
  // Every architecture, stream choice and blend form, at the paper size and a tiny one.
  NetOptions tiny;
  tiny.dim = 16, tiny.heads = 2, tiny.layers = 1, tiny.ff = 32, tiny.latent = 8, tiny.dec_hidden = 8, tiny.dec_kernel = 9;
  std::vector<NetOptions> opts;
  for (const NetOptions& base : {NetOptions{}, tiny}) {
    for (Arch a : {Arch::DivaTrack, Arch::Regress, Arch::AvatarPoser}) {
      NetOptions o = base;
      o.arch = a;
      opts.push_back(o);
    }
    for (Streams st : {Streams::Proj, Streams::Traj}) {
      NetOptions o = base;
      o.streams = st;
      opts.push_back(o);
    }
    for (BlendForm b : {BlendForm::Residual, BlendForm::Weights}) {
      NetOptions o = base;
      o.blend = b;
      opts.push_back(o);
    }
  }
  for (const NetOptions& o : opts) {
    nn::Rng rng(1);
    const FModel f(o, rng);
    const double n = double(f.num_parameters()), lb = min_parameters(o);
    INFO("dim " << o.dim << " arch " << arch_name(o.arch) << " streams " << streams_name(o.streams) << " blend "
                 << blend_form_name(o.blend) << ": " << n << " parameters, bound " << lb);
    CHECK(lb <= n);
    if (o.dim == NetOptions{}.dim) CHECK(lb > 0.5 * n);
  }
  nn::Rng rng(1);
  const CalibModel c(256, rng);
  CHECK(min_calib_parameters(256) <= double(c.num_parameters()));
  CHECK(min_calib_parameters(256) > 0.95 * double(c.num_parameters()));
}

TEST_CASE("rotate_pose rotates positions and 6D columns, not contacts", "[networks]") {
  const int64_t B = 2, T = 3;
  Tensor full = random_full_pose(B, T, 3);
  Tensor pose = ops::concat({full, rand({B, T, 2}, 4)}, 2);
  Tensor R = Tensor::zeros({B, 3, 3}, nn::DType::F64);
  const Mat3 R0 = rot_y(0.7), R1 = rot_y(-2.0);
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) {
      R.set(r * 3 + c, R0(r, c));
      R.set(9 + r * 3 + c, R1(r, c));
    }
  Tensor out = rotate_pose(pose, R);
  for (int64_t b = 0; b < B; ++b)
    for (int64_t t = 0; t < T; ++t) {
      const Mat3& Rb = b == 0 ? R0 : R1;
      const double* src = pose.data<double>() + (b * T + t) * kCondDim;
      const double* dst = out.data<double>() + (b * T + t) * kCondDim;
      for (int j = 0; j < kNumSegments; ++j) {
        const Vec3 p = Rb * Vec3(src[j * 9], src[j * 9 + 1], src[j * 9 + 2]);
        Vec6 six;
        for (int k = 0; k < 6; ++k) six[k] = src[j * 9 + 3 + k];
        const Mat3 M = Rb * sixd_to_matrix(six);
        const Vec6 want = matrix_to_6d(M);
        for (int k = 0; k < 3; ++k) CHECK(dst[j * 9 + k] == Approx(p[k]).margin(1e-12));
        for (int k = 0; k < 6; ++k) CHECK(dst[j * 9 + 3 + k] == Approx(want[k]).margin(1e-12));
      }
      CHECK(dst[207] == src[207]);
      CHECK(dst[208] == src[208]);
    }
}

TEST_CASE("fk_positions matches the skeleton's Eigen FK", "[networks][fk]") {
  const int64_t B = 2, T = 2;
  Tensor full = random_full_pose(B, T, 7);
  Tensor offsets = rand({B, kNumSegments, 3}, 8, 0.2);
  Tensor rot, root;
  split_full_pose(full, rot, root);
  Tensor pos = fk_positions(rot, root, offsets);
  for (int64_t b = 0; b < B; ++b)
    for (int64_t t = 0; t < T; ++t) {
      Rotations G;
      Offsets off;
      for (int j = 0; j < kNumSegments; ++j) {
        Vec6 six;
        for (int k = 0; k < 6; ++k) six[k] = full.get((b * T + t) * kFullDim + j * 9 + 3 + k);
        G[size_t(j)] = sixd_to_matrix(six);
        for (int k = 0; k < 3; ++k) off(j, k) = offsets.get((b * kNumSegments + j) * 3 + k);
      }
      const Vec3 r0(full.get((b * T + t) * kFullDim), full.get((b * T + t) * kFullDim + 1),
                    full.get((b * T + t) * kFullDim + 2));
      const Positions want = positions_from_global(r0, G, off);
      for (int j = 0; j < kNumSegments; ++j)
        for (int k = 0; k < 3; ++k)
          CHECK(pos.get(((b * T + t) * kNumSegments + j) * 3 + k) == Approx(want[size_t(j)][k]).margin(1e-12));
    }
}

TEST_CASE("gradcheck: UC, L, B and calibration models at a tiny size", "[networks][grad]") {
  const NetOptions o = tiny();
  diva::test::GradCheckOptions gco;
  gco.max_checks_per_input = 6;
  nn::Rng rng(2);
  {
    UCModel m(o, rng);
    m.to(nn::DType::F64);
    V in{diva::test::rand64({2, 5, kInputDim}, 1)};
    params_into(m, in);
    CHECK_GRAD("UCModel", [&](const V& v) {
      UCModel::Out r = m.forward(v[0], nullptr);
      return ops::concat({r.upper, r.contact}, 2);
    }, in, gco);
  }
  {
    LModel m(o, rng);
    m.to(nn::DType::F64);
    V in{diva::test::rand64({2, 5, kLowerDim}, 2), diva::test::rand64({2, 5, kCondDim}, 3),
         diva::test::rand64({2, 4}, 4)};
    params_into(m, in);
    CHECK_GRAD("LModel encode+decode", [&](const V& v) {
      Tensor mu, lv;
      m.encode(v[0], v[1], nullptr, mu, lv);
      Tensor z = ops::add(mu, ops::mul(ops::exp(ops::mul_scalar(lv, 0.5)), v[2]));
      return ops::concat({ops::reshape(m.decode(z, v[1], nullptr), {2, -1}), mu, lv}, 1);
    }, in, gco);
  }
  for (const BlendForm form : {BlendForm::Paper, BlendForm::Residual, BlendForm::Weights}) {
    NetOptions ob = o;
    ob.blend = form;
    BModel m(ob, rng);
    m.to(nn::DType::F64);
    V in{diva::test::rand64({2, 5, kInputDim}, 5), diva::test::rand64({2, 5, kCondDim}, 6),
         diva::test::rand64({2, 5, kCondDim}, 7)};
    params_into(m, in);
    CHECK_GRAD(std::string("BModel (") + blend_form_name(form) + ")", [&](const V& v) {
      BModel::Out r = m.forward(v[0], v[1], v[2], nullptr);
      return ops::concat({r.full, r.contact}, 2);
    }, in, gco);
    if (form == BlendForm::Residual) {  // the decoded value plus the mean of the streams' full bodies
      nn::NoGrad ng;
      const Tensor a = m.forward(in[0], in[1], in[2], nullptr).full;
      m.form = BlendForm::Paper;
      const Tensor b = m.forward(in[0], in[1], in[2], nullptr).full;
      for (int64_t i = 0; i < a.numel(); ++i) {
        const int64_t c = i % kFullDim, bt = i / kFullDim;
        const double mean = 0.5 * (in[1].get(bt * kCondDim + c) + in[2].get(bt * kCondDim + c));
        REQUIRE(a.get(i) == Approx(b.get(i) + mean).epsilon(1e-12).margin(1e-12));
      }
    }
    if (form == BlendForm::Weights) {
      // Every segment's 9 values and every foot's contact: w p_proj + (1 - w) p_traj with
      // w the sigmoid of that segment's (foot's) logit of the frame.
      CHECK(!m.full_dec);
      CHECK(!m.embed_x);
      CHECK(m.embed->weight.shape() == nn::Shape{o.dim, kInputDim + 2 * kCondDim});
      nn::NoGrad ng;
      const Tensor logits = diva::test::rand64({2, 5, BModel::kWeights}, 9);
      const BModel::Out r = BModel::mix_streams(logits, in[1], in[2]);
      for (int64_t bt = 0; bt < 10; ++bt)
        for (int64_t c = 0; c < kCondDim; ++c) {
          const int64_t k = c < kFullDim ? c / 9 : kNumSegments + (c - kFullDim);
          const double w = 1.0 / (1.0 + std::exp(-logits.get(bt * BModel::kWeights + k)));
          const double want = w * in[1].get(bt * kCondDim + c) + (1 - w) * in[2].get(bt * kCondDim + c);
          const double got = c < kFullDim ? r.full.get(bt * kFullDim + c) : r.contact.get(bt * 2 + c - kFullDim);
          REQUIRE(got == Approx(want).epsilon(1e-12).margin(1e-12));
        }
    }
  }
  {
    CalibModel m(16, rng);
    m.to(nn::DType::F64);
    V in{diva::test::rand64({3, 6, 3, 9}, 8)};
    params_into(m, in);
    CHECK_GRAD("CalibModel", [&](const V& v) { return m.forward(v[0]); }, in, gco);
  }
}

TEST_CASE("gradcheck: the whole Eq. 1 loss through the F-Model", "[networks][grad][loss]") {
  NetOptions o = tiny();
  o.dropout = 0.2;
  nn::Rng rng(3);
  FModel f(o, rng);
  f.to(nn::DType::F64);
  f.set_normalization(rand({kInputDim}, 30, 0.1), ops::add_scalar(ops::abs(rand({kInputDim}, 31)), 0.5),
                      rand({kInputDim}, 32, 0.1), ops::add_scalar(ops::abs(rand({kInputDim}, 33)), 0.5));
  Batch b = make_batch(o, 2, 40);
  b.in.proj.x.set_requires_grad(true);
  V in{b.in.proj.x};
  params_into(f, in);
  LossWeights w;
  w.consist = 0.3;  // large enough that the FK term matters for the check
  w.kl = 0.1;
  diva::test::GradCheckOptions gco;
  gco.max_checks_per_input = 3;
  CHECK_GRAD("Eq. 1 loss", [&](const V& v) {
    FModelInputs fi = b.in;
    fi.proj.x = v[0];
    nn::Rng noise(99);  // the same dropout masks on every evaluation
    FModelOut out = f.forward(fi, &noise);
    return fmodel_loss(out, b.t, w).total;
  }, in, gco);
}

TEST_CASE("loss: every term of Eq. 1 is present, finite and weighted", "[loss]") {
  const NetOptions o = tiny();
  nn::Rng rng(4);
  FModel f(o, rng);
  f.to(nn::DType::F64);
  Batch b = make_batch(o, 2, 50);
  FModelOut out = f.forward(b.in, &rng);
  LossWeights w;
  LossTerms L = fmodel_loss(out, b.t, w);
  const std::vector<std::string> names = {"upper_proj", "lower_proj", "upper_traj", "lower_traj", "full",
                                          "vel_upper_proj", "vel_lower_proj", "vel_upper_traj", "vel_lower_traj",
                                          "vel_full", "contact_proj", "contact_traj", "contact_blend", "consist",
                                          "kl_proj", "kl_traj"};
  REQUIRE(L.terms.size() == names.size());
  double total = 0;
  for (size_t i = 0; i < names.size(); ++i) {
    CHECK(L.terms[i].first == names[i]);
    const double v = L.terms[i].second.item();
    CHECK(std::isfinite(v));
    CHECK(v >= 0);
    const std::string& n = names[i];
    const double wt = n.rfind("vel_", 0) == 0 ? 0.1 : n.rfind("contact_", 0) == 0 ? 1e-3 : n == "consist" ? 1e-5
                      : n.rfind("kl_", 0) == 0 ? 1e-3 : 1.0;
    total += wt * v;
  }
  CHECK(L.total.item() == Approx(total).epsilon(1e-12));
  CHECK_THROWS_AS(L.value("nope"), Error);
}

TEST_CASE("baseline: the AvatarPoser-style regression model, its gradient and its loss", "[networks][grad][baseline]") {
  NetOptions o = tiny();
  o.arch = Arch::Regress;
  nn::Rng rng(6);
  FModel f(o, rng);
  f.to(nn::DType::F64);
  REQUIRE(f.is_baseline());
  CHECK(!f.proj);
  CHECK(!f.traj);
  CHECK(!f.blend);
  REQUIRE(f.regress);
  // Only the regression network's parameters exist (nothing of the P- or B-Models).
  for (const auto& [n, p] : f.named_parameters()) CHECK(n.rfind("regress.", 0) == 0);
  Batch b = make_batch(o, 2, 60);
  FModelOut out = f.forward(b.in, nullptr);
  CHECK(out.full.shape() == nn::Shape{2, 5, kFullDim});
  CHECK(!out.contact.defined());
  CHECK(!out.proj.upper.defined());
  LossTerms L = fmodel_loss(out, b.t, LossWeights{});
  REQUIRE(L.terms.size() == 2);
  CHECK(L.terms[0].first == "full");
  CHECK(L.terms[1].first == "vel_full");
  CHECK(L.total.item() == Approx(L.terms[0].second.item() + 0.1 * L.terms[1].second.item()).epsilon(1e-12));

  // The R_traj input plays no part.
  FModelInputs other = b.in;
  other.traj.x = rand({2, 5, kInputDim}, 77);
  CHECK(diva::test::max_abs_diff(f.forward(other, nullptr).full, out.full) == 0.0);

  diva::test::GradCheckOptions gco;
  gco.max_checks_per_input = 6;
  V in{diva::test::rand64({2, 5, kInputDim}, 61)};
  params_into(*f.regress, in);
  CHECK_GRAD("RegressionModel", [&](const V& v) { return f.regress->forward(v[0], nullptr); }, in, gco);
  for (const char* a : {"divatrack", "regress", "avatarposer"}) CHECK(std::string(arch_name(parse_arch(a))) == a);
  CHECK_THROWS_WITH(parse_arch("avatar"), Catch::Contains("divatrack, regress, avatarposer"));
  for (const char* b : {"paper", "residual", "weights"}) CHECK(std::string(blend_form_name(parse_blend_form(b))) == b);
  CHECK_THROWS_WITH(parse_blend_form("mean"), Catch::Contains("paper, residual, weights"));
  for (const char* st : {"both", "proj", "traj"}) CHECK(std::string(streams_name(parse_streams(st))) == st);
  CHECK_THROWS_WITH(parse_streams("one"), Catch::Contains("both, proj, traj"));
}

TEST_CASE("PModel: oracle contacts replace the predicted ones in the L-Model's condition", "[networks]") {
  const NetOptions o = tiny();
  nn::Rng rng(7);
  PModel m(o, rng);
  m.to(nn::DType::F64);
  m.eval();
  nn::NoGrad ng;
  PModelInputs in;
  in.x = rand({2, 5, kInputDim}, 70);
  in.prev_lower = rand({2, 5, kLowerDim}, 71, 0.3);
  in.zero_z = true;
  const PModelOut pred = m.forward(in, nullptr);
  // Oracle contacts equal to the predicted ones: the same lower body, bit for bit.
  PModelInputs same = in;
  same.oracle_contacts = true;
  same.gt_contact = pred.contact;
  CHECK(diva::test::max_abs_diff(m.forward(same, nullptr).lower, pred.lower) == 0.0);
  // Different contacts change the lower body; the upper body and contacts are the UC-Model's.
  PModelInputs flipped = same;
  flipped.gt_contact = ops::add_scalar(ops::neg(pred.contact), 1.0);
  const PModelOut o2 = m.forward(flipped, nullptr);
  CHECK(diva::test::max_abs_diff(o2.lower, pred.lower) > 1e-6);
  CHECK(diva::test::max_abs_diff(o2.upper, pred.upper) == 0.0);
  // Missing oracle contacts are an error naming the input.
  PModelInputs missing = in;
  missing.oracle_contacts = true;
  CHECK_THROWS_WITH(m.forward(missing, nullptr), Catch::Contains("oracle contacts"));
}

TEST_CASE("AvatarPoser: global rotations chain its parent-relative ones; its output in R_proj; its own loss",
          "[networks][grad][baseline]") {
  NetOptions o = tiny();
  o.arch = Arch::AvatarPoser;
  nn::Rng rng(8);
  FModel f(o, rng);
  f.to(nn::DType::F64);
  REQUIRE(f.is_baseline());
  REQUIRE(f.avatarposer);
  CHECK(!f.proj);
  CHECK(!f.regress);
  for (const auto& [n, p] : f.named_parameters()) CHECK(n.rfind("avatarposer.", 0) == 0);
  CHECK(f.avatarposer->embed->weight.shape() == nn::Shape{o.dim, kAvatarPoserInputDim});
  // Its heads: 256 wide, 6 + 22 x 6 out (its code).
  CHECK(f.avatarposer->stab1->weight.shape() == nn::Shape{kAvatarPoserHidden, o.dim});
  CHECK(f.avatarposer->rot2->weight.shape() == nn::Shape{(kNumSegments - 1) * 6, kAvatarPoserHidden});

  const int64_t B = 2;
  Batch b = make_batch(o, B, 80);
  b.in.x_world = rand({B, o.frames, kAvatarPoserInputDim}, 81);
  Tensor P = Tensor::zeros({B, 3, 3}, nn::DType::F64);
  for (int64_t i = 0; i < B; ++i) {
    const Mat3 R = rot_y(1.1 - 2.0 * double(i));
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) P.set(i * 9 + r * 3 + c, R(r, c));
  }
  b.in.proj_to_world = P;
  b.t.proj_to_world = P;
  FModelOut out = f.forward(b.in, nullptr);
  REQUIRE(out.full.shape() == nn::Shape{B, 1, kFullDim});  // the last frame only
  CHECK(!out.contact.defined());
  REQUIRE(out.ap_orient.shape() == nn::Shape{B, 6});
  REQUIRE(out.ap_local.shape() == nn::Shape{B, kNumSegments - 1, 6});
  // The R_proj features play no part: AvatarPoser reads only its own input.
  FModelInputs other = b.in;
  other.proj.x = rand({B, o.frames, kInputDim}, 82);
  CHECK(diva::test::max_abs_diff(f.forward(other, nullptr).full, out.full) == 0.0);
  // Global rotations = the skeleton's local_to_global of (orient, local), and the output's
  // rotations are those in R_proj.
  const Tensor G = avatarposer_global_rotations(out.ap_orient, out.ap_local);
  for (int64_t i = 0; i < B; ++i) {
    Rotations local;
    auto six_at = [](const Tensor& t, int64_t off) {
      Vec6 v;
      for (int k = 0; k < 6; ++k) v[k] = t.get(off + k);
      return v;
    };
    local[0] = sixd_to_matrix(six_at(out.ap_orient, i * 6));
    for (int j = 1; j < kNumSegments; ++j) local[size_t(j)] = sixd_to_matrix(six_at(out.ap_local, (i * 22 + j - 1) * 6));
    const Rotations want = local_to_global(local);
    Mat3 Pi;
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) Pi(r, c) = P.get(i * 9 + r * 3 + c);
    for (int j = 0; j < kNumSegments; ++j) {
      for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) CHECK(G.get(((i * 23 + j) * 3 + r) * 3 + c) == Approx(want[size_t(j)](r, c)).margin(1e-12));
      const Vec6 six = matrix_to_6d(Pi.transpose() * want[size_t(j)]);
      for (int k = 0; k < 6; ++k) CHECK(out.full.get(i * kFullDim + j * 9 + 3 + k) == Approx(six[k]).margin(1e-12));
    }
  }
  // Its loss: 0.02 x orientation + rotations + positions, and zero for outputs that are the
  // targets' last frame (world orientation, parent-relative rotations).
  LossTerms L = fmodel_loss(out, b.t, LossWeights{});
  REQUIRE(L.terms.size() == 3);
  CHECK(L.terms[0].first == "ap_orient");
  CHECK(L.terms[1].first == "ap_local");
  CHECK(L.terms[2].first == "ap_fk");
  CHECK(L.total.item() ==
        Approx(0.02 * L.terms[0].second.item() + L.terms[1].second.item() + L.terms[2].second.item()).epsilon(1e-12));
  FModelOut exact;
  exact.ap_orient = Tensor::zeros({B, 6}, nn::DType::F64);
  exact.ap_local = Tensor::zeros({B, kNumSegments - 1, 6}, nn::DType::F64);
  for (int64_t i = 0; i < B; ++i) {
    Rotations Gp;
    const int64_t last = (i * o.frames + o.frames - 1);
    for (int j = 0; j < kNumSegments; ++j) {
      Vec6 six;
      for (int k = 0; k < 6; ++k)
        six[k] = j < kNumUpper ? b.t.upper_proj.get(last * kUpperDim + j * 9 + 3 + k)
                               : b.t.lower_proj.get(last * kLowerDim + (j - kNumUpper) * 9 + 3 + k);
      Gp[size_t(j)] = sixd_to_matrix(six);
    }
    Mat3 Pi;
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) Pi(r, c) = P.get(i * 9 + r * 3 + c);
    const Rotations local = global_to_local(Gp);
    const Vec6 ori = matrix_to_6d(Pi * Gp[0]);
    for (int k = 0; k < 6; ++k) exact.ap_orient.set(i * 6 + k, ori[k]);
    for (int j = 1; j < kNumSegments; ++j) {
      const Vec6 l6 = matrix_to_6d(local[size_t(j)]);
      for (int k = 0; k < 6; ++k) exact.ap_local.set((i * 22 + j - 1) * 6 + k, l6[k]);
    }
  }
  const LossTerms L0 = fmodel_loss(exact, b.t, LossWeights{});
  for (const auto& [n, v] : L0.terms) {
    INFO(n);
    CHECK(v.item() < 1e-10);
  }

  diva::test::GradCheckOptions gco;
  gco.max_checks_per_input = 4;
  V in{b.in.x_world};
  params_into(f, in);
  CHECK_GRAD("AvatarPoser loss", [&](const V& v) {
    FModelInputs fi = b.in;
    fi.x_world = v[0];
    return fmodel_loss(f.forward(fi, nullptr), b.t, LossWeights{}).total;
  }, in, gco);
}

TEST_CASE("networks: a single-stream F-Model holds one P-Model, and its output is that stream's", "[networks][grad]") {
  for (const Streams st : {Streams::Proj, Streams::Traj}) {
    INFO(streams_name(st));
    NetOptions o = tiny();
    o.streams = st;
    nn::Rng rng(9);
    FModel f(o, rng);
    f.to(nn::DType::F64);
    CHECK(!f.blend);
    CHECK(bool(f.proj) == (st == Streams::Proj));
    CHECK(bool(f.traj) == (st == Streams::Traj));
    const std::string mine = st == Streams::Proj ? "proj." : "traj.";
    for (const auto& [n, p] : f.named_parameters()) CHECK(n.rfind(mine, 0) == 0);
    Batch b = make_batch(o, 2, 90);
    FModelOut out = f.forward(b.in, &rng);
    const PModelOut& s = st == Streams::Proj ? out.proj : out.traj;
    REQUIRE(s.upper.defined());
    CHECK(!(st == Streams::Proj ? out.traj : out.proj).upper.defined());
    // Its pose, R_traj's re-expressed in R_proj.
    const Tensor pose = st == Streams::Proj ? s.pose() : rotate_pose(s.pose(), b.in.traj_to_proj);
    CHECK(diva::test::max_abs_diff(out.full, ops::slice(pose, 2, 0, kFullDim)) < 1e-12);
    CHECK(diva::test::max_abs_diff(out.contact, ops::slice(pose, 2, kFullDim, kCondDim)) < 1e-12);
    // Eq. 1 restricted to the stream: its terms, consistency on its pose, its KL.
    const std::string sfx = st == Streams::Proj ? "proj" : "traj";
    LossTerms L = fmodel_loss(out, b.t, LossWeights{});
    std::vector<std::string> names;
    for (const auto& [n, v] : L.terms) names.push_back(n);
    CHECK(names == std::vector<std::string>{"upper_" + sfx, "lower_" + sfx, "vel_upper_" + sfx, "vel_lower_" + sfx,
                                            "contact_" + sfx, "consist", "kl_" + sfx});
    if (st == Streams::Traj) {
      diva::test::GradCheckOptions gco;
      gco.max_checks_per_input = 3;
      V in;
      params_into(f, in);
      CHECK_GRAD("single-stream loss", [&](const V&) {
        nn::Rng noise(99);
        return fmodel_loss(f.forward(b.in, &noise), b.t, LossWeights{}).total;
      }, in, gco);
    }
  }
}
