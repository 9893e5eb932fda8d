#include "model/model_config.h"

#include <limits>

#include "nn/error.h"

namespace diva::model {

namespace {

using Key = nn::ConfigKey<ModelConfig>;
using nn::Range;
constexpr int64_t kI64Max = std::numeric_limits<int64_t>::max();
// The window, l + 1 frames (§3.1): the data layer's data::kWindow, NetOptions' default.
constexpr int64_t kWindow = 29;
static_assert(NetOptions{}.frames == kWindow);

// A key's field, reached the same way in a mutable config (reading) and a const one
// (writing, checking).
#define FIELD(path) [](auto& c) -> auto& { return c.path; }

// The keys an older build wrote, read so that its configs and checkpoints still load.
std::vector<Key> legacy_keys() {
  std::vector<Key> keys;
  {
    // model.frames: the window length l + 1 (§3.1), never a free choice: the data layer
    // makes 29-frame windows (kWindow), and evaluation, the runtime, the C API and
    // the ONNX export all use that length.
    Key k = Key::integer("model.frames", FIELD(net.frames), kWindow, kWindow,
                         "the window length l + 1 (§3.1). It only ever took one value: the data layer, evaluation, "
                         "the runtime, the C API and the ONNX export all use 29-frame windows. Configs and "
                         "checkpoints written before say `frames = 29`, which is still accepted; any other value "
                         "is an error");
    k.legacy = true;
    k.read = [](const nn::Toml& t, ModelConfig&) {
      if (!t.has("model.frames")) return;
      const int64_t v = t.get_int("model.frames", 0);
      DIVA_CHECK(v == kWindow, t.where("model.frames"), ": key 'model.frames' must be ", kWindow, ", got ", v,
                 ": the window is fixed at ", kWindow,
                 " frames (l + 1, §3.1) by the data layer, evaluation and the runtime; the key is no longer "
                 "written and may be removed");
    };
    keys.push_back(k);
  }
  {
    Key k = Key::start("model.blend_residual", Key::Type::Boolean,
                       "the key `model.blend` replaced: `true` is `blend = \"residual\"`, `false` is `\"paper\"`; "
                       "given with a different `model.blend` it is an error");
    k.legacy = true;
    k.read = [](const nn::Toml& t, ModelConfig& c) {
      if (!t.has("model.blend_residual")) return;
      const bool residual = t.get_bool("model.blend_residual", false);
      NetOptions& n = c.net;
      DIVA_CHECK(!t.has("model.blend") || residual == (n.blend == BlendForm::Residual), t.where("model.blend"),
                 ": keys 'model.blend' and 'model.blend_residual' (", t.where("model.blend_residual"),
                 ") disagree; model.blend replaces model.blend_residual");
      if (!t.has("model.blend")) n.blend = residual ? BlendForm::Residual : BlendForm::Paper;
    };
    k.write = [](const ModelConfig& c) { return std::string(c.net.blend == BlendForm::Residual ? "true" : "false"); };
    k.ok = [](const ModelConfig&) { return true; };  // model.blend holds the value
    keys.push_back(k);
  }
  return keys;
}

std::vector<Key> make_keys() {
  std::vector<Key> k = {
      Key::text("name", FIELD(name), {}, "a label printed in logs"),

      // [model]
      Key::named(
          "model.arch", FIELD(net.arch), std::vector<Arch>{Arch::DivaTrack, Arch::Regress, Arch::AvatarPoser},
          arch_name, parse_arch,
          "`\"divatrack\"`: the F-Model (P-Models + B-Model, §3.7); `\"avatarposer\"`: AvatarPoser as its authors "
          "built it, the Table 2 baseline (its own input: world-frame tracker 6D rotations, angular velocities, "
          "positions and per-frame position differences, 54 per frame, not normalised, no IMU or head "
          "projection; no positional encoding; the last frame's token through two MLPs to the pelvis's global "
          "orientation and the other segments' parent-relative rotations; its loss 0.02 × orientation + "
          "rotations + FK positions, L1; uses `dim`, `heads`, `layers`, `ff`, `dropout`); `\"regress\"`: an "
          "AvatarPoser-style regression on our representation (one transformer encoder over the R_proj input "
          "with our normalisation, IMU and head projection, per-frame MLP regressing the full body; no CVAE, "
          "contacts or blending). The runtime (`divatrack`, `diva::Tracker`) runs only `\"divatrack\"` models "
          "with both streams"),
      with_rule(Key::integer("model.dim", FIELD(net.dim), 1, 65536, "transformer width d"), "a multiple of model.heads",
                [](const ModelConfig& c) { return c.net.heads > 0 && c.net.dim % c.net.heads == 0; }),
      Key::integer("model.heads", FIELD(net.heads), 1, kI64Max, "attention heads (must divide `dim`)"),
      Key::integer("model.layers", FIELD(net.layers), 1, 1024,
                   "layers per transformer encoder (UC, L encoder, L decoder, B)"),
      Key::integer("model.ff", FIELD(net.ff), 1, int64_t(1) << 20, "feed-forward width"),
      Key::number("model.dropout", FIELD(net.dropout), Range::unit_open(), "dropout inside every transformer layer"),
      Key::integer("model.latent", FIELD(net.latent), 1, int64_t(1) << 20, "CVAE latent width (§3.5)"),
      Key::integer("model.dec_hidden", FIELD(net.dec_hidden), 1, int64_t(1) << 20, "conv decoder hidden channels"),
      with_rule(Key::integer("model.dec_kernel", FIELD(net.dec_kernel), 1, 2 * kWindow + 1,
                             "first decoder conv kernel (padding kernel / 2 keeps the window's 29 frames)"),
                "odd", [](const ModelConfig& c) { return c.net.dec_kernel % 2 == 1; }),
      Key::flag("model.norm_first", FIELD(net.norm_first),
                "pre-norm transformer layers (+ final LayerNorm) instead of post-norm"),
      Key::named("model.blend", FIELD(net.blend),
                 std::vector<BlendForm>{BlendForm::Paper, BlendForm::Residual, BlendForm::Weights}, blend_form_name,
                 parse_blend_form,
                 "the B-Model's output: `\"paper\"` decodes the full body and contacts outright (§3.7); `\"residual\"` "
                 "decodes a correction added to the mean of the two P-Models' full bodies (the R_traj one in R_proj), "
                 "contacts outright (`quick.toml`); `\"weights\"` decodes, per frame, one blend weight per segment and "
                 "per foot, w = sigmoid(logit), and outputs w × R_proj stream + (1 − w) × R_traj stream (its tokens: "
                 "the three inputs concatenated per frame). Only `\"weights\"` can copy a stream exactly "
                 "(ARCHITECTURE.md)"),
      with_rule(
          Key::named("model.streams", FIELD(net.streams),
                     std::vector<Streams>{Streams::Both, Streams::Proj, Streams::Traj}, streams_name, parse_streams,
                     "`\"both\"`: two P-Models and the B-Model; `\"proj\"` / `\"traj\"`: one P-Model alone, "
                     "trained on its own terms of Eq. 1 (plus the consistency term on its pose), its output the "
                     "model's (R_traj's re-expressed in R_proj): Table 5's separately trained streams"),
          "\"both\" unless model.arch is \"divatrack\"",
          [](const ModelConfig& c) { return c.net.streams == Streams::Both || c.net.arch == Arch::DivaTrack; }),

      // [cvae]
      Key::flag("cvae.use_contacts", FIELD(use_contacts),
                "false: the contact part of the condition is zero (Table 6 \"w/o contacts\")"),

      // [data]
      Key::named(
          "data.accel", FIELD(features.accel),
          std::vector<AccelSource>{AccelSource::Imu, AccelSource::FiniteDiff, AccelSource::None}, accel_source_name,
          parse_accel_source,
          "acceleration input channels (Table 7): `\"imu\"` (the trackers' free acceleration), `\"finite_diff\"` "
          "((v_t − v_{t−1})·fps of the tracked positions), `\"none\"` (zero). Part of the model: evaluation and "
          "the runtime build the features the same way from the checkpoint's value"),
      Key::flag(
          "data.traj_fallback", FIELD(features.traj_fallback),
          "R_traj for a nearly stationary head (displacement under 5 cm over the window): true blends its forward "
          "smoothly towards R_proj's (ours, features.h); false is the paper's d / |d| however small d is (for "
          "d = 0 exactly, where it is undefined, R_proj's forward). Part of the model like `accel`"),

      // [calib]
      Key::integer("calib.hidden", FIELD(calib_hidden), 1, int64_t(1) << 20, "hidden width"),
  };
  for (const Key& e : legacy_keys()) k.push_back(e);
  return k;
}

#undef FIELD

}  // namespace

const std::vector<nn::ConfigKey<ModelConfig>>& model_config_keys() {
  static const std::vector<Key> keys = make_keys();
  return keys;
}

const nn::ConfigKey<ModelConfig>& model_config_key(const std::string& name) {
  for (const Key& k : model_config_keys())
    if (k.name == name) return k;
  DIVA_FAIL("config: no model key '", name, "'");
}

ModelConfig ModelConfig::from_toml(const nn::Toml& t) {
  ModelConfig c;
  nn::read_keys(model_config_keys(), t, c);
  return c;
}

}  // namespace diva::model
