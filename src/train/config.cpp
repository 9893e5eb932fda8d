#include "train/config.h"

#include <algorithm>
#include <cmath>
#include <sstream>

#include "nn/error.h"

namespace diva::train {

namespace {

model::ConditionSource parse_source(const Toml& t, const std::string& key, model::ConditionSource def) {
  const std::string s = t.get_string(key, def == model::ConditionSource::Predicted ? "predicted" : "ground_truth");
  if (s == "predicted") return model::ConditionSource::Predicted;
  if (s == "ground_truth") return model::ConditionSource::GroundTruth;
  DIVA_FAIL(t.source(), ": key '", key, "' must be \"predicted\" or \"ground_truth\", got \"", s, "\"");
}

const char* source_name(model::ConditionSource s) {
  return s == model::ConditionSource::Predicted ? "predicted" : "ground_truth";
}

const char* schedule_name(nn::LrSchedule::Kind k) {
  switch (k) {
    case nn::LrSchedule::Kind::Constant: return "constant";
    case nn::LrSchedule::Kind::Step: return "step";
    case nn::LrSchedule::Kind::Cosine: return "cosine";
  }
  return "constant";
}

// A key whose string value names one of a set (schedules, architectures, sources): the
// parser's own error, prefixed with the file and the key.
template <class T, class Parse>
T parse_named(const Toml& t, const std::string& key, const std::string& def, Parse parse) {
  const std::string s = t.get_string(key, def);
  try {
    return parse(s);
  } catch (const Error& e) {
    DIVA_FAIL(t.source(), ": key '", key, "': ", e.what());
  }
}

void require(bool ok, const std::string& key, const std::string& what) {
  DIVA_CHECK(ok, "config: key '", key, "' ", what);
}

}  // namespace

TrainConfig TrainConfig::from_toml(const Toml& t) {
  TrainConfig c;
  c.name = t.get_string("name", c.name);
  model::NetOptions& n = c.net;
  n.frames = t.get_int("model.frames", n.frames);
  n.dim = t.get_int("model.dim", n.dim);
  n.heads = t.get_int("model.heads", n.heads);
  n.layers = t.get_int("model.layers", n.layers);
  n.ff = t.get_int("model.ff", n.ff);
  n.dropout = t.get_double("model.dropout", n.dropout);
  n.latent = t.get_int("model.latent", n.latent);
  n.dec_hidden = t.get_int("model.dec_hidden", n.dec_hidden);
  n.dec_kernel = t.get_int("model.dec_kernel", n.dec_kernel);
  n.norm_first = t.get_bool("model.norm_first", n.norm_first);
  n.blend = parse_named<model::BlendForm>(t, "model.blend", model::blend_form_name(n.blend), model::parse_blend_form);
  // model.blend_residual: the key model.blend replaced, still read in older configs and
  // checkpoints (true is blend = "residual").
  if (t.has("model.blend_residual")) {
    const bool residual = t.get_bool("model.blend_residual", false);
    const bool given = t.has("model.blend");
    DIVA_CHECK(!given || residual == (n.blend == model::BlendForm::Residual), t.source(),
               ": keys 'model.blend' and 'model.blend_residual' disagree; model.blend replaces model.blend_residual");
    if (!given) n.blend = residual ? model::BlendForm::Residual : model::BlendForm::Paper;
  }
  n.streams = parse_named<model::Streams>(t, "model.streams", model::streams_name(n.streams), model::parse_streams);
  n.arch = parse_named<model::Arch>(t, "model.arch", model::arch_name(n.arch), model::parse_arch);

  model::LossWeights& w = c.loss;
  w.pose = t.get_double("loss.pose", w.pose);
  w.vel = t.get_double("loss.vel", w.vel);
  w.contact = t.get_double("loss.contact", w.contact);
  w.consist = t.get_double("loss.consist", w.consist);
  w.kl = t.get_double("loss.kl", w.kl);

  CvaeConfig& v = c.cvae;
  v.prev_dropout = t.get_double("cvae.prev_dropout", v.prev_dropout);
  v.prev_dropout_mode = t.get_string("cvae.prev_dropout_mode", v.prev_dropout_mode);
  v.contact_flip = t.get_double("cvae.contact_flip", v.contact_flip);
  v.upper_source = parse_source(t, "cvae.upper_source", v.upper_source);
  v.contact_source = parse_source(t, "cvae.contact_source", v.contact_source);
  v.use_contacts = t.get_bool("cvae.use_contacts", v.use_contacts);
  v.sample_z = t.get_bool("cvae.sample_z", v.sample_z);
  v.prev_rollout = t.get_double("cvae.prev_rollout", v.prev_rollout);
  v.prev_rollout_windows = int(t.get_int("cvae.prev_rollout_windows", v.prev_rollout_windows));
  v.prev_rollout_ramp = t.get_int("cvae.prev_rollout_ramp", v.prev_rollout_ramp);

  OptimConfig& o = c.optim;
  o.optimizer = t.get_string("optim.optimizer", o.optimizer);
  o.lr = t.get_double("optim.lr", o.lr);
  o.weight_decay = t.get_double("optim.weight_decay", o.weight_decay);
  o.clip_grad = t.get_double("optim.clip_grad", o.clip_grad);
  o.schedule.kind = parse_named<nn::LrSchedule::Kind>(t, "optim.schedule", "constant", nn::LrSchedule::parse_kind);
  o.schedule.warmup_steps = t.get_int("optim.warmup_steps", o.schedule.warmup_steps);
  o.schedule.step_size = t.get_int("optim.step_size", o.schedule.step_size);
  o.schedule.gamma = t.get_double("optim.gamma", o.schedule.gamma);
  o.schedule.min_lr = t.get_double("optim.min_lr", o.schedule.min_lr);

  TrainLoopConfig& l = c.train;
  l.steps = t.get_int("train.steps", l.steps);
  l.batch = t.get_int("train.batch", l.batch);
  l.seed = uint64_t(t.get_int("train.seed", int64_t(l.seed)));
  l.threads = int(t.get_int("train.threads", l.threads));
  l.log_every = t.get_int("train.log_every", l.log_every);
  l.val_every = t.get_int("train.val_every", l.val_every);
  l.checkpoint_every = t.get_int("train.checkpoint_every", l.checkpoint_every);
  l.out_dir = t.get_string("train.out_dir", l.out_dir);
  o.schedule.base_lr = o.lr;
  o.schedule.total_steps = l.steps;

  DataConfig& d = c.data;
  d.dir = t.get_string("data.dir", d.dir);
  d.gen_dir = t.get_string("data.gen_dir", d.gen_dir);
  d.gen_seed = uint64_t(t.get_int("data.gen_seed", int64_t(d.gen_seed)));
  d.gen_subjects = int(t.get_int("data.gen_subjects", d.gen_subjects));
  d.gen_test_subjects = int(t.get_int("data.gen_test_subjects", d.gen_test_subjects));
  d.gen_val_subjects = int(t.get_int("data.gen_val_subjects", d.gen_val_subjects));
  d.gen_hours = t.get_double("data.gen_hours", d.gen_hours);
  d.gen_clip_seconds = t.get_double("data.gen_clip_seconds", d.gen_clip_seconds);
  d.stride = int(t.get_int("data.stride", d.stride));
  d.norm_windows = t.get_int("data.norm_windows", d.norm_windows);
  d.accel = parse_named<data::AccelSource>(t, "data.accel", data::accel_source_name(d.accel), data::parse_accel_source);
  d.traj_fallback = t.get_bool("data.traj_fallback", d.traj_fallback);

  for (const auto& [k, f] : data::perturbation_fields(c.augment)) *f = t.get_double("augment." + k, *f);

  c.eval.val_clips = int(t.get_int("eval.val_clips", c.eval.val_clips));
  c.eval.val_max_frames = t.get_int("eval.val_max_frames", c.eval.val_max_frames);

  c.calib.hidden = t.get_int("calib.hidden", c.calib.hidden);
  c.calib.steps = t.get_int("calib.steps", c.calib.steps);
  c.calib.batch = t.get_int("calib.batch", c.calib.batch);
  c.calib.lr = t.get_double("calib.lr", c.calib.lr);

  t.check_all_used();
  try {
    c.validate();
  } catch (const Error& e) {
    DIVA_FAIL(t.source(), ": ", e.what());
  }
  return c;
}

TrainConfig TrainConfig::load(const std::string& path) { return from_toml(Toml::load(path)); }

data::FeatureOptions DataConfig::features() const {
  data::FeatureOptions f;
  f.accel = accel;
  f.traj_fallback = traj_fallback;
  return f;
}

double CvaeConfig::rollout_prob(int64_t step) const {
  if (prev_rollout_ramp <= 0 || step >= prev_rollout_ramp) return prev_rollout;
  return prev_rollout * double(std::max<int64_t>(step, 0)) / double(prev_rollout_ramp);
}

void TrainConfig::validate() const {
  // Upper bounds too: a checkpoint's stored config comes from its file, and these bound
  // what building its model costs before the loader compares it with the file's size.
  require(net.frames >= 3 && net.frames <= 4096, "model.frames", "must be in [3, 4096]");
  require(net.dim > 0 && net.heads > 0 && net.dim % net.heads == 0 && net.dim <= 65536, "model.dim",
          "must be a positive multiple of model.heads, at most 65536");
  require(net.layers > 0 && net.layers <= 1024, "model.layers", "must be in [1, 1024]");
  require(net.ff > 0 && net.ff <= (1 << 20), "model.ff", "must be in [1, 2^20]");
  require(net.dropout >= 0 && net.dropout < 1, "model.dropout", "must be in [0, 1)");
  require(net.latent > 0 && net.latent <= (1 << 20), "model.latent", "must be in [1, 2^20]");
  require(net.dec_hidden > 0 && net.dec_hidden <= (1 << 20), "model.dec_hidden", "must be in [1, 2^20]");
  require(net.dec_kernel > 0 && net.dec_kernel % 2 == 1 && net.dec_kernel <= 2 * net.frames + 1, "model.dec_kernel",
          "must be a positive odd number, at most 2 model.frames + 1");
  for (auto [k, v] : {std::pair{"loss.pose", loss.pose}, {"loss.vel", loss.vel}, {"loss.contact", loss.contact},
                      {"loss.consist", loss.consist}, {"loss.kl", loss.kl}})
    require(v >= 0, k, "must be >= 0");
  require(cvae.prev_dropout >= 0 && cvae.prev_dropout < 1, "cvae.prev_dropout", "must be in [0, 1)");
  require(cvae.prev_dropout_mode == "element" || cvae.prev_dropout_mode == "sample", "cvae.prev_dropout_mode",
          "must be \"element\" or \"sample\"");
  require(cvae.contact_flip >= 0 && cvae.contact_flip <= 1, "cvae.contact_flip", "must be in [0, 1]");
  require(cvae.prev_rollout >= 0 && cvae.prev_rollout <= 1, "cvae.prev_rollout", "must be in [0, 1]");
  require(cvae.prev_rollout_windows >= 1, "cvae.prev_rollout_windows", "must be at least 1");
  require(cvae.prev_rollout_ramp >= 0, "cvae.prev_rollout_ramp", "must be >= 0 (0: no ramp)");
  require(cvae.prev_rollout == 0 || net.arch == model::Arch::DivaTrack, "cvae.prev_rollout",
          "needs model.arch = \"divatrack\" (the baselines have no previous lower body)");
  require(net.streams == model::Streams::Both || net.arch == model::Arch::DivaTrack, "model.streams",
          "applies to model.arch = \"divatrack\" only");
  require(optim.optimizer == "adam" || optim.optimizer == "adamw", "optim.optimizer", "must be \"adam\" or \"adamw\"");
  require(optim.lr > 0, "optim.lr", "must be positive");
  require(optim.weight_decay >= 0, "optim.weight_decay", "must be >= 0");
  require(optim.clip_grad >= 0, "optim.clip_grad", "must be >= 0 (0 disables clipping)");
  require(optim.schedule.warmup_steps >= 0, "optim.warmup_steps", "must be >= 0");
  require(optim.schedule.step_size > 0, "optim.step_size", "must be positive");
  require(train.steps > 0, "train.steps", "must be positive");
  require(train.batch > 0, "train.batch", "must be positive");
  require(train.threads >= 0, "train.threads", "must be >= 0");
  require(train.log_every > 0, "train.log_every", "must be positive");
  require(train.val_every > 0, "train.val_every", "must be positive");
  require(train.checkpoint_every > 0, "train.checkpoint_every", "must be positive");
  require(data.gen_subjects >= data.gen_test_subjects + data.gen_val_subjects + 1, "data.gen_subjects",
          "must leave at least one training subject after the test and validation subjects");
  require(data.gen_hours > 0, "data.gen_hours", "must be positive");
  require(data.gen_clip_seconds >= 2, "data.gen_clip_seconds", "must be at least 2 s");
  require(data.stride > 0, "data.stride", "must be positive");
  require(data.norm_windows > 0, "data.norm_windows", "must be positive");
  {
    data::TrackerPerturbation a = augment;
    for (const auto& [k, f] : data::perturbation_fields(a)) {
      const double hi = data::perturbation_max(k);
      DIVA_CHECK(std::isfinite(*f) && *f >= 0 && *f <= hi, "config: key 'augment.", k, "' must be in [0, ", hi, "]");
    }
    require(a.latency_frames == std::floor(a.latency_frames), "augment.latency_frames", "must be a whole number of frames");
  }
  require(eval.val_clips >= 0, "eval.val_clips", "must be >= 0");
  require(eval.val_max_frames > 0, "eval.val_max_frames", "must be positive");
  require(calib.hidden > 0 && calib.steps > 0 && calib.batch > 0 && calib.lr > 0, "calib",
          "hidden, steps, batch and lr must be positive");
  require(calib.hidden <= (1 << 20), "calib.hidden", "must be at most 2^20");
}

std::string TrainConfig::to_toml() const {
  std::ostringstream s;
  s.precision(17);
  auto str = [](const std::string& v) {  // a TOML basic string: backslash, quote, newline, tab escaped
    std::string out = "\"";
    for (char c : v) {
      if (c == '\\' || c == '"') out += '\\', out += c;
      else if (c == '\n') out += "\\n";
      else if (c == '\t') out += "\\t";
      else out += c;
    }
    return out + "\"";
  };
  auto b = [](bool v) { return v ? "true" : "false"; };
  s << "name = " << str(name) << "\n\n[model]\n"
    << "frames = " << net.frames << "\ndim = " << net.dim << "\nheads = " << net.heads << "\nlayers = " << net.layers
    << "\nff = " << net.ff << "\ndropout = " << net.dropout << "\nlatent = " << net.latent
    << "\ndec_hidden = " << net.dec_hidden << "\ndec_kernel = " << net.dec_kernel << "\nnorm_first = " << b(net.norm_first)
    << "\narch = " << str(model::arch_name(net.arch)) << "\nblend = " << str(model::blend_form_name(net.blend))
    << "\nstreams = " << str(model::streams_name(net.streams))
    << "\n\n[loss]\npose = " << loss.pose << "\nvel = " << loss.vel << "\ncontact = " << loss.contact
    << "\nconsist = " << loss.consist << "\nkl = " << loss.kl
    << "\n\n[cvae]\nprev_dropout = " << cvae.prev_dropout << "\nprev_dropout_mode = " << str(cvae.prev_dropout_mode)
    << "\ncontact_flip = " << cvae.contact_flip
    << "\nupper_source = " << str(source_name(cvae.upper_source))
    << "\ncontact_source = " << str(source_name(cvae.contact_source)) << "\nuse_contacts = " << b(cvae.use_contacts)
    << "\nsample_z = " << b(cvae.sample_z) << "\nprev_rollout = " << cvae.prev_rollout
    << "\nprev_rollout_windows = " << cvae.prev_rollout_windows << "\nprev_rollout_ramp = " << cvae.prev_rollout_ramp
    << "\n\n[optim]\noptimizer = " << str(optim.optimizer) << "\nlr = " << optim.lr
    << "\nweight_decay = " << optim.weight_decay << "\nclip_grad = " << optim.clip_grad
    << "\nschedule = " << str(schedule_name(optim.schedule.kind)) << "\nwarmup_steps = " << optim.schedule.warmup_steps
    << "\nstep_size = " << optim.schedule.step_size << "\ngamma = " << optim.schedule.gamma
    << "\nmin_lr = " << optim.schedule.min_lr
    << "\n\n[train]\nsteps = " << train.steps << "\nbatch = " << train.batch << "\nseed = " << train.seed
    << "\nthreads = " << train.threads << "\nlog_every = " << train.log_every << "\nval_every = " << train.val_every
    << "\ncheckpoint_every = " << train.checkpoint_every << "\nout_dir = " << str(train.out_dir)
    << "\n\n[data]\ndir = " << str(data.dir) << "\ngen_dir = " << str(data.gen_dir) << "\ngen_seed = " << data.gen_seed
    << "\ngen_subjects = " << data.gen_subjects << "\ngen_test_subjects = " << data.gen_test_subjects
    << "\ngen_val_subjects = " << data.gen_val_subjects << "\ngen_hours = " << data.gen_hours
    << "\ngen_clip_seconds = " << data.gen_clip_seconds << "\nstride = " << data.stride
    << "\nnorm_windows = " << data.norm_windows << "\naccel = " << str(data::accel_source_name(data.accel))
    << "\ntraj_fallback = " << b(data.traj_fallback)
    << "\n\n[augment]";
  {
    data::TrackerPerturbation a = augment;
    for (const auto& [k, f] : data::perturbation_fields(a)) s << "\n" << k << " = " << *f;
  }
  s << "\n\n[eval]\nval_clips = " << eval.val_clips << "\nval_max_frames = " << eval.val_max_frames
    << "\n\n[calib]\nhidden = " << calib.hidden << "\nsteps = " << calib.steps << "\nbatch = " << calib.batch
    << "\nlr = " << calib.lr << "\n";
  return s.str();
}

}  // namespace diva::train
