// The online step (FModel::forward_last_frame, ConvDecoder::forward_last_frame): the last
// frame of the full forward in eval mode, for every B-Model form, stream setting and
// baseline, at batch 1 and above, on one thread and two.
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <memory>
#include <string>

#include "model/networks.h"
#include "nn/nn.h"

using namespace diva;
using namespace diva::model;
using nn::Tensor;
namespace ops = nn::ops;

namespace {

// A small model with the paper's window and decoder kernel (29 frames, k = 29: the last
// frame reads rows [14, 29)), so the rows the decoders read are the paper's.
NetOptions small(int64_t kernel = 29) {
  NetOptions o;
  o.dim = 16;
  o.heads = 2;
  o.layers = 2;
  o.ff = 32;
  o.latent = 8;
  o.dec_hidden = 12;
  o.dec_kernel = kernel;
  return o;
}

Tensor rand(const nn::Shape& s, uint64_t seed, double scale = 1.0, double shift = 0.0) {
  nn::Rng r(seed);
  Tensor t = nn::randn(s, r, nn::DType::F32, scale);
  if (shift != 0.0)
    for (int64_t i = 0; i < t.numel(); ++i) t.data<float>()[i] += float(shift);
  return t;
}

// BatchNorm statistics and affine parameters away from their defaults (mean 0, var 1,
// weight 1, bias 0), so that using the wrong ones shows.
void randomize_batch_norms(nn::Module& m, uint64_t seed) {
  for (auto& entry : m.state()) {
    const std::string& name = entry.first;  // not a structured binding: C++17 lambdas cannot capture one
    auto& t = entry.second;
    const auto ends = [&](const std::string& s) {
      return name.size() > s.size() && name.compare(name.size() - s.size(), s.size(), s) == 0;
    };
    if (ends(".bn.running_mean")) t.copy_from(rand(t.shape(), seed++, 0.5));
    if (ends(".bn.running_var")) {
      Tensor v = rand(t.shape(), seed++, 0.3);
      for (int64_t i = 0; i < v.numel(); ++i) v.data<float>()[i] = 0.5f + std::abs(v.data<float>()[i]);
      t.copy_from(v);
    }
    if (ends(".bn.weight")) t.copy_from(rand(t.shape(), seed++, 0.3, 1.0));
    if (ends(".bn.bias")) t.copy_from(rand(t.shape(), seed++, 0.3));
  }
}

// A model in eval mode with random normalisation and BatchNorm statistics.
std::unique_ptr<FModel> make_model(const NetOptions& o, uint64_t seed) {
  nn::Rng rng(seed);
  auto p = std::make_unique<FModel>(o, rng);
  FModel& m = *p;
  Tensor sp = rand({kInputDim}, seed + 1, 0.2, 1.0), st = rand({kInputDim}, seed + 2, 0.2, 1.0);
  for (Tensor* s : {&sp, &st})
    for (int64_t i = 0; i < s->numel(); ++i) s->data<float>()[i] = std::abs(s->data<float>()[i]) + 0.1f;
  m.set_normalization(rand({kInputDim}, seed + 3, 0.3), sp, rand({kInputDim}, seed + 4, 0.3), st);
  randomize_batch_norms(m, seed + 10);
  m.eval();
  return p;
}

FModelInputs make_inputs(const NetOptions& o, int64_t B, uint64_t seed, bool draw_z) {
  const int64_t T = o.frames;
  FModelInputs in;
  for (PModelInputs* p : {&in.proj, &in.traj}) {
    p->x = rand({B, T, kInputDim}, seed++);
    p->prev_lower = rand({B, T, kLowerDim}, seed++, 0.3);
    p->zero_z = !draw_z;
    if (draw_z) p->noise.eps = rand({B, o.latent}, seed++);
  }
  in.traj_to_proj = Tensor::zeros({B, 3, 3});
  for (int64_t i = 0; i < B; ++i) {
    const Mat3 R = rot_y(0.4 + 0.9 * double(i));
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) in.traj_to_proj.data<float>()[i * 9 + r * 3 + c] = float(R(r, c));
  }
  in.x_world = rand({B, T, kAvatarPoserInputDim}, seed++);
  in.proj_to_world = ops::slice(in.traj_to_proj, 0, 0, B).clone();
  return in;
}

// max |a - b| over two float tensors of one shape.
double max_diff(const Tensor& a, const Tensor& b) {
  REQUIRE(a.shape() == b.shape());
  double d = 0;
  for (int64_t i = 0; i < a.numel(); ++i) d = std::max(d, std::abs(double(a.data<float>()[i]) - double(b.data<float>()[i])));
  return d;
}
bool same(const Tensor& a, const Tensor& b) {
  return a.shape() == b.shape() && std::memcmp(a.data<float>(), b.data<float>(), size_t(a.numel()) * sizeof(float)) == 0;
}
Tensor last(const Tensor& t) { return ops::slice(t, 1, t.size(1) - 1, t.size(1)).clone(); }

// The decoders' double sums against forward()'s float ones: values of order 1 agree to
// float rounding, a few ulp of the largest term.
constexpr double kTol = 2e-5;

}  // namespace

