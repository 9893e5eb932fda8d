// TOML reader and training config: values, defaults, round trip, and errors that name the
// key, the file and the line.
#include <catch2/catch.hpp>

#include <filesystem>
#include <fstream>

#include "train/config.h"
#include "support/helpers.h"

using diva::test::error_of;

using namespace diva;
using namespace diva::train;

TEST_CASE("toml: tables, scalars, arrays, comments", "[config]") {
  Toml t = Toml::parse(R"(
name = "quick"   # trailing comment
[model]
dim = 64
dropout = 0.1
norm_first = true
[data.sub]
names = ["a", "b # not a comment"]
big = 1_000
)", "test.toml");
  CHECK(t.get_string("name", "") == "quick");
  CHECK(t.get_int("model.dim", 0) == 64);
  CHECK(t.get_double("model.dropout", 0) == 0.1);
  CHECK(t.get_double("model.dim", 0) == 64.0);
  CHECK(t.get_bool("model.norm_first", false));
  CHECK(t.get_strings("data.sub.names", {}) == std::vector<std::string>{"a", "b # not a comment"});
  CHECK(t.get_int("data.sub.big", 0) == 1000);
  CHECK(t.get_int("missing", 7) == 7);
  t.check_all_used();
}

TEST_CASE("toml: malformed input names file and line", "[config]") {
  CHECK(error_of([] { Toml::parse("a = 1\nb 2\n", "x.toml"); }).find("x.toml:2: expected 'key = value'") != std::string::npos);
  CHECK(error_of([] { Toml::parse("[model\n", "x.toml"); }).find("x.toml:1: malformed table header") != std::string::npos);
  CHECK(error_of([] { Toml::parse("a = \"open\n", "x.toml"); }).find("unterminated string") != std::string::npos);
  CHECK(error_of([] { Toml::parse("a = 1\na = 2\n", "x.toml"); }).find("defined twice") != std::string::npos);
  CHECK(error_of([] { Toml::parse("a = 1x\n", "x.toml"); }).find("cannot read value '1x'") != std::string::npos);
  Toml t = Toml::parse("[train]\nsteps = \"ten\"\n", "x.toml");
  CHECK(error_of([&] { t.get_int("train.steps", 0); }).find("x.toml:2: key 'train.steps' must be an integer, got string") !=
        std::string::npos);
}

TEST_CASE("config: unknown keys and bad values are named", "[config]") {
  const std::string unk = error_of([] { TrainConfig::from_toml(Toml::parse("[train]\nstpes = 5\n", "bad.toml")); });
  CHECK(unk.find("bad.toml") != std::string::npos);
  CHECK(unk.find("unknown key 'train.stpes' (line 2)") != std::string::npos);
  const std::string val = error_of([] { TrainConfig::from_toml(Toml::parse("[model]\ndim = 30\nheads = 8\n", "b.toml")); });
  CHECK(val.find("model.dim") != std::string::npos);
  CHECK(error_of([] { TrainConfig::from_toml(Toml::parse("[optim]\nschedule = \"linear\"\n", "b.toml")); })
            .find("optim.schedule") != std::string::npos);
  CHECK(error_of([] { TrainConfig::from_toml(Toml::parse("[cvae]\nupper_source = \"gt\"\n", "b.toml")); })
            .find("cvae.upper_source") != std::string::npos);
  CHECK(error_of([] { TrainConfig::from_toml(Toml::parse("[train]\nbatch = 0\n", "b.toml")); }).find("train.batch") !=
        std::string::npos);
  // Upper bounds: a checkpoint's stored config comes from its file (issue 18).
  for (const char* text : {"[model]\ndim = 131072\nheads = 8\n", "[model]\nlayers = 5000\n", "[model]\nff = 2000000\n",
                           "[model]\nframes = 5000\n", "[model]\ndec_kernel = 61\n", "[calib]\nhidden = 2000000\n"}) {
    const std::string e = error_of([&] { TrainConfig::from_toml(Toml::parse(text, "b.toml")); });
    INFO(text);
    CHECK(e.find("must be") != std::string::npos);
  }
}

