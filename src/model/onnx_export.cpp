// The F-Model at inference as ONNX nodes, network by network, each function the ONNX twin
// of the forward in networks.cpp it names (eval mode). A new variant of a network is one
// more branch in its function here; tests/runtime/test_onnx.cpp holds the graph to
// diva::Tracker under ONNX Runtime.
#include "model/onnx_export.h"

#include <algorithm>

#include "nn/onnx_layers.h"

namespace diva::model {

namespace {

namespace onnx = nn::onnx;
using onnx::Graph;
using onnx::Rows;
using Value = std::string;

struct Ctx {
  Graph& g;
  int64_t T, d;
  Value batch;  // (1) int64: B, read from an input's shape
  // (B, dims...) zeros, the value our forward feeds where there is no input (z = 0, the
  // L-Model's query tokens before their positional encoding).
  Value zeros(const std::vector<int64_t>& dims) {
    return g.node("Expand", {zero(), g.node("Concat", {batch, g.ints(dims)}, {onnx::Attr::i("axis", 0)})});
  }
  Value zero() { return g.has("zero") ? Value("zero") : g.weight("zero", {}, {0.f}); }
  Value transpose12(const Value& x) { return g.node("Transpose", {x}, {onnx::Attr::ints("perm", {0, 2, 1})}); }
};

// ConvDecoder::forward over the window: h (B, T, d) -> (B, T, out).
Value conv_decoder(Ctx& c, const ConvDecoder& dec, const std::string& name, const Value& h) {
  Value x = c.transpose12(h);  // (B, d, T)
  x = c.g.node("Tanh", {onnx::conv1d(c.g, onnx::fold_batch_norm(*dec.conv1, *dec.bn), name + ".conv1+bn", x)});
  return c.transpose12(onnx::conv1d(c.g, *dec.conv2, name + ".conv2", x));
}

// The newest frame of ConvDecoder::forward: h (B, T - h0, d) holds rows [h0, T) of the
// window -> (B, out). The folded conv at that frame is one product of the rows its kernel
// reads, flattened, with the taps they meet (as ConvDecoder::forward_last_frame).
Value conv_decoder_last_frame(Ctx& c, const ConvDecoder& dec, const std::string& name, const Value& h, int64_t h0) {
  const onnx::FoldedConv f = onnx::fold_batch_norm(*dec.conv1, *dec.bn);
  const auto [r0, r1] = dec.last_frame_rows(c.T);
  DIVA_CHECK(h0 <= r0 && r1 == c.T, "onnx export ", name, ": rows [", h0, ", ", c.T, ") miss [", r0, ", ", r1, ")");
  const int64_t n = r1 - r0, D = f.in, H = f.out, K = f.kernel;
  // Row r meets tap k = r - (T - 1) + padding.
  std::vector<float> w(size_t(n * D * H));
  for (int64_t j = 0; j < n; ++j) {
    const int64_t k = r0 + j - (c.T - 1) + f.padding;
    DIVA_CHECK(k >= 0 && k < K, "onnx export ", name, ": row ", r0 + j, " meets no tap");
    for (int64_t i = 0; i < D; ++i)
      for (int64_t o = 0; o < H; ++o) w[size_t((j * D + i) * H + o)] = f.weight[size_t((o * D + i) * K + k)];
  }
  Graph::Scope s(c.g, name);
  Value x = r0 > h0 ? onnx::slice(c.g, h, 1, r0 - h0, r1 - h0) : h;
  x = c.g.node("Reshape", {x, c.g.ints({0, n * D})});
  x = c.g.node("MatMul", {x, c.g.weight(name + ".conv1+bn.last_frame.weight", {n * D, H}, w)});
  x = c.g.node("Tanh", {c.g.node("Add", {x, c.g.weight(name + ".conv1+bn.bias", {H}, f.bias)})});
  const nn::Conv1d& c2 = *dec.conv2;  // kernel 1: a per-frame linear map
  return onnx::linear(c.g, c2.weight.view({c2.options.out, c2.options.in}), c2.bias, name + ".conv2", x);
}

struct UcOut {
  Value upper, contact;
};

// UCModel::forward: x (B, T, 81) normalised -> upper (B, T, 135), contact (B, T, 2).
UcOut uc_model(Ctx& c, const UCModel& m, const std::string& name, const Value& x) {
  Value h = onnx::positional(c.g, *m.pos, name + ".pos", onnx::linear(c.g, *m.embed, name + ".embed", x), c.T);
  h = onnx::encoder(c.g, *m.encoder, name + ".encoder", h);
  return {conv_decoder(c, *m.upper_dec, name + ".upper_dec", h),
          c.g.node("Sigmoid", {conv_decoder(c, *m.contact_dec, name + ".contact_dec", h)})};
}

// LModel::decode with z = 0: cond (B, T, 209) -> lower (B, T, 72).
Value l_decode(Ctx& c, const LModel& m, const std::string& name, const Value& cond) {
  const Value queries = onnx::positional(c.g, *m.pos, name + ".pos", c.zeros({c.T, c.d}), c.T);
  const Value z = c.zeros({m.options.latent});  // z = 0: dec_z gives its bias
  const Value zt = c.g.node("Reshape", {onnx::linear(c.g, *m.dec_z, name + ".dec_z", z), c.g.ints({0, 1, c.d})});
  const Value ct = onnx::positional(c.g, *m.pos, name + ".pos", onnx::linear(c.g, *m.dec_cond, name + ".dec_cond", cond), c.T);
  const Value tokens = c.g.node("Concat", {queries, ct, zt}, {onnx::Attr::i("axis", 1)});  // (B, 2T + 1, d)
  const Value h = onnx::encoder(c.g, *m.decoder, name + ".decoder", tokens, Rows{0, c.T});
  return onnx::linear(c.g, *m.dec_out, name + ".dec_out", h);
}

struct POut {
  Value pose, lower;  // (B, T, 209) = upper | lower | contact; (B, T, 72)
};

// PModel::forward at inference: the condition from the UC outputs and the fed-back lower body.
POut p_model(Ctx& c, const PModel& m, const std::string& name, const Value& x, const Value& prev_lower,
             bool use_contacts) {
  const UcOut uc = uc_model(c, *m.uc, name + ".uc", x);
  Value c_contact = uc.contact;
  if (!use_contacts) c_contact = c.g.node("Mul", {uc.contact, c.zero()});
  const Value cond = c.g.node("Concat", {uc.upper, prev_lower, c_contact}, {onnx::Attr::i("axis", 2)});
  const Value lower = l_decode(c, *m.l, name + ".l", cond);
  return {c.g.node("Concat", {uc.upper, lower, uc.contact}, {onnx::Attr::i("axis", 2)}), lower};
}

// rotate_pose: pose (B, T, 209), R (B, 3, 3) -> (B, T, 209), every 3-vector v -> R v.
Value rotate_pose(Ctx& c, const Value& pose, const Value& R) {
  Graph::Scope s(c.g, "rotate_pose");
  const Value vecs = c.g.node("Reshape", {onnx::slice(c.g, pose, 2, 0, kFullDim), c.g.ints({0, c.T * 69, 3})});
  const Value rotated = c.g.node("MatMul", {vecs, c.transpose12(R)});
  return c.g.node("Concat", {c.g.node("Reshape", {rotated, c.g.ints({0, c.T, kFullDim})}),
                             onnx::slice(c.g, pose, 2, kFullDim, kCondDim)},
                  {onnx::Attr::i("axis", 2)});
}

struct BOut {
  Value full, contact;  // (B, 207), (B, 2): the newest frame
};

// BModel::forward at inference, newest frame only: the last encoder layer for the rows
// the decoders' last frame reads (as the runtime). The variants of the B-Model branch here.
BOut b_model(Ctx& c, const BModel& m, const std::string& name, const Value& x, const Value& p_proj,
             const Value& p_traj) {
  auto embed = [&](const nn::Linear& lin, const char* what, const Value& in) {
    return onnx::positional(c.g, *m.pos, name + ".pos", onnx::linear(c.g, lin, name + "." + what, in), c.T);
  };
  // The streams' newest frame: (B, 209) = pose 207 | contacts 2.
  auto last = [&](const Value& p, int64_t from, int64_t to) {
    const Value f = onnx::slice(c.g, onnx::slice(c.g, p, 1, c.T - 1, c.T), 2, from, to);
    return c.g.node("Reshape", {f, c.g.ints({0, to - from})});
  };
  BOut out;
  if (m.form == BlendForm::Weights) {
    // One token per frame (the three inputs concatenated), one decoder of 25 logits, and the
    // newest frame's blend of the streams: q + sigmoid(logit) (p - q), per segment and foot.
    Graph::Scope s(c.g, name + ".weights");
    const Value tokens = embed(*m.embed, "embed", c.g.node("Concat", {x, p_proj, p_traj}, {onnx::Attr::i("axis", 2)}));
    const int64_t r0 = m.weight_dec->last_frame_rows(c.T).first;  // to the window's end
    const Value h = onnx::encoder(c.g, *m.encoder, name + ".encoder", tokens, Rows{r0, c.T});
    const Value w = c.g.node("Sigmoid", {conv_decoder_last_frame(c, *m.weight_dec, name + ".weight_dec", h, r0)});
    const Value ws = c.g.node("Reshape", {onnx::slice(c.g, w, 1, 0, kNumSegments), c.g.ints({0, kNumSegments, 1})});
    const Value wc = onnx::slice(c.g, w, 1, kNumSegments, BModel::kWeights);
    auto mix = [&](const Value& a, const Value& b, const Value& wt) {  // b + wt (a - b)
      return c.g.node("Add", {b, c.g.node("Mul", {wt, c.g.node("Sub", {a, b})})});
    };
    auto segs = [&](const Value& p) { return c.g.node("Reshape", {last(p, 0, kFullDim), c.g.ints({0, kNumSegments, 9})}); };
    out.full = c.g.node("Reshape", {mix(segs(p_proj), segs(p_traj), ws), c.g.ints({0, kFullDim})});
    out.contact = mix(last(p_proj, kFullDim, kCondDim), last(p_traj, kFullDim, kCondDim), wc);
    return out;
  }
  const Value tokens = c.g.node("Concat", {embed(*m.embed_x, "embed_x", x), embed(*m.embed_proj, "embed_proj", p_proj),
                                           embed(*m.embed_traj, "embed_traj", p_traj)},
                                {onnx::Attr::i("axis", 1)});  // (B, 3T, d)
  const auto rf = m.full_dec->last_frame_rows(c.T), rc = m.contact_dec->last_frame_rows(c.T);
  const int64_t r0 = std::min(rf.first, rc.first), r1 = std::max(rf.second, rc.second);
  const Value h = onnx::encoder(c.g, *m.encoder, name + ".encoder", tokens, Rows{r0, r1});
  out.full = conv_decoder_last_frame(c, *m.full_dec, name + ".full_dec", h, r0);
  if (m.form == BlendForm::Residual) {  // plus the mean of the streams' bodies at the newest frame
    Graph::Scope s(c.g, name + ".residual");
    const Value mean = c.g.node("Mul", {c.g.node("Add", {last(p_proj, 0, kFullDim), last(p_traj, 0, kFullDim)}),
                                        c.g.weight(name + ".half", {}, {0.5f})});
    out.full = c.g.node("Add", {out.full, mean});
  }
  out.contact = c.g.node("Sigmoid", {conv_decoder_last_frame(c, *m.contact_dec, name + ".contact_dec", h, r0)});
  return out;
}

}  // namespace

OnnxExport export_onnx(const FModel& m, const OnnxExportOptions& o) {
  DIVA_CHECK(!m.is_baseline(), "ONNX export: this checkpoint is a baseline (model.arch = ", arch_name(m.options.arch),
             "); the export (like diva::Tracker) serves DivaTrack models");
  DIVA_CHECK(m.options.streams == Streams::Both, "ONNX export: this checkpoint has one stream (model.streams = ",
             streams_name(m.options.streams), "); the export (like diva::Tracker) serves two-stream models");
  const int64_t T = m.options.frames, d = m.options.dim;
  Graph g("divatrack_fmodel");
  const onnx::Dim B("batch");
  const Value xp = g.input("x_proj", {B, T, kInputDim}, "raw window features in R_proj (data/features.h), 29 x 81");
  const Value xt = g.input("x_traj", {B, T, kInputDim}, "raw window features in R_traj");
  const Value lp = g.input("prev_lower_proj", {B, T, kLowerDim},
                           "the previous window's lower_proj re-expressed in this window's R_proj; zeros at the first");
  const Value lt = g.input("prev_lower_traj", {B, T, kLowerDim}, "the same for R_traj");
  const Value R = g.input("traj_to_proj", {B, 3, 3}, "rotation R_traj -> R_proj (data::traj_to_proj)");
  Ctx c{g, T, d, g.node("Shape", {xp}, {onnx::Attr::i("start", 0), onnx::Attr::i("end", 1)})};

  auto normalise = [&](const Value& x, const nn::Tensor& mean, const nn::Tensor& std, const char* which) {
    Graph::Scope s(g, std::string("normalize_") + which);
    return g.node("Div", {g.node("Sub", {x, g.weight(std::string("mean_") + which, mean)}),
                          g.weight(std::string("std_") + which, std)});
  };
  const Value xpn = normalise(xp, m.mean_proj, m.std_proj, "proj");
  const Value xtn = normalise(xt, m.mean_traj, m.std_traj, "traj");
  const POut pp = p_model(c, *m.proj, "proj", xpn, lp, o.use_contacts);
  const POut pt = p_model(c, *m.traj, "traj", xtn, lt, o.use_contacts);
  const BOut b = b_model(c, *m.blend, "blend", xpn, pp.pose, rotate_pose(c, pt.pose, R));

  g.output(b.full, "full", {B, kFullDim}, "newest frame, R_proj: 23 segments x (position 3, 6D rotation 6)");
  g.output(b.contact, "contact", {B, kContactDim}, "newest frame: contact probabilities, left and right foot");
  g.output(pp.lower, "lower_proj", {B, T, kLowerDim}, "R_proj P-Model's lower body: the next window's feedback");
  g.output(pt.lower, "lower_traj", {B, T, kLowerDim}, "R_traj P-Model's lower body: the next window's feedback");
  OnnxExport out;
  out.bytes = g.serialize(o.info);
  out.nodes = g.num_nodes();
  out.weights = g.num_weights();
  return out;
}

}  // namespace diva::model