TEST_CASE("ConvDecoder::forward_last_frame is forward()'s last frame, BatchNorm with running statistics", "[networks][online]") {
  const int64_t T = 29, d = 16;
  for (const int64_t kernel : {3, 29, 31}) {
    INFO("kernel " << kernel);
    nn::Rng rng(3);
    ConvDecoder dec(d, 12, 7, kernel, rng);
    randomize_batch_norms(dec, 20);
    dec.eval();
    nn::NoGrad ng;
    const Tensor h = rand({3, T, d}, 5);
    const Tensor want = last(dec.forward(h));
    const int64_t row0 = dec.last_frame_rows(T).first;
    const Tensor rows = ops::slice(h, 1, row0, T).clone();
    const Tensor got = dec.forward_last_frame(rows, T);
    REQUIRE(got.shape() == nn::Shape({3, 1, 7}));
    CHECK(max_diff(got, want) < kTol);
    // More rows than it reads change nothing; batch entries are independent.
    CHECK(same(dec.forward_last_frame(h, T), got));
    CHECK(same(dec.forward_last_frame(ops::slice(rows, 0, 1, 2).clone(), T), ops::slice(got, 0, 1, 2).clone()));
    // In training mode too it uses the running statistics (the last frame is inference's).
    dec.train();
    CHECK(same(dec.forward_last_frame(rows, T), got));
    // Too few rows: an error naming the row it misses.
    if (row0 + 1 < T) {
      try {
        dec.forward_last_frame(ops::slice(h, 1, row0 + 1, T).clone(), T);
        FAIL("no error");
      } catch (const Error& e) {
        CHECK(std::string(e.what()).find("miss row " + std::to_string(row0)) != std::string::npos);
      }
    }
  }
}

TEST_CASE("FModel::forward_last_frame is forward()'s last frame in eval mode: every blend form and stream setting",
          "[networks][online]") {
  for (const BlendForm form : {BlendForm::Paper, BlendForm::Residual, BlendForm::Weights})
    for (const Streams streams : {Streams::Both, Streams::Proj, Streams::Traj}) {
      if (streams != Streams::Both && form != BlendForm::Paper) continue;  // no B-Model
      for (const bool draw_z : {false, true})
        for (const int64_t B : {1, 3}) {
          INFO(blend_form_name(form) << ", streams " << streams_name(streams) << ", z drawn " << draw_z << ", B " << B);
          NetOptions o = small();
          o.blend = form;
          o.streams = streams;
          const std::unique_ptr<FModel> mp = make_model(o, 7);
          FModel& m = *mp;
          const FModelInputs in = make_inputs(o, B, 40, draw_z);
          nn::NoGrad ng;
          const FModelOut want = m.forward(in, nullptr);
          for (const bool two : {false, true}) {
            INFO("two threads " << two);
            const FModelOut got = m.forward_last_frame(in, two);
            REQUIRE(got.full.shape() == nn::Shape({B, 1, kFullDim}));
            REQUIRE(got.contact.shape() == nn::Shape({B, 1, kContactDim}));
            // The P-Models are forward()'s own.
            for (const auto& [g, w] : {std::pair(&got.proj, &want.proj), std::pair(&got.traj, &want.traj)}) {
              REQUIRE(g->lower.defined() == w->lower.defined());
              if (!g->lower.defined()) continue;
              CHECK(same(g->upper, w->upper));
              CHECK(same(g->lower, w->lower));
              CHECK(same(g->contact, w->contact));
            }
            if (streams == Streams::Both) {
              CHECK(max_diff(got.full, last(want.full)) < kTol);
              CHECK(max_diff(got.contact, last(want.contact)) < kTol);
            } else {  // no decoder of its own: forward()'s last frame
              CHECK(same(got.full, last(want.full)));
              CHECK(same(got.contact, last(want.contact)));
            }
          }
        }
    }
}

TEST_CASE("FModel::forward_last_frame: the batch's windows are independent, the baselines give their last frame",
          "[networks][online]") {
  nn::NoGrad ng;
  {  // Window 1 of a batch of 3 is window 1 alone.
    const NetOptions o = small();
    const std::unique_ptr<FModel> mp = make_model(o, 9);
    FModel& m = *mp;
    const FModelInputs in3 = make_inputs(o, 3, 60, true);
    FModelInputs in1;
    auto one = [](const Tensor& t) { return ops::slice(t, 0, 1, 2).clone(); };
    in1.proj.x = one(in3.proj.x);
    in1.traj.x = one(in3.traj.x);
    in1.proj.prev_lower = one(in3.proj.prev_lower);
    in1.traj.prev_lower = one(in3.traj.prev_lower);
    in1.proj.noise.eps = one(in3.proj.noise.eps);
    in1.traj.noise.eps = one(in3.traj.noise.eps);
    in1.traj_to_proj = one(in3.traj_to_proj);
    const FModelOut a = m.forward_last_frame(in3), b = m.forward_last_frame(in1);
    CHECK(max_diff(one(a.full), b.full) < kTol);
    CHECK(max_diff(one(a.contact), b.contact) < kTol);
  }
  for (const Arch arch : {Arch::Regress, Arch::AvatarPoser}) {
    INFO(arch_name(arch));
    NetOptions o = small();
    o.arch = arch;
    const std::unique_ptr<FModel> mp = make_model(o, 11);
    FModel& m = *mp;
    const FModelInputs in = make_inputs(o, 2, 80, false);
    const FModelOut want = m.forward(in, nullptr), got = m.forward_last_frame(in);
    REQUIRE(got.full.shape() == nn::Shape({2, 1, kFullDim}));
    CHECK(!got.contact.defined());
    CHECK(!got.proj.lower.defined());
    CHECK(same(got.full, last(want.full)));
  }
  {  // Inference only.
    const NetOptions o = small();
    const std::unique_ptr<FModel> mp = make_model(o, 9);
    FModel& m = *mp;
    m.train();
    CHECK_THROWS_WITH(m.forward_last_frame(make_inputs(o, 1, 1, false)), Catch::Contains("inference only"));
  }
}
