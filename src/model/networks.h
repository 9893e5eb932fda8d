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

#include "model/skeleton.h"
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

// Which network a config builds (the paper's Table 2 comparison):
//   DivaTrack    the F-Model (§3.7)
//   Regress      an AvatarPoser-style regression on our representation: one transformer
//                encoder over the R_proj input (IMU and head projection included, our
//                normalisation) regressing the full body of every frame; no CVAE,
//                contacts or blending
//   AvatarPoser  AvatarPoser (Jiang et al. 2022) as its authors built it: its own input
//                (world-frame tracker rotations, angular velocities, positions and
//                per-frame position differences; no IMU, no head projection, no
//                normalisation), no positional encoding, the last frame's token decoded into
//                the pelvis's global orientation and the other segments' parent-relative
//                rotations, its own loss (ARCHITECTURE.md)
enum class Arch { DivaTrack, Regress, AvatarPoser };
const char* arch_name(Arch a);            // "divatrack", "regress", "avatarposer"
Arch parse_arch(const std::string& s);  // throws naming the accepted values

// How the B-Model forms the full body and the contacts (§3.7; ARCHITECTURE.md):
//   Paper     decoded outright from the encoder's UC-input tokens (the paper)
//   Residual  a decoded correction added to the mean of the two streams' full bodies;
//             contacts decoded outright
//   Weights   per frame, per segment and per foot a blend weight w = sigmoid(decoded) over
//             the two streams: w * R_proj stream + (1 - w) * R_traj stream (R_traj already
//             in R_proj). It can copy either stream exactly, frame by frame.
enum class BlendForm { Paper, Residual, Weights };
const char* blend_form_name(BlendForm b);       // "paper", "residual", "weights"
BlendForm parse_blend_form(const std::string& s);  // throws naming the accepted values

// Which P-Models a DivaTrack F-Model holds (Table 5): both and the B-Model (the paper), or
// one stream alone, trained on its own (its output is the model's output, in R_proj).
enum class Streams { Both, Proj, Traj };
const char* streams_name(Streams s);          // "both", "proj", "traj"
Streams parse_streams(const std::string& s);  // throws naming the accepted values

constexpr int64_t kAvatarPoserInputDim = 54;  // 3 trackers x (6D 6, angular velocity 6D 6, position 3, velocity 3)
constexpr int64_t kAvatarPoserHidden = 256;   // the width of its two output MLPs (its code)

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
  BlendForm blend = BlendForm::Paper;  // the B-Model's output (§3.7 decodes it outright)
  Streams streams = Streams::Both;     // DivaTrack only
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
  // The last output frame of forward() at inference, 1/T of its work (live inference
  // returns only the newest frame): h (B, R, d) holds the last R rows of each T-frame
  // window, R >= T - last_frame_rows(T).first -> (B, 1, out). BatchNorm uses its running
  // statistics whatever the mode. conv1 is conv1d's own inference arithmetic for that frame
  // (ops::conv1d_packed_frames); its bias, BatchNorm, tanh and conv2 are summed in double,
  // so it equals forward()'s last frame within float rounding. Not recorded.
  nn::Tensor forward_last_frame(const nn::Tensor& h, int64_t T) const;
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