TEST_CASE("config: defaults follow the paper, and the dump round-trips", "[config]") {
  TrainConfig c = TrainConfig::from_toml(Toml::parse("", "empty"));
  CHECK(c.net.dim == 256);
  CHECK(c.net.heads == 8);
  CHECK(c.net.layers == 3);
  CHECK(c.net.frames == 29);
  CHECK(c.loss.vel == 0.1);
  CHECK(c.loss.consist == 1e-5);
  CHECK(c.optim.lr == 1e-4);
  CHECK(c.train.batch == 256);
  CHECK(c.cvae.prev_dropout == 0.9);
  Toml t = Toml::parse("name = \"x\"\n[model]\ndim = 32\nheads = 4\n[optim]\nschedule = \"cosine\"\nwarmup_steps = 10\n", "x");
  TrainConfig a = TrainConfig::from_toml(t);
  TrainConfig b = TrainConfig::from_toml(Toml::parse(a.to_toml(), "dump"));
  CHECK(a.to_toml() == b.to_toml());
  CHECK(b.net.dim == 32);
  CHECK(b.optim.schedule.kind == nn::LrSchedule::Kind::Cosine);
  CHECK(b.optim.schedule.total_steps == b.train.steps);
  // Command-line overrides.
  Toml o = Toml::parse(a.to_toml(), "dump");
  o.set_from_string("train.steps=12");
  CHECK(TrainConfig::from_toml(o).train.steps == 12);
}

TEST_CASE("config: [augment] keys default to off, parse, round-trip and are checked", "[config]") {
  CHECK(!TrainConfig::from_toml(Toml::parse("", "empty")).augment.any());
  const TrainConfig a = TrainConfig::from_toml(Toml::parse(
      "[augment]\npos_noise = 0.002\nrot_noise_deg = 1\nimu_noise = 0.3\nimu_bias = 0.2\ngravity_tilt_deg = 2\n"
      "latency_frames = 2\nwrist_offset = 0.08\nimu_heading_deg = 10\n",
      "aug.toml"));
  CHECK(a.augment.pos_noise == 0.002);
  CHECK(a.augment.latency_frames == 2);
  CHECK(a.augment.imu_heading_deg == 10);
  const TrainConfig b = TrainConfig::from_toml(Toml::parse(a.to_toml(), "dump"));
  CHECK(b.augment.describe() == a.augment.describe());
  CHECK(error_of([] { TrainConfig::from_toml(Toml::parse("[augment]\nimu_bias = -1\n", "b.toml")); })
            .find("augment.imu_bias") != std::string::npos);
  CHECK(error_of([] { TrainConfig::from_toml(Toml::parse("[augment]\nwrist_offset = 2\n", "b.toml")); })
            .find("config: key 'augment.wrist_offset' must be in [0, 1]") != std::string::npos);
  CHECK(error_of([] { TrainConfig::from_toml(Toml::parse("[augment]\nlatency_frames = 1.5\n", "b.toml")); })
            .find("whole number") != std::string::npos);
  CHECK(error_of([] { TrainConfig::from_toml(Toml::parse("[augment]\nheading = 1\n", "b.toml")); })
            .find("unknown key 'augment.heading'") != std::string::npos);
}

TEST_CASE("config: the shipped configs load", "[config]") {
  for (const char* f :
       {"paper.toml", "quick.toml", "ci.toml", "shipped.toml", "ablation.toml", "ablations/blend.toml",
        "ablations/blend_weights.toml", "ablations/rollout.toml", "ablations/no_contacts.toml",
        "ablations/accel_none.toml", "ablations/accel_fd.toml", "ablations/proj_only.toml", "ablations/traj_only.toml",
        "ablations/traj_nofallback.toml", "ablations/avatarposer.toml", "ablations/regress.toml"}) {
    INFO(f);
    TrainConfig c = TrainConfig::load(std::string(DIVA_SOURCE_DIR) + "/configs/" + f);
    CHECK(c.train.steps > 0);
  }
}

