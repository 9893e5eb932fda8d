#pragma once
// The DivaTrack networks (§3.3–§3.7), as nn::Modules with option structs.
//
// Shapes: B batch, T = 29 frames (l + 1), d model width. Per frame:
//   input x      81  = 3 trackers x 21 (p 3, 6D 6, velocity 9, acceleration 3) + head-projected 18
//   upper       135  = 15 segments x 9 (position 3, 6D rotation 6), segment order of skeleton.h
//   lower        72  = 8 segments x 9
//   full        207  = upper | lower
//   contact       2  = left foot, right foot (probabilities)
//   condition   209  = upper | previous-window lower | contact (§3.5)
// Rotations are global segment orientations expressed in the window's reference frame; the
// 6D is the first two columns of the rotation matrix, [c0.xyz, c1.xyz].
#include <memory>
#include <string>
#include <utility>

#include "nn/layers.h"
#include "nn/transformer.h"

namespace diva::model {

constexpr int64_t kInputDim = 81;
constexpr int64_t kTrackerDim = 63;
constexpr int64_t kUpperDim = 135;
constexpr int64_t kLowerDim = 72;
constexpr int64_t kFullDim = 207;
constexpr int64_t kContactDim = 2;
constexpr int64_t kCondDim = kUpperDim + kLowerDim + kContactDim;  // 209

// Which network a config builds: the DivaTrack F-Model (§3.7), or an AvatarPoser-style
// baseline (one transformer encoder over the R_proj input regressing the full body, no
// CVAE, contacts or blending; the paper's Table 2 comparison).
enum class Arch { DivaTrack, AvatarPoser };
const char* arch_name(Arch a);            // "divatrack", "avatarposer"
Arch parse_arch(const std::string& s);  // throws naming the accepted values

struct NetOptions {
  Arch arch = Arch::DivaTrack;
  int64_t frames = 29;      // T = l + 1 (§3.1)
  int64_t dim = 256;        // d
  int64_t heads = 8;
  int64_t layers = 3;       // per transformer encoder
  int64_t ff = 1024;
  double dropout = 0.1;
  int64_t latent = 256;     // z (§3.5)
  int64_t dec_hidden = 128; // conv decoder width
  int64_t dec_kernel = 29;  // first decoder conv; padding kernel / 2 keeps T
  bool norm_first = false;  // post-norm, PyTorch's default
  // B-Model output: false (the paper, §3.7) decodes the full body outright; true decodes a
  // correction added to the mean of the two streams' bodies (ARCHITECTURE.md).
  bool blend_residual = false;
  nn::EncoderOptions encoder() const;
};

// Temporal conv decoder (§3.4): Conv1d(d -> hidden, k, pad k/2) -> BatchNorm -> tanh ->
// Conv1d(hidden -> out, 1). h: (B, T, d) -> (B, T, out).
class ConvDecoder : public nn::Module {
 public:
  ConvDecoder(int64_t in, int64_t hidden, int64_t out, int64_t kernel, nn::Rng& rng);
  nn::Tensor forward(const nn::Tensor& h);
  // The input rows [first, last) of a T-frame window that the last output frame reads:
  // the last kernel / 2 + 1 frames (live inference computes only that frame).
  std::pair<int64_t, int64_t> last_frame_rows(int64_t T) const;
  std::shared_ptr<nn::Conv1d> conv1, conv2;
  std::shared_ptr<nn::BatchNorm1d> bn;
};

// UC-Model (§3.4): x (B, T, 81) -> upper (B, T, 135), contact probabilities (B, T, 2).
class UCModel : public nn::Module {
 public:
  UCModel(const NetOptions& o, nn::Rng& rng);
  struct Out {
    nn::Tensor upper, contact;
  };
  Out forward(const nn::Tensor& x, nn::Rng* rng);
  std::shared_ptr<nn::Linear> embed;
  std::shared_ptr<nn::PositionalEncoding> pos;
  std::shared_ptr<nn::TransformerEncoder> encoder;
  std::shared_ptr<ConvDecoder> upper_dec, contact_dec;
};

// L-Model (§3.5), a CVAE with transformers in encoder and decoder.
// Encoder tokens: [mu query, logvar query, lower (T), condition (T)], each stream embedded
// and given the positional encoding; mu and logvar are the outputs at the two learned
// query tokens (width d; projected to the latent width).
// Decoder tokens: [T queries (positional encoding only), condition (T), z (1)]; the first T
// outputs give the lower body through Linear(d -> 72).
class LModel : public nn::Module {
 public:
  LModel(const NetOptions& o, nn::Rng& rng);
  // lower: (B, T, 72) ground truth; cond: (B, T, 209). mu, logvar: (B, latent).
  void encode(const nn::Tensor& lower, const nn::Tensor& cond, nn::Rng* rng, nn::Tensor& mu,
              nn::Tensor& logvar);
  // z: (B, latent); cond: (B, T, 209) -> (B, T, 72).
  nn::Tensor decode(const nn::Tensor& z, const nn::Tensor& cond, nn::Rng* rng);
  std::shared_ptr<nn::Linear> enc_lower, enc_cond, enc_mu, enc_logvar, dec_cond, dec_z, dec_out;
  std::shared_ptr<nn::PositionalEncoding> pos;
  std::shared_ptr<nn::TransformerEncoder> encoder, decoder;
  nn::Tensor mu_query, logvar_query;  // (1, 1, d)
  NetOptions options;
};

// The noise of one CVAE call, passed in so tests and parity fixtures can hold it fixed.
struct CvaeNoise {
  nn::Tensor eps;        // (B, latent): N(0, I) for reparameterisation or prior sampling
  nn::Tensor prev_keep;  // (B, T, 72) or (B, 1, 1) 0/1 keep mask for the previous lower body; undefined: keep all
  double prev_drop = 0;  // its drop probability (kept entries are scaled by 1 / (1 - p))
  nn::Tensor flip;       // (B, T, 2) 0/1: flip the ground-truth contact label; undefined: none
};

// What conditions the L-Model during training (§3.5; documented in ARCHITECTURE.md).
enum class ConditionSource { Predicted, GroundTruth };

struct PModelInputs {
  nn::Tensor x;           // (B, T, 81), normalised features in this stream's frame
  nn::Tensor prev_lower;  // (B, T, 72): previous window's lower body, in this frame
  // Training only (undefined at inference):
  nn::Tensor gt_lower;    // (B, T, 72) for the CVAE encoder
  nn::Tensor gt_upper;    // (B, T, 135), used when upper_source is GroundTruth
  nn::Tensor gt_contact;  // (B, T, 2), used when contact_source is GroundTruth
  ConditionSource upper_source = ConditionSource::Predicted;
  ConditionSource contact_source = ConditionSource::GroundTruth;
  bool use_contacts = true;  // false: the contact part of C is zero (Table 6 ablation)
  bool oracle_contacts = false;  // inference: condition on gt_contact instead (Table 6 upper bound)
  bool zero_z = false;       // inference: z = 0 instead of eps
  CvaeNoise noise;
};

struct PModelOut {
  nn::Tensor upper, lower, contact;  // (B, T, 135), (B, T, 72), (B, T, 2)
  nn::Tensor mu, logvar;             // (B, latent); undefined at inference
  nn::Tensor pose() const;           // (B, T, 209) = upper | lower | contact
};

// P-Model (§3.6) = UC + L in one reference frame.
class PModel : public nn::Module {
 public:
  PModel(const NetOptions& o, nn::Rng& rng);
  PModelOut forward(const PModelInputs& in, nn::Rng* rng);
  std::shared_ptr<UCModel> uc;
  std::shared_ptr<LModel> l;
};

// B-Model (§3.7): embeddings of the UC input (81 -> d) and of each P-Model output
// (209 -> d, the R_traj one already re-expressed in R_proj), positional encoding on each,
// concatenated along time (3T tokens) -> transformer encoder -> conv decoders. The
// decoders read the T output tokens of the UC-input stream (the first T), which attend to
// both P-Model streams; the output is in R_proj. With NetOptions::blend_residual the full
// body is the decoded value plus the mean of the two streams' full bodies (the R_traj one
// already in R_proj); contacts are decoded outright either way.
class BModel : public nn::Module {
 public:
  BModel(const NetOptions& o, nn::Rng& rng);
  struct Out {
    nn::Tensor full, contact;  // (B, T, 207), (B, T, 2)
  };
  Out forward(const nn::Tensor& x, const nn::Tensor& p_proj, const nn::Tensor& p_traj, nn::Rng* rng);
  std::shared_ptr<nn::Linear> embed_x, embed_proj, embed_traj;
  std::shared_ptr<nn::PositionalEncoding> pos;
  std::shared_ptr<nn::TransformerEncoder> encoder;
  std::shared_ptr<ConvDecoder> full_dec, contact_dec;
  bool residual = false;  // NetOptions::blend_residual
};

// AvatarPoser-style baseline: x (B, T, 81) in R_proj -> Linear(81 -> d) -> positional
// encoding -> transformer encoder -> per-frame MLP (d -> d, ReLU, d -> 207): the full body
// in R_proj, without contacts.
class RegressionModel : public nn::Module {
 public:
  RegressionModel(const NetOptions& o, nn::Rng& rng);
  nn::Tensor forward(const nn::Tensor& x, nn::Rng* rng);
  std::shared_ptr<nn::Linear> embed, head1, head2;
  std::shared_ptr<nn::PositionalEncoding> pos;
  std::shared_ptr<nn::TransformerEncoder> encoder;
};

// Re-expresses a (B, T, 209) pose from one reference frame in another that shares its
// origin: R (B, 3, 3) maps the source frame's axes into the target's. Positions and both
// 6D columns of every segment rotate; contacts are unchanged.
nn::Tensor rotate_pose(const nn::Tensor& pose, const nn::Tensor& R);

struct FModelInputs {
  PModelInputs proj, traj;  // x in each frame (raw features: normalised inside)
  nn::Tensor traj_to_proj;  // (B, 3, 3)
};

struct FModelOut {
  PModelOut proj, traj;      // undefined tensors for the AvatarPoser baseline
  nn::Tensor full, contact;  // blended, in R_proj: (B, T, 207), (B, T, 2); the baseline has no contact
};

// F-Model (§3.7): two P-Models with their own weights (R_proj, R_traj) + the B-Model.
// Holds the input normalisation statistics of each stream as buffers, so they are saved
// with the weights; forward() takes raw features and normalises them. With
// options.arch == AvatarPoser it holds only the baseline `regress` (proj, traj and blend
// are null) and forward() fills only `full` from in.proj.x.
class FModel : public nn::Module {
 public:
  FModel(const NetOptions& o, nn::Rng& rng);
  FModelOut forward(const FModelInputs& in, nn::Rng* rng);
  // (x - mean) / std with a stream's stored statistics; x: (..., 81).
  nn::Tensor normalize_proj(const nn::Tensor& x) const;
  nn::Tensor normalize_traj(const nn::Tensor& x) const;
  // Each (81); every std must be positive and finite.
  void set_normalization(const nn::Tensor& mean_proj, const nn::Tensor& std_proj, const nn::Tensor& mean_traj,
                         const nn::Tensor& std_traj);
  std::shared_ptr<PModel> proj, traj;
  std::shared_ptr<BModel> blend;
  std::shared_ptr<RegressionModel> regress;
  bool is_baseline() const { return options.arch == Arch::AvatarPoser; }
  nn::Tensor mean_proj, std_proj, mean_traj, std_traj;  // (81) buffers
  NetOptions options;
};

// Lower bounds on the parameters of FModel(o) and CalibModel(hidden), from the options
// alone (the encoder layers', decoder convolutions' and latent projections' weights): a
// loader compares them with a checkpoint's size before it builds the model its stored
// config describes, so a file cannot make it allocate more than it holds. In double, as
// the options may be anything a file says.
double min_parameters(const NetOptions& o);
double min_calib_parameters(int64_t hidden);

// Calibration model (§3.3): MLP 162 -> hidden -> 66 with ReLU. x: (B, 6, 3, 9) or
// (B, 162), each pose in its own ground-projected head frame; out (B, 22, 3) bone offsets
// of every segment but the pelvis.
class CalibModel : public nn::Module {
 public:
  CalibModel(int64_t hidden, nn::Rng& rng);
  nn::Tensor forward(const nn::Tensor& x) const;
  std::shared_ptr<nn::Linear> fc1, fc2;
};

}  // namespace diva::model