// B-Model (§3.7). Inputs: the UC input x (B, T, 81) and both P-Model outputs (B, T, 209),
// the R_traj one already re-expressed in R_proj; the output is in R_proj.
// Paper and Residual forms: embeddings of the UC input (81 -> d) and of each P-Model
// output (209 -> d), positional encoding on each, concatenated along time (3T tokens) ->
// transformer encoder -> conv decoders of the full body (207) and the contacts (2). The
// decoders read the T output tokens of the UC-input stream (the first T), which attend to
// both P-Model streams. Residual adds the mean of the two streams' full bodies to the
// decoded one; contacts are decoded outright in both.
// Weights form: per frame the three inputs concatenated (81 + 209 + 209 = 499) ->
// Linear(499 -> d) + positional encoding (T tokens) -> transformer encoder -> one conv
// decoder of 25 logits per frame (23 segments, 2 feet) -> mix_streams.
//
// Why the paper's form cannot copy its inputs: the decoders see a P-Model pose only through
// attention from another stream's tokens and then a conv decoder whose tanh layer has
// dec_hidden (128) channels, fewer than the 138 degrees of freedom of a pose, so even
// ground-truth streams are not reproduced exactly (ARCHITECTURE.md).
class BModel : public nn::Module {
 public:
  BModel(const NetOptions& o, nn::Rng& rng);
  struct Out {
    nn::Tensor full, contact;  // (B, T, 207), (B, T, 2)
  };
  Out forward(const nn::Tensor& x, const nn::Tensor& p_proj, const nn::Tensor& p_traj, nn::Rng* rng);
  // The encoder's input tokens: (B, 3T, d) for Paper and Residual, (B, T, d) for Weights.
  nn::Tensor tokens(const nn::Tensor& x, const nn::Tensor& p_proj, const nn::Tensor& p_traj);
  // The Weights form's blend: logits (B, T', 25) = 23 segments | 2 feet; p_proj, p_traj
  // (B, T', 209). Each segment's 9 values and each foot's contact probability are
  // w p_proj + (1 - w) p_traj with w = sigmoid(logit). Any T' (the runtime mixes 1 frame).
  static Out mix_streams(const nn::Tensor& logits, const nn::Tensor& p_proj, const nn::Tensor& p_traj);
  // forward()'s last frame at inference (eval mode): full (B, 1, 207), contact (B, 1, 2).
  // The encoder's last layer runs only for the rows the decoders' last frame reads
  // (TransformerEncoder::forward_rows), the decoders only for that frame
  // (ConvDecoder::forward_last_frame); the contacts' sigmoid is taken in double. Equal to
  // forward()'s last frame within float rounding. `two_threads`: the Paper and Residual
  // forms' two decoders on two OpenMP threads, one each.
  Out forward_last_frame(const nn::Tensor& x, const nn::Tensor& p_proj, const nn::Tensor& p_traj,
                         bool two_threads = false);
  static constexpr int64_t kWeights = kNumSegments + kContactDim;  // 25 logits per frame
  // Paper and Residual:
  std::shared_ptr<nn::Linear> embed_x, embed_proj, embed_traj;
  std::shared_ptr<ConvDecoder> full_dec, contact_dec;
  // Weights:
  std::shared_ptr<nn::Linear> embed;
  std::shared_ptr<ConvDecoder> weight_dec;
  std::shared_ptr<nn::PositionalEncoding> pos;
  std::shared_ptr<nn::TransformerEncoder> encoder;
  BlendForm form = BlendForm::Paper;
};

// The AvatarPoser-style regression on our representation (Arch::Regress): x (B, T, 81) in
// R_proj -> Linear(81 -> d) -> positional encoding -> transformer encoder -> per-frame MLP
// (d -> d, ReLU, d -> 207): the full body in R_proj, without contacts.
class RegressionModel : public nn::Module {
 public:
  RegressionModel(const NetOptions& o, nn::Rng& rng);
  nn::Tensor forward(const nn::Tensor& x, nn::Rng* rng);
  // forward()'s last frame at inference (eval mode), bit for bit: (B, 1, 207); the
  // encoder's last layer and the head run for that frame alone.
  nn::Tensor forward_last_frame(const nn::Tensor& x);
  std::shared_ptr<nn::Linear> embed, head1, head2;
  std::shared_ptr<nn::PositionalEncoding> pos;
  std::shared_ptr<nn::TransformerEncoder> encoder;
};

// AvatarPoser as published (Arch::AvatarPoser): x (B, T, 54) of data::avatarposer_features
// (world frame, not normalised) -> Linear(54 -> d) -> transformer encoder (no positional
// encoding) -> the last frame's token -> two MLPs (d -> 256, ReLU, -> out): the "stabilizer"
// gives the pelvis's global orientation (6D, world), the other the 22 other segments'
// rotations relative to their parents (22 x 6D).
class AvatarPoserModel : public nn::Module {
 public:
  AvatarPoserModel(const NetOptions& o, nn::Rng& rng);
  struct Out {
    nn::Tensor orient;  // (B, 6)
    nn::Tensor local;   // (B, 22, 6)
  };
  Out forward(const nn::Tensor& x, nn::Rng* rng);
  std::shared_ptr<nn::Linear> embed, stab1, stab2, rot1, rot2;
  std::shared_ptr<nn::TransformerEncoder> encoder;
  int64_t frames = 29;
};

// AvatarPoser's output as global rotations: orient (B, 6) and local (B, 22, 6) ->
// (B, 23, 3, 3), each segment's rotation = its parent's times its own parent-relative one,
// the pelvis's = orient. Differentiable.
nn::Tensor avatarposer_global_rotations(const nn::Tensor& orient, const nn::Tensor& local);