TEST_CASE("config: model.arch, model.blend, model.streams, data.accel and the rollout keys round-trip", "[config]") {
  TrainConfig c = TrainConfig::from_toml(Toml::parse(
      "[model]\narch = \"avatarposer\"\nblend = \"weights\"\n[data]\naccel = \"finite_diff\"\ntraj_fallback = false\n", "x"));
  CHECK(c.net.arch == model::Arch::AvatarPoser);
  CHECK(c.net.blend == model::BlendForm::Weights);
  CHECK(c.data.accel == data::AccelSource::FiniteDiff);
  CHECK_FALSE(c.data.traj_fallback);
  CHECK_FALSE(c.data.features().traj_fallback);
  CHECK(c.data.features().accel == data::AccelSource::FiniteDiff);
  TrainConfig d = TrainConfig::from_toml(Toml::parse(c.to_toml(), "dump"));
  CHECK(d.net.arch == model::Arch::AvatarPoser);
  CHECK(d.net.blend == model::BlendForm::Weights);
  CHECK(d.data.accel == data::AccelSource::FiniteDiff);
  CHECK_FALSE(d.data.traj_fallback);
  TrainConfig r = TrainConfig::from_toml(Toml::parse(
      "[model]\nstreams = \"traj\"\n[cvae]\nprev_rollout = 0.5\nprev_rollout_windows = 3\nprev_rollout_ramp = 100\n", "r"));
  TrainConfig r2 = TrainConfig::from_toml(Toml::parse(r.to_toml(), "dump"));
  CHECK(r2.net.streams == model::Streams::Traj);
  CHECK(r2.cvae.prev_rollout == 0.5);
  CHECK(r2.cvae.prev_rollout_windows == 3);
  CHECK(r2.cvae.prev_rollout_ramp == 100);
  // The ramp: linear from 0 to prev_rollout over its steps, then constant.
  CHECK(r2.cvae.rollout_prob(0) == 0.0);
  CHECK(r2.cvae.rollout_prob(50) == Approx(0.25));
  CHECK(r2.cvae.rollout_prob(100) == 0.5);
  CHECK(r2.cvae.rollout_prob(5000) == 0.5);
  const TrainConfig def = TrainConfig::from_toml(Toml::parse("", "empty"));
  CHECK(def.net.arch == model::Arch::DivaTrack);
  CHECK(def.net.blend == model::BlendForm::Paper);  // the paper's B-Model
  CHECK(def.net.streams == model::Streams::Both);
  CHECK(def.data.accel == data::AccelSource::Imu);
  CHECK(def.data.traj_fallback);
  CHECK(def.cvae.prev_rollout == 0.0);
  CHECK(def.cvae.rollout_prob(1000) == 0.0);
  // The key model.blend replaced is still read (configs and checkpoints written before).
  CHECK(TrainConfig::from_toml(Toml::parse("[model]\nblend_residual = true\n", "old")).net.blend == model::BlendForm::Residual);
  CHECK(TrainConfig::from_toml(Toml::parse("[model]\nblend_residual = false\n", "old")).net.blend == model::BlendForm::Paper);
  CHECK(error_of([] { TrainConfig::from_toml(Toml::parse("[model]\nblend_residual = true\nblend = \"weights\"\n", "both")); })
            .find("disagree") != std::string::npos);
  const std::string a = error_of([] { TrainConfig::from_toml(Toml::parse("[model]\narch = \"poser\"\n", "b.toml")); });
  CHECK(a.find("b.toml: key 'model.arch'") != std::string::npos);
  CHECK(a.find("divatrack, regress, avatarposer") != std::string::npos);
  CHECK(error_of([] { TrainConfig::from_toml(Toml::parse("[model]\nblend = \"mean\"\n", "b.toml")); })
            .find("b.toml: key 'model.blend'") != std::string::npos);
  const std::string e = error_of([] { TrainConfig::from_toml(Toml::parse("[data]\naccel = \"fd\"\n", "b.toml")); });
  CHECK(e.find("b.toml: key 'data.accel'") != std::string::npos);
  CHECK(e.find("imu, finite_diff, none") != std::string::npos);
  CHECK(error_of([] { TrainConfig::from_toml(Toml::parse("[cvae]\nprev_rollout = 1.5\n", "b.toml")); })
            .find("cvae.prev_rollout") != std::string::npos);
  CHECK(error_of([] { TrainConfig::from_toml(Toml::parse("[model]\narch = \"regress\"\n[cvae]\nprev_rollout = 0.5\n", "b")); })
            .find("needs model.arch") != std::string::npos);
  CHECK(error_of([] { TrainConfig::from_toml(Toml::parse("[model]\narch = \"regress\"\nstreams = \"proj\"\n", "b")); })
            .find("model.streams") != std::string::npos);
}

