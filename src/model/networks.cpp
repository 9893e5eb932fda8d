#include "model/networks.h"

#include <omp.h>

#include <algorithm>
#include <cmath>
#include <exception>
#include <vector>

#include "nn/ops/conv.h"
#include "nn/ops/elementwise.h"
#include "nn/ops/matmul.h"
#include "nn/ops/reduce.h"
#include "nn/ops/rotation.h"
#include "nn/ops/shape.h"
#include "nn/tape.h"

namespace diva::model {

using nn::Rng;
using nn::Tensor;
namespace ops = nn::ops;

const char* arch_name(Arch a) {
  switch (a) {
    case Arch::DivaTrack: return "divatrack";
    case Arch::Regress: return "regress";
    case Arch::AvatarPoser: return "avatarposer";
  }
  return "divatrack";
}

Arch parse_arch(const std::string& s) {
  if (s == "divatrack") return Arch::DivaTrack;
  if (s == "regress") return Arch::Regress;
  if (s == "avatarposer") return Arch::AvatarPoser;
  DIVA_FAIL("architecture '", s, "' is not one of divatrack, regress, avatarposer");
}

const char* blend_form_name(BlendForm b) {
  switch (b) {
    case BlendForm::Paper: return "paper";
    case BlendForm::Residual: return "residual";
    case BlendForm::Weights: return "weights";
  }
  return "paper";
}

BlendForm parse_blend_form(const std::string& s) {
  if (s == "paper") return BlendForm::Paper;
  if (s == "residual") return BlendForm::Residual;
  if (s == "weights") return BlendForm::Weights;
  DIVA_FAIL("B-Model form '", s, "' is not one of paper, residual, weights");
}

const char* streams_name(Streams s) {
  switch (s) {
    case Streams::Both: return "both";
    case Streams::Proj: return "proj";
    case Streams::Traj: return "traj";
  }
  return "both";
}

Streams parse_streams(const std::string& s) {
  if (s == "both") return Streams::Both;
  if (s == "proj") return Streams::Proj;
  if (s == "traj") return Streams::Traj;
  DIVA_FAIL("streams '", s, "' is not one of both, proj, traj");
}

nn::EncoderOptions NetOptions::encoder() const {
  nn::EncoderOptions e;
  e.layer = {dim, heads, ff, dropout, 1e-5, norm_first};
  e.layers = layers;
  e.final_norm = norm_first;  // a pre-norm stack ends in a LayerNorm
  return e;
}

namespace {
void check_btc(const Tensor& t, int64_t T, int64_t C, const char* who, const char* what) {
  DIVA_CHECK(t.defined() && t.dim() == 3 && t.size(1) == T && t.size(2) == C, who, ": ", what, " ",
             t.defined() ? t.shape().str() : std::string("undefined"), " is not (B, ", T, ", ", C, ")");
}
// first() and second(), on two OpenMP threads (one each) when `two_threads`, else one after
// the other; an exception from either is rethrown here. Each thread records nothing
// (NoGrad and the tape are per thread), and products inside the region run serial.
template <class F0, class F1>
void run_pair(bool two_threads, F0&& first, F1&& second) {
  if (!two_threads) {
    first();
    second();
    return;
  }
  std::exception_ptr err[2];
#pragma omp parallel num_threads(2)
  {
    const int i = omp_get_thread_num();
    nn::NoGrad ng;
    try {
      if (i == 0) first();
      if (i == 1 || omp_get_num_threads() == 1) second();
    } catch (...) {
      err[i] = std::current_exception();
    }
  }
  for (auto& e : err)
    if (e) std::rethrow_exception(e);
}

// Frames [T - 1, T) of a (B, T, C) tensor.
Tensor last_frame(const Tensor& t) { return ops::slice(t, 1, t.size(1) - 1, t.size(1)); }

}  // namespace

ConvDecoder::ConvDecoder(int64_t in, int64_t hidden, int64_t out, int64_t kernel, Rng& rng)
    : Module("ConvDecoder") {
  DIVA_CHECK(kernel % 2 == 1, "ConvDecoder: kernel ", kernel, " must be odd to keep T");
  conv1 = register_module("conv1", std::make_shared<nn::Conv1d>(nn::Conv1dOptions{in, hidden, kernel, kernel / 2, true}, rng));
  bn = register_module("bn", std::make_shared<nn::BatchNorm1d>(nn::BatchNorm1dOptions{hidden}));
  conv2 = register_module("conv2", std::make_shared<nn::Conv1d>(nn::Conv1dOptions{hidden, out, 1, 0, true}, rng));
}

// h: (B, T, d) -> (B, T, out)
Tensor ConvDecoder::forward(const Tensor& h) {
  Tensor c = ops::transpose(h, 1, 2);  // (B, d, T)
  c = conv2->forward(ops::tanh(bn->forward(conv1->forward(c))));
  return ops::transpose(c, 1, 2);
}

std::pair<int64_t, int64_t> ConvDecoder::last_frame_rows(int64_t T) const {
  const int64_t K = conv1->options.kernel, P = conv1->options.padding, t = T - 1;
  return {std::max<int64_t>(0, t - P), std::min<int64_t>(T, t - P + K)};
}

// h: (B, R, d), the last R rows of T -> (B, 1, out)
Tensor ConvDecoder::forward_last_frame(const Tensor& h, int64_t T) const {
  const nn::Conv1d& c1 = *conv1;
  const nn::Conv1d& c2 = *conv2;
  const int64_t H = c1.options.out, K = c1.options.kernel, P = c1.options.padding, O = c2.options.out;
  const int64_t d = c1.options.in;
  DIVA_CHECK(h.defined() && h.dim() == 3 && h.size(2) == d && h.dtype() == nn::DType::F32,
             "ConvDecoder::forward_last_frame: h ", h.defined() ? h.shape().str() : std::string("undefined"),
             " is not float (B, R, ", d, ")");
  DIVA_CHECK(c2.options.in == H && c2.options.kernel == 1, "ConvDecoder::forward_last_frame: conv2 is not 1x1 over ", H);
  const int64_t B = h.size(0), R = h.size(1), row0 = T - R, t = T - 1;
  const int64_t k0 = std::max<int64_t>(0, P - t), k1 = std::min<int64_t>(K, T - t + P);
  DIVA_CHECK(row0 >= 0 && row0 <= t - P + k0, "ConvDecoder::forward_last_frame: ", R, " rows of a ", T,
             "-frame window miss row ", t - P + k0, " (the last frame reads rows from ", last_frame_rows(T).first, ")");
  const float* w1 = c1.weight.data<float>();  // (H, d, K)
  const float* w2 = c2.weight.data<float>();  // (O, H, 1)
  const float* b1 = c1.bias.defined() ? c1.bias.data<float>() : nullptr;
  const float* b2 = c2.bias.defined() ? c2.bias.data<float>() : nullptr;
  const float* rm = bn->running_mean.data<float>();
  const float* rv = bn->running_var.data<float>();
  const float* gamma = bn->weight.defined() ? bn->weight.data<float>() : nullptr;
  const float* beta = bn->bias.defined() ? bn->bias.data<float>() : nullptr;
  const double eps = bn->options.eps;
  Tensor out = Tensor::empty({B, 1, O});
  const float* hd = h.data<float>();
  float* od = out.data<float>();
  // One window at a time (a live frame's batch is 1; evaluate_online's windows on threads).
#pragma omp parallel for schedule(static) if (B > 1 && !omp_in_parallel())
  for (int64_t b = 0; b < B; ++b) {
    // conv1 at the last frame, as conv1d computes it at inference: the window frame-major
    // and zero-padded, read in place through the tap-major packed weight; else directly.
    std::vector<float> xp(size_t((T + 2 * P) * d), 0.0f), conv(static_cast<size_t>(H)), act(static_cast<size_t>(H));
    const float* hb = hd + b * R * d;
    std::copy(hb, hb + R * d, xp.begin() + (row0 + P) * d);
    if (!nn::ops::conv1d_packed_frames(c1.weight, xp.data(), T, P, t, t + 1, conv.data()))
      for (int64_t o = 0; o < H; ++o) {
        float s = 0;
        for (int64_t k = k0; k < k1; ++k)
          for (int64_t i = 0; i < d; ++i) s += w1[(o * d + i) * K + k] * xp[size_t((t + k) * d + i)];
        conv[size_t(o)] = s;
      }
    for (int64_t o = 0; o < H; ++o) {
      const double acc = double(conv[size_t(o)]) + (b1 ? double(b1[o]) : 0.0);
      double y = (acc - double(rm[o])) / std::sqrt(double(rv[o]) + eps);
      if (gamma) y = y * double(gamma[o]);
      if (beta) y += double(beta[o]);
      act[size_t(o)] = float(std::tanh(y));
    }
    for (int64_t c = 0; c < O; ++c) {
      double acc = b2 ? double(b2[c]) : 0.0;
      for (int64_t o = 0; o < H; ++o) acc += double(w2[c * H + o]) * double(act[size_t(o)]);
      od[b * O + c] = float(acc);
    }
  }
  return out;
}

UCModel::UCModel(const NetOptions& o, Rng& rng) : Module("UCModel") {
  embed = register_module("embed", std::make_shared<nn::Linear>(nn::LinearOptions{kInputDim, o.dim, true}, rng));
  pos = register_module("pos", std::make_shared<nn::PositionalEncoding>(o.dim, o.frames));
  encoder = register_module("encoder", std::make_shared<nn::TransformerEncoder>(o.encoder(), rng));
  upper_dec = register_module("upper_dec", std::make_shared<ConvDecoder>(o.dim, o.dec_hidden, kUpperDim, o.dec_kernel, rng));
  contact_dec = register_module("contact_dec", std::make_shared<ConvDecoder>(o.dim, o.dec_hidden, kContactDim, o.dec_kernel, rng));
}

UCModel::Out UCModel::forward(const Tensor& x, Rng* rng) {
  check_btc(x, pos->max_len, kInputDim, "UCModel", "input");
  Tensor h = encoder->forward(pos->forward(embed->forward(x)), Tensor(), rng);
  return {upper_dec->forward(h), ops::sigmoid(contact_dec->forward(h))};
}

LModel::LModel(const NetOptions& o, Rng& rng) : Module("LModel"), options(o) {
  auto lin = [&](const char* name, int64_t in, int64_t out) {
    return register_module(name, std::make_shared<nn::Linear>(nn::LinearOptions{in, out, true}, rng));
  };
  enc_lower = lin("enc_lower", kLowerDim, o.dim);
  enc_cond = lin("enc_cond", kCondDim, o.dim);
  mu_query = register_parameter("mu_query", nn::randn({1, 1, o.dim}, rng));
  logvar_query = register_parameter("logvar_query", nn::randn({1, 1, o.dim}, rng));
  encoder = register_module("encoder", std::make_shared<nn::TransformerEncoder>(o.encoder(), rng));
  enc_mu = lin("enc_mu", o.dim, o.latent);
  enc_logvar = lin("enc_logvar", o.dim, o.latent);
  dec_cond = lin("dec_cond", kCondDim, o.dim);
  dec_z = lin("dec_z", o.latent, o.dim);
  decoder = register_module("decoder", std::make_shared<nn::TransformerEncoder>(o.encoder(), rng));
  dec_out = lin("dec_out", o.dim, kLowerDim);
  pos = register_module("pos", std::make_shared<nn::PositionalEncoding>(o.dim, o.frames));
}

void LModel::encode(const Tensor& lower, const Tensor& cond, Rng* rng, Tensor& mu, Tensor& logvar) {
  const int64_t T = options.frames, d = options.dim;
  check_btc(lower, T, kLowerDim, "LModel::encode", "lower body");
  check_btc(cond, T, kCondDim, "LModel::encode", "condition");
  const int64_t B = lower.size(0);
  Tensor q_mu = ops::broadcast_to(mu_query, {B, 1, d});
  Tensor q_lv = ops::broadcast_to(logvar_query, {B, 1, d});
  Tensor tokens = ops::concat({q_mu, q_lv, pos->forward(enc_lower->forward(lower)),
                               pos->forward(enc_cond->forward(cond))}, 1);  // (B, 2 + 2T, d)
  Tensor h = encoder->forward(tokens, Tensor(), rng);
  mu = enc_mu->forward(ops::reshape(ops::slice(h, 1, 0, 1), {B, d}));
  logvar = enc_logvar->forward(ops::reshape(ops::slice(h, 1, 1, 2), {B, d}));
}

Tensor LModel::decode(const Tensor& z, const Tensor& cond, Rng* rng) {
  const int64_t T = options.frames, d = options.dim;
  check_btc(cond, T, kCondDim, "LModel::decode", "condition");
  const int64_t B = cond.size(0);
  DIVA_CHECK(z.dim() == 2 && z.size(0) == B && z.size(1) == options.latent, "LModel::decode: z ", z.shape(),
             " is not (", B, ", ", options.latent, ")");
  Tensor queries = pos->forward(Tensor::zeros({B, T, d}, cond.dtype()));
  Tensor zt = ops::reshape(dec_z->forward(z), {B, 1, d});
  Tensor tokens = ops::concat({queries, pos->forward(dec_cond->forward(cond)), zt}, 1);  // (B, 2T + 1, d)
  // Only the T query rows are read: at inference the last layer runs for those alone
  // (TransformerEncoder::forward_rows, bit for bit these rows of the full forward).
  Tensor h = is_training() ? ops::slice(decoder->forward(tokens, Tensor(), rng), 1, 0, T)
                           : decoder->forward_rows(tokens, Tensor(), 0, T);
  return dec_out->forward(h);
}

Tensor PModelOut::pose() const { return ops::concat({upper, lower, contact}, 2); }

PModel::PModel(const NetOptions& o, Rng& rng) : Module("PModel") {
  uc = register_module("uc", std::make_shared<UCModel>(o, rng));
  l = register_module("l", std::make_shared<LModel>(o, rng));
}

PModelOut PModel::forward(const PModelInputs& in, Rng* rng) {
  const int64_t T = l->options.frames;
  check_btc(in.prev_lower, T, kLowerDim, "PModel", "previous lower body");
  PModelOut out;
  UCModel::Out uc_out = uc->forward(in.x, rng);
  out.upper = uc_out.upper;
  out.contact = uc_out.contact;
  const bool training = is_training() && in.gt_lower.defined();

  // Condition C = {upper, previous lower, contact} (§3.5).
  Tensor c_upper = out.upper;
  if (training && in.upper_source == ConditionSource::GroundTruth) {
    check_btc(in.gt_upper, T, kUpperDim, "PModel", "ground-truth upper body");
    c_upper = in.gt_upper;
  }
  Tensor c_contact = out.contact;
  if (!training && in.oracle_contacts) {
    check_btc(in.gt_contact, T, kContactDim, "PModel", "oracle contacts");
    c_contact = in.gt_contact;
  } else if (training && in.contact_source == ConditionSource::GroundTruth) {
    check_btc(in.gt_contact, T, kContactDim, "PModel", "ground-truth contacts");
    c_contact = in.gt_contact;
    if (in.noise.flip.defined()) {
      // Flip 0/1 labels where flip = 1: c + f - 2 c f (§3.5: 10 % flipped).
      const Tensor& f = in.noise.flip;
      c_contact = ops::sub(ops::add(c_contact, f), ops::mul_scalar(ops::mul(c_contact, f), 2.0));
    }
  }
  if (!in.use_contacts) c_contact = ops::mul_scalar(c_contact, 0.0);
  Tensor c_prev = in.prev_lower;
  if (training && in.noise.prev_keep.defined()) {
    // 90 % dropout on the previous lower body (§3.5), inverted-dropout scaling as nn.Dropout.
    c_prev = ops::mul_scalar(ops::mul(c_prev, in.noise.prev_keep), 1.0 / (1.0 - in.noise.prev_drop));
  }
  Tensor cond = ops::concat({c_upper, c_prev, c_contact}, 2);

  Tensor z;
  if (training) {
    check_btc(in.gt_lower, T, kLowerDim, "PModel", "ground-truth lower body");
    l->encode(in.gt_lower, cond, rng, out.mu, out.logvar);
    DIVA_CHECK(in.noise.eps.defined(), "PModel: training needs the reparameterisation noise eps");
    z = ops::add(out.mu, ops::mul(ops::exp(ops::mul_scalar(out.logvar, 0.5)), in.noise.eps));
  } else if (in.zero_z || !in.noise.eps.defined()) {
    z = Tensor::zeros({in.x.size(0), l->options.latent}, in.x.dtype());
  } else {
    z = in.noise.eps;
  }
  out.lower = l->decode(z, cond, rng);
  return out;
}

BModel::BModel(const NetOptions& o, Rng& rng) : Module("BModel"), form(o.blend) {
  auto lin = [&](const char* name, int64_t in) {
    return register_module(name, std::make_shared<nn::Linear>(nn::LinearOptions{in, o.dim, true}, rng));
  };
  if (form == BlendForm::Weights) {
    embed = lin("embed", kInputDim + 2 * kCondDim);
  } else {
    embed_x = lin("embed_x", kInputDim);
    embed_proj = lin("embed_proj", kCondDim);
    embed_traj = lin("embed_traj", kCondDim);
  }
  pos = register_module("pos", std::make_shared<nn::PositionalEncoding>(o.dim, o.frames));
  encoder = register_module("encoder", std::make_shared<nn::TransformerEncoder>(o.encoder(), rng));
  auto dec = [&](const char* name, int64_t out) {
    return register_module(name, std::make_shared<ConvDecoder>(o.dim, o.dec_hidden, out, o.dec_kernel, rng));
  };
  if (form == BlendForm::Weights) {
    weight_dec = dec("weight_dec", kWeights);
  } else {
    full_dec = dec("full_dec", kFullDim);
    contact_dec = dec("contact_dec", kContactDim);
  }
}

Tensor BModel::tokens(const Tensor& x, const Tensor& p_proj, const Tensor& p_traj) {
  if (form == BlendForm::Weights) return pos->forward(embed->forward(ops::concat({x, p_proj, p_traj}, 2)));  // (B, T, d)
  return ops::concat({pos->forward(embed_x->forward(x)), pos->forward(embed_proj->forward(p_proj)),
                      pos->forward(embed_traj->forward(p_traj))}, 1);  // (B, 3T, d)
}

// logits: (B, T, 25), p_proj, p_traj: (B, T, 209) -> full (B, T, 207), contact (B, T, 2)
BModel::Out BModel::mix_streams(const Tensor& logits, const Tensor& p_proj, const Tensor& p_traj) {
  DIVA_CHECK(logits.dim() == 3 && logits.size(2) == kWeights, "BModel::mix_streams: logits ", logits.shape(),
             " are not (B, T, ", kWeights, ")");
  const int64_t B = logits.size(0), T = logits.size(1);
  check_btc(p_proj, T, kCondDim, "BModel::mix_streams", "R_proj pose");
  check_btc(p_traj, T, kCondDim, "BModel::mix_streams", "R_traj pose");
  const Tensor w = ops::sigmoid(logits);
  const Tensor ws = ops::reshape(ops::slice(w, 2, 0, kNumSegments), {B, T, kNumSegments, 1});
  const Tensor fp = ops::reshape(ops::slice(p_proj, 2, 0, kFullDim), {B, T, kNumSegments, 9});
  const Tensor ft = ops::reshape(ops::slice(p_traj, 2, 0, kFullDim), {B, T, kNumSegments, 9});
  const Tensor cp = ops::slice(p_proj, 2, kFullDim, kCondDim), ct = ops::slice(p_traj, 2, kFullDim, kCondDim);
  const Tensor wc = ops::slice(w, 2, kNumSegments, kWeights);
  // w p + (1 - w) q = q + w (p - q)
  return {ops::reshape(ops::add(ft, ops::mul(ws, ops::sub(fp, ft))), {B, T, kFullDim}),
          ops::add(ct, ops::mul(wc, ops::sub(cp, ct)))};
}

BModel::Out BModel::forward(const Tensor& x, const Tensor& p_proj, const Tensor& p_traj, Rng* rng) {
  const int64_t T = pos->max_len;
  check_btc(x, T, kInputDim, "BModel", "input");
  check_btc(p_proj, T, kCondDim, "BModel", "R_proj pose");
  check_btc(p_traj, T, kCondDim, "BModel", "R_traj pose");
  const Tensor tok = tokens(x, p_proj, p_traj);
  if (form == BlendForm::Weights)  // the decoder reads every frame's token
    return mix_streams(weight_dec->forward(encoder->forward(tok, Tensor(), rng)), p_proj, p_traj);
  // (B, T, d): the decoders read the first T rows; at inference the last layer runs for
  // those alone (bit for bit the same rows).
  Tensor h = is_training() ? ops::slice(encoder->forward(tok, Tensor(), rng), 1, 0, T)
                           : encoder->forward_rows(tok, Tensor(), 0, T);
  Tensor full = full_dec->forward(h);
  if (form == BlendForm::Residual)
    full = ops::add(full, ops::mul_scalar(ops::add(ops::slice(p_proj, 2, 0, kFullDim), ops::slice(p_traj, 2, 0, kFullDim)), 0.5));
  return {full, ops::sigmoid(contact_dec->forward(h))};
}

BModel::Out BModel::forward_last_frame(const Tensor& x, const Tensor& p_proj, const Tensor& p_traj, bool two_threads) {
  const int64_t T = pos->max_len;
  DIVA_CHECK(!is_training(), "BModel::forward_last_frame: inference only (eval mode)");
  check_btc(x, T, kInputDim, "BModel", "input");
  check_btc(p_proj, T, kCondDim, "BModel", "R_proj pose");
  check_btc(p_traj, T, kCondDim, "BModel", "R_traj pose");
  nn::NoGrad no_grad;
  const Tensor tok = tokens(x, p_proj, p_traj);
  if (form == BlendForm::Weights) {
    // The decoder's last frame reads the last k/2 + 1 tokens (all T are the encoder's
    // input); its 25 logits blend the streams' last frames.
    const auto rw = weight_dec->last_frame_rows(T);
    const Tensor h = encoder->forward_rows(tok, Tensor(), rw.first, T);
    return mix_streams(weight_dec->forward_last_frame(h, T), last_frame(p_proj), last_frame(p_traj));
  }
  // The decoders read the first T rows, their last frame only those its kernel covers (15
  // of 87 in the paper config).
  const int64_t r0 = std::min(full_dec->last_frame_rows(T).first, contact_dec->last_frame_rows(T).first);
  const Tensor h = encoder->forward_rows(tok, Tensor(), r0, T);
  // The two decoders' last frames read their weights (3.8 MB each in the paper config)
  // from memory: on two threads when asked, one each.
  Out out;
  run_pair(two_threads, [&] { out.full = full_dec->forward_last_frame(h, T); },
           [&] { out.contact = contact_dec->forward_last_frame(h, T); });
  if (form == BlendForm::Residual)  // as forward(): plus the mean of the streams' last frames
    out.full = ops::add(out.full, ops::mul_scalar(ops::add(ops::slice(last_frame(p_proj), 2, 0, kFullDim),
                                                           ops::slice(last_frame(p_traj), 2, 0, kFullDim)), 0.5));
  for (int64_t i = 0; i < out.contact.numel(); ++i) {
    float& c = out.contact.data<float>()[i];
    c = float(1.0 / (1.0 + std::exp(-double(c))));
  }
  return out;
}

RegressionModel::RegressionModel(const NetOptions& o, Rng& rng) : Module("RegressionModel") {
  embed = register_module("embed", std::make_shared<nn::Linear>(nn::LinearOptions{kInputDim, o.dim, true}, rng));
  pos = register_module("pos", std::make_shared<nn::PositionalEncoding>(o.dim, o.frames));
  encoder = register_module("encoder", std::make_shared<nn::TransformerEncoder>(o.encoder(), rng));
  head1 = register_module("head1", std::make_shared<nn::Linear>(nn::LinearOptions{o.dim, o.dim, true}, rng));
  head2 = register_module("head2", std::make_shared<nn::Linear>(nn::LinearOptions{o.dim, kFullDim, true}, rng));
}

// x: (B, T, 81) -> (B, T, 207)
Tensor RegressionModel::forward(const Tensor& x, Rng* rng) {
  check_btc(x, pos->max_len, kInputDim, "RegressionModel", "input");
  Tensor h = encoder->forward(pos->forward(embed->forward(x)), Tensor(), rng);
  return head2->forward(ops::linear_relu(h, head1->weight, head1->bias));
}

// x: (B, T, 81) -> (B, 1, 207)
Tensor RegressionModel::forward_last_frame(const Tensor& x) {
  const int64_t T = pos->max_len;
  check_btc(x, T, kInputDim, "RegressionModel", "input");
  DIVA_CHECK(!is_training(), "RegressionModel::forward_last_frame: inference only (eval mode)");
  nn::NoGrad no_grad;
  const Tensor h = encoder->forward_rows(pos->forward(embed->forward(x)), Tensor(), T - 1, T);
  return head2->forward(ops::linear_relu(h, head1->weight, head1->bias));
}

AvatarPoserModel::AvatarPoserModel(const NetOptions& o, Rng& rng) : Module("AvatarPoserModel"), frames(o.frames) {
  auto lin = [&](const char* name, int64_t in, int64_t out) {
    return register_module(name, std::make_shared<nn::Linear>(nn::LinearOptions{in, out, true}, rng));
  };
  embed = lin("embed", kAvatarPoserInputDim, o.dim);
  encoder = register_module("encoder", std::make_shared<nn::TransformerEncoder>(o.encoder(), rng));
  stab1 = lin("stab1", o.dim, kAvatarPoserHidden);
  stab2 = lin("stab2", kAvatarPoserHidden, 6);
  rot1 = lin("rot1", o.dim, kAvatarPoserHidden);
  rot2 = lin("rot2", kAvatarPoserHidden, (kNumSegments - 1) * 6);
  // Its code initialises the four MLP weights Kaiming-normal (fan in, gain sqrt 2).
  for (nn::Linear* l : {stab1.get(), stab2.get(), rot1.get(), rot2.get()})
    l->weight.copy_from(nn::randn(l->weight.shape(), rng, nn::DType::F32, std::sqrt(2.0 / double(l->weight.size(1)))));
}

// x: (B, T, 54) -> orient (B, 6), local (B, 22, 6)
AvatarPoserModel::Out AvatarPoserModel::forward(const Tensor& x, Rng* rng) {
  check_btc(x, frames, kAvatarPoserInputDim, "AvatarPoserModel", "input");
  const int64_t B = x.size(0), T = frames;
  const Tensor tok = embed->forward(x);
  // Only the last frame's token is read: at inference the last layer runs for it alone.
  const Tensor h = is_training() ? ops::slice(encoder->forward(tok, Tensor(), rng), 1, T - 1, T)
                                 : encoder->forward_rows(tok, Tensor(), T - 1, T);
  const Tensor last = ops::reshape(h, {B, h.size(2)});
  Out out;
  out.orient = stab2->forward(ops::linear_relu(last, stab1->weight, stab1->bias));
  out.local = ops::reshape(rot2->forward(ops::linear_relu(last, rot1->weight, rot1->bias)), {B, kNumSegments - 1, 6});
  return out;
}

// orient (B, 6), local (B, 22, 6) -> (B, 23, 3, 3)
Tensor avatarposer_global_rotations(const Tensor& orient, const Tensor& local) {
  DIVA_CHECK(orient.dim() == 2 && orient.size(1) == 6, "avatarposer_global_rotations: orient ", orient.shape(),
             " is not (B, 6)");
  const int64_t B = orient.size(0);
  DIVA_CHECK(local.dim() == 3 && local.size(0) == B && local.size(1) == kNumSegments - 1 && local.size(2) == 6,
             "avatarposer_global_rotations: local ", local.shape(), " is not (", B, ", 22, 6)");
  const Tensor L = ops::rot6d_to_matrix(local);  // (B, 22, 3, 3)
  const auto& parents = segment_parents();
  std::vector<Tensor> G(static_cast<size_t>(kNumSegments));
  G[0] = ops::reshape(ops::rot6d_to_matrix(orient), {B, 1, 3, 3});
  for (int j = 1; j < kNumSegments; ++j)  // a parent precedes its child
    G[size_t(j)] = ops::rotmat_mul(G[size_t(parents[size_t(j)])], ops::slice(L, 1, j - 1, j));
  return ops::concat(G, 1);
}

// pose: (B, T, 209), R: (B, 3, 3) -> (B, T, 209)
Tensor rotate_pose(const Tensor& pose, const Tensor& R) {
  DIVA_CHECK(pose.dim() == 3 && pose.size(2) == kCondDim, "rotate_pose: pose ", pose.shape(), " is not (B, T, 209)");
  const int64_t B = pose.size(0), T = pose.size(1);
  DIVA_CHECK(R.dim() == 3 && R.size(0) == B && R.size(1) == 3 && R.size(2) == 3, "rotate_pose: R ", R.shape(),
             " is not (", B, ", 3, 3)");
  // 23 segments x (p, c0, c1) = 69 three-vectors per frame, each v -> R v (rows: v^T R^T).
  Tensor vecs = ops::reshape(ops::slice(pose, 2, 0, kFullDim), {B, T * 69, 3});
  Tensor rotated = ops::reshape(ops::matmul(vecs, R, false, true), {B, T, kFullDim});
  return ops::concat({rotated, ops::slice(pose, 2, kFullDim, kCondDim)}, 2);
}

double min_parameters(const NetOptions& o) {
  const double d = double(o.dim), ff = double(o.ff), layers = double(o.layers);
  const double layer = 4 * d * d + 2 * d * ff;  // attention in/out projections, feed-forward
  const double decoder = d * double(o.dec_hidden) * double(o.dec_kernel);  // a conv decoder's first conv
  if (o.arch == Arch::Regress) return layers * layer + d * d;                   // + head1
  if (o.arch == Arch::AvatarPoser) return layers * layer + 2 * 256 * d;         // + the two heads' first layers
  // Per P-Model: three encoders (UC, L encoder, L decoder), two conv decoders (upper and
  // contact), the mu / logvar / z projections. The B-Model: one encoder and its decoders
  // (full and contact, or the weights form's one).
  const double streams = o.streams == Streams::Both ? 2 : 1;
  double n = streams * (3 * layers * layer + 2 * decoder + 3 * d * double(o.latent));
  if (o.streams == Streams::Both) n += layers * layer + (o.blend == BlendForm::Weights ? 1 : 2) * decoder;
  return n;
}

double min_calib_parameters(int64_t hidden) { return double(hidden) * (162 + 66); }

FModel::FModel(const NetOptions& o, Rng& rng) : Module("FModel"), options(o) {
  if (o.arch == Arch::Regress) {
    regress = register_module("regress", std::make_shared<RegressionModel>(o, rng));
  } else if (o.arch == Arch::AvatarPoser) {
    avatarposer = register_module("avatarposer", std::make_shared<AvatarPoserModel>(o, rng));
  } else {
    if (o.streams != Streams::Traj) proj = register_module("proj", std::make_shared<PModel>(o, rng));
    if (o.streams != Streams::Proj) traj = register_module("traj", std::make_shared<PModel>(o, rng));
    if (o.streams == Streams::Both) blend = register_module("blend", std::make_shared<BModel>(o, rng));
  }
  mean_proj = register_buffer("mean_proj", Tensor::zeros({kInputDim}));
  std_proj = register_buffer("std_proj", Tensor::ones({kInputDim}));
  mean_traj = register_buffer("mean_traj", Tensor::zeros({kInputDim}));
  std_traj = register_buffer("std_traj", Tensor::ones({kInputDim}));
}

Tensor FModel::normalize_proj(const Tensor& x) const { return ops::div(ops::sub(x, mean_proj), std_proj); }
Tensor FModel::normalize_traj(const Tensor& x) const { return ops::div(ops::sub(x, mean_traj), std_traj); }

void FModel::set_normalization(const Tensor& mp, const Tensor& sp, const Tensor& mt, const Tensor& st) {
  for (const Tensor* t : {&mp, &sp, &mt, &st})
    DIVA_CHECK(t->shape() == mean_proj.shape(), "FModel::set_normalization: expected (81) statistics, got ",
               t->shape());
  for (const Tensor* t : {&sp, &st})
    for (int64_t i = 0; i < t->numel(); ++i)
      DIVA_CHECK(std::isfinite(t->get(i)) && t->get(i) > 0, "FModel::set_normalization: std[", i, "] = ",
                 t->get(i), " must be positive");
  mean_proj.copy_from(mp);
  std_proj.copy_from(sp);
  mean_traj.copy_from(mt);
  std_traj.copy_from(st);
}

void FModel::forward_streams(const FModelInputs& in, Rng* rng, FModelOut& out) {
  DIVA_CHECK(!is_baseline(), "FModel::forward_streams: model.arch ", arch_name(options.arch), " has no P-Models");
  if (proj) {
    PModelInputs pin = in.proj;
    pin.x = normalize_proj(in.proj.x);
    out.proj = proj->forward(pin, rng);
  }
  if (traj) {
    PModelInputs tin = in.traj;
    tin.x = normalize_traj(in.traj.x);
    out.traj = traj->forward(tin, rng);
  }
}

// The AvatarPoser output as a full body in R_proj (B, 1, 207): its global rotations turned
// into R_proj; positions zero (the reconstruction of §3.7 reads only rotations).
static Tensor avatarposer_full(const Tensor& orient, const Tensor& local, const Tensor& proj_to_world) {
  const int64_t B = orient.size(0);
  DIVA_CHECK(proj_to_world.dim() == 3 && proj_to_world.size(0) == B && proj_to_world.size(1) == 3 &&
                 proj_to_world.size(2) == 3,
             "FModel (avatarposer): proj_to_world ", proj_to_world.defined() ? proj_to_world.shape().str() : "undefined",
             " is not (", B, ", 3, 3)");
  const Tensor to_proj = ops::reshape(ops::rotmat_transpose(proj_to_world), {B, 1, 3, 3});
  const Tensor six = ops::matrix_to_rot6d(ops::rotmat_mul(to_proj, avatarposer_global_rotations(orient, local)));
  const Tensor zeros = Tensor::zeros({B, kNumSegments, 3}, orient.dtype());
  return ops::reshape(ops::concat({zeros, six}, 2), {B, 1, kFullDim});
}

FModelOut FModel::forward(const FModelInputs& in, Rng* rng) {
  FModelOut out;
  if (regress) {
    out.full = regress->forward(normalize_proj(in.proj.x), rng);
    return out;
  }
  if (avatarposer) {
    AvatarPoserModel::Out a = avatarposer->forward(in.x_world, rng);
    out.ap_orient = a.orient;
    out.ap_local = a.local;
    out.full = avatarposer_full(a.orient, a.local, in.proj_to_world);
    return out;
  }
  forward_streams(in, rng, out);
  if (blend) {
    Tensor traj_in_proj = rotate_pose(out.traj.pose(), in.traj_to_proj);
    BModel::Out b = blend->forward(normalize_proj(in.proj.x), out.proj.pose(), traj_in_proj, rng);
    out.full = b.full;
    out.contact = b.contact;
  } else if (proj) {  // R_proj alone (Table 5)
    out.full = ops::concat({out.proj.upper, out.proj.lower}, 2);
    out.contact = out.proj.contact;
  } else {  // R_traj alone, re-expressed in R_proj (Table 5)
    Tensor p = rotate_pose(out.traj.pose(), in.traj_to_proj);
    out.full = ops::slice(p, 2, 0, kFullDim);
    out.contact = ops::slice(p, 2, kFullDim, kCondDim);
  }
  return out;
}

FModelOut FModel::forward_last_frame(const FModelInputs& in, bool two_threads) {
  DIVA_CHECK(!is_training(), "FModel::forward_last_frame: inference only (call eval() first)");
  nn::NoGrad no_grad;
  FModelOut out;
  if (regress) {
    out.full = regress->forward_last_frame(normalize_proj(in.proj.x));
    return out;
  }
  if (avatarposer) return forward(in, nullptr);  // its forward reads and gives the last frame alone
  PModelInputs pin = in.proj, tin = in.traj;
  if (proj) pin.x = normalize_proj(in.proj.x);
  if (traj) tin.x = normalize_traj(in.traj.x);
  // The two P-Models share nothing until the B-Model (§3.7).
  run_pair(two_threads && proj && traj, [&] { if (proj) out.proj = proj->forward(pin, nullptr); },
           [&] { if (traj) out.traj = traj->forward(tin, nullptr); });
  if (blend) {
    const BModel::Out b = blend->forward_last_frame(pin.x, out.proj.pose(), rotate_pose(out.traj.pose(), in.traj_to_proj),
                                                    two_threads);
    out.full = b.full;
    out.contact = b.contact;
  } else if (proj) {  // R_proj alone (Table 5)
    out.full = ops::concat({last_frame(out.proj.upper), last_frame(out.proj.lower)}, 2);
    out.contact = last_frame(out.proj.contact);
  } else {  // R_traj alone, re-expressed in R_proj (Table 5); the whole window, as forward()
    // does (the product's rounding depends on its rows), then its last frame
    const Tensor p = last_frame(rotate_pose(out.traj.pose(), in.traj_to_proj));
    out.full = ops::slice(p, 2, 0, kFullDim);
    out.contact = ops::slice(p, 2, kFullDim, kCondDim);
  }
  return out;
}

CalibModel::CalibModel(int64_t hidden, Rng& rng) : Module("CalibModel") {
  fc1 = register_module("fc1", std::make_shared<nn::Linear>(nn::LinearOptions{6 * 3 * 9, hidden, true}, rng));
  fc2 = register_module("fc2", std::make_shared<nn::Linear>(nn::LinearOptions{hidden, 22 * 3, true}, rng));
}

Tensor CalibModel::forward(const Tensor& x) const {
  const int64_t B = x.size(0);
  DIVA_CHECK(x.numel() == B * 162, "CalibModel: input ", x.shape(), " is not (B, 6, 3, 9) or (B, 162)");
  Tensor h = ops::relu(fc1->forward(ops::reshape(x, {B, 162})));
  return ops::reshape(fc2->forward(h), {B, 22, 3});
}

}  // namespace diva::model
