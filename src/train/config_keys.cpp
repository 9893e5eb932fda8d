#include "train/config_keys.h"

#include <cmath>
#include <limits>
#include <sstream>

#include "data/augment.h"
#include "model/model_config.h"
#include "nn/error.h"

namespace diva::train {

namespace {

using Key = ConfigKey;
using nn::Range;
constexpr int64_t kIntMax = std::numeric_limits<int>::max();
constexpr int64_t kI64Max = std::numeric_limits<int64_t>::max();

// A key's field, reached the same way in a mutable config (reading) and a const one
// (writing, checking).
#define FIELD(path) [](auto& c) -> auto& { return c.path; }

// The model's key of this name (model/model_config.cpp), bound through TrainConfig::model.
Key model_key(const char* name) {
  return Key::lift(model::model_config_key(name), [](auto& c) -> auto& { return c.model; });
}

const char* source_name(model::ConditionSource s) {
  return s == model::ConditionSource::Predicted ? "predicted" : "ground_truth";
}
model::ConditionSource parse_source(const std::string& s) {
  if (s == "predicted") return model::ConditionSource::Predicted;
  if (s == "ground_truth") return model::ConditionSource::GroundTruth;
  DIVA_FAIL("condition source '", s, "' is not \"predicted\" or \"ground_truth\"");
}

const char* schedule_name(nn::LrSchedule::Kind k) {
  switch (k) {
    case nn::LrSchedule::Kind::Constant: return "constant";
    case nn::LrSchedule::Kind::Step: return "step";
    case nn::LrSchedule::Kind::Cosine: return "cosine";
  }
  return "constant";
}

std::vector<Key> make_keys() {
  using model::Arch;
  using model::ConditionSource;
  using Kind = nn::LrSchedule::Kind;
  std::vector<Key> k = {
      model_key("name"),
      // [model]: the model's keys, inserted below
      // [loss]
      Key::number("loss.pose", FIELD(loss.pose), Range::at_least(0), "L1 pose terms (upper/lower per stream, full)"),
      Key::number("loss.vel", FIELD(loss.vel), Range::at_least(0), "L2 velocity terms"),
      Key::number("loss.contact", FIELD(loss.contact), Range::at_least(0), "BCE contact terms (proj, traj, blend)"),
      Key::number("loss.consist", FIELD(loss.consist), Range::at_least(0), "contact-consistency term"),
      Key::number("loss.kl", FIELD(loss.kl), Range::at_least(0), "KL terms (proj, traj)"),

      // [cvae]
      Key::number("cvae.prev_dropout", FIELD(cvae.prev_dropout), Range::unit_open(),
                  "dropout on the previous-window lower body during training"),
      Key::text(
          "cvae.prev_dropout_mode", FIELD(cvae.prev_dropout_mode), {"element", "sample"},
          "`\"element\"`: per-value inverted dropout as `nn.Dropout` (kept values × 1/(1−p)); `\"sample\"`: a "
          "sample's whole previous lower body is zeroed with probability p, else kept unscaled, so what the model "
          "sees at inference (a full, unscaled history) also occurs in training"),
      Key::number("cvae.contact_flip", FIELD(cvae.contact_flip), Range::closed(0, 1),
                  "fraction of ground-truth contact labels flipped during training"),
      Key::named("cvae.upper_source", FIELD(cvae.upper_source),
                 std::vector<ConditionSource>{ConditionSource::Predicted, ConditionSource::GroundTruth}, source_name,
                 parse_source,
                 "upper body in the condition during training: `\"predicted\"` (UC output) or `\"ground_truth\"`"),
      Key::named("cvae.contact_source", FIELD(cvae.contact_source),
                 std::vector<ConditionSource>{ConditionSource::GroundTruth, ConditionSource::Predicted}, source_name,
                 parse_source,
                 "contacts in the condition during training: `\"ground_truth\"` (flipped) or `\"predicted\"`"),
      model_key("cvae.use_contacts"),
      Key::flag("cvae.sample_z", FIELD(cvae.sample_z),
                "at inference, z ~ N(0, I) from a seeded RNG (true) or z = 0 (false)"),
      with_rule(Key::number("cvae.prev_rollout", FIELD(cvae.prev_rollout), Range::closed(0, 1),
                            "scheduled sampling against exposure bias: the probability that a training window's "
                            "previous lower body is the model's own prediction instead of the ground truth. The model "
                            "runs as at inference (eval mode, no gradients, z as `sample_z`) over the "
                            "`prev_rollout_windows` windows before it, the first with no history, each later one fed "
                            "the one before, exactly as the online protocol slides (tested equal); a clip's first "
                            "window has no history. The 90 % dropout still applies. Costs up to `prev_rollout × "
                            "prev_rollout_windows` extra no-gradient forwards of the P-Models per step"),
                "0 unless model.arch is \"divatrack\" (the baselines have no previous lower body)",
                [](const TrainConfig& c) { return c.cvae.prev_rollout == 0 || c.model.net.arch == Arch::DivaTrack; }),
      Key::integer("cvae.prev_rollout_windows", FIELD(cvae.prev_rollout_windows), 1, kIntMax,
                   "windows rolled out before each chosen window"),
      Key::integer("cvae.prev_rollout_ramp", FIELD(cvae.prev_rollout_ramp), 0, kI64Max,
                   "steps over which the probability rises linearly from 0 to `prev_rollout` (0: from the start)"),

      // [optim]
      Key::text("optim.optimizer", FIELD(optim.optimizer), {"adam", "adamw"}, "the optimizer"),
      Key::number("optim.lr", FIELD(optim.lr), Range::positive(), "learning rate (§3.8)"),
      Key::number("optim.weight_decay", FIELD(optim.weight_decay), Range::at_least(0),
                  "L2 (Adam) or decoupled (AdamW) decay"),
      Key::number("optim.clip_grad", FIELD(optim.clip_grad), Range::at_least(0),
                  "max global gradient norm; 0 disables clipping"),
      Key::named("optim.schedule", FIELD(optim.schedule.kind),
                 std::vector<Kind>{Kind::Constant, Kind::Step, Kind::Cosine}, schedule_name, nn::LrSchedule::parse_kind,
                 "the learning-rate schedule"),
      Key::integer("optim.warmup_steps", FIELD(optim.schedule.warmup_steps), 0, kI64Max,
                   "linear warm-up steps (all schedules)"),
      Key::integer("optim.step_size", FIELD(optim.schedule.step_size), 1, kI64Max,
                   "step schedule: multiply the rate by `gamma` every `step_size` steps after warm-up"),
      Key::number("optim.gamma", FIELD(optim.schedule.gamma), Range::finite(), "step schedule: the factor"),
      Key::number("optim.min_lr", FIELD(optim.schedule.min_lr), Range::finite(), "cosine schedule floor"),

      // [train]
      Key::integer("train.steps", FIELD(train.steps), 1, kI64Max, "optimizer steps (§3.8)"),
      Key::integer("train.batch", FIELD(train.batch), 1, kI64Max, "windows per step (§3.8)"),
      Key::integer("train.seed", FIELD(train.seed), 0, kI64Max, "seeds weights, data order, CVAE noise and dropout"),
      Key::integer("train.threads", FIELD(train.threads), 0, kIntMax,
                   "threads (per rank); 0 = OMP_NUM_THREADS or all cores (shared by the ranks of a node)"),
      with_rule(Key::integer("train.chunk", FIELD(train.chunk), 0, kI64Max,
                             "windows per gradient chunk: the step runs chunk by chunk (BatchNorm over each chunk, "
                             "noise per chunk) and sums the gradients in a fixed tree, the same for any number of "
                             "MPI ranks; needed under mpirun. 0 = the whole batch at once"),
                "0, or a divisor of train.batch that leaves a power of two of chunks",
                [](const TrainConfig& c) {
                  if (c.train.chunk == 0) return true;
                  if (c.train.batch % c.train.chunk != 0) return false;
                  const int64_t k = c.train.batch / c.train.chunk;
                  return (k & (k - 1)) == 0;
                }),
      Key::number("train.bucket_mb", FIELD(train.bucket_mb), Range::at_least(0),
                  "MB of gradients per bucket reduced across MPI ranks while the backward pass goes on "
                  "(as PyTorch DDP); 0 = the whole gradient after it. The weights are the same either way; "
                  "worth it where a core per node is left free for the reducing thread"),
      Key::integer("train.log_every", FIELD(train.log_every), 1, kI64Max,
                   "console line with every term every N steps (the CSV gets every step)"),
      Key::integer("train.val_every", FIELD(train.val_every), 1, kI64Max,
                   "online validation every N steps (and at the end)"),
      Key::integer("train.checkpoint_every", FIELD(train.checkpoint_every), 1, kI64Max,
                   "write `last.h5` every N steps (and on Ctrl-C / at the end)"),
      Key::text("train.out_dir", FIELD(train.out_dir), {}, "output folder"),

      // [data]
      Key::text("data.dir", FIELD(data.dir), {},
                "dataset folder with `manifest.tsv`; empty: generate one into `gen_dir`"),
      Key::text("data.gen_dir", FIELD(data.gen_dir), {},
                "where the generated dataset goes; re-used when present, if its `generator.txt` matches the `gen_*` "
                "options (else a clear error naming the options that differ)"),
      Key::integer("data.gen_seed", FIELD(data.gen_seed), 0, kI64Max, "generator seed"),
      with_rule(Key::integer("data.gen_subjects", FIELD(data.gen_subjects), 1, kIntMax,
                             "generated subjects (split by subject)"),
                "more than data.gen_test_subjects + data.gen_val_subjects (one training subject at least)",
                [](const TrainConfig& c) {
                  return int64_t(c.data.gen_subjects) >=
                         int64_t(c.data.gen_test_subjects) + int64_t(c.data.gen_val_subjects) + 1;
                }),
      Key::integer("data.gen_test_subjects", FIELD(data.gen_test_subjects), 0, kIntMax, "held-out test subjects"),
      Key::integer("data.gen_val_subjects", FIELD(data.gen_val_subjects), 0, kIntMax, "held-out validation subjects"),
      Key::number("data.gen_hours", FIELD(data.gen_hours), Range::positive(), "hours of motion to generate"),
      Key::number("data.gen_clip_seconds", FIELD(data.gen_clip_seconds), Range::at_least(2), "clip length, s"),
      Key::integer("data.stride", FIELD(data.stride), 1, kIntMax, "raw frames between training windows"),
      Key::integer("data.norm_windows", FIELD(data.norm_windows), 1, kI64Max,
                   "windows sampled for the normalisation statistics and the mean pose"),
      Key::flag("data.shard", FIELD(data.shard),
                "each gradient chunk (train.chunk > 0) draws from its own fixed share of the training clips (dealt "
                "by the manifest's lengths), so each MPI rank reads only its chunks' clips; the normalisation "
                "statistics and mean pose are summed over the shares (norm_windows / chunks windows each). The same "
                "for any number of ranks"),
      model_key("data.accel"),
      model_key("data.traj_fallback"),
  };
  // [model]: the network's keys, all the model's, after `name`.
  std::vector<Key> net;
  for (const nn::ConfigKey<model::ModelConfig>& m : model::model_config_keys())
    if (!m.legacy && m.section() == "model") net.push_back(model_key(m.name.c_str()));
  k.insert(k.begin() + 1, net.begin(), net.end());

  // [augment]: the data layer's perturbation keys.
  for (const data::PerturbationKey& p : data::perturbation_keys()) {
    double data::TrackerPerturbation::*m = p.field;
    const std::string name = std::string("augment.") + p.name;
    Key a = Key::number(
        name.c_str(), [m](auto& c) -> auto& { return c.augment.*m; }, Range::closed(0, p.max), p.doc);
    if (m == &data::TrackerPerturbation::latency_frames)
      a = with_rule(a, "a whole number",
                    [m](const TrainConfig& c) { return c.augment.*m == std::floor(c.augment.*m); });
    k.push_back(a);
  }

  k.insert(k.end(),
           {
               // [eval]
               Key::integer("eval.val_clips", FIELD(eval.val_clips), 0, kIntMax, "validation clips used"),
               Key::integer("eval.val_max_frames", FIELD(eval.val_max_frames), 1, kI64Max, "predicted frames per clip"),
               // [calib]
               model_key("calib.hidden"),
               Key::integer("calib.steps", FIELD(calib.steps), 1, kI64Max, "training steps"),
               Key::integer("calib.batch", FIELD(calib.batch), 1, kI64Max, "samples per step"),
               Key::number("calib.lr", FIELD(calib.lr), Range::positive(), "learning rate"),
           });
  for (const nn::ConfigKey<model::ModelConfig>& m : model::model_config_keys())
    if (m.legacy) k.push_back(model_key(m.name.c_str()));
  return k;
}

#undef FIELD

// A Markdown table cell: a pipe would end it.
std::string cell(const std::string& s) {
  std::string out;
  for (char c : s) {
    if (c == '|') out += '\\';
    out += c;
  }
  return out;
}

constexpr const char* kDocHeader = R"(# Config keys

<!-- Generated by `divatrain config-doc` from the key tables in src/model/model_config.cpp
     (the model's keys) and src/train/config_keys.cpp (the trainer's): edit a table, then
     run `divatrain config-doc > docs/CONFIG.md`. A test (tests/train/test_config.cpp)
     fails while this file and the tables differ. -->

`divatrain` reads TOML (`configs/paper.toml`, `quick.toml`, `ci.toml`, `shipped.toml`,
`ablation.toml` and the variants in `configs/ablations/`). Every key is optional; absent
keys take the defaults below (the paper's values). An unknown key, a wrong type or a value
outside what the key allows stops with a message naming the file, the line, the key, what
it must be and what it was. Any key can be overridden on the command line:
`--set train.steps=100`. The resolved config is stored in every checkpoint, so a checkpoint
alone rebuilds its model (its architecture, and the features it was trained on). As a
checkpoint may come from anyone, the model keys have upper bounds too (below), and a loader
builds the model a stored config describes only if its parameters fit the file
(docs/FORMAT.md).

A config can start from another: a top-level `base = "other.toml"` (a path relative to the
file) loads that config first and then applies this file's keys over it. The ablation
variants use this: `configs/ablations/no_contacts.toml` is `base = "../ablation.toml"` plus
`[cvae] use_contacts = false`.

The configs in the tree: `paper.toml` (§3.8's hyper-parameters), `quick.toml` (a small
model, about 15 minutes on 2 cores), `ci.toml` (seconds; the tests), `shipped.toml` (the
model in `models/`, `scripts/train_shipped.sh`), `ablation.toml` (the shared setting of
`scripts/ablations.sh`, which sets the seeds and step budgets).

The window is 29 frames (l + 1, §3.1) everywhere: the data layer, evaluation, the runtime
and the ONNX export; it is not a key (`model.frames`, below, is still read from older files).
)";

}  // namespace

const std::vector<ConfigKey>& config_keys() {
  static const std::vector<ConfigKey> keys = make_keys();
  return keys;
}

const std::vector<ConfigSection>& config_sections() {
  static const std::vector<ConfigSection> sections = {
      {"", ""},
      {"model", "The network (§3.4–3.7)."},
      {"loss", "Eq. 1 weights (§3.8)."},
      {"cvae", "L-Model conditioning (§3.5)."},
      {"optim", "The optimizer and the learning-rate schedule."},
      {"train", "The training loop."},
      {"data", "The dataset: a folder, or one the synthetic generator makes."},
      {"augment",
       "What a real headset does to the tracker input (src/data/augment.h): each window's input perturbed with a "
       "fresh draw while training; targets never. All 0 (off) by default. `divaeval --perturb key=value,...` "
       "applies the same perturbations at test time (one draw per clip)."},
      {"eval", "Validation during training (online protocol)."},
      {"calib", "The calibration MLP (§3.3), `divatrain calib`."},
  };
  return sections;
}

const ConfigKey& config_key(const std::string& name) {
  for (const ConfigKey& k : config_keys())
    if (k.name == name) return k;
  DIVA_FAIL("config: no key '", name, "'");
}

std::string config_doc() {
  const TrainConfig defaults;
  std::ostringstream s;
  s << kDocHeader;
  auto row = [&](const ConfigKey& k, bool with_default) {
    const std::string allowed = k.allowed();
    s << "| `" << k.name << "` | " << k.type_name() << " | ";
    if (with_default) s << '`' << cell(k.write(defaults)) << "` | ";
    s << (allowed.empty() ? "any" : cell(allowed)) << " | " << cell(k.doc) << " |\n";
  };
  for (const ConfigSection& sec : config_sections()) {
    s << "\n## " << (sec.name.empty() ? "Top level" : "[" + sec.name + "]") << "\n\n";
    if (!sec.doc.empty()) s << sec.doc << "\n\n";
    s << "| key | type | default | allowed | meaning |\n|---|---|---|---|---|\n";
    for (const ConfigKey& k : config_keys())
      if (!k.legacy && k.section() == sec.name) row(k, true);
  }
  s << "\n## Keys read from older configs and checkpoints\n\n"
       "Never written; read so that configs and checkpoints made by earlier builds still load.\n\n"
       "| key | type | allowed | meaning |\n|---|---|---|---|\n";
  for (const ConfigKey& k : config_keys())
    if (k.legacy) row(k, false);
  return s.str();
}

}  // namespace diva::train