TEST_CASE("toml: a config extends its base, its own keys win", "[config]") {
  namespace fs = std::filesystem;
  const fs::path dir = fs::temp_directory_path() / "diva_toml_base";
  fs::remove_all(dir);
  fs::create_directories(dir / "sub");
  auto write = [](const fs::path& p, const std::string& text) { std::ofstream(p) << text; };
  write(dir / "base.toml", "name = \"base\"\n[train]\nsteps = 10\nbatch = 4\n");
  write(dir / "sub" / "child.toml", "base = \"../base.toml\"\nname = \"child\"\n[train]\nsteps = 20\n");
  Toml t = Toml::load((dir / "sub" / "child.toml").string());
  CHECK(t.get_string("name", "") == "child");
  CHECK(t.get_int("train.steps", 0) == 20);
  CHECK(t.get_int("train.batch", 0) == 4);
  CHECK(!t.has("base"));
  t.check_all_used();
  // A missing base, a base that is not a string, and a cycle are named.
  write(dir / "missing.toml", "base = \"nope.toml\"\n");
  CHECK(error_of([&] { Toml::load((dir / "missing.toml").string()); }).find("nope.toml: cannot open config file") !=
        std::string::npos);
  write(dir / "num.toml", "base = 3\n");
  CHECK(error_of([&] { Toml::load((dir / "num.toml").string()); }).find("'base' must be a \"string\"") != std::string::npos);
  write(dir / "loop.toml", "base = \"loop.toml\"\n");
  CHECK(error_of([&] { Toml::load((dir / "loop.toml").string()); }).find("deeper than 8") != std::string::npos);
  // An unknown key in the child is reported against the child file.
  write(dir / "typo.toml", "base = \"base.toml\"\n[train]\nstpes = 1\n");
  const std::string u = error_of([&] { TrainConfig::load((dir / "typo.toml").string()); });
  CHECK(u.find("typo.toml") != std::string::npos);
  CHECK(u.find("unknown key 'train.stpes'") != std::string::npos);
  // A bad value inherited from the base names the base file and its line.
  write(dir / "badbase.toml", "[train]\nsteps = \"many\"\n");
  write(dir / "usesbad.toml", "base = \"badbase.toml\"\nname = \"x\"\n");
  const std::string b = error_of([&] { TrainConfig::load((dir / "usesbad.toml").string()); });
  CHECK(b.find("badbase.toml:2: key 'train.steps' must be an integer") != std::string::npos);
  fs::remove_all(dir);
}

// Found by fuzz_toml (issue 18): to_toml wrote strings unescaped, so a path holding a
// backslash read back as another path (and a stored config could fail to load); inf and
// nan passed the range checks (data.gen_hours = inf generated forever).
TEST_CASE("config: strings with escapes round-trip; inf, nan and control characters are refused", "[config]") {
  const std::string text = "name = \"a\\\\nb \\\"q\\\" #x\\tz\"\n[data]\ndir = \"C:\\\\data\\\\\"  # a comment\n";
  const TrainConfig c = TrainConfig::from_toml(Toml::parse(text, "esc.toml"));
  CHECK(c.name == "a\\nb \"q\" #x\tz");
  CHECK(c.data.dir == "C:\\data\\");
  const TrainConfig r = TrainConfig::from_toml(Toml::parse(c.to_toml(), "to_toml"));
  CHECK(r.name == c.name);
  CHECK(r.data.dir == c.data.dir);
  CHECK(r.to_toml() == c.to_toml());
  for (const char* bad : {"[data]\ngen_hours = inf\n", "[optim]\nlr = nan\n", "[loss]\npose = inf\n"})
    CHECK(error_of([&] { TrainConfig::from_toml(Toml::parse(bad, "b.toml")); }).find("must be a finite number") !=
          std::string::npos);
  CHECK(error_of([] { TrainConfig::from_toml(Toml::parse(std::string("name = \"a\0b\"\n", 13), "b.toml")); })
            .find("control character 0") != std::string::npos);
  CHECK(error_of([] { Toml::parse("name = \"a\"b\"\n", "b.toml"); }).find("unescaped quote") != std::string::npos);
}