// Re-expresses a (B, T, 209) pose from one reference frame in another that shares its
// origin: R (B, 3, 3) maps the source frame's axes into the target's. Positions and both
// 6D columns of every segment rotate; contacts are unchanged.
nn::Tensor rotate_pose(const nn::Tensor& pose, const nn::Tensor& R);

struct FModelInputs {
  PModelInputs proj, traj;  // x in each frame (raw features: normalised inside)
  nn::Tensor traj_to_proj;  // (B, 3, 3)
  // Arch::AvatarPoser only: its input (B, T, 54), and R_proj's axes in the world (B, 3, 3:
  // v_world = proj_to_world v_proj) to express its world-frame output in R_proj.
  nn::Tensor x_world, proj_to_world;
};

struct FModelOut {
  PModelOut proj, traj;      // undefined tensors for the baselines and a missing stream
  // The model's output in R_proj: (B, T, 207), (B, T, 2). The baselines have no contact;
  // Arch::AvatarPoser gives the last frame only (B, 1, 207), its positions the forward
  // kinematics of its rotations with the head at the tracked head (in.proj.x).
  nn::Tensor full, contact;
  nn::Tensor ap_orient, ap_local;  // Arch::AvatarPoser: its own outputs, (B, 6), (B, 22, 6), world
};

// F-Model (§3.7): two P-Models with their own weights (R_proj, R_traj) + the B-Model.
// Holds the input normalisation statistics of each stream as buffers, so they are saved
// with the weights; forward() takes raw features and normalises them. With one stream
// (options.streams) it holds only that P-Model and its output is the model's (R_traj's
// re-expressed in R_proj). With options.arch == Regress it holds only `regress` and
// forward() fills only `full` from in.proj.x; with AvatarPoser only `avatarposer`, which
// reads in.x_world unnormalised (the statistics buffers stay, unused).
class FModel : public nn::Module {
 public:
  FModel(const NetOptions& o, nn::Rng& rng);
  FModelOut forward(const FModelInputs& in, nn::Rng* rng);
  // The P-Models' outputs alone (no B-Model), e.g. for a rollout of the previous lower
  // body; the stream a single-stream model lacks stays undefined.
  void forward_streams(const FModelInputs& in, nn::Rng* rng, FModelOut& out);
  // The online step (§4): the model at inference for the newest frame of each window, what
  // diva::Tracker and train::evaluate_online read. Eval mode only (BatchNorm with running
  // statistics, no dropout; z as in.proj / in.traj say: zero_z or noise.eps); records
  // nothing. Returns what forward() does, but full and contact for the last frame alone:
  //   proj, traj    the P-Models' outputs over the whole window, as forward()'s (the lower
  //                 bodies are the next window's feedback, the last frames the per-stream
  //                 metrics); undefined where not held
  //   full          (B, 1, 207) in R_proj: forward()'s last frame, within float rounding
  //                 (the B-Model's decoders sum in double: BModel::forward_last_frame);
  //                 bit for bit for a single stream and the baselines
  //   contact       (B, 1, 2); undefined for the baselines
  //   ap_orient, ap_local   Arch::AvatarPoser, as forward()'s
  // The B-Model's encoder runs its last layer for the rows its decoders' last frame reads.
  // `two_threads`: the two P-Models, then the B-Model's two decoders, on two OpenMP
  // threads, one each, products inside running serial (at batch 1 this beats splitting
  // each small product; the numbers are the same either way).
  FModelOut forward_last_frame(const FModelInputs& in, bool two_threads = false);
  // (x - mean) / std with a stream's stored statistics; x: (..., 81).
  nn::Tensor normalize_proj(const nn::Tensor& x) const;
  nn::Tensor normalize_traj(const nn::Tensor& x) const;
  // Each (81); every std must be positive and finite.
  void set_normalization(const nn::Tensor& mean_proj, const nn::Tensor& std_proj, const nn::Tensor& mean_traj,
                         const nn::Tensor& std_traj);
  std::shared_ptr<PModel> proj, traj;  // null when not held (baselines, single stream)
  std::shared_ptr<BModel> blend;       // null unless both streams
  std::shared_ptr<RegressionModel> regress;
  std::shared_ptr<AvatarPoserModel> avatarposer;
  bool is_baseline() const { return options.arch != Arch::DivaTrack; }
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
